"""The single-electromagnet EMS plant (paper Section 2).

States and inputs (SI units inside the whole engine):

=========  ===========================  ======  =====================================
symbol     meaning                      unit    limits
=========  ===========================  ======  =====================================
``x``      air gap, magnet to rail      m       ``rail_gap_m < x <= skid_gap_m``
``v``      gap velocity ``dx/dt``       m/s     positive = gap opening (falling)
``i``      coil current                 A       ``0 <= i``; command clipped to
                                                ``[0, current_limit_A]``
``i_cmd``  current command (input)      A       from the controller
=========  ===========================  ======  =====================================

Dynamics (Eq. 9/10/11) with actual mass ``m_a = m + dm (+ mass step)``::

    dx/dt = v                                   (+ A2 row 1 . X(t - tau))
    dv/dt = g + (f_d - k_F (i / x)^2) / m_a     (+ A2 row 2 . X(t - tau))
    k_F   = mu0 A N^2 / 4       (Eq. 4; the paper's kappa = k_F / m)

Three input models, chosen by ``PlantModel.input``:

* ``"current"`` — an ideal current source, ``i = clip(i_cmd)`` at once (Eq. 11,
  the paper's Remark 1);
* ``"current_lag"`` — a first-order current loop, ``di/dt = (clip(i_cmd) - i)/T``;
* ``"voltage"`` — the coil dynamics Eq. 8/10,
  ``di/dt = (x/L_c)(u - R i) + v i / x`` with ``L(x) = L_c / x``, ``L_c = mu0 N^2 A / 2``,
  driven by a chopper whose proportional current loop sets
  ``u = clip(R i_cmd + K_c (i_cmd - i), -U_max, U_max)``; the current cannot
  reverse (``i >= 0``).

Inductance. The models use the gap-dependent inductance of Eq. 6, which is
167.5 mH at the 8.5 mm target gap. Table 1 prints 177.8 mH; that figure is kept as
:attr:`ElectromagnetParams.printed_inductance_H` for reference only (the two
differ by 6 %, plausibly leakage flux that Eq. 6 ignores).

Physical limits the paper leaves out: the magnet only attracts (``F >= 0``,
``i >= 0``); the current is limited; the magnet touches the rail at
``rail_gap_m`` (default 0) and rests on its skids at ``skid_gap_m`` (default
16 mm). The paper's initial state ``X0 = [0.0016, 0]`` is read as the magnet
resting on its skids at 16 mm (a factor-ten typo: a 1.6 mm start is 6.9 mm
*closer* to the rail than the target, which no levitation start looks like);
``PlantModel.initial_state("paper-literal")`` keeps the literal 1.6 mm reachable.
While resting on the skids the magnet stays put until the magnetic force
exceeds its weight plus any downward disturbance.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Literal

import numpy as np

from ..disturbance import Disturbance
from ..errors import (
    ConfigurationError,
    ParameterError,
    check_finite,
    check_nonnegative,
    check_positive,
)
from . import _magnet as M
from ._base import PlantKernel, PlantPlug

__all__ = [
    "ElectromagnetParams",
    "StateDelayTerm",
    "PlantModel",
    "PLANT_INPUTS",
]

PLANT_INPUTS = tuple(M.VARIANTS)
#: most levitation points of one run of independent magnets
MAX_POINTS = 64

#: Gap floor used inside the force law and coil equation to keep them finite in the
#: last micrometres before rail contact (contact itself is declared at rail_gap_m).
FORCE_GAP_FLOOR_M = 1e-5


@dataclass(frozen=True)
class ElectromagnetParams:
    """Physical parameters of one levitation electromagnet (paper Table 1).

    Parameters
    ----------
    mass_kg : float
        Nominal levitated mass ``m`` [kg], Table 1: 100.
    coil_resistance_ohm : float
        Coil resistance ``R`` [ohm], Table 1: 0.420.
    turns : float
        Number of coil turns ``N``, Table 1: 340.
    pole_width_m, pole_length_m : float
        Magnetic pole face 28 mm x 700 mm (Table 1) [m]; ``A = width * length``.
    mu0_H_per_m : float
        Permeability of free space [H/m], ``4 pi 1e-7``.
    target_gap_m : float
        Target levitation gap [m], Table 1: 8.5 mm.
    printed_inductance_H : float
        The coil inductance printed in Table 1 [H] (177.8 mH). Informational: the
        models use ``L(x)`` of Eq. 6 (see module docs).
    gravity_m_per_s2 : float
        Gravitational acceleration ``g`` [m/s^2].

    Examples
    --------
    >>> p = ElectromagnetParams()
    >>> round(p.equilibrium_current(), 2)
    9.98
    >>> round(p.inductance() * 1e3, 1)
    167.5
    """

    mass_kg: float = 100.0
    coil_resistance_ohm: float = 0.420
    turns: float = 340.0
    pole_width_m: float = 0.028
    pole_length_m: float = 0.700
    mu0_H_per_m: float = 4.0e-7 * math.pi
    target_gap_m: float = 0.0085
    printed_inductance_H: float = 0.1778
    gravity_m_per_s2: float = 9.81

    def __post_init__(self) -> None:
        for f in fields(self):
            check_positive(f"ElectromagnetParams.{f.name}", getattr(self, f.name))

    # ---- derived quantities ----------------------------------------------------
    @property
    def pole_area_m2(self) -> float:
        """Effective pole area ``A`` [m^2]."""
        return self.pole_width_m * self.pole_length_m

    @property
    def force_constant(self) -> float:
        """``k_F = mu0 A N^2 / 4`` [N m^2/A^2]: ``F = k_F (i/x)^2`` (Eq. 4)."""
        return self.mu0_H_per_m * self.pole_area_m2 * self.turns**2 / 4.0

    @property
    def kappa(self) -> float:
        """The paper's transmission coefficient ``kappa = mu0 A N^2 / (4 m)`` [m^3/(A^2 s^2)]."""
        return self.force_constant / self.mass_kg

    @property
    def inductance_constant(self) -> float:
        """``L_c = mu0 N^2 A / 2`` [H m]: ``L(x) = L_c / x`` (Eq. 6)."""
        return self.mu0_H_per_m * self.turns**2 * self.pole_area_m2 / 2.0

    @property
    def weight_N(self) -> float:
        """Nominal weight ``m g`` [N]."""
        return self.mass_kg * self.gravity_m_per_s2

    def inductance(self, gap_m: float | None = None) -> float:
        """Gap-dependent coil inductance ``L(x) = mu0 N^2 A / (2 x)`` [H] (Eq. 6).

        Parameters
        ----------
        gap_m : float, optional
            Air gap ``x`` [m], > 0; default: the target gap.

        Returns
        -------
        float
            Coil inductance [H].
        """
        x = self.target_gap_m if gap_m is None else check_positive("gap_m", gap_m, "m")
        return self.inductance_constant / x

    def force(self, current_A: np.ndarray | float, gap_m: np.ndarray | float) -> np.ndarray:
        """Attractive magnetic force ``F = k_F (i/x)^2`` [N] (magnitude of Eq. 4).

        No gap floor is applied here (the engine's force law uses
        :data:`FORCE_GAP_FLOOR_M`): a zero gap gives inf or NaN.

        Parameters
        ----------
        current_A : float or array_like
            Coil current ``i`` [A].
        gap_m : float or array_like
            Air gap ``x`` [m] (broadcast against ``current_A``).

        Returns
        -------
        numpy.ndarray
            Force [N], the broadcast shape of the inputs (0-d for scalars).
        """
        i = np.asarray(current_A, dtype=float)
        x = np.asarray(gap_m, dtype=float)
        return self.force_constant * (i / x) ** 2

    def equilibrium_current(self, gap_m: float | None = None,
                            mass_kg: float | None = None) -> float:
        """Current ``i0`` [A] whose force balances the weight at ``gap_m`` (Eq. 12).

        Parameters
        ----------
        gap_m : float, optional
            Air gap [m], > 0; default: the target gap.
        mass_kg : float, optional
            Levitated mass [kg], > 0; default: the nominal mass.

        Returns
        -------
        float
            ``i0 = x sqrt(m g / k_F)`` [A].
        """
        x = self.target_gap_m if gap_m is None else check_positive("gap_m", gap_m, "m")
        m = self.mass_kg if mass_kg is None else check_positive("mass_kg", mass_kg, "kg")
        return x * math.sqrt(m * self.gravity_m_per_s2 / self.force_constant)

    def current_for_force(self, force_N: float, gap_m: float) -> float:
        """Eq. 12: the current that produces ``force_N`` (>= 0) at ``gap_m`` [A].

        Parameters
        ----------
        force_N : float
            Demanded attractive force [N]; a negative demand gives no current (the
            magnet cannot push).
        gap_m : float
            Air gap [m]; a non-positive gap gives no current.

        Returns
        -------
        float
            ``i = x sqrt(F / k_F)`` [A], >= 0.

        Examples
        --------
        >>> p = ElectromagnetParams()
        >>> round(p.current_for_force(p.weight_N, p.target_gap_m), 2)
        9.98
        >>> p.current_for_force(-10.0, p.target_gap_m)
        0.0
        """
        return float(M.force_to_current.py_func(float(force_N), float(gap_m),
                                                self.force_constant))

    def linearise(
        self, gap_m: float | None = None, input: Literal["current", "voltage"] = "current"
    ) -> tuple[np.ndarray, np.ndarray]:
        """Linearisation about the equilibrium at ``gap_m`` (default: the target gap).

        ``input="current"``: states ``(x, v)``, input ``i`` (Eq. 11); the open-loop
        poles are ``+-sqrt(2 g / x0)`` (about +-48 1/s at 8.5 mm).
        ``input="voltage"``: states ``(x, v, i)``, input coil voltage ``u`` (Eq. 10).

        Parameters
        ----------
        gap_m : float, optional
            Equilibrium air gap ``x0`` [m], > 0; default: the target gap.
        input : {"current", "voltage"}, default "current"
            Plant input of the linear model: coil current [A] or coil voltage [V].

        Returns
        -------
        A, B : ndarray
            ``d(dX)/dt = A dX + B du``, shapes ``(n, n)`` and ``(n, 1)``.

        Raises
        ------
        ParameterError
            When ``input`` is neither ``"current"`` nor ``"voltage"``.
        """
        x0 = self.target_gap_m if gap_m is None else check_positive("gap_m", gap_m, "m")
        i0 = self.equilibrium_current(x0)
        g = self.gravity_m_per_s2
        a_x = 2.0 * g / x0  # d(dv/dt)/dx
        a_i = -2.0 * g / i0  # d(dv/dt)/di
        if input == "current":
            return np.array([[0.0, 1.0], [a_x, 0.0]]), np.array([[0.0], [a_i]])
        if input == "voltage":
            Lc, R = self.inductance_constant, self.coil_resistance_ohm
            # di/dt = (x/Lc)(u - R i) + v i / x; at equilibrium u0 = R i0, v0 = 0
            A = np.array([[0.0, 1.0, 0.0], [a_x, 0.0, a_i], [0.0, i0 / x0, -x0 * R / Lc]])
            B = np.array([[0.0], [0.0], [x0 / Lc]])
            return A, B
        raise ParameterError(f"input must be 'current' or 'voltage', got {input!r}")


