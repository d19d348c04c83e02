"""Parameters of the vehicle–guideway models: the girder, the two-point levitation
unit and its current-loop controller, and the published set shipped with them.

Coordinates are down-positive; units are in the names (SI throughout). Every
:class:`GuidewayCase` carries a ``source`` that says where its numbers come from;
a set that is not from the literature says so.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from ..errors import ParameterError, check_finite, check_positive

__all__ = ["Girder", "Mechanics", "SingleMagnetCarrier", "TwoPointUnit", "FourPointBogie",
           "Vehicle", "CurrentLoopPD", "GuidewayCase", "LI2015_TWO_POINT", "SEED_ONE_POINT",
           "FOUR_POINT_BOGIE", "CASES", "MU0"]

MU0 = 4e-7 * math.pi
MAX_MODES = 32


@dataclass(frozen=True)
class Girder:
    """A simply supported Euler–Bernoulli span, modal.

    ``phi_n(x) = sin(n pi x / L)``, ``omega_n = (n pi / L)^2 sqrt(EI / mu)``,
    modal mass ``M_n = mu L / 2``, modal damping ratio ``zeta`` (every mode), the first
    ``n_modes`` modes kept.

    Parameters
    ----------
    span_m : float
        Span length ``L`` [m], > 0 (default 24 m).
    mass_per_length_kg_m : float
        Mass per unit length ``mu`` [kg/m], > 0 (default 400 kg/m).
    bending_stiffness_Nm2 : float
        Bending stiffness ``EI`` [N m^2], > 0 (default 1.68e9 N m^2: ``f1`` = 5.59 Hz).
    damping_ratio : float
        Modal damping ratio ``zeta`` of every mode [-], in [0, 1) (default 0.02).
    n_modes : int
        Number of modes kept, an integer in [1, 32] (default 2).
    """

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
        or default): ``EI = mu (2 pi f1)^2 (L / pi)^4``.

        Parameters
        ----------
        f1_Hz : float
            First natural frequency ``f1`` [Hz], > 0.
        **kw
            Other fields of :class:`Girder` (``span_m``, ``mass_per_length_kg_m``,
            ``damping_ratio``, ``n_modes``); a ``bending_stiffness_Nm2`` given is replaced.

        Returns
        -------
        Girder
            The girder with ``bending_stiffness_Nm2`` set so that its first mode is at
            ``f1_Hz``.

        Examples
        --------
        >>> g = Girder.with_first_frequency(8.0)
        >>> g.frequencies_Hz.round(6).tolist()
        [8.0, 32.0]
        """
        check_positive("f1_Hz", f1_Hz)
        g = cls(**kw)
        ei = g.mass_per_length_kg_m * (2.0 * math.pi * f1_Hz) ** 2 * (g.span_m / math.pi) ** 4
        return replace(g, bending_stiffness_Nm2=ei)

    @property
    def modal_mass_kg(self) -> float:
        """Modal mass ``M_n = mu L / 2`` [kg] (the same for every mode)."""
        return 0.5 * self.mass_per_length_kg_m * self.span_m

    @property
    def omegas(self) -> np.ndarray:
        """``omega_n`` [rad/s], n = 1 .. n_modes."""
        n = np.arange(1, self.n_modes + 1)
        return (n * math.pi / self.span_m) ** 2 * math.sqrt(
            self.bending_stiffness_Nm2 / self.mass_per_length_kg_m)

    @property
    def frequencies_Hz(self) -> np.ndarray:
        """Natural frequencies ``f_n = omega_n / (2 pi)`` [Hz], n = 1 .. n_modes."""
        return self.omegas / (2.0 * math.pi)

    def modal_acceleration(self, q, p, modal_load_N):
        """``d p_n / dt = -2 zeta w_n p_n - w_n^2 q_n + load_n / M_n`` (the modal
        equation).

        Parameters
        ----------
        q : array_like
            Modal displacements ``q_n`` [m], one per kept mode (last axis).
        p : array_like
            Modal velocities ``p_n = dq_n/dt`` [m/s], shaped as ``q``.
        modal_load_N : array_like
            Modal loads ``sum_j phi_n(x_j) F_j`` [N] (down-positive), shaped as ``q``.

        Returns
        -------
        ndarray
            Modal accelerations ``dp_n/dt`` [m/s^2], shaped as ``q``.
        """
        om = self.omegas
        return (-2.0 * self.damping_ratio * om * p - om * om * q
                + np.asarray(modal_load_N) / self.modal_mass_kg)

    def shapes(self, x_m) -> np.ndarray:
        """The mode shapes ``phi_n(x) = sin(n pi x / L)`` at positions ``x_m``.

        Parameters
        ----------
        x_m : float or array_like
            Positions along the span [m], from the left support.

        Returns
        -------
        ndarray
            ``phi_n(x)`` [-], shape ``(len(x), n_modes)``; 0 where ``x`` is off the span
            ``[0, L]``.
        """
        x = np.atleast_1d(np.asarray(x_m, float))
        n = np.arange(1, self.n_modes + 1)
        on = (x >= 0.0) & (x <= self.span_m)
        return np.where(on[:, None], np.sin(np.outer(x, n) * math.pi / self.span_m), 0.0)


