"""The plant-model plug: what a plant gives the engine.

A plant model is two halves, usually two files:

* its **compiled half**, a :class:`PlantKernel`: numba functions over the *lanes* of
  a chunk (one column per run) that the engine's generated dispatch calls in each
  phase of a tick. The integration scheme is the engine's (one RK4 for every plug,
  ``engine._rk4.rk4_for``): the plug writes its right-hand side as
  ``rhs(c, x) -> dx`` on a lane's state tuple and its step over the lanes with it.
* its **Python half**, a :class:`PlantPlug`: a frozen dataclass of parameters (units
  in the names) that validates them, packs them into the float vector its kernel
  reads, and knows its state vector (names, units), its levitation points, their
  measured outputs and the nominal single magnet each point's controller is designed
  for.

The lanes (see the magnet, :mod:`._magnet`, for a worked layout)::

    S (n_srows, R)  rows 0..N-1 the state X, rows N..2N-1 its first stage (the
                    right-hand side at the step start: FSAL), then the plug's own rows
    Q (n_q, R)      row 0 (engine._layout.Q_LIVE): 1 while the run goes on, 0 once it
                    ended (the right-hand side must then freeze the state); the rest
                    is the plug's: coefficients, limits, held commands, mode flags

The hooks (every one takes the plug's ``variant`` constant first; ``P`` is the number
of levitation points; a lane of the controllers is ``l = p R + r``):

==================  ===================================================================
``init``            ``(pp, x0, S, Q, P) -> (any_tv, any_sd, n_pinned)``: fill the lanes;
                    some run has time-varying coefficients / a delayed-state term; how
                    many points rest on supports (released by ``unpin``)
``commands``        ``(cmd, S, Q, P)``: new commands take effect (clip, hold)
``coeffs``          ``(pp, t, dt, Q)``: time-varying coefficients of the step from ``t``
``sd_tau``          ``(pp, r, S, Q, P) -> tau``: run ``r``'s delayed-state term now
                    (0: none); the engine then reads the state at ``t_k - tau`` from
                    its history for the three stage times ``k``
``sd_input``        ``(pp, r, k, xd, Q, S, P)``: stage ``k``'s delayed-state input
``sd_fixed``        ``(pp, r) -> tau``: the delay run ``r``'s term has whenever it is
                    on, where that is the same throughout the run (0: never on; then
                    ``sd_tau`` must be 0 or this value in every step), or -1.0 where
                    it may change; where every run of a chunk has one and the runs
                    with a nonzero one share a whole number of steps ``d``, a batch
                    calls ``sd_lanes`` in every step from step ``d + 1`` on (whether
                    a run's term is on yet or not) and asks ``sd_tau`` no more; a
                    single run with ``d`` no shorter than a controller period asks it
                    at each period's start and offers the period to ``sd_block``
``sd_lanes``        ``(pp, X0, XH, X1, Q, S, P)``: all three stages for every run at
                    once from the delayed states ``X0, XH, X1 (N, R)`` at
                    ``t_k - tau`` (``X0``, ``X1``: read-only views of the engine's
                    history; the engine calls it when every run whose term is on has
                    the same delay, a whole number of steps); it must give what
                    ``sd_input`` gives where ``sd_tau`` is on, and leave the other
                    runs' inputs as they are (it may write them again with the value
                    they hold: the engine's ``Q`` starts zeroed)
``sd_block``        ``(pp, H, s0, M, jumped, h8, B, S, Q, P) -> bool``: a single run's
                    inputs for the ``K`` steps of a controller period at once, where its
                    fixed delay (``sd_fixed``) is a whole number ``d`` of steps no
                    shorter than the period, the period starts at step ``d + 1`` or
                    later and the term is on (``sd_tau``) at its start. The delayed
                    nodes are slots ``s0, s0 + 1, ..`` (mod ``M``) of the history
                    ``H (M, 4N, 1)`` (read-only; its layout is the kernel's, see
                    ``engine._kernel``): step ``k``'s stage times ``t - tau`` and
                    ``t + dt - tau`` fall on slots ``s0 + k`` and ``s0 + k + 1``
                    (rows ``0..N-1``), ``t + dt/2 - tau`` between them,
                    at ``engine._rk4.midpoint`` of the first slot's values and
                    derivatives (rows ``b0..``, ``b0 + 2N..``; ``b0 = N`` where
                    ``jumped[slot]``, else 0) and the second's (rows ``0..``,
                    ``2N..``), ``h8 = dt/8``. The plug writes what ``sd_lanes`` would
                    write into run 0's rows of ``Q`` in step ``k`` into column ``k`` of
                    ``B (n_q, K)``, the same rows, and returns True, only where that
                    holds for every one of the steps whatever the state does meanwhile
                    (else False: the engine calls ``sd_lanes`` step by step; a plug
                    without a block form returns False)
``sd_take``         ``(B, k, Q, P)``: step ``k``'s inputs from column ``k`` of ``B`` into
                    run 0's rows of ``Q`` (called in each of those steps where
                    ``sd_lanes`` would be)
``unpin``           ``(S, Q, P, flag) -> n``: release resting points before a step
                    (each with its first stage afresh)
``first_stage``     ``(S, Q, P, r)``; ``first_stage_lanes (S, Q, P)``: the first stage
                    afresh after a jump (one run; every run)
``step_one``        ``(plain, dt, S, Q, P) -> n``: one step of run 0, inlined
``step_lanes``      the same for every run (lane-major: the magnet's is vectorised
                    across runs, and so is the girder's fast step); both
                    return how many points flagged an event (``plain``: no
                    time-varying coefficients, no delayed-state term)
``flags``           ``(dt, W, ws, b0, S, Q, P, flag)``: which runs flagged (``W[ws]``
                    the step start, as for ``resolve``)
``resolve``         ``(r, t, dt, W, ws, b0, S, Q, P) -> (code, t_event, n)``: a
                    flagged, finite run: 0 to go on (``n`` points landed on supports),
                    or a contact status with the point ``n`` and the located time;
                    ``W[ws]`` holds the step start (values from row ``b0``, first
                    stage ``2N`` rows further), from which the plug integrates the
                    step again to locate a contact (the magnet: finely, see its
                    ``contact_fine``); it may also replace the step's end state and
                    its first stage and go on (a split at a kink). A non-finite
                    state is the engine's: it restores the step start and ends the
                    run ``diverged``
``outputs``         ``(j, XD, Q, Y, l0, P)``: point ``j``'s measured gap, gap rate and
                    current from the interpolated states ``XD`` (only the rows
                    :meth:`PlantPlug.output_rows` names are filled; ``Q`` for the
                    plug's coefficients, e.g. mode shapes) into lanes ``l0 ..`` of ``Y``
``steps_one``       ``(plain, dt, n, k, S, Q, P, B, blk, W, w, L) -> (done, nflag)``
                    (optional: ``None`` gives the engine's own loop of ``step_one``):
                    up to ``n`` steps of run 0, steps ``k ..`` of a controller period
                    in which nothing else happens (no command takes effect, no point
                    rests, constant coefficients); with ``blk`` each step first takes
                    its delayed-state inputs (``sd_take(B, k + i, Q, P)``). After each
                    step it stores the end node as the engine's history does, rows
                    ``0..N-1`` of ``S`` into ``W[w', 0..N-1, 0]`` and rows ``N..2N-1``
                    into ``W[w', 2N..3N-1, 0]``, ``w'`` the slot after ``w`` (mod ``L``),
                    and moves on to it; at the first step that flags it stops with that
                    step made but not stored. ``done``: the steps made and stored;
                    ``nflag``: what that step's ``step_one`` would have returned (0:
                    none flagged). The same bits as ``step_one`` step by step; a loop
                    of the plug's own can be compiled for its model (the magnet's is)
==================  ===================================================================

Shapes (``R`` runs in the chunk, ``L = P R`` lanes): ``pp (R, len(pack()))``,
``x0 (R, N)``, ``cmd (L,)``, ``Y (3, L)``, ``XD (N, R)``, ``flag`` int64 ``(R,)``,
``W (slots, 4N, R)`` with ``b0`` 0 or ``N`` (after a jump). Every plug's hook sits in
one generated ``if``/``elif`` chain per hook, so return types must be the magnet's:
``init -> (bool, bool, int)``, ``resolve -> (int, float, int)``, ``sd_tau`` and
``sd_fixed -> float``, ``sd_block -> bool``, ``unpin``/``step_*`` ``-> int``,
``steps_one -> (int, int)``. The
engine's history keeps rows ``0..2N-1`` of ``S``; after a non-finite step it restores
rows ``0..N-1`` only (the plug's own rows are its business). ``init``, ``unpin`` and a
landing in ``resolve`` refresh the first stage themselves; after ``commands`` the
engine does (``first_stage*``). A point reports three measured channels (gap, gap
rate, current: the sensor model's noise and quantisation apply to these).

(``sd_block`` and ``sd_take`` are new in this version, as ``sd_fixed`` and the
three-stage ``sd_lanes`` were in the one before: a plug written before needs
``sd_fixed``, returning -1.0 to keep the engine asking ``sd_tau`` in every step, its
``sd_lanes`` in the new form, and an ``sd_block`` that returns False with an
``sd_take`` that does nothing; a :class:`PlantKernel` is built from the hooks in
:data:`HOOKS` order, so build it by keyword or from that list. ``steps_one``, newer
still, is optional: the last field, ``None`` by default.)

Register the kernel with :func:`maglev_control.plants.register_plant_kernel` before
the first compiled run (the engine seals its dispatch then, as for controllers); the
plug's ``kernel`` property must return that same registered object (ids are looked up
by identity).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import namedtuple
from typing import Any

import numpy as np

__all__ = ["PlantKernel", "PlantPlug", "HOOKS", "OPTIONAL_HOOKS"]

#: hook name -> its arguments after ``variant`` (the generated dispatch's signatures),
#: and whether it returns a value
HOOKS: dict[str, tuple[str, bool]] = {
    "init": ("pp, x0, S, Q, P", True),
    "commands": ("cmd, S, Q, P", False),
    "coeffs": ("pp, t, dt, Q", False),
    "sd_tau": ("pp, r, S, Q, P", True),
    "sd_input": ("pp, r, k, xd, Q, S, P", False),
    "sd_fixed": ("pp, r", True),
    "sd_lanes": ("pp, X0, XH, X1, Q, S, P", False),
    "sd_block": ("pp, H, s0, M, jumped, h8, B, S, Q, P", True),
    "sd_take": ("B, k, Q, P", False),
    "unpin": ("S, Q, P, flag", True),
    "first_stage": ("S, Q, P, r", False),
    "first_stage_lanes": ("S, Q, P", False),
    "step_one": ("plain, dt, S, Q, P", True),
    "step_lanes": ("plain, dt, S, Q, P", True),
    "flags": ("dt, W, ws, b0, S, Q, P, flag", False),
    "resolve": ("r, t, dt, W, ws, b0, S, Q, P", True),
    "outputs": ("j, XD, Q, Y, l0, P", False),
    "steps_one": ("plain, dt, n, k, S, Q, P, B, blk, W, w, L", True),  # optional: last
}
#: hooks a plug may leave out (``None``): the engine generates a default (see
#: ``engine._dispatch``)
OPTIONAL_HOOKS = ("steps_one",)

#: A plant model's compiled half: its name, its variant constant and one numba
#: function per hook (``inline="always"``: the dispatch inlines them into the kernel).
PlantKernel = namedtuple("PlantKernel", ["name", "variant", *HOOKS],
                         defaults=(None,) * len(OPTIONAL_HOOKS))


class PlantPlug(ABC):
    """The Python half of a plant model (see the module docs).

    Subclasses are frozen dataclasses. Besides what is declared here the engine reads
    one thing more: :meth:`point_plant` returns a one-point
    :class:`~maglev_control.plants.PlantModel` (controllers design against it; the
    engine checks targets against its rail and skid gaps and records its force
    constant).
    """

    @property
    @abstractmethod
    def kernel(self) -> PlantKernel:
        """The compiled half (registered)."""

    @property
    @abstractmethod
    def n_points(self) -> int:
        """Levitation points P (>= 1), each with its own controller, delay, actuation."""

    @property
    @abstractmethod
    def state_names(self) -> tuple[str, ...]:
        """Names of the state vector's entries (units in the names)."""

    @property
    def n_state(self) -> int:
        """Length N of the state vector."""
        return len(self.state_names)

    @property
    @abstractmethod
    def n_srows(self) -> int:
        """Rows of the lane state S (at least 2N)."""

    @property
    @abstractmethod
    def n_q(self) -> int:
        """Rows of the lane matrix Q."""

    @abstractmethod
    def pack(self) -> np.ndarray:
        """The float parameter vector the kernel reads.

        Returns
        -------
        numpy.ndarray
            1-D float parameters (one row ``pp`` of the kernel's input).
        """

    @abstractmethod
    def output_rows(self) -> np.ndarray:
        """The state rows each point's measured outputs read.

        Returns
        -------
        numpy.ndarray
            ``(P, K)`` integers: row ``p`` holds the state rows point ``p`` reads.
        """

    @abstractmethod
    def initial_state(self, start: Any = ...) -> np.ndarray:
        """A state vector ``(N,)`` for a named start.

        Parameters
        ----------
        start : Any
            The start, e.g. a name such as :attr:`default_start` (the plug defines
            which it accepts).

        Returns
        -------
        numpy.ndarray
            The state vector, ``(N,)``.
        """

    @abstractmethod
    def check_initial_state(self, x0: np.ndarray) -> np.ndarray:
        """A validated state vector ``(N,)``.

        Parameters
        ----------
        x0 : numpy.ndarray
            A state vector given by the user.

        Returns
        -------
        numpy.ndarray
            The validated state vector, ``(N,)``.
        """

    @abstractmethod
    def point_plant(self, p: int) -> Any:
        """The single-magnet model a controller of point ``p`` is designed against.

        Parameters
        ----------
        p : int
            Levitation point, ``0 <= p < n_points``.

        Returns
        -------
        PlantModel
            A :class:`~maglev_control.plants.PlantModel` with one point.
        """

    @abstractmethod
    def outputs_from_states(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """Each point's gap, velocity and current from recorded states.

        Parameters
        ----------
        states : numpy.ndarray
            Recorded states ``(n, N)``.

        Returns
        -------
        dict of str to numpy.ndarray
            ``gap`` [m], ``velocity`` [m/s] and ``current`` [A], each ``(n, P)``.
        """

    @property
    def batch_key(self) -> Any:
        """What the runs of one batch must share besides the kernel (default: nothing
        more); a chunk's kernel may read it from the first run alone."""
        return self.kernel.name

    @property
    def default_start(self) -> str:
        """The named start :meth:`initial_state` gives a run that names none."""
        return "skids"

    @property
    def second_channel(self) -> str:
        """What the second measured row carries: ``"rate"`` (a velocity: the magnet's gap
        rate) or ``"acceleration"`` (a plug that offers it)."""
        return "rate"

    @property
    def state_delay_s(self) -> float:
        """The longest delay of a delayed-state term (sizes the history); 0: none."""
        return 0.0

    def step_warnings(self, dt_s: float) -> list[str]:
        """Reasons the engine's step ``dt_s`` is too coarse for this plant.

        The engine warns them once per batch; the default has none.

        Parameters
        ----------
        dt_s : float
            The engine's RK4 step [s].

        Returns
        -------
        list of str
            One message per reason; empty when the step is fine.
        """
        return []

    def describe(self) -> dict[str, Any]:
        """Settings for result metadata.

        Returns
        -------
        dict
            JSON-serialisable settings; the default names the plug's class.
        """
        return {"plant": type(self).__name__}
