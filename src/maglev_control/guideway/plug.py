"""The two-point unit on a girder as a plant plug: runs in the compiled engine.

``RunSpec(controller=current_pd_for(case), plant=TwoPointGirderPlant(case), delay=...)``
runs the unit with a controller per point (any registered law; the industrial
current law ``current-pd`` is the case's own), any measurement delay per point, the
batch engine across runs and cores. The equations and the state are
:class:`~.model.TwoPointGirder`'s (the numpy model is the plug's reference); the
compiled half is :mod:`maglev_control.plants._girder`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigurationError, ParameterError, check_positive
from ..plants import GIRDER_KERNEL, ElectromagnetParams, PlantKernel, PlantModel, PlantPlug
from ..plants import _girder as G
from .model import TwoPointGirder
from .params import LI2015_TWO_POINT, GuidewayCase

__all__ = ["TwoPointGirderPlant", "current_pd_for"]

#: the force law's gap floor inside the compiled right-hand side (contact is declared at 0)
GAP_FLOOR_M = 1e-5


@dataclass(frozen=True)
class TwoPointGirderPlant(PlantPlug):
    """The two-point unit of ``case`` on its girder (``flexible``) or a rigid guideway.

    Parameters
    ----------
    case : GuidewayCase
        Unit, girder and current-loop gain ``k_I`` (``case.controller.k_I_V_A``: the
        chopper is the plant's) and which rate the plant reports on each point's second
        measured channel (``case.controller.velocity``: the magnet's absolute velocity,
        ``"magnet"``, or the gap rate, ``"gap"``).
    flexible : bool
        False: the rigid guideway (the girder's modes are kept in the state but frozen
        at zero, so rigid and flexible runs share a layout).
    current_limit_A : float
        Commands are clipped to ``[0, current_limit_A]`` (100 A, as in the source's
        code).
    skid_gap_m : float
        A gap reaching it ends the run ``skid_contact`` (20 mm: two nominal gaps; not
        from the literature). The rail is at gap 0.
    """

    case: GuidewayCase = field(default_factory=lambda: LI2015_TWO_POINT)
    flexible: bool = True
    current_limit_A: float = 100.0
    skid_gap_m: float = 0.020

    def __post_init__(self) -> None:
        if not isinstance(self.case, GuidewayCase):
            raise ParameterError(f"case must be a GuidewayCase, got {type(self.case).__name__}")
        check_positive("current_limit_A", self.current_limit_A, "A")
        check_positive("skid_gap_m", self.skid_gap_m, "m")
        if not self.skid_gap_m > self.case.unit.nominal_gap_m:
            raise ParameterError(f"skid_gap_m = {self.skid_gap_m!r} must exceed the nominal gap "
                                 f"{self.case.unit.nominal_gap_m!r} m")
        i0 = self._i0()
        if np.any(i0 > self.current_limit_A):
            raise ParameterError(f"current_limit_A = {self.current_limit_A!r} is below the "
                                 f"equilibrium currents {i0.tolist()} A")

    # ---- what the points' controllers see -------------------------------------------
    def point_plant(self, p: int) -> PlantModel:
        """Point ``p``'s magnet as a single-magnet model (its share of the load:
        ``m_p + M/2``; force constant ``C_e``; target the nominal gap)."""
        if p not in (0, 1):
            raise ParameterError(f"point must be 0 or 1, got {p!r}")
        u = self.case.unit
        ep = ElectromagnetParams(mass_kg=u.magnet_masses_kg[p] + 0.5 * u.common_mass_kg,
                                 turns=float(u.turns), pole_width_m=u.pole_area_m2,
                                 pole_length_m=1.0, target_gap_m=u.nominal_gap_m,
                                 gravity_m_per_s2=u.gravity_m_s2)
        return PlantModel(params=ep, input="current_lag", current_limit_A=self.current_limit_A,
                          rail_gap_m=0.0, skid_gap_m=self.skid_gap_m)

    def _i0(self) -> np.ndarray:
        return np.array([self.point_plant(p).params.equilibrium_current() for p in (0, 1)])

    # ---- the plug -------------------------------------------------------------------
    @property
    def kernel(self) -> PlantKernel:
        return GIRDER_KERNEL

    @property
    def modes(self) -> int:
        return self.case.girder.n_modes

    @property
    def batch_key(self) -> str:
        return f"girder-two-point, {self.modes} mode(s)"

    @property
    def n_points(self) -> int:
        return 2

    @property
    def state_names(self) -> tuple[str, ...]:
        return TwoPointGirder(self.case).state_names

    @property
    def n_srows(self) -> int:
        return G.n_srows(self.modes)

    @property
    def n_q(self) -> int:
        return G.n_q(self.modes)

    @property
    def default_start(self) -> str:
        return "equilibrium"

    def pack(self) -> np.ndarray:
        u, g, c = self.case.unit, self.case.girder, self.case.controller
        J = self.modes
        i0 = self._i0()
        ce = self.point_plant(0).params.force_constant
        d0 = u.nominal_gap_m
        p = np.zeros(G.n_params(J))
        p[G.CE], p[G.D0], p[G.KI] = ce, d0, c.k_I_V_A
        p[G.M1], p[G.M2] = u.magnet_masses_kg
        p[G.MC] = u.common_mass_kg
        p[G.K1], p[G.K2] = u.link_stiffness_N_m
        p[G.C1], p[G.C2] = u.link_damping_Ns_m
        # the static loads as the kernel's force law gives them at (i0, delta0): zero
        # increments are then an exact fixed point
        p[G.F1], p[G.F2] = (ce * i * i / (d0 * d0) for i in i0)
        p[G.ZETA], p[G.MN], p[G.NJ] = g.damping_ratio, g.modal_mass_kg, J
        p[G.IMAX], p[G.SKID] = self.current_limit_A, self.skid_gap_m
        p[G.VEL] = G.VEL_MAGNET if c.velocity == "magnet" else G.VEL_GAP
        p[G.XMIN] = GAP_FLOOR_M
        phi = g.shapes(u.positions_m)  # (2, J)
        om = g.omegas
        for n in range(J):
            b = G.MODE0 + G.MODE_W * n
            p[b] = om[n]
            # the rigid guideway: the modes exist but no force reaches them
            p[b + 1], p[b + 2] = (phi[0, n], phi[1, n]) if self.flexible else (0.0, 0.0)
        return p

    def output_rows(self) -> np.ndarray:
        J = self.modes
        girder = list(range(6, 6 + 2 * J))
        return np.array([[j, 3 + j, 6 + 2 * J + j, *girder] for j in (0, 1)], dtype=np.int64)

    def initial_state(self, start: Any = "equilibrium") -> np.ndarray:
        """``"equilibrium"`` (or ``"target"``): zero increments at the equilibrium
        currents. Resting on the skids and the lift-off are not modelled for this unit."""
        if start in ("equilibrium", "target"):
            x = np.zeros(8 + 2 * self.modes)
            x[-2:] = self._i0()
            return x
        raise ConfigurationError(f"start {start!r}: the two-point unit starts at its loaded "
                                 f"equilibrium ('equilibrium'); pass initial_state= for any "
                                 f"other state (resting on skids is not modelled)")

    def check_initial_state(self, x0: np.ndarray) -> np.ndarray:
        x = np.asarray(x0, float)
        N = 8 + 2 * self.modes
        if x.shape != (N,):
            raise ParameterError(f"initial_state must have shape ({N},) "
                                 f"({', '.join(self.state_names)}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ParameterError("initial_state must be finite")
        if np.any(x[-2:] < 0.0):
            raise ParameterError(f"initial currents must be >= 0 A, got {x[-2:].tolist()}")
        gaps = self.gaps(x[None, :])[0]
        if not np.all((gaps > 0.0) & (gaps < self.skid_gap_m)):
            raise ParameterError(f"initial gaps {gaps.tolist()} m must lie in (0, "
                                 f"{self.skid_gap_m}) m")
        return x.copy()

    def _shapes(self) -> np.ndarray:
        u, g = self.case.unit, self.case.girder
        return g.shapes(u.positions_m) if self.flexible else np.zeros((2, self.modes))

    def gaps(self, states: np.ndarray) -> np.ndarray:
        """The two gaps ``(n, 2)`` [m] from states ``(n, N)``."""
        s = np.asarray(states)
        J = self.modes
        return self.case.unit.nominal_gap_m + s[:, 0:2] - s[:, 6:6 + J] @ self._shapes().T

    def outputs_from_states(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """``gap`` and ``velocity`` (the gap rate) and ``current`` per point."""
        s = np.asarray(states)
        J = self.modes
        rate = s[:, 3:5] - s[:, 6 + J:6 + 2 * J] @ self._shapes().T
        return {"gap": self.gaps(s), "velocity": rate, "current": s[:, 6 + 2 * J:8 + 2 * J]}

    def model(self) -> TwoPointGirder:
        """The numpy model of the same unit (the reference; rigid when not flexible)."""
        return TwoPointGirder(self.case, flexible=self.flexible)

    def describe(self) -> dict[str, Any]:
        d = self.model().describe()
        d.update(plant=type(self).__name__, flexible=self.flexible,
                 current_limit_A=self.current_limit_A, skid_gap_m=self.skid_gap_m)
        return d


def current_pd_for(case: GuidewayCase = LI2015_TWO_POINT):
    """The case's own per-point law: ``current-pd`` with its ``k_p``, ``k_d``."""
    from ..controllers import get_controller

    c = case.controller
    return get_controller("current-pd", k_p_A_per_m=c.k_p_A_m, k_d_A_s_per_m=c.k_d_As_m)