@dataclass(frozen=True)
class Mechanics:
    """A vehicle's carrier as a linear mechanical system of ``D`` degrees of freedom
    (down-positive; rotations in rad, positive when a point ahead of the centre moves
    down): ``diag(mass) y'' + C y' + K y = weight - S^T F``, the magnet forces ``F_j``
    acting up on the first ``n_points`` degrees of freedom (the magnets; point ``j`` is
    degree of freedom ``j``). In increments about the static equilibrium the weight
    drops out: ``diag(mass) y'' = -K y - C y' - S^T dF``.

    Attributes
    ----------
    dof_names : tuple of str
        Names of the ``D`` degrees of freedom, units in the names (e.g. ``"z1_m"``,
        ``"thf_rad"``); the first ``n_points`` are the magnets.
    rate_names : tuple of str
        Names of their rates, in the same order (e.g. ``"v1_m_s"``, ``"wf_rad_s"``).
    mass : ndarray
        Diagonal of the mass matrix, shape ``(D,)``: masses [kg], pitch inertias
        [kg m^2] on rotations.
    K : ndarray
        Stiffness matrix, shape ``(D, D)`` [N/m] (N/rad, N m/rad where a rotation enters).
    C : ndarray
        Damping matrix, shape ``(D, D)`` [N s/m] (likewise for rotations).
    weight_N : ndarray
        Gravity load on each degree of freedom, shape ``(D,)`` [N] (0 on rotations).
    n_points : int
        Number of magnets ``P`` (the first ``P`` degrees of freedom).
    body_row : ndarray
        The car body's vertical displacement at its comfort point as a row over the
        degrees of freedom, shape ``(D,)`` (ride comfort reads ``body_row . y''``).
    """

    dof_names: tuple[str, ...]
    rate_names: tuple[str, ...]
    mass: np.ndarray
    K: np.ndarray
    C: np.ndarray
    weight_N: np.ndarray
    n_points: int
    body_row: np.ndarray

    @property
    def n_dof(self) -> int:
        """Number of degrees of freedom ``D``."""
        return len(self.dof_names)

    def static_loads_N(self) -> np.ndarray:
        """The magnets' loads ``F_j*`` [N] with every magnet at its nominal gap: the
        suspended degrees of freedom settle where ``K_ff y_f = weight_f``, and each
        magnet carries its own weight plus its links' pull.

        Returns
        -------
        ndarray
            Static load of each magnet [N] (up on the magnet), shape ``(n_points,)``.
        """
        P = self.n_points
        Kff = self.K[P:, P:]
        yf = np.linalg.solve(Kff, self.weight_N[P:]) if Kff.size else np.zeros(0)
        return self.weight_N[:P] - self.K[:P, P:] @ yf

    def free_following(self, y_magnets) -> np.ndarray:
        """The suspended degrees of freedom in static balance with the magnets displaced
        by ``y_magnets`` (increments): ``y_f = -K_ff^-1 K_fm y_m``.

        Parameters
        ----------
        y_magnets : array_like
            Displacement increments of the magnets ``y_m`` [m] (down-positive), shape
            ``(n_points,)``.

        Returns
        -------
        ndarray
            Increments of the suspended degrees of freedom ``y_f``, shape
            ``(D - n_points,)`` ([m]; [rad] for rotations); empty when every degree of
            freedom is a magnet.
        """
        P = self.n_points
        ym = np.asarray(y_magnets, float)
        if self.n_dof == P:
            return np.zeros(0)
        return -np.linalg.solve(self.K[P:, P:], self.K[P:, :P] @ ym)


