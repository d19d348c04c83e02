"""A vehicle (V1, V2, V3) on a girder as a plant plug: runs in the compiled engine.

``RunSpec(controller=current_pd_for(case), plant=GirderPlant(case), delay=...)``
runs the vehicle with a controller per point (any registered law; the industrial
current law ``current-pd`` is the case's own), any measurement delay per point, the
batch engine across runs and cores. The equations and the state are
:class:`~.model.GirderModel`'s (the numpy model is the plug's reference); the
compiled half is :mod:`maglev_control.plants._girder`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigurationError, ParameterError, check_positive
from ..plants import GIRDER_KERNEL, ElectromagnetParams, PlantKernel, PlantModel, PlantPlug
from ..plants import _girder as G
from .model import GirderModel
from .params import LI2015_TWO_POINT, GuidewayCase

__all__ = ["GirderPlant", "current_pd_for"]

#: the force law's gap floor inside the compiled right-hand side (contact is declared at 0)
GAP_FLOOR_M = 1e-5


@dataclass(frozen=True)
class GirderPlant(PlantPlug):
    """The vehicle of ``case`` (V1, V2 or V3: :mod:`.params`) on its girder
    (``flexible``) or a rigid guideway, at rest or moving over several spans, with or
    without track irregularity.

    Parameters
    ----------
    case : GuidewayCase
        Unit, girder and current-loop gain ``k_I`` (``case.controller.k_I_V_A``: the
        chopper is the plant's) and which rate the plant reports on each point's second
        measured channel (``case.controller.velocity``: the magnet's absolute velocity,
        ``"magnet"``, or the gap rate, ``"gap"``, for a unit at rest on one span without
        a profile). Default ``LI2015_TWO_POINT``.
    flexible : bool
        True (default): on the girder. False: a rigid guideway (the girder's modes are
        in the state but nothing reaches them, so rigid and flexible runs share a
        layout).
    speed_m_s : float
        The unit's speed [m/s], in [0, 200] (0, the default: at rest at
        ``case.unit.positions_m`` on the first span).
    spans : int
        Independent simply supported spans of ``case.girder`` end to end, an integer in
        [1, 16] (default 1); a point moves onto the next span at the end of one, and off
        the last onto rigid ground.
    start_m : float or None
        Moving only: the front point's position at t = 0 [m] (default: 1 m before the
        first span, the unit on rigid ground, the girder at rest and unloaded).
    profile : irregularity.Profile or None
        The track profile every point rides on (the trailing ones the same profile,
        later); default none (a level track).
    girder_reference : "loaded" or "unloaded" or None
        Girder coordinates as increments about the loaded static equilibrium (a unit at
        rest: zero increments are an exact fixed point), or absolute (unloaded girder at
        zero). Default: "loaded" at rest on one span, "unloaded" when moving or on
        several spans (only that is valid there).
    girder_alone_forces_N : tuple of float or None
        The girder alone (magnets' force off) under constant forces at the points [N],
        down-positive, one per point: Fryba's moving force. The magnets' states then
        play no part. Default none.
    current_limit_A : float
        Commands are clipped to ``[0, current_limit_A]`` [A] (default 100 A, as in the
        source's code); it must not be below the equilibrium currents.
    skid_gap_m : float
        A gap reaching it ends the run ``skid_contact`` [m] (default 20 mm: two nominal
        gaps; not from the literature); it must exceed the nominal gap. The rail is at
        gap 0.
    profile_step_m : float
        Spacing of the profile's table in the kernel [m], > 0 (cubic Hermite between
        values and slopes: the default 5 cm keeps it within 1e-6 of the sum of cosines
        for wavelengths above 1.7 m).
    max_duration_s : float
        The profile's table covers the path of a run this long [s], > 0 (default 60 s);
        past its end the track is level at the table's last value.
    profile_taper_m : float
        The profile fades in over this distance from where the front point starts [m],
        >= 0 (a raised-cosine ramp, default 10 m; level before it), so that a run starts
        at its equilibrium on a smooth track instead of with a step of the profile's
        value there (0: no taper).
    second_channel : "rate" or "acceleration"
        What each point's second measured channel carries: the rate (default, above),
        or the magnet's absolute acceleration from the carrier's equations at the
        measured (delayed) state — an accelerometer, for laws that estimate the velocity
        themselves (``current-observer`` with ``velocity_source="acceleration"``); not
        with ``velocity="gap"``.

    Raises
    ------
    ParameterError
        For a value out of its range or a combination that is not valid (above).
    """

    case: GuidewayCase = field(default_factory=lambda: LI2015_TWO_POINT)
    flexible: bool = True
    speed_m_s: float = 0.0
    spans: int = 1
    start_m: float | None = None
    profile: Any = None
    girder_reference: str | None = None
    girder_alone_forces_N: tuple[float, ...] | None = None
    current_limit_A: float = 100.0
    skid_gap_m: float = 0.020
    profile_step_m: float = 0.05
    max_duration_s: float = 60.0
    profile_taper_m: float = 10.0
    second_channel: str = "rate"

    def __post_init__(self) -> None:
        from .irregularity import Profile

        if not isinstance(self.case, GuidewayCase):
            raise ParameterError(f"case must be a GuidewayCase, got {type(self.case).__name__}")
        check_positive("current_limit_A", self.current_limit_A, "A")
        check_positive("skid_gap_m", self.skid_gap_m, "m")
        check_positive("profile_step_m", self.profile_step_m, "m")
        check_positive("max_duration_s", self.max_duration_s, "s")
        if not (math.isfinite(self.profile_taper_m) and self.profile_taper_m >= 0.0):
            raise ParameterError(f"profile_taper_m = {self.profile_taper_m!r} must be >= 0 m")
        if not (math.isfinite(self.speed_m_s) and 0.0 <= self.speed_m_s <= 200.0):
            raise ParameterError(f"speed_m_s = {self.speed_m_s!r} must lie in [0, 200] m/s")
        if (not isinstance(self.spans, (int, np.integer)) or isinstance(self.spans, bool)
                or not 1 <= self.spans <= 16):
            raise ParameterError(f"spans = {self.spans!r} must be an integer in [1, 16]")
        if self.profile is not None and not isinstance(self.profile, Profile):
            raise ParameterError(f"profile must be an irregularity.Profile, got "
                                 f"{type(self.profile).__name__}")
        ref = self.girder_reference
        if ref is None:
            object.__setattr__(self, "girder_reference", "loaded" if (
                self.speed_m_s == 0.0 and self.spans == 1) else "unloaded")
        elif ref not in ("loaded", "unloaded"):
            raise ParameterError(f"girder_reference = {ref!r} must be 'loaded' or 'unloaded'")
        if self.girder_reference == "loaded" and (self.speed_m_s != 0.0 or self.spans != 1):
            raise ParameterError("girder_reference='loaded' (increments about the loaded "
                                 "equilibrium) needs a unit at rest on one span; a moving "
                                 "unit or several spans use 'unloaded'")
        moving = self.speed_m_s != 0.0 or self.profile is not None or self.spans != 1
        if self.case.controller.velocity == "gap" and moving:
            raise ParameterError("velocity='gap' (the gap rate on the second channel) is "
                                 "available for a unit at rest on one span without a "
                                 "profile; use velocity='magnet'")
        if self.second_channel not in ("rate", "acceleration"):
            raise ParameterError(f"second_channel = {self.second_channel!r} must be 'rate' or "
                                 f"'acceleration'")
        if self.second_channel == "acceleration" and self.case.controller.velocity == "gap":
            raise ParameterError("second_channel='acceleration' carries the magnet's "
                                 "acceleration; velocity='gap' names a rate: use one")
        if self.girder_alone_forces_N is not None:
            f = tuple(float(x) for x in self.girder_alone_forces_N)
            if len(f) != self.n_points or not all(math.isfinite(x) for x in f):
                raise ParameterError(f"girder_alone_forces_N = {self.girder_alone_forces_N!r} "
                                     f"must be {self.n_points} finite forces [N] (one per "
                                     f"point)")
            object.__setattr__(self, "girder_alone_forces_N", f)
        if self.start_m is not None and not math.isfinite(self.start_m):
            raise ParameterError(f"start_m = {self.start_m!r} must be finite")
        if self.start_m is not None and self.speed_m_s == 0.0:
            raise ParameterError("start_m is for a moving unit; a unit at rest stands at "
                                 "case.unit.positions_m on the first span")
        if not self.skid_gap_m > self.case.unit.nominal_gap_m:
            raise ParameterError(f"skid_gap_m = {self.skid_gap_m!r} must exceed the nominal gap "
                                 f"{self.case.unit.nominal_gap_m!r} m")
        i0 = self._i0()
        if np.any(i0 > self.current_limit_A):
            raise ParameterError(f"current_limit_A = {self.current_limit_A!r} is below the "
                                 f"equilibrium currents {i0.tolist()} A")

    # ---- what the points' controllers see -------------------------------------------
    def point_plant(self, p: int) -> PlantModel:
        """Point ``p``'s magnet as a single-magnet model (its share of the load, ``F_p* /
        g``; force constant ``C_e``; target the nominal gap).

        Parameters
        ----------
        p : int
            The point, an integer in ``[0, n_points - 1]`` (rear to front).

        Returns
        -------
        PlantModel
            A current-lag input magnet with this plug's current limit and skid gap, the
            rail at gap 0.
        """
        if not (isinstance(p, (int, np.integer)) and 0 <= p < self.n_points):
            raise ParameterError(f"point must be an integer in [0, {self.n_points - 1}], "
                                 f"got {p!r}")
        u = self.case.unit
        load = float(u.static_loads_N[p])
        ep = ElectromagnetParams(mass_kg=load / u.gravity_m_s2,
                                 turns=float(u.turns), pole_width_m=u.pole_area_m2,
                                 pole_length_m=1.0, target_gap_m=u.nominal_gap_m,
                                 gravity_m_per_s2=u.gravity_m_s2)
        return PlantModel(params=ep, input="current_lag", current_limit_A=self.current_limit_A,
                          rail_gap_m=0.0, skid_gap_m=self.skid_gap_m)

    def _i0(self) -> np.ndarray:
        return np.array([self.point_plant(p).params.equilibrium_current()
                         for p in range(self.n_points)])

    # ---- geometry -------------------------------------------------------------------
    @property
    def modes(self) -> int:
        """Number of girder modes kept per span."""
        return self.case.girder.n_modes

    @property
    def moving(self) -> bool:
        """Whether the unit moves (``speed_m_s`` != 0)."""
        return self.speed_m_s != 0.0

    def start_positions_m(self) -> np.ndarray:
        """The points' positions along the line at t = 0 [m] (rear to front).

        Returns
        -------
        ndarray
            Positions [m], shape ``(n_points,)``: ``case.unit.positions_m`` at rest; when
            moving, the unit's layout with the front point at ``start_m`` (default -1 m).
        """
        x = np.asarray(self.case.unit.positions_m, float)
        if not self.moving and self.start_m is None:
            return x
        front = -1.0 if self.start_m is None else float(self.start_m)
        return front - (x[-1] - x)

    def _table_span(self) -> tuple[float, int]:
        """Start and length of the profile's table on the path the points cover."""
        x = self.start_positions_m()
        lo = x.min() - 1.0
        hi = x.max() + self.speed_m_s * self.max_duration_s + 1.0
        return lo, int(math.ceil((hi - lo) / self.profile_step_m)) + 1

    def _profile_table(self, duration_s: float):
        """Values and slopes of the profile on the path the points cover."""
        lo, n = self._table_span()
        if n > 2_000_000:
            raise ParameterError(f"the profile table would hold {n} points: raise "
                                 f"profile_step_m or shorten max_duration_s")
        xs = lo + self.profile_step_m * np.arange(n)
        r, dr = self.track(xs)
        return lo, r, dr

    def track(self, x_m) -> tuple[np.ndarray, np.ndarray]:
        """The profile the points ride on and its slope at ``x_m`` (the tapered
        ``profile``; zeros without one).

        Parameters
        ----------
        x_m : float or array_like
            Positions along the line [m].

        Returns
        -------
        r : ndarray
            The profile [m], shaped as ``x_m``.
        dr : ndarray
            Its slope ``dr/dx`` [m/m], shaped as ``x_m``.
        """
        x = np.asarray(x_m, float)
        if self.profile is None:
            return np.zeros(x.shape), np.zeros(x.shape)
        r, dr = self.profile.at(x), self.profile.slope(x)
        T = self.profile_taper_m
        if T == 0.0:
            return r, dr
        u = np.clip((x - self.start_positions_m()[-1]) / T, 0.0, 1.0)
        w = 0.5 - 0.5 * np.cos(np.pi * u)
        dw = np.where((u > 0.0) & (u < 1.0), 0.5 * np.pi / T * np.sin(np.pi * u), 0.0)
        return r * w, dr * w + r * dw

    # ---- the plug -------------------------------------------------------------------
    @property
    def kernel(self) -> PlantKernel:
        """The compiled half, ``GIRDER_KERNEL``."""
        return GIRDER_KERNEL

    @property
    def batch_key(self) -> str:
        """Runs of one batch share the layout and the packed length (the profile's table
        grows with speed and run length)."""
        table = 0 if self.profile is None else 2 * self._table_span()[1]
        return (f"girder, {self.n_points} point(s), {self.n_dof} dof, {self.modes} "
                f"mode(s), {self.spans} span(s), profile table {table}")

    def step_warnings(self, dt_s: float) -> list[str]:
        """RK4 needs ``omega_max dt`` well below 1 for the kept modes (and the mechanics),
        and a step may pass at most one support per point.

        Parameters
        ----------
        dt_s : float
            The engine's integration step [s].

        Returns
        -------
        list of str
            Why ``dt_s`` is too coarse (``omega dt`` > 0.3 for the highest kept mode, or a
            step longer than a quarter span); empty when it is fine.
        """
        out = []
        om = float(self.case.girder.omegas[-1])
        if om * dt_s > 0.3:
            out.append(f"dt = {dt_s:g} s is coarse for the girder's highest kept mode "
                       f"({om / (2 * math.pi):.4g} Hz): omega dt = {om * dt_s:.3g} > 0.3")
        if self.speed_m_s * dt_s > 0.25 * self.case.girder.span_m:
            out.append(f"a step covers {self.speed_m_s * dt_s:g} m of a "
                       f"{self.case.girder.span_m:g} m span: reduce dt")
        return out

    @property
    def n_points(self) -> int:
        """Number of levitation points ``P``."""
        return self.case.unit.n_points

    @property
    def n_dof(self) -> int:
        """Number of the vehicle's mechanical degrees of freedom ``D``."""
        return self.case.unit.mechanics().n_dof

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the state vector's entries, units in the names: displacements,
        rates, the girder's modal coordinates and rates (per span when several), the
        currents and the gaps."""
        J, K = self.modes, self.spans
        if K == 1:
            qs = tuple(f"q{n}_m" for n in range(1, J + 1))
            ps = tuple(f"p{n}_m_s" for n in range(1, J + 1))
        else:
            qs = tuple(f"q{n}[{k}]_m" for k in range(K) for n in range(1, J + 1))
            ps = tuple(f"p{n}[{k}]_m_s" for k in range(K) for n in range(1, J + 1))
        mech = self.case.unit.mechanics()
        P = self.n_points
        return (*mech.dof_names, *mech.rate_names, *qs, *ps,
                *(f"i{j}_A" for j in range(1, P + 1)), *(f"gap{j}_m" for j in range(1, P + 1)))

    def _sizes(self) -> tuple[int, int, int, int]:
        return self.modes, self.spans, self.n_dof, self.n_points

    @property
    def n_srows(self) -> int:
        """Rows of the lane state ``S``."""
        return G.n_srows(*self._sizes())

    @property
    def n_q(self) -> int:
        """Rows of the lane matrix ``Q``."""
        J, _, D, P = self._sizes()
        return G.n_q(J, D, P)

    @property
    def default_start(self) -> str:
        """The named start of a run that names none: ``"equilibrium"``."""
        return "equilibrium"

    def pack(self) -> np.ndarray:
        """The float parameter vector the kernel reads.

        Returns
        -------
        ndarray
            The header (coil, gains, girder, flags, limits), the modal frequencies, the
            mechanics, the static loads, the start positions and the girder-alone forces;
            with a profile, its table's values and slopes appended.
        """
        u, g, c = self.case.unit, self.case.girder, self.case.controller
        J, _, D, P = self._sizes()
        mech = u.mechanics()
        i0 = self._i0()
        ce = self.point_plant(0).params.force_constant
        d0 = u.nominal_gap_m
        p = np.zeros(G.head_len(J, D, P))
        p[G.CE], p[G.D0], p[G.KI] = ce, d0, c.k_I_V_A
        p[G.ZETA], p[G.MN], p[G.NJ], p[G.NK] = g.damping_ratio, g.modal_mass_kg, J, self.spans
        p[G.ND], p[G.NP] = D, P
        p[G.ACC] = 1.0 if self.second_channel == "acceleration" else 0.0
        Km, Cm = np.asarray(mech.K, float), np.asarray(mech.C, float)
        p[G.UNIT2] = 1.0 if (D, P) == (3, 2) and Km[0, 1] == Km[1, 0] == Cm[0, 1] == \
            Cm[1, 0] == 0.0 else 0.0
        p[G.IMAX], p[G.SKID] = self.current_limit_A, self.skid_gap_m
        p[G.VEL] = G.VEL_MAGNET if c.velocity == "magnet" else G.VEL_GAP
        p[G.XMIN] = GAP_FLOOR_M
        p[G.SPAN], p[G.SPEED] = g.span_m, self.speed_m_s
        p[G.LOADREF] = 1.0 if self.girder_reference == "loaded" else 0.0
        alone = self.girder_alone_forces_N
        p[G.MAG] = 0.0 if alone is not None else 1.0
        p[G.FLEX] = 1.0 if self.flexible else 0.0
        p[G.IMN] = 1.0 / g.modal_mass_kg
        p[G.KI2CE] = c.k_I_V_A / (2.0 * ce)
        om, im, km, cm, fs, x0, px = G.offsets(J, D, P)
        p[om:om + J] = g.omegas
        p[im:im + D] = 1.0 / np.asarray(mech.mass, float)
        p[km:km + D * D] = np.asarray(mech.K, float).ravel()
        p[cm:cm + D * D] = np.asarray(mech.C, float).ravel()
        # the static loads as the kernel's force law gives them at (i0, delta0), the same
        # operations in the same order: zero increments are then an exact fixed point
        for j, i in enumerate(i0):
            rr = i * (1.0 / d0)
            p[fs + j] = ce * rr * rr
        p[x0:x0 + P] = self.start_positions_m()
        p[px:px + P] = alone if alone is not None else 0.0
        p[G.FAST] = self._fast_flag(p)
        if self.profile is None:
            return p
        xt, r, dr = self._profile_table(self.max_duration_s)
        p[G.IRR_N], p[G.IRR_X0], p[G.IRR_H] = r.size, xt, self.profile_step_m
        return np.concatenate([p, r, dr])

    def _fast_flag(self, p: np.ndarray) -> float:
        """The kernel's fast step (``G.FAST``): the two-point unit at rest on one span of
        two modes with its magnets' force on the girder, both points on the span
        (``FAST_FLEX``) or a rigid guideway (``FAST_RIGID``); 0 otherwise."""
        J, K, _, _ = self._sizes()
        if not (p[G.UNIT2] == 1.0 and J == 2 and K == 1 and self.speed_m_s == 0.0
                and self.profile is None and self.girder_alone_forces_N is None):
            return 0.0
        if not self.flexible:
            return G.FAST_RIGID
        L = self.case.girder.span_m
        return G.FAST_FLEX if all(0.0 < x < L for x in self.start_positions_m()) else 0.0

    def output_rows(self) -> np.ndarray:
        """The state rows each point's measured outputs read.

        Returns
        -------
        ndarray
            int64, shape ``(n_points, K)``: per point its gap, its magnet's velocity and
            its current rows, the girder's modal rows and, with
            ``second_channel="acceleration"``, the carrier's displacement and rate rows.
        """
        J, K, D, P = self._sizes()
        KJ = K * J
        g0 = 2 * D
        girder = list(range(g0, g0 + 2 * KJ))
        N = G.n_state(J, K, D, P)
        carrier = list(range(2 * D)) if self.second_channel == "acceleration" else []
        return np.array([[N - P + j, D + j, N - 2 * P + j, *girder, *carrier]
                         for j in range(P)], dtype=np.int64)

    def _rows(self):
        J, K, D, P = self._sizes()
        KJ = K * J
        g0 = 2 * D
        return slice(g0, g0 + KJ), slice(g0 + KJ, g0 + 2 * KJ), \
            slice(g0 + 2 * KJ, g0 + 2 * KJ + P), slice(g0 + 2 * KJ + P, g0 + 2 * KJ + 2 * P)

    def initial_state(self, start: Any = "equilibrium") -> np.ndarray:
        """``"equilibrium"`` (or ``"target"``): the vehicle at its equilibrium currents with
        zero increments — at rest, about the loaded equilibrium (or, with the unloaded
        reference, the girder statically deflected and the magnets following it);
        moving, on rigid ground before the first span with the girder at rest. The gaps
        follow from the geometry. Resting on the skids is not modelled for this unit.

        Parameters
        ----------
        start : str
            ``"equilibrium"`` (default) or ``"target"``, the same start.

        Returns
        -------
        ndarray
            The state, shape ``(n_state,)``.

        Raises
        ------
        ConfigurationError
            For any other ``start`` (pass an explicit ``initial_state`` to the run).
        """
        if start not in ("equilibrium", "target"):
            raise ConfigurationError(f"start {start!r}: a vehicle on a girder starts at its "
                                     f"equilibrium ('equilibrium'); pass initial_state= for any "
                                     f"other state (resting on skids is not modelled)")
        x = np.zeros(G.n_state(*self._sizes()))
        qs, _, cur, _ = self._rows()
        x[cur] = self._i0()
        if self.girder_reference == "unloaded" and not self.moving and self.flexible \
                and self.girder_alone_forces_N is None:
            # the girder statically deflected, the magnets following it; the suspended
            # masses where the links balance (an equilibrium when the deflections under
            # the points are a rigid motion of the carrier, e.g. a symmetric two-point
            # placement)
            eq = GirderModel(self.case).equilibrium()
            P = self.n_points
            x[qs.start:qs.start + self.modes] = eq.modal_m
            x[0:P] = eq.deflection_m
            x[P:self.n_dof] = self.case.unit.mechanics().free_following(eq.deflection_m)
        return self._with_gaps(x)

    def _with_gaps(self, x: np.ndarray) -> np.ndarray:
        """``x`` with its gap rows set from the geometry at t = 0."""
        x = x.copy()
        qs, _, _, gaps = self._rows()
        J = self.modes
        pos = self.start_positions_m()
        L = self.case.girder.span_m
        P = self.n_points
        w = np.zeros(P)
        if self.flexible:
            for j in range(P):
                k = int(math.floor(pos[j] / L))
                if 0 <= k < self.spans and pos[j] > 0.0:
                    w[j] = self.case.girder.shapes([pos[j] - k * L])[0] @ x[qs][k * J:(k + 1) * J]
        x[gaps] = self.case.unit.nominal_gap_m + x[0:P] - w - self.track(pos)[0]
        return x

    def check_initial_state(self, x0: np.ndarray) -> np.ndarray:
        """A validated start: the gap rows are derived (set from the displacements, the
        girder and the profile at t = 0); currents >= 0, gaps within (0, skid).

        Parameters
        ----------
        x0 : array_like
            A state, shape ``(n_state,)``, finite (its gap rows are replaced).

        Returns
        -------
        ndarray
            A copy with the gap rows derived.

        Raises
        ------
        ParameterError
            For a wrong shape, a non-finite entry, a negative current or a gap outside
            ``(0, skid_gap_m)``.
        """
        x = np.asarray(x0, float)
        N = G.n_state(*self._sizes())
        if x.shape != (N,):
            raise ParameterError(f"initial_state must have shape ({N},) "
                                 f"({', '.join(self.state_names)}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ParameterError("initial_state must be finite")
        _, _, cur, gaps = self._rows()
        if np.any(x[cur] < 0.0):
            raise ParameterError(f"initial currents must be >= 0 A, got {x[cur].tolist()}")
        x = self._with_gaps(x)
        if not np.all((x[gaps] > 0.0) & (x[gaps] < self.skid_gap_m)):
            raise ParameterError(f"initial gaps {x[gaps].tolist()} m must lie in (0, "
                                 f"{self.skid_gap_m}) m")
        return x

    def gaps(self, states: np.ndarray) -> np.ndarray:
        """The gaps ``(n, P)`` [m] of recorded states ``(n, N)``.

        Parameters
        ----------
        states : ndarray
            Recorded states, shape ``(n, n_state)``.

        Returns
        -------
        ndarray
            The gaps [m], shape ``(n, n_points)``.
        """
        return np.asarray(states)[:, self._rows()[3]]

    def outputs_from_states(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """``gap`` (the gap states), ``velocity`` (the rate: the magnets' own velocities,
        or with ``velocity="gap"`` their velocities relative to the girder under them;
        with ``second_channel="acceleration"`` still the magnets' velocities — the
        acceleration the controllers read is in the result's ``measured["velocity"]``)
        and ``current``.

        Parameters
        ----------
        states : ndarray
            Recorded states, shape ``(n, n_state)``.

        Returns
        -------
        dict of str to ndarray
            ``gap`` [m], ``velocity`` [m/s] and ``current`` [A], each of shape
            ``(n, n_points)``.
        """
        s = np.asarray(states)
        qs, ps, cur, gaps = self._rows()
        D, P = self.n_dof, self.n_points
        rate = s[:, D:D + P].copy()
        if self.case.controller.velocity == "gap" and self.flexible:  # at rest, one span
            phi = self.case.girder.shapes(self.start_positions_m())
            rate -= s[:, ps] @ phi.T
        return {"gap": s[:, gaps], "velocity": rate, "current": s[:, cur]}

    def model(self) -> GirderModel:
        """The numpy model of the same vehicle at rest on one span (the reference; rigid
        when not flexible).

        Returns
        -------
        GirderModel
            ``GirderModel(case, flexible=flexible)``.
        """
        return GirderModel(self.case, flexible=self.flexible)

    def describe(self) -> dict[str, Any]:
        """Settings for result metadata.

        Returns
        -------
        dict
            :meth:`GirderModel.describe` of :meth:`model`, with the plug's class name,
            ``flexible``, ``speed_m_s``, ``spans``, ``girder_reference``, the profile's
            description, ``girder_alone_forces_N``, ``second_channel``,
            ``current_limit_A`` and ``skid_gap_m``.
        """
        d = self.model().describe()
        d.update(plant=type(self).__name__, flexible=self.flexible, speed_m_s=self.speed_m_s,
                 spans=self.spans, girder_reference=self.girder_reference,
                 profile=None if self.profile is None else self.profile.description,
                 girder_alone_forces_N=self.girder_alone_forces_N,
                 second_channel=self.second_channel,
                 current_limit_A=self.current_limit_A, skid_gap_m=self.skid_gap_m)
        return d


def current_pd_for(case: GuidewayCase = LI2015_TWO_POINT):
    """The case's own per-point law: ``current-pd`` with its ``k_p``, ``k_d``.

    Parameters
    ----------
    case : GuidewayCase
        The case whose controller gains to use (default ``LI2015_TWO_POINT``).

    Returns
    -------
    Controller
        ``current-pd`` with ``k_p_A_per_m`` = ``k_p`` [A/m] and ``k_d_A_s_per_m`` =
        ``k_d`` [A s/m] (``k_I`` is the plant's, :class:`GirderPlant`).
    """
    from ..controllers import get_controller

    c = case.controller
    return get_controller("current-pd", k_p_A_per_m=c.k_p_A_m, k_d_A_s_per_m=c.k_d_As_m)
