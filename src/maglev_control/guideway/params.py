"""Parameters of the vehicle–guideway models: the girder, the two-point levitation
unit and its current-loop controller, and the published set shipped with them.

Coordinates are down-positive; units are in the names (SI throughout). Every
:class:`GuidewayCase` carries a ``source`` that says where its numbers come from;
a set that is not from the literature says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from ..errors import ParameterError, check_finite, check_positive

__all__ = ["Girder", "TwoPointUnit", "CurrentLoopPD", "GuidewayCase", "LI2015_TWO_POINT",
           "MU0"]

MU0 = 4e-7 * math.pi
MAX_MODES = 32


@dataclass(frozen=True)
class Girder:
    """A simply supported Euler–Bernoulli span, modal.

    ``phi_n(x) = sin(n pi x / L)``, ``omega_n = (n pi / L)^2 sqrt(EI / mu)``,
    modal mass ``M_n = mu L / 2``, modal damping ratio ``zeta`` (every mode), the first
    ``n_modes`` modes kept."""

    span_m: float = 24.0
    mass_per_length_kg_m: float = 400.0
    bending_stiffness_Nm2: float = 1.68e9
    damping_ratio: float = 0.02
    n_modes: int = 2

    def __post_init__(self) -> None:
        check_positive("span_m", self.span_m)
        check_positive("mass_per_length_kg_m", self.mass_per_length_kg_m)
        check_positive("bending_stiffness_Nm2", self.bending_stiffness_Nm2)
        check_finite("damping_ratio", self.damping_ratio)
        if not 0.0 <= self.damping_ratio < 1.0:
            raise ParameterError(f"damping_ratio = {self.damping_ratio!r} must be in [0, 1)")
        if (not isinstance(self.n_modes, (int, np.integer)) or isinstance(self.n_modes, bool)
                or not 1 <= self.n_modes <= MAX_MODES):
            raise ParameterError(f"n_modes = {self.n_modes!r} must be an integer in "
                                 f"[1, {MAX_MODES}]")

    @classmethod
    def with_first_frequency(cls, f1_Hz: float, **kw) -> Girder:
        """The girder whose first mode is at ``f1_Hz`` (span and mass per length as given
        or default): ``EI = mu (2 pi f1)^2 (L / pi)^4``."""
        check_positive("f1_Hz", f1_Hz)
        g = cls(**kw)
        ei = g.mass_per_length_kg_m * (2.0 * math.pi * f1_Hz) ** 2 * (g.span_m / math.pi) ** 4
        return replace(g, bending_stiffness_Nm2=ei)

    @property
    def modal_mass_kg(self) -> float:
        return 0.5 * self.mass_per_length_kg_m * self.span_m

    @property
    def omegas(self) -> np.ndarray:
        """``omega_n`` [rad/s], n = 1 .. n_modes."""
        n = np.arange(1, self.n_modes + 1)
        return (n * math.pi / self.span_m) ** 2 * math.sqrt(
            self.bending_stiffness_Nm2 / self.mass_per_length_kg_m)

    @property
    def frequencies_Hz(self) -> np.ndarray:
        return self.omegas / (2.0 * math.pi)

    def modal_acceleration(self, q, p, modal_load_N):
        """``d p_n / dt = -2 zeta w_n p_n - w_n^2 q_n + load_n / M_n`` (the modal
        equation; ``modal_load_N`` is ``sum_j phi_n(x_j) F_j``)."""
        om = self.omegas
        return (-2.0 * self.damping_ratio * om * p - om * om * q
                + np.asarray(modal_load_N) / self.modal_mass_kg)

    def shapes(self, x_m) -> np.ndarray:
        """``phi_n(x)``, shape ``(len(x), n_modes)`` (0 off the span)."""
        x = np.atleast_1d(np.asarray(x_m, float))
        n = np.arange(1, self.n_modes + 1)
        on = (x >= 0.0) & (x <= self.span_m)
        return np.where(on[:, None], np.sin(np.outer(x, n) * math.pi / self.span_m), 0.0)


@dataclass(frozen=True)
class TwoPointUnit:
    """The two-point levitation unit: magnets ``m1``, ``m2`` linked by stiffness ``k_j``
    and damping ``c_j`` to a common mass ``M`` (the common arm and the car body's share),
    the magnets at ``positions_m`` on the girder. Magnet ``F = C_e i^2 / delta^2``,
    ``C_e = mu0 N^2 A / 4``, coil inductance ``L_e(delta) = 2 C_e / delta``."""

    magnet_masses_kg: tuple[float, float] = (300.0, 300.0)
    common_mass_kg: float = 330.0 + 2437.5
    link_stiffness_N_m: tuple[float, float] = (2.0e7, 2.0e7)
    link_damping_Ns_m: tuple[float, float] = (5000.0, 5000.0)
    turns: int = 270
    pole_area_m2: float = 0.115
    nominal_gap_m: float = 0.010
    positions_m: tuple[float, float] = (9.6, 14.4)
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        for name in ("magnet_masses_kg", "link_stiffness_N_m", "link_damping_Ns_m",
                     "positions_m"):
            v = getattr(self, name)
            if len(v) != 2:
                raise ParameterError(f"{name} = {v!r} must hold two values (rear, front)")
            for x in v:
                check_finite(name, x)
        for x in self.magnet_masses_kg:
            check_positive("magnet_masses_kg", x)
        for x in self.link_stiffness_N_m:
            check_positive("link_stiffness_N_m", x)
        for x in self.link_damping_Ns_m:
            if x < 0.0:
                raise ParameterError(f"link_damping_Ns_m = {x!r} must be >= 0")
        check_positive("common_mass_kg", self.common_mass_kg)
        check_positive("turns", self.turns)
        check_positive("pole_area_m2", self.pole_area_m2)
        check_positive("nominal_gap_m", self.nominal_gap_m)
        check_positive("gravity_m_s2", self.gravity_m_s2)
        if not self.positions_m[0] < self.positions_m[1]:
            raise ParameterError(f"positions_m = {self.positions_m!r}: the rear point must "
                                 f"come first (x1 < x2)")

    @property
    def force_coefficient(self) -> float:
        """``C_e = mu0 N^2 A / 4`` [N m^2 / A^2]."""
        return MU0 * self.turns ** 2 * self.pole_area_m2 / 4.0

    @property
    def static_loads_N(self) -> np.ndarray:
        """``F_j* = m_j g + M g / 2`` (equal links share the common mass equally)."""
        m = np.asarray(self.magnet_masses_kg, float)
        return (m + 0.5 * self.common_mass_kg) * self.gravity_m_s2

    @property
    def equilibrium_currents_A(self) -> np.ndarray:
        """``i_0j = delta_0 sqrt(F_j* / C_e)``."""
        return self.nominal_gap_m * np.sqrt(self.static_loads_N / self.force_coefficient)

    @property
    def nominal_inductance_H(self) -> float:
        return 2.0 * self.force_coefficient / self.nominal_gap_m


@dataclass(frozen=True)
class CurrentLoopPD:
    """The industrial law on each point, with the chopper as a proportional current
    loop: ``i_ref = i_0 + k_p (delta - delta_0) + k_d v`` and
    ``u = R i + k_I (i_ref - i)``, so ``di/dt = (k_I / L_e)(i_ref - i) + (i / delta)
    d(delta)/dt``.

    ``velocity``: which rate ``k_d`` multiplies — ``"magnet"`` (the magnet's absolute
    velocity ``dz/dt``, from its accelerometer: Li et al. 2015's law) or ``"gap"``
    (the gap rate ``d(delta)/dt``, what a gap sensor alone gives). On a rigid guideway
    they are the same."""

    k_p_A_m: float = 5500.0
    k_d_As_m: float = 50.0
    k_I_V_A: float = 65.0
    velocity: Literal["magnet", "gap"] = "magnet"

    def __post_init__(self) -> None:
        check_finite("k_p_A_m", self.k_p_A_m)
        check_finite("k_d_As_m", self.k_d_As_m)
        check_positive("k_I_V_A", self.k_I_V_A)
        if self.velocity not in ("magnet", "gap"):
            raise ParameterError(f"velocity = {self.velocity!r} must be 'magnet' or 'gap'")


@dataclass(frozen=True)
class GuidewayCase:
    """A two-point unit on a girder with its controller, and where the numbers come
    from."""

    unit: TwoPointUnit = field(default_factory=TwoPointUnit)
    girder: Girder = field(default_factory=Girder)
    controller: CurrentLoopPD = field(default_factory=CurrentLoopPD)
    source: str = "not from the literature"

    def __post_init__(self) -> None:
        for x in self.unit.positions_m:
            if not 0.0 < x < self.girder.span_m:
                raise ParameterError(f"a levitation point at {x!r} m is off the "
                                     f"{self.girder.span_m:g} m span (0, L)")

    def with_(self, **changes) -> GuidewayCase:
        """A copy with controller or girder fields changed: ``k_I_V_A=80``,
        ``f1_Hz=8`` (the first girder frequency, EI adjusted), ``n_modes=1``, ..."""
        ctl = {k: v for k, v in changes.items() if k in CurrentLoopPD.__dataclass_fields__}
        gir = {k: v for k, v in changes.items() if k in Girder.__dataclass_fields__}
        f1 = changes.get("f1_Hz")
        rest = set(changes) - set(ctl) - set(gir) - {"f1_Hz"}
        if rest:
            raise ParameterError(f"unknown case field(s) {sorted(rest)}; allowed: "
                                 f"{sorted(CurrentLoopPD.__dataclass_fields__)}, "
                                 f"{sorted(Girder.__dataclass_fields__)}, f1_Hz")
        girder = replace(self.girder, **gir)
        if f1 is not None:
            kw = {k: getattr(girder, k) for k in Girder.__dataclass_fields__
                  if k != "bending_stiffness_Nm2"}
            girder = Girder.with_first_frequency(f1, **kw)
        return replace(self, controller=replace(self.controller, **ctl), girder=girder)


#: The two-point high-speed unit on a 24 m girder (issue 13, section 2).
LI2015_TWO_POINT = GuidewayCase(
    unit=TwoPointUnit(),
    girder=Girder(),
    controller=CurrentLoopPD(k_p_A_m=5500.0, k_d_As_m=50.0, k_I_V_A=65.0),
    source=("current loop and gains (k_p = 5500 A/m, k_d = 50 A s/m on the magnet's "
            "velocity, k_I = 65 / 80 V/A), girder: Li, Li, Zhou & Wang 2015, Mathematical "
            "Problems in Engineering, art. 709583; two-point mechanics: Wang, Xu, Ni, Gao, "
            "Chen & Lin 2026, J. Vibration Engineering 39(5) (common arm 330 kg as in its "
            "supplied code; its Table 1 prints 450 kg); equations as written out in the "
            "public repository Sailero/MaglevCoupledDynamics, docs/dynamic_model.md"),
)