def _assemble(n_dof: int, links) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness and damping matrices of spring-dampers ``(k, c, row_a, row_b)`` between
    two attachment displacements ``row . y``."""
    K = np.zeros((n_dof, n_dof))
    C = np.zeros((n_dof, n_dof))
    for k, c, a, b in links:
        d = np.asarray(a, float) - np.asarray(b, float)
        K += k * np.outer(d, d)
        C += c * np.outer(d, d)
    return K, C


def _unit_row(n: int, *entries) -> np.ndarray:
    row = np.zeros(n)
    for idx, val in entries:
        row[idx] = val
    return row


class _Magnets:
    """What every vehicle level shares: the magnet and coil (``turns``, ``pole_area_m2``,
    ``nominal_gap_m``), the points' positions on the girder and gravity."""

    def _check_coil(self) -> None:
        check_positive("turns", self.turns)
        check_positive("pole_area_m2", self.pole_area_m2)
        check_positive("nominal_gap_m", self.nominal_gap_m)
        check_positive("gravity_m_s2", self.gravity_m_s2)
        pos = tuple(self.positions_m)
        for x in pos:
            check_finite("positions_m", x)
        if any(b <= a for a, b in itertools.pairwise(pos)):
            raise ParameterError(f"positions_m = {pos!r}: the points must be ordered rear to "
                                 f"front (increasing)")
        loads = self.mechanics().static_loads_N()
        if np.any(loads <= 0.0):
            raise ParameterError(f"the static loads {loads.tolist()} N must all be > 0 (a "
                                 f"magnet can only pull up)")

    @property
    def n_points(self) -> int:
        """Number of levitation points (magnets) ``P``."""
        return len(self.positions_m)

    @property
    def force_coefficient(self) -> float:
        """``C_e = mu0 N^2 A / 4`` [N m^2 / A^2]."""
        return MU0 * self.turns ** 2 * self.pole_area_m2 / 4.0

    @property
    def static_loads_N(self) -> np.ndarray:
        """``F_j*`` [N]: :meth:`Mechanics.static_loads_N`."""
        return self.mechanics().static_loads_N()

    @property
    def equilibrium_currents_A(self) -> np.ndarray:
        """``i_0j = delta_0 sqrt(F_j* / C_e)`` [A]: each magnet's current at the nominal
        gap."""
        return self.nominal_gap_m * np.sqrt(self.static_loads_N / self.force_coefficient)

    @property
    def nominal_inductance_H(self) -> float:
        """``L_0 = 2 C_e / delta_0`` [H]: the coil inductance at the nominal gap."""
        return 2.0 * self.force_coefficient / self.nominal_gap_m


