"""The controller interface.

A controller is a sampled-data law run at the controller rate under zero-order
hold. Its state is explicit: ``init`` returns a :class:`ControllerState` and
``update(state, t, measurement, reference) -> (command, state, signals)`` returns a
new one, leaving the old untouched, so replays are deterministic and comparable.

The command is always a **coil-current command** [A]; the plant clips it to
``[0, current_limit_A]`` (an attracting magnet cannot push) and its input model
(ideal source, lagged current loop, or chopper and coil) turns it into a current.
Force-based laws convert their force demand into a current with Eq. 12 using the
*measured* gap (:func:`force_to_current`, the one implementation of Eq. 12).

Writing a new controller (one file)
-----------------------------------
Subclass :class:`Controller`, decorate it with
:func:`~maglev_control.controllers.register_controller`, and

1. set ``name`` (the registry key), ``signal_names`` (the internals it exposes,
   recorded in the result) and ``n_state`` (length of its state vector);
2. declare its parameters as ``params_spec = {"kp_N_per_m": default, ...}``
   and their units as ``param_units = {"kp_N_per_m": "N/m", ...}`` (``maglev
   controllers`` prints them; override :meth:`parameter_units` where a unit follows an
   option), and validate them in :meth:`_validate` (raise
   :class:`~maglev_control.errors.ParameterError` naming the value and range);
3. implement :meth:`_pack` (parameters -> float vector, may use the nominal plant
   and the controller period) and, if the state does not start at zero,
   :meth:`_init_values`;
4. write the law once, either

   * as a numba ``njit`` function ``kernel(p, s, sig, t, y, ref, cmd)`` over *lanes*
     ``l`` (one lane per run and levitation point): ``p[k, l]`` parameters, ``s[k, l]``
     state (updated in place), ``sig[k, l]`` signals, ``y[c, l]`` the measurement
     (rows :data:`Y_GAP` gap [m], :data:`Y_RATE` gap rate [m/s], :data:`Y_CURRENT`
     coil current [A]), ``ref[l]`` target gap [m], writing the current command
     ``cmd[l]`` [A]. Set ``kernel = staticmethod(my_law)``; the registry gives it a
     kernel id and the engine's compiled dispatch, generated from the registry, calls
     it (keep the loop free of data-dependent branches where you can: it then
     vectorises). Mark it ``inline="always"``; it runs compiled and, through its
     ``py_func``, on the plain-Python reference engine;
   * or as the Python method :meth:`_update_impl` (runs on the plain-Python engine only).

5. optionally name the packed rows and the state rows (``packed_rows``, ``state_rows``):
   the C export (``maglev export-c``) translates the compiled law's source to C99 and
   uses these names in its parameter and state structs.

A compiled law must be registered before the first compiled run of a process (the
engine then seals its dispatch); ``"package.module:Class"`` references and entry
points (group ``maglev_control.controllers``) do that for you.

The base class does the validation and bookkeeping; subclasses never copy state.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import ParameterError, check_finite
from ..plants import PlantModel
from ..plants._magnet import force_to_current

__all__ = ["Controller", "ControllerState", "Measurement", "current_from_force", "force_law_tf",
           "row_indices",
           "force_to_current", "Y_GAP", "Y_RATE", "Y_CURRENT", "N_MEASURED"]

#: rows of the measurement matrix ``y`` a compiled law reads
Y_GAP, Y_RATE, Y_CURRENT = 0, 1, 2
N_MEASURED = 3


@dataclass(frozen=True)
class Measurement:
    """What the controller receives at one tick (already delayed and noisy).

    Attributes
    ----------
    gap_m : float
        Measured air gap [m].
    velocity_m_s : float
        Measured gap velocity [m/s].
    current_A : float
        Measured coil current [A].
    """

    gap_m: float
    velocity_m_s: float
    current_A: float


@dataclass(frozen=True)
class ControllerState:
    """Explicit controller state: packed parameters and the state vector.

    ``params`` is fixed for a run; ``values`` changes at every update (a new
    object each time).

    Attributes
    ----------
    params : numpy.ndarray
        The packed parameter vector the law reads (:meth:`Controller.pack`).
    values : numpy.ndarray
        The law's state vector, shape ``(n_state,)``.
    period_s : float
        Controller period [s].
    """

    params: np.ndarray
    values: np.ndarray
    period_s: float


def force_law_tf(Fn, Fd, plant: PlantModel) -> tuple[np.ndarray, np.ndarray]:
    """``C(s)`` of a force law ``dF = Fn/Fd E_m`` through Eq. 12 linearised:
    ``dI = (i0/x0) dx_m + i0/(2 m g) dF``.

    Parameters
    ----------
    Fn, Fd : array_like
        Numerator and denominator (highest power first) of the force law from the
        measured gap deviation [m] to the force deviation [N].
    plant : PlantModel
        The plant whose equilibrium (current i0 at the target gap x0, weight m g)
        linearises Eq. 12.

    Returns
    -------
    num, den : numpy.ndarray
        ``C(s)`` from the measured gap deviation [m] to the current command [A].
    """
    ep = plant.params
    i0, x0 = ep.equilibrium_current(), ep.target_gap_m
    Fn, Fd = np.atleast_1d(np.asarray(Fn, float)), np.atleast_1d(np.asarray(Fd, float))
    num = np.polyadd((i0 / x0) * Fd, (i0 / (2.0 * ep.weight_N)) * Fn)
    return num, Fd


def current_from_force(force_N: float, gap_m: float, force_constant: float) -> float:
    """Eq. 12: coil current [A] for a force demand [N] at a measured gap [m].

    A negative demand (which an attracting magnet cannot produce) gives zero
    current; so does a non-positive measured gap. The same function as the compiled
    laws use (:func:`force_to_current`), run as Python.

    Parameters
    ----------
    force_N : float
        Force demand [N].
    gap_m : float
        Measured air gap [m].
    force_constant : float
        ``k_F`` of Eq. 12, ``F = k_F (i / x)^2`` [N m^2/A^2].

    Returns
    -------
    float
        Coil current [A], ``x sqrt(F / k_F)``.

    Examples
    --------
    >>> current_from_force(4.0, 0.01, 1.0e-4)
    2.0
    """
    return float(force_to_current.py_func(float(force_N), float(gap_m), float(force_constant)))


def row_indices(rows: tuple[tuple[str, str, str], ...], *names: str,
                partial: bool = False) -> tuple[int, ...]:
    """The indices of the named rows of a ``packed_rows`` / ``state_rows`` table, in
    the order asked, so that the constants a compiled law reads come from the table
    (one description of the layout: moving a row in the table moves the constant).

    Every name must be a row of the table, once; unless ``partial``, every row of the
    table must be asked for. Raises ``ValueError`` naming what is missing (a bug in a
    controller module, met at import).
    """
    table = [r[0] for r in rows]
    if len(set(table)) != len(table):
        raise ValueError(f"row names repeat in the table: {table}")
    if len(set(names)) != len(names):
        raise ValueError(f"a row is asked for twice: {names}")
    unknown = [n for n in names if n not in table]
    if unknown:
        raise ValueError(f"no such rows {unknown}; the table has {table}")
    if not partial and len(names) != len(table):
        raise ValueError(f"rows not asked for: {[n for n in table if n not in names]}")
    return tuple(table.index(n) for n in names)


class Controller(ABC):
    """Base class of every levitation controller (see the module docs)."""

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    signal_names: ClassVar[tuple[str, ...]] = ()
    n_state: ClassVar[int] = 0
    params_spec: ClassVar[dict[str, Any]] = {}
    #: the compiled law (a numba njit function, see the module docs), or None for a
    #: controller written only in Python (:meth:`_update_impl`)
    kernel: ClassVar[Any] = None
    #: names of the packed parameter rows, ``(c_name, unit, meaning)`` each, for the C
    #: export's parameter struct (:mod:`maglev_control.export`); None: ``p0, p1, ...``
    packed_rows: ClassVar[tuple[tuple[str, str, str], ...] | None] = None
    #: names of the state rows, the same way (None: ``s0, s1, ...``)
    state_rows: ClassVar[tuple[tuple[str, str, str], ...] | None] = None
    #: unit of each quantity in ``params_spec`` (``"1"``: dimensionless); an option
    #: (a string or bool choice) has none. A law whose units follow one of its options
    #: (the paper's symbols ``kp``, ``c1``, ``K2`` keep their names, so their units come
    #: from ``structure``/``units``) overrides :meth:`parameter_units` instead.
    param_units: ClassVar[dict[str, str]] = {}

    def __init__(self, **params: Any) -> None:
        unknown = sorted(set(params) - set(self.params_spec))
        if unknown:
            allowed = ", ".join(sorted(self.params_spec)) or "none"
            raise ParameterError(
                f"unknown parameter(s) {unknown} for controller {self.name!r}; allowed: {allowed}"
            )
        merged = dict(self.params_spec)
        merged.update(params)
        self.params = self._validate(merged)

    # ---- to be provided by subclasses --------------------------------------------
    def _validate(self, params: dict[str, Any]) -> dict[str, Any]:
        """Check and normalise parameters; default: every value finite."""
        return {k: (check_finite(f"{self.name}.{k}", v) if isinstance(v, (int, float))
                    and not isinstance(v, bool) else v) for k, v in params.items()}

    @abstractmethod
    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        """Packed float parameter vector read by the law."""

    def _init_values(self, plant: PlantModel, period_s: float, p: np.ndarray) -> np.ndarray:
        """Initial state vector (default zeros)."""
        return np.zeros(self.n_state)

    def _update_impl(self, p: np.ndarray, s: np.ndarray, t: float, y: Measurement,
                     reference: float, sig: np.ndarray) -> float:
        """The law of a Python-only controller; mutates ``s`` and ``sig`` in place and
        returns the current command [A]. Not called for a controller with a ``kernel``."""
        raise TypeError(f"{type(self).__name__} must set kernel or override _update_impl")

    # ---- public API ---------------------------------------------------------------
    def parameter_units(self) -> dict[str, str]:
        """The unit of every quantity among this controller's parameters, under its
        options (``maglev controllers`` prints them beside the defaults).

        Returns
        -------
        dict of str to str
            Parameter name to unit (``"1"``: dimensionless); options are left out.
        """
        return {k: u for k, u in self.param_units.items() if k in self.params_spec}

    @property
    def second_channel(self) -> str | None:
        """What the law needs on the second measured row (``y[1]``): None — whatever the
        plant puts there (its rate); ``"acceleration"`` — the magnet's acceleration,
        which only some plants supply (the engine refuses a plant that does not)."""
        return None

    @property
    def compiled(self) -> bool:
        """True when the controller has a compiled law (it then runs on the compiled
        engine; its kernel id comes from the registry)."""
        return type(self).kernel is not None

    @property
    def kernel_id(self) -> int:
        """Index of the law in the engine's generated dispatch (-1: Python only)."""
        if type(self).kernel is None:
            return -1
        from ._registry import law_id

        return law_id(type(self).kernel, who=f"controller {self.name!r}")

    def pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        """Packed parameter vector for ``plant`` at controller period ``period_s`` [s].

        Parameters
        ----------
        plant : PlantModel
            The nominal plant the law is built for (mass, force constant, target gap).
        period_s : float
            Controller period [s].

        Returns
        -------
        numpy.ndarray
            The finite float vector the law reads (rows: ``packed_rows``).
        """
        p = np.asarray(self._pack(plant, float(period_s)), dtype=float)
        if not np.all(np.isfinite(p)):
            raise ParameterError(f"controller {self.name!r} packed non-finite parameters {p}")
        return p

    def init(self, plant: PlantModel | None = None, period_s: float = 1e-4) -> ControllerState:
        """Initial state for ``plant`` (default plant) at period ``period_s`` [s].

        Parameters
        ----------
        plant : PlantModel, optional
            The nominal plant (default: the paper's Table 1 magnet).
        period_s : float
            Controller period [s] (default 0.1 ms).

        Returns
        -------
        ControllerState
            Packed parameters and the initial state vector.
        """
        plant = PlantModel() if plant is None else plant
        p = self.pack(plant, period_s)
        s = np.asarray(self._init_values(plant, period_s, p), dtype=float).copy()
        if s.shape != (self.n_state,):
            raise ParameterError(f"controller {self.name!r} state must have shape "
                                 f"({self.n_state},), got {s.shape}")
        return ControllerState(params=p, values=s, period_s=float(period_s))

    def update(
        self, state: ControllerState, t: float, measurement: Measurement | tuple[float, ...],
        reference: float,
    ) -> tuple[float, ControllerState, dict[str, float]]:
        """One controller tick.

        Parameters
        ----------
        state : ControllerState
            From :meth:`init` or a previous update (not modified).
        t : float
            Tick time [s].
        measurement : Measurement or (gap_m, velocity_m_s, current_A)
        reference : float
            Target gap [m].

        Returns
        -------
        command : float
            Current command [A].
        new_state : ControllerState
        signals : dict
            The controller's named internals at this tick.
        """
        from ._runner import LawRunner

        y = measurement if isinstance(measurement, Measurement) else Measurement(*measurement)
        run = LawRunner(self, state)
        cmd = run.step(float(t), y.gap_m, y.velocity_m_s, y.current_A, float(reference))
        new = ControllerState(params=state.params, values=run.values, period_s=state.period_s)
        return cmd, new, run.signals()

    def linearise(self, plant: PlantModel, period_s: float = 1e-4
                  ) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """The law linearised about the target gap: ``dI = C(s) E_m``.

        Controllers that cannot be linearised raise
        :class:`~maglev_control.errors.ConfigurationError`.

        Parameters
        ----------
        plant : PlantModel
            The plant whose equilibrium the law is linearised about.
        period_s : float
            Controller period [s] (the linear model is continuous; the period only
            enters laws whose constants depend on it).

        Returns
        -------
        num, den : numpy.ndarray
            Polynomial coefficients of ``C(s)`` (highest power first) from the measured
            gap deviation [m] to the current command [A] (the velocity measurement
            enters as ``s E_m``).
        notes : list of str
            What the linearisation left out.
        """
        from ..errors import ConfigurationError

        raise ConfigurationError(f"controller {self.name!r} has no linearisation")

    def describe(self) -> dict[str, Any]:
        """Name, parameters and description, for reports and JSON summaries.

        Returns
        -------
        dict
            ``controller`` (the registry name), ``description`` and ``params``.
        """
        return {"controller": self.name, "description": self.description,
                "params": dict(self.params)}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"