@dataclass(frozen=True)
class StateDelayTerm:
    """The paper's delayed-state plant term ``A2 X(t - tau)`` (Eq. 17).

    Parameters
    ----------
    a2 : tuple of tuples
        2x2 matrix ``A2`` [1/s] acting on ``X = (x, v)``.
    tau_s : float
        The delay ``tau`` [s]; 0 switches the term off. When on it must be at
        least one integration step (checked by the engine).
    form : {"deviation", "absolute"}
        ``"deviation"`` (default) adds ``A2 (X(t - tau) - X_d)`` so the target stays
        an equilibrium; ``"absolute"`` adds ``A2 X(t - tau)`` literally as printed,
        which shifts the equilibrium (with the paper's A2 the gap would creep at
        ``0.03 a x`` m/s).

    Notes
    -----
    The term acts once the magnet has lifted off its skids (see
    ``PlantModel.liftoff_margin_m``): on a magnet at rest it would be a velocity
    with nothing to move, and in the deviation form it would hold the magnet on
    its skids for ever (``dx/dt = 0.03 a (x - x_d) > 0`` at ``v = 0``).
    """

    a2: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 0.0), (0.0, 0.0))
    tau_s: float = 0.0
    form: Literal["deviation", "absolute"] = "deviation"

    def __post_init__(self) -> None:
        a = np.asarray(self.a2, dtype=float)
        if a.shape != (2, 2):
            raise ParameterError(f"StateDelayTerm.a2 must be 2x2, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ParameterError(f"StateDelayTerm.a2 must be finite, got {self.a2!r}")
        object.__setattr__(self, "a2", tuple(tuple(float(v) for v in row) for row in a))
        check_nonnegative("StateDelayTerm.tau_s", self.tau_s, "s")
        if self.form not in ("deviation", "absolute"):
            raise ParameterError(
                f"StateDelayTerm.form must be 'deviation' or 'absolute', got {self.form!r}"
            )

    @classmethod
    def paper_draw(cls, seed: int | np.random.Generator, tau_s: float,
                   form: Literal["deviation", "absolute"] = "deviation") -> StateDelayTerm:
        """Draw ``A2 = diag(0.03 randi(10), 0.001 randi(20))`` as in Section 5.

        ``randi(n)`` is MATLAB's uniform integer in ``1..n``; the draw comes from
        ``seed`` (an int or a :class:`numpy.random.Generator`).

        Parameters
        ----------
        seed : int or numpy.random.Generator
            Seed of a new generator, or a generator to draw from (advanced by the draw).
        tau_s : float
            The delay ``tau`` [s], >= 0.
        form : {"deviation", "absolute"}, default "deviation"
            How the term acts (see the class docs).

        Returns
        -------
        StateDelayTerm
            The term with the drawn diagonal ``A2`` [1/s].
        """
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        a = int(rng.integers(1, 11))
        b = int(rng.integers(1, 21))
        return cls(a2=((0.03 * a, 0.0), (0.0, 0.001 * b)), tau_s=tau_s, form=form)

    @property
    def is_active(self) -> bool:
        """True when the term contributes (non-zero A2 and tau > 0)."""
        return self.tau_s > 0.0 and any(v != 0.0 for row in self.a2 for v in row)

    @property
    def matrix(self) -> np.ndarray:
        """``A2`` as a (2, 2) array [1/s]."""
        return np.array(self.a2, dtype=float)


@dataclass(frozen=True)
class PlantModel(PlantPlug):
    """A complete plant: magnet parameters, input model, limits and uncertainties.

    Parameters
    ----------
    params : ElectromagnetParams
        Nominal physical parameters (what the controllers are designed for).
    input : {"current", "current_lag", "voltage"}
        Input model (see module docs). Default ``"current"`` (the paper's Eq. 11).
    current_lag_s : float
        Time constant ``T`` of the ``"current_lag"`` model [s].
    chopper_gain_V_per_A : float
        Proportional gain ``K_c`` of the chopper's current loop, ``"voltage"`` model
        [V/A]. The default 170 V/A gives ``L/(R+K_c)`` of about 1 ms at 8.5 mm.
    voltage_limit_V : float
        Chopper output limit ``U_max`` [V] of the ``"voltage"`` model.
    current_limit_A : float
        Largest coil current the chopper delivers [A]; commands are clipped to
        ``[0, current_limit_A]``.
    rail_gap_m : float
        Gap at which the magnet touches the rail [m] (default 0).
    skid_gap_m : float
        Gap at which the magnet rests on its skids [m] (default 16 mm).
    liftoff_margin_m : float
        The magnet counts as lifted once its gap is below ``skid_gap_m -
        liftoff_margin_m`` [m] (default 0.1 mm). Before that, touching the skids
        again is an inelastic landing: it rests there again and the run goes on;
        after it, dropping onto the skids ends the run with ``skid_contact``.
    mass_offset_kg : float
        Mass uncertainty ``dm`` of Eq. 13 [kg]: the plant's actual mass is
        ``mass_kg + mass_offset_kg`` while controllers keep the nominal mass.
    disturbance : Disturbance
        External force and mass step.
    state_delay : StateDelayTerm
        The optional ``A2 X(t - tau)`` term of Eq. 17.
    points : int
        Levitation points of a run, 1 (default) to 64: that many independent copies of
        the magnet, each with its own controller, measurement delay, actuation and
        initial state (a test plant of the multi-point machinery: two points equal two
        single runs bit for bit). States ``(x, v, i)`` of point ``p`` at ``3p .. 3p+2``.
    """

    params: ElectromagnetParams = field(default_factory=ElectromagnetParams)
    input: Literal["current", "current_lag", "voltage"] = "current"
    current_lag_s: float = 1.0e-3
    chopper_gain_V_per_A: float = 170.0
    voltage_limit_V: float = 300.0
    current_limit_A: float = 30.0
    rail_gap_m: float = 0.0
    skid_gap_m: float = 0.016
    liftoff_margin_m: float = 1.0e-4
    mass_offset_kg: float = 0.0
    disturbance: Disturbance = field(default_factory=Disturbance)
    state_delay: StateDelayTerm = field(default_factory=StateDelayTerm)
    points: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.params, ElectromagnetParams):
            raise ParameterError(
                f"PlantModel.params must be ElectromagnetParams, got {type(self.params).__name__}"
            )
        if self.input not in PLANT_INPUTS:
            raise ParameterError(
                f"PlantModel.input must be one of {PLANT_INPUTS}, got {self.input!r}"
            )
        check_positive("PlantModel.current_lag_s", self.current_lag_s, "s")
        check_nonnegative("PlantModel.chopper_gain_V_per_A", self.chopper_gain_V_per_A, "V/A")
        check_positive("PlantModel.voltage_limit_V", self.voltage_limit_V, "V")
        check_positive("PlantModel.current_limit_A", self.current_limit_A, "A")
        check_nonnegative("PlantModel.rail_gap_m", self.rail_gap_m, "m")
        check_positive("PlantModel.skid_gap_m", self.skid_gap_m, "m")
        check_nonnegative("PlantModel.liftoff_margin_m", self.liftoff_margin_m, "m")
        check_finite("PlantModel.mass_offset_kg", self.mass_offset_kg)
        if not isinstance(self.points, (int, np.integer)) or isinstance(self.points, bool) \
                or not 1 <= self.points <= MAX_POINTS:
            raise ParameterError(f"PlantModel.points must be an integer in [1, {MAX_POINTS}], "
                                 f"got {self.points!r}")
        if self.skid_gap_m <= self.rail_gap_m:
            raise ConfigurationError(
                f"skid_gap_m ({self.skid_gap_m} m) must exceed rail_gap_m ({self.rail_gap_m} m)"
            )
        tg = self.params.target_gap_m
        if not (self.rail_gap_m < tg < self.skid_gap_m):
            raise ConfigurationError(
                f"target gap {tg} m must lie strictly between rail_gap_m ({self.rail_gap_m} m) "
                f"and skid_gap_m ({self.skid_gap_m} m)"
            )
        if self.liftoff_margin_m >= self.skid_gap_m - tg:
            raise ConfigurationError(
                f"liftoff_margin_m ({self.liftoff_margin_m} m) must be smaller than the distance "
                f"from the skids to the target gap ({self.skid_gap_m - tg} m)"
            )
        m = self.params.mass_kg
        for total, what in ((m + self.mass_offset_kg, "mass_kg + mass_offset_kg"),
                            (m + self.mass_offset_kg + self.disturbance.mass_step_kg,
                             "mass_kg + mass_offset_kg + disturbance.mass_step_kg")):
            if total <= 0.0:
                raise ConfigurationError(f"{what} must stay > 0 kg, got {total} kg")

    def replace(self, **changes) -> PlantModel:
        """A copy with ``changes`` applied (``dataclasses.replace``).

        Parameters
        ----------
        **changes
            Fields of :class:`PlantModel` to change, by name (validated again).

        Returns
        -------
        PlantModel
            The changed copy.
        """
        return replace(self, **changes)

    @property
    def actual_mass_kg(self) -> float:
        """Mass the plant really levitates at t = 0, ``m + dm`` [kg]."""
        return self.params.mass_kg + self.mass_offset_kg

    @property
    def model_code(self) -> int:
        """The input model's code in the compiled plug (:data:`._magnet.VARIANTS`; packed
        into its parameters, see :meth:`pack`)."""
        return M.VARIANTS[self.input]

    # ---- the plug (see plants._base) ---------------------------------------------------
    @property
    def kernel(self) -> PlantKernel:
        """The compiled half (one for every input model: the model is in :meth:`pack`)."""
        from . import MAGNET_KERNEL

        return MAGNET_KERNEL

    @property
    def batch_key(self) -> str:
        """The runs of a batch share the input model (the kernel reads it once)."""
        return f"magnet, input {self.input!r}"

    @property
    def n_points(self) -> int:
        return int(self.points)

    @property
    def state_names(self) -> tuple[str, ...]:
        base = ("gap_m", "velocity_m_s", "current_A")
        if self.points == 1:
            return base
        return tuple(f"{n}[{p}]" for p in range(self.points) for n in base)

    @property
    def n_srows(self) -> int:
        return M.n_srows(self.points)

    @property
    def n_q(self) -> int:
        return M.n_q(self.points)

    def output_rows(self) -> np.ndarray:
        """Point ``p`` reads its own magnet's rows ``3p .. 3p+2``.

        Returns
        -------
        numpy.ndarray
            ``(P, 3)`` int64 state rows of each point's gap, velocity and current.
        """
        return np.arange(3 * self.points, dtype=np.int64).reshape(self.points, 3)

    def point_plant(self, p: int) -> PlantModel:
        """The single magnet a controller of point ``p`` is designed against.

        Parameters
        ----------
        p : int
            Levitation point, ``0 <= p < points``.

        Returns
        -------
        PlantModel
            This plant with ``points=1`` (itself when it has one point).

        Raises
        ------
        ParameterError
            When ``p`` is not a point of the plant.
        """
        if not 0 <= p < self.points:
            raise ParameterError(f"point must lie in [0, {self.points - 1}], got {p}")
        return self if self.points == 1 else replace(self, points=1)

    def outputs_from_states(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """Each point's gap, velocity and current from recorded states.

        Parameters
        ----------
        states : numpy.ndarray
            Recorded states ``(n, 3 P)``, point ``p`` in columns ``3p .. 3p+2``.

        Returns
        -------
        dict of str to numpy.ndarray
            ``gap`` [m], ``velocity`` [m/s] and ``current`` [A], each ``(n, P)``.
        """
        s = np.asarray(states)
        return {"gap": s[:, 0::3], "velocity": s[:, 1::3], "current": s[:, 2::3]}

    def electrical_time_constant_s(self) -> float | None:
        """The input model's fastest electrical time constant [s].

        ``L(δ)/(R + K_c)`` at the skid gap (the largest gap, smallest inductance) for
        ``"voltage"``, ``T`` for ``"current_lag"``; None for the ideal current source.

        Returns
        -------
        float or None
            Time constant [s], or None for the ``"current"`` input model.
        """
        if self.input == "voltage":
            ep = self.params
            return ep.inductance_constant / (self.skid_gap_m * (ep.coil_resistance_ohm
                                                               + self.chopper_gain_V_per_A))
        if self.input == "current_lag":
            return self.current_lag_s
        return None

    def step_warnings(self, dt_s: float) -> list[str]:
        """Why ``dt_s`` is too coarse for this plant (empty when it is not).

        RK4 wants ``dt <= tau/10`` for the electrical time constant ``tau`` (it stays
        stable to about 2.8 tau, but the current loop's transients and the chopper's clip
        are not resolved; measured on the voltage model, PD, 30 ms delay, before the
        contact step was integrated finely: negative currents and 1e7 A records at
        250 us).

        Parameters
        ----------
        dt_s : float
            The engine's RK4 step [s].

        Returns
        -------
        list of str
            One warning when ``dt_s > tau/10`` (see
            :meth:`electrical_time_constant_s`), else empty.
        """
        tau = self.electrical_time_constant_s()
        if tau is None or dt_s <= tau / 10.0:
            return []
        what = ("L/(R + K_c) at the skid gap" if self.input == "voltage"
                else "current_lag_s")
        return [f"dt_s = {dt_s:g} s is coarse for the {self.input!r} input model: its "
                f"electrical time constant ({what}) is {tau:.3g} s; use dt_s <= "
                f"{tau / 10.0:.2g} s (tau/10) for an accurate current"]

    @property
    def state_delay_s(self) -> float:
        return self.state_delay.tau_s if self.state_delay.is_active else 0.0

    def describe(self) -> dict:
        """Settings for result metadata.

        Returns
        -------
        dict
            The input model, points, ``mass_kg`` and ``mass_offset_kg`` [kg],
            ``current_limit_A`` [A], ``rail_gap_m``, ``skid_gap_m`` and
            ``liftoff_margin_m`` [m], every electromagnet parameter (``params``: the
            fields of :class:`ElectromagnetParams`, in their units), the input models'
            settings (``current_lag_s`` [s] of ``"current_lag"``,
            ``chopper_gain_V_per_A`` [V/A] and ``voltage_limit_V`` [V] of
            ``"voltage"``; each given whatever the input), the inductance model, the
            disturbance's fields and the state-delay term.
        """
        return {"input": self.input, "points": self.points, "mass_kg": self.params.mass_kg,
                "mass_offset_kg": self.mass_offset_kg, "current_limit_A": self.current_limit_A,
                "rail_gap_m": self.rail_gap_m, "skid_gap_m": self.skid_gap_m,
                "liftoff_margin_m": self.liftoff_margin_m,
                "params": asdict(self.params),
                "current_lag_s": self.current_lag_s,
                "chopper_gain_V_per_A": self.chopper_gain_V_per_A,
                "voltage_limit_V": self.voltage_limit_V,
                "inductance_model": "L(x) = mu0 N^2 A / (2 x), Eq. 6",
                "disturbance": vars(self.disturbance).copy(),
                "state_delay": {"a2": self.state_delay.a2, "tau_s": self.state_delay.tau_s,
                                "form": self.state_delay.form}}

    def initial_state(
        self, start: Literal["skids", "target", "paper-literal"] | float = "skids",
        velocity_m_s: float = 0.0, current_A: float = 0.0,
    ) -> np.ndarray:
        """An initial state ``(x, v, i)``.

        With several points every magnet starts so (shape ``(3 P,)``). The state is not
        checked against the gap and current limits here (:meth:`check_initial_state`
        does that).

        Parameters
        ----------
        start : {"skids", "target", "paper-literal"} or float, default "skids"
            ``"skids"`` rests the magnet on its skids (the reading of the paper's
            ``X0 = [0.0016, 0]`` as 16 mm); ``"target"`` starts at the target gap;
            ``"paper-literal"`` starts at 1.6 mm exactly as printed; a float is a gap [m].
        velocity_m_s : float, default 0
            Initial gap velocity [m/s] (positive: gap opening).
        current_A : float, default 0
            Initial coil current [A], >= 0.

        Returns
        -------
        numpy.ndarray
            ``(gap_m, velocity_m_s, current_A)`` repeated for every point, ``(3 P,)``.

        Raises
        ------
        ParameterError
            For an unknown named start, a non-finite gap or velocity, or a negative
            current.
        """
        if isinstance(start, str):
            gaps = {"skids": self.skid_gap_m, "target": self.params.target_gap_m,
                    "paper-literal": 0.0016}
            if start not in gaps:
                raise ParameterError(
                    f"start must be one of {tuple(gaps)} or a gap in m, got {start!r}"
                )
            x0 = gaps[start]
        else:
            x0 = check_finite("start gap", start)
        one = np.array([x0, check_finite("velocity_m_s", velocity_m_s),
                        check_nonnegative("current_A", current_A, "A")])
        return np.tile(one, self.points)

    def check_initial_state(self, x0: np.ndarray) -> np.ndarray:
        """Validate an initial state against the gap and current limits.

        Parameters
        ----------
        x0 : array_like
            ``(gap_m, velocity_m_s, current_A)`` for every point, shape ``(3,)``, or one
            triple per point, ``(3 P,)``. Each gap must lie in ``(rail_gap_m,
            skid_gap_m]`` [m], the velocity on the skids must not be positive [m/s], the
            current must lie in ``[0, current_limit_A]`` [A].

        Returns
        -------
        numpy.ndarray
            The state as floats, shape ``(3 P,)``.

        Raises
        ------
        ParameterError
            When the shape is wrong, an entry is not finite, or a limit is broken.
        """
        x0 = np.asarray(x0, dtype=float)
        P = self.points
        if x0.shape == (3,) and P > 1:
            x0 = np.tile(x0, P)
        if x0.shape != (3 * P,):
            want = "(gap_m, velocity_m_s, current_A)" + (f" per point, (3,) or ({3 * P},)"
                                                         if P > 1 else ", shape (3,)")
            raise ParameterError(f"initial state must be {want}, got shape {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ParameterError(f"initial state must be finite, got {x0.tolist()}")
        for p in range(P):
            g, v, i = x0[3 * p: 3 * p + 3]
            at = f" of point {p}" if P > 1 else ""
            if not (self.rail_gap_m < g <= self.skid_gap_m):
                raise ParameterError(f"initial gap{at} must lie in ({self.rail_gap_m}, "
                                     f"{self.skid_gap_m}] m, got {g} m")
            if g == self.skid_gap_m and v > 0.0:
                raise ParameterError(f"on the skids the initial velocity{at} cannot be "
                                     f"positive (downwards), got {v} m/s")
            if not 0.0 <= i <= self.current_limit_A:
                raise ParameterError(f"initial current{at} must lie in [0, "
                                     f"{self.current_limit_A}] A (current_limit_A), got {i} A")
        return x0

    def pack(self) -> np.ndarray:
        """The parameter vector read by the compiled kernel (layout in ``_magnet``).

        Returns
        -------
        numpy.ndarray
            ``(N_PLANT,)`` floats: force and inductance constants, actual mass, limits,
            disturbance, state-delay term, gap floor, lift-off gap and input model code.
        """
        p = np.zeros(M.N_PLANT)
        ep, d, sd = self.params, self.disturbance, self.state_delay
        p[M.KF] = ep.force_constant
        p[M.M_ACT] = self.actual_mass_kg
        p[M.G] = ep.gravity_m_per_s2
        p[M.RES] = ep.coil_resistance_ohm
        p[M.LC] = ep.inductance_constant
        p[M.TLAG] = self.current_lag_s
        p[M.KC] = self.chopper_gain_V_per_A
        p[M.UMAX] = self.voltage_limit_V
        p[M.IMAX] = self.current_limit_A
        p[M.RAIL] = self.rail_gap_m
        p[M.SKID] = self.skid_gap_m
        p[M.D_AMP] = d.amplitude_N
        p[M.D_DECAY] = d.decay_per_s
        p[M.D_OMEGA] = d.angular_frequency_rad_s
        p[M.D_PHASE] = d.phase_rad
        p[M.D_STEP] = d.step_force_N
        p[M.D_STEP_T] = d.step_time_s
        p[M.M_STEP] = d.mass_step_kg
        p[M.M_STEP_T] = d.mass_step_time_s
        a2 = sd.a2
        p[M.A2_11], p[M.A2_12], p[M.A2_21], p[M.A2_22] = a2[0][0], a2[0][1], a2[1][0], a2[1][1]
        p[M.A2_TAU] = sd.tau_s if sd.is_active else 0.0
        p[M.A2_FORM] = 0.0 if sd.form == "deviation" else 1.0
        p[M.A2_XREF] = ep.target_gap_m
        p[M.XMIN] = FORCE_GAP_FLOOR_M
        p[M.LIFT] = self.skid_gap_m - self.liftoff_margin_m
        p[M.MODEL] = self.model_code
        return p

    def rhs(self, t: float, x: np.ndarray, u: float,
            delayed: np.ndarray | None = None) -> np.ndarray:
        """Plant right-hand side ``f(t, x, u, p)`` [SI] of one magnet, free of the skid
        constraint.

        Parameters
        ----------
        t : float
            Time [s].
        x : ndarray, shape (3,)
            State ``(gap_m, velocity_m_s, current_A)``.
        u : float
            Current command [A] (clipped to ``[0, current_limit_A]``). For the ideal
            ``"current"`` model the current state is ignored and ``i = clip(u)``.
        delayed : ndarray, shape (2,), optional
            ``X(t - tau)`` for the ``A2`` term; default: the current state.

        Returns
        -------
        ndarray, shape (3,)
            ``(dx/dt, dv/dt, di/dt)``.
        """
        p = self.pack()
        x = np.asarray(x, dtype=float)
        ucl = min(max(float(u), 0.0), self.current_limit_A)
        i = ucl if self.model_code == M.MODEL_CURRENT else x[2]
        xd = x[:2] if delayed is None else np.asarray(delayed, dtype=float)
        ge, km = M.stage_coeffs.py_func(p, t)
        a2x, a2v = M.a2_terms.py_func(p, xd[0], xd[1]) if p[M.A2_TAU] > 0.0 else (0.0, 0.0)
        return np.array(M.rhs.py_func(self.model_code, ge, km, p[M.XMIN], 1.0 / p[M.TLAG],
                                      p[M.RES], p[M.KC], p[M.UMAX], 1.0 / p[M.LC], x[0], x[1],
                                      i, ucl, a2x, a2v, 1.0, 1.0))