@dataclass(frozen=True)
class SingleMagnetCarrier(_Magnets):
    """V1: one magnet (mass ``magnet_mass_kg``) carrying a car-body mass on a
    spring-damper (the secondary suspension), at ``positions_m`` (one point).

    Parameters
    ----------
    magnet_mass_kg : float
        Magnet mass [kg], > 0 (default 20 kg).
    body_mass_kg : float
        Car-body share the magnet carries [kg], > 0 (default 80 kg).
    suspension_stiffness_N_m : float
        Secondary-suspension stiffness [N/m], > 0 (default 8e4 N/m).
    suspension_damping_Ns_m : float
        Secondary-suspension damping [N s/m], >= 0 (default 800 N s/m).
    turns : int
        Coil turns ``N``, > 0 (default 340).
    pole_area_m2 : float
        Pole-face area ``A`` [m^2], > 0 (default 0.028 m x 0.700 m).
    nominal_gap_m : float
        Nominal (target) air gap ``delta_0`` [m], > 0 (default 8.5 mm).
    positions_m : tuple of float
        The point's position on the girder [m], exactly one value (default ``(3.0,)``).
    gravity_m_s2 : float
        Gravitational acceleration [m/s^2], > 0 (default 9.81).
    """

    magnet_mass_kg: float = 20.0
    body_mass_kg: float = 80.0
    suspension_stiffness_N_m: float = 8.0e4
    suspension_damping_Ns_m: float = 800.0
    turns: int = 340
    pole_area_m2: float = 0.028 * 0.700
    nominal_gap_m: float = 0.0085
    positions_m: tuple[float] = (3.0,)
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        check_positive("magnet_mass_kg", self.magnet_mass_kg)
        check_positive("body_mass_kg", self.body_mass_kg)
        check_positive("suspension_stiffness_N_m", self.suspension_stiffness_N_m)
        if not self.suspension_damping_Ns_m >= 0.0:
            raise ParameterError(f"suspension_damping_Ns_m = {self.suspension_damping_Ns_m!r} "
                                 f"must be >= 0")
        if len(self.positions_m) != 1:
            raise ParameterError(f"positions_m = {self.positions_m!r} must hold one position")
        self._check_coil()

    def mechanics(self) -> Mechanics:
        """The carrier as a linear mechanical system.

        Returns
        -------
        Mechanics
            Two degrees of freedom, the magnet ``z1_m`` and the car body ``zb_m`` (the
            comfort point), linked by the secondary suspension.
        """
        K, C = _assemble(2, [(self.suspension_stiffness_N_m, self.suspension_damping_Ns_m,
                              _unit_row(2, (0, 1.0)), _unit_row(2, (1, 1.0)))])
        m = np.array([self.magnet_mass_kg, self.body_mass_kg])
        return Mechanics(("z1_m", "zb_m"), ("v1_m_s", "vb_m_s"), m, K, C,
                         m * self.gravity_m_s2, 1, _unit_row(2, (1, 1.0)))


@dataclass(frozen=True)
class TwoPointUnit(_Magnets):
    """V2: the two-point levitation unit: magnets ``m1``, ``m2`` linked by stiffness
    ``k_j`` and damping ``c_j`` to a common mass ``M`` (the common arm and the car body's
    share), the magnets at ``positions_m`` on the girder. Magnet ``F = C_e i^2 /
    delta^2``, ``C_e = mu0 N^2 A / 4``, coil inductance ``L_e(delta) = 2 C_e / delta``.

    Parameters
    ----------
    magnet_masses_kg : tuple of float
        Masses of the rear and front magnets ``(m1, m2)`` [kg], each > 0 (default 300 kg).
    common_mass_kg : float
        Common mass ``M`` [kg]: the common arm and the car body's share, > 0 (default
        330 + 2437.5 kg).
    link_stiffness_N_m : tuple of float
        Link stiffnesses ``(k_1, k_2)`` between each magnet and the common mass [N/m],
        each > 0 (default 2e7 N/m).
    link_damping_Ns_m : tuple of float
        Link dampings ``(c_1, c_2)`` [N s/m], each >= 0 (default 5000 N s/m).
    turns : int
        Coil turns ``N``, > 0 (default 270).
    pole_area_m2 : float
        Pole-face area ``A`` [m^2], > 0 (default 0.115 m^2).
    nominal_gap_m : float
        Nominal (target) air gap ``delta_0`` [m], > 0 (default 10 mm).
    positions_m : tuple of float
        Positions of the rear and front points on the girder ``(x1, x2)`` [m], with
        ``x1 < x2`` (default ``(9.6, 14.4)``).
    gravity_m_s2 : float
        Gravitational acceleration [m/s^2], > 0 (default 9.81).
    """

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
        if not self.positions_m[0] < self.positions_m[1]:
            raise ParameterError(f"positions_m = {self.positions_m!r}: the rear point must "
                                 f"come first (x1 < x2)")
        self._check_coil()

    def mechanics(self) -> Mechanics:
        """The unit as a linear mechanical system.

        Returns
        -------
        Mechanics
            Three degrees of freedom: the magnets ``z1_m``, ``z2_m`` and the common mass
            ``zc_m`` (the comfort point), each magnet linked to the common mass.
        """
        e = [_unit_row(3, (a, 1.0)) for a in range(3)]
        K, C = _assemble(3, [(k, c, e[j], e[2]) for j, (k, c) in enumerate(
            zip(self.link_stiffness_N_m, self.link_damping_Ns_m, strict=True))])
        m = np.array([*self.magnet_masses_kg, self.common_mass_kg], float)
        return Mechanics(("z1_m", "z2_m", "zc_m"), ("v1_m_s", "v2_m_s", "vc_m_s"), m, K, C,
                         m * self.gravity_m_s2, 2, e[2])


