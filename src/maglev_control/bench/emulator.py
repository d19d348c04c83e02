"""The plant emulator: the compiled plant model advanced in real time.

The bench's plant node calls :meth:`PlantEmulator.advance_to` with the wall-clock
time; the emulator runs the offline engine's own advance phase
(:func:`maglev_control.engine._kernel.plant_advance`: the plant plug's RK4 step at
``dt_s``, its supports, its contact and landing rules) with the coil-current command
held constant between calls, so a command that arrives takes effect at the next step
boundary. What the offline engine's history ring does (delayed reads, the
``A2 X(t - tau)`` term) has no place here: delays on the bench come from the message
path.

Contacts end the run as offline: the rail at ``rail_gap_m``, once lifted the skids,
located inside the step (the emulated time is then the contact's); before lift-off a
touch of the skids is an inelastic landing, as offline.
"""

from __future__ import annotations

import math

import numpy as np

from ..engine import _layout as EL
from ..engine._compile_lock import ensure_compiled
from ..errors import ConfigurationError
from ..plants import PlantModel, plant_id
from ..plants import _magnet as M

__all__ = ["PlantEmulator"]


class PlantEmulator:
    """One magnet advanced step by step (see module docs).

    Parameters
    ----------
    plant : PlantModel
        Any input model, one point; the bench default is the chopper's first-order
        current loop (``input="current_lag"``). The ``A2 X(t - tau)`` term is rejected.
    dt_s : float
        RK4 step [s] (default 10 us, as offline); must lie in (0, 1e-3] s.
    initial_state : (gap_m, velocity_m_s, current_A) or None
        Initial gap [m], velocity [m/s] and coil current [A], checked against the
        plant's gap limits. Default: resting on the skids.

    Raises
    ------
    ConfigurationError
        For a plant with an active ``state_delay``, more than one levitation point, or
        ``dt_s`` outside (0, 1e-3] s.
    """

    def __init__(self, plant: PlantModel, dt_s: float = 1e-5,
                 initial_state: np.ndarray | None = None) -> None:
        from ..engine._dispatch import sealed_kernel

        if plant.state_delay.is_active:
            raise ConfigurationError(
                "the bench plant has no A2 X(t - tau) term: on the bench the delay comes from "
                "the message path; use a plant without state_delay")
        if plant.n_points != 1:
            raise ConfigurationError(f"the bench emulates one magnet, got points={plant.points}")
        if not (0.0 < dt_s <= 1e-3):
            raise ConfigurationError(f"bench dt_s must lie in (0, 1e-3] s, got {dt_s}")
        self.plant = plant
        self.dt_s = float(dt_s)
        self._k = sealed_kernel()
        self._mid = plant_id(plant.kernel)
        self._p = plant.pack()
        x0 = plant.initial_state("skids") if initial_state is None else initial_state
        x0 = plant.check_initial_state(x0)
        self._S = np.zeros((plant.n_srows, 1))
        self._Q = np.zeros((plant.n_q, 1))
        self._W = np.zeros((1, 4 * plant.n_state, 1))
        self._flag = np.zeros(1, dtype=np.int64)
        k = self._k  # its entry points are compiled or loaded now, not in the real-time
        # loop (a cold cache: one process compiles each, the others wait for it, then load)
        p1 = self._p[np.newaxis]
        setup = (self._mid, p1, x0[np.newaxis], self._S, self._Q, 1)
        ensure_compiled(k.plant_setup, *setup)
        any_tv, _, n_pinned = k.plant_setup(*setup)
        self._any_tv = bool(any_tv)
        self._pinned = int(n_pinned)
        self._t = 0.0
        self._status = EL.ST_COMPLETED
        self._cmd = np.zeros(1)
        ensure_compiled(k.plant_command, self._mid, self._cmd, self._S, self._Q, 1)
        self.command_A = 0.0
        self.steps = 0
        advance = (self._mid, p1, self._S, self._Q, 1, self._W, 0.0, 0, self.dt_s,
                   self._any_tv, self._pinned, self._flag)
        ensure_compiled(k.plant_advance, *advance)
        k.plant_advance(*advance)

    @property
    def command_A(self) -> float:
        """The coil-current command held now [A]; setting it applies a new one."""
        return float(self._cmd[0])

    @command_A.setter
    def command_A(self, value: float) -> None:
        self._cmd[0] = float(value)
        if self._status == EL.ST_COMPLETED:
            self._k.plant_command(self._mid, self._cmd, self._S, self._Q, 1)

    @property
    def t(self) -> float:
        """Emulated time [s]."""
        return self._t

    @property
    def state(self) -> tuple[float, float, float]:
        """``(gap_m, velocity_m_s, current_A)``."""
        return float(self._S[0, 0]), float(self._S[1, 0]), float(self._S[2, 0])

    @property
    def status(self) -> str:
        """``"completed"`` while the run goes on, else what ended it (``"rail_contact"``,
        ``"skid_contact"``, ``"diverged"``)."""
        return EL.STATUS_NAMES[self._status]

    @property
    def lifted(self) -> bool:
        """True once the gap went below the lift-off threshold."""
        return bool(self._S[6, 0] < self._p[M.LIFT])

    def advance_to(self, t_s: float) -> str:
        """Integrate up to the last whole step at or before ``t_s``; return the status.

        The coil-current command is held constant over the steps. Once the run has
        ended (a contact), nothing is integrated any more.

        Parameters
        ----------
        t_s : float
            Emulated time to advance to [s]; a time at or before the current one does
            nothing.

        Returns
        -------
        str
            The status after the advance (see :attr:`status`): ``"completed"`` while
            the magnet is free, else the contact that ended the run.
        """
        if self._status != EL.ST_COMPLETED:
            return self.status
        n = int(math.floor((t_s - self._t) / self.dt_s + 1e-9))
        if n > 0:
            code, t, self._pinned = self._k.plant_advance(
                self._mid, self._p[np.newaxis], self._S, self._Q, 1, self._W, self._t, n,
                self.dt_s, self._any_tv, self._pinned, self._flag)
            self._status = int(code)
            self.steps += n if code == EL.ST_COMPLETED else int(math.ceil(
                (t - self._t) / self.dt_s - 1e-9))
            self._t = float(t)
        return self.status