@dataclass(frozen=True)
class FourPointBogie(_Magnets):
    """V3: a four-point bogie as on mid-low-speed vehicles: four magnets, each on a
    primary link to a frame (heave ``zf``, pitch ``thf``) at its longitudinal offset
    from the frame's centre, the frame under a car body (heave ``zb``, pitch ``thb``) on
    a secondary suspension at offsets ``+-secondary_offset_m``. The comfort point is the
    body above the frame's centre.

    Parameters
    ----------
    magnet_mass_kg : float
        Mass of each of the four magnets [kg], > 0 (default 150 kg).
    frame_mass_kg : float
        Frame mass [kg], > 0 (default 800 kg).
    frame_pitch_inertia_kgm2 : float
        Frame pitch inertia [kg m^2], > 0 (default 420 kg m^2).
    body_mass_kg : float
        Car-body share on the frame [kg], > 0 (default 5000 kg).
    body_pitch_inertia_kgm2 : float
        Pitch inertia of that car-body share [kg m^2], > 0 (default 3750 kg m^2).
    primary_stiffness_N_m : float
        Stiffness of each magnet's primary link to the frame [N/m], > 0 (default 2e7 N/m).
    primary_damping_Ns_m : float
        Damping of each primary link [N s/m], >= 0 (default 5000 N s/m).
    secondary_stiffness_N_m : float
        Stiffness of each of the two secondary springs [N/m], > 0 (default 1.2e5 N/m).
    secondary_damping_Ns_m : float
        Damping of each secondary suspension [N s/m], >= 0 (default 6000 N s/m).
    point_offsets_m : tuple of float
        The four magnets' longitudinal offsets from the frame's centre [m], rear to front
        (increasing; default ``(-1.875, -0.625, 0.625, 1.875)``).
    secondary_offset_m : float
        Offset of the two secondary suspensions from the centre, at ``+-`` it [m], > 0
        (default 1.25 m).
    centre_m : float
        The frame's centre on the girder [m], finite (default 12 m); the points are at
        ``centre_m + point_offsets_m``.
    turns : int
        Coil turns ``N``, > 0 (default 270).
    pole_area_m2 : float
        Pole-face area ``A`` [m^2], > 0 (default 0.115 m^2).
    nominal_gap_m : float
        Nominal (target) air gap ``delta_0`` [m], > 0 (default 10 mm).
    gravity_m_s2 : float
        Gravitational acceleration [m/s^2], > 0 (default 9.81).
    """

    magnet_mass_kg: float = 150.0
    frame_mass_kg: float = 800.0
    frame_pitch_inertia_kgm2: float = 420.0
    body_mass_kg: float = 5000.0
    body_pitch_inertia_kgm2: float = 3750.0
    primary_stiffness_N_m: float = 2.0e7
    primary_damping_Ns_m: float = 5000.0
    secondary_stiffness_N_m: float = 1.2e5
    secondary_damping_Ns_m: float = 6000.0
    point_offsets_m: tuple[float, float, float, float] = (-1.875, -0.625, 0.625, 1.875)
    secondary_offset_m: float = 1.25
    centre_m: float = 12.0
    turns: int = 270
    pole_area_m2: float = 0.115
    nominal_gap_m: float = 0.010
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        for name in ("magnet_mass_kg", "frame_mass_kg", "frame_pitch_inertia_kgm2",
                     "body_mass_kg", "body_pitch_inertia_kgm2", "primary_stiffness_N_m",
                     "secondary_stiffness_N_m", "secondary_offset_m"):
            check_positive(name, getattr(self, name))
        for name in ("primary_damping_Ns_m", "secondary_damping_Ns_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ParameterError(f"{name} = {v!r} must be >= 0")
        if len(self.point_offsets_m) != 4:
            raise ParameterError(f"point_offsets_m = {self.point_offsets_m!r} must hold four "
                                 f"offsets (rear to front)")
        check_finite("centre_m", self.centre_m)
        self._check_coil()

    @property
    def positions_m(self) -> tuple[float, ...]:
        """The four points' positions on the girder [m], ``centre_m + point_offsets_m``."""
        return tuple(self.centre_m + a for a in self.point_offsets_m)

    def mechanics(self) -> Mechanics:
        """The bogie as a linear mechanical system.

        Returns
        -------
        Mechanics
            Eight degrees of freedom: the magnets ``z1_m`` .. ``z4_m``, the frame's heave
            ``zf_m`` and pitch ``thf_rad``, the body's heave ``zb_m`` (the comfort point)
            and pitch ``thb_rad``.
        """
        D = 8  # z1..z4, zf, thf, zb, thb
        ZF, TF, ZB, TB = 4, 5, 6, 7
        links = [(self.primary_stiffness_N_m, self.primary_damping_Ns_m,
                  _unit_row(D, (j, 1.0)), _unit_row(D, (ZF, 1.0), (TF, a)))
                 for j, a in enumerate(self.point_offsets_m)]
        b = self.secondary_offset_m
        links += [(self.secondary_stiffness_N_m, self.secondary_damping_Ns_m,
                   _unit_row(D, (ZF, 1.0), (TF, s)), _unit_row(D, (ZB, 1.0), (TB, s)))
                  for s in (-b, b)]
        K, C = _assemble(D, links)
        m = np.array([self.magnet_mass_kg] * 4 + [self.frame_mass_kg,
                                                  self.frame_pitch_inertia_kgm2,
                                                  self.body_mass_kg,
                                                  self.body_pitch_inertia_kgm2])
        g = self.gravity_m_s2
        weight = np.array([self.magnet_mass_kg * g] * 4
                          + [self.frame_mass_kg * g, 0.0, self.body_mass_kg * g, 0.0])
        return Mechanics(("z1_m", "z2_m", "z3_m", "z4_m", "zf_m", "thf_rad", "zb_m",
                          "thb_rad"),
                         ("v1_m_s", "v2_m_s", "v3_m_s", "v4_m_s", "vf_m_s", "wf_rad_s",
                          "vb_m_s", "wb_rad_s"), m, K, C, weight, 4, _unit_row(D, (ZB, 1.0)))


Vehicle = SingleMagnetCarrier | TwoPointUnit | FourPointBogie


@dataclass(frozen=True)
class CurrentLoopPD:
    """The industrial law on each point, with the chopper as a proportional current
    loop: ``i_ref = i_0 + k_p (delta - delta_0) + k_d v`` and
    ``u = R i + k_I (i_ref - i)``, so ``di/dt = (k_I / L_e)(i_ref - i) + (i / delta)
    d(delta)/dt``.

    Parameters
    ----------
    k_p_A_m : float
        Proportional gain ``k_p`` on the gap error [A/m], finite (default 5500 A/m).
    k_d_As_m : float
        Gain ``k_d`` on the rate chosen by ``velocity`` [A s/m], finite (default 50 A s/m).
    k_I_V_A : float
        The chopper's current-loop gain ``k_I`` [V/A], > 0 (default 65 V/A).
    velocity : {"magnet", "gap"}
        Which rate ``k_d`` multiplies: ``"magnet"`` (default; the magnet's absolute
        velocity ``dz/dt``, from its accelerometer: Li et al. 2015's law) or ``"gap"``
        (the gap rate ``d(delta)/dt``, what a gap sensor alone gives). On a rigid
        guideway they are the same.
    """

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
    """A vehicle (V1 :class:`SingleMagnetCarrier`, V2 :class:`TwoPointUnit` or V3
    :class:`FourPointBogie`) on a girder with its per-point controller, and where the
    numbers come from.

    Parameters
    ----------
    unit : SingleMagnetCarrier or TwoPointUnit or FourPointBogie
        The vehicle (default ``TwoPointUnit()``); every point must lie inside the span,
        ``0 < x < girder.span_m``.
    girder : Girder
        The girder (default ``Girder()``).
    controller : CurrentLoopPD
        The controller on every point (default ``CurrentLoopPD()``).
    source : str
        Where the numbers come from (default ``"not from the literature"``).
    """

    unit: Vehicle = field(default_factory=TwoPointUnit)
    girder: Girder = field(default_factory=Girder)
    controller: CurrentLoopPD = field(default_factory=CurrentLoopPD)
    source: str = "not from the literature"

    def __post_init__(self) -> None:
        if not isinstance(self.unit, (SingleMagnetCarrier, TwoPointUnit, FourPointBogie)):
            raise ParameterError(f"unit must be a SingleMagnetCarrier, TwoPointUnit or "
                                 f"FourPointBogie, got {type(self.unit).__name__}")
        for x in self.unit.positions_m:
            if not 0.0 < x < self.girder.span_m:
                raise ParameterError(f"a levitation point at {x!r} m is off the "
                                     f"{self.girder.span_m:g} m span (0, L)")

    def with_(self, **changes) -> GuidewayCase:
        """A copy with controller or girder fields changed: ``k_I_V_A=80``,
        ``f1_Hz=8`` (the first girder frequency, EI adjusted), ``n_modes=1``, ...

        Parameters
        ----------
        **changes
            Fields of :class:`CurrentLoopPD` (``k_p_A_m`` [A/m], ``k_d_As_m`` [A s/m],
            ``k_I_V_A`` [V/A], ``velocity``) and of :class:`Girder` (``span_m`` [m], ...,
            ``n_modes``), and ``f1_Hz`` [Hz]: the first girder frequency, for which
            ``bending_stiffness_Nm2`` is recomputed after the other girder changes (it
            overrides a ``bending_stiffness_Nm2`` given too).

        Returns
        -------
        GuidewayCase
            The changed copy (same unit and ``source``).

        Raises
        ------
        ParameterError
            For a name that is none of these fields.
        """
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

#: V1: the seed paper's Table 1 magnet carrying a car-body share on a demonstration
#: girder — not from the literature.
SEED_ONE_POINT = GuidewayCase(
    unit=SingleMagnetCarrier(),
    girder=Girder.with_first_frequency(12.0, span_m=6.0, mass_per_length_kg_m=50.0,
                                       damping_ratio=0.02, n_modes=2),
    controller=CurrentLoopPD(k_p_A_m=2400.0, k_d_As_m=30.0, k_I_V_A=40.0),
    source=("not from the literature: the magnet of the seed paper's Table 1 (Sun, Xie, Xu & "
            "Lin 2020: N = 340, pole face 28 mm x 700 mm, 8.5 mm target gap, 100 kg "
            "levitated) split here into a 20 kg magnet under an 80 kg car-body share on an "
            "8e4 N/m, 800 N s/m suspension, at mid-span of a 6 m, 50 kg/m demonstration "
            "girder with f1 = 12 Hz; the current-loop gains are ours"),
)

#: V3: a four-point bogie with a car-body share on the section-2 girder — not from the
#: literature.
FOUR_POINT_BOGIE = GuidewayCase(
    unit=FourPointBogie(),
    girder=Girder(),
    controller=CurrentLoopPD(k_p_A_m=5500.0, k_d_As_m=50.0, k_I_V_A=65.0),
    source=("not from the literature: a demonstration four-point bogie (four 150 kg magnets "
            "on 2e7 N/m primary links to an 800 kg frame, a 5000 kg car-body share on two "
            "1.2e5 N/m secondary springs at +-1.25 m; magnet coils and the current-loop "
            "gains of Li et al. 2015) centred on the 24 m girder of Li et al. 2015"),
)

#: the shipped cases by name (CLI ``--case``, scenario files)
CASES = {"li2015-two-point": LI2015_TWO_POINT, "seed-one-point": SEED_ONE_POINT,
         "four-point-bogie": FOUR_POINT_BOGIE}
