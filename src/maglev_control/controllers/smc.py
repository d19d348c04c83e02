"""Sliding-mode controller with the paper's c1 = 20, c2 = 5, k_smc = 15, xi_smc = 20.

The paper gives the four numbers but neither the surface nor the reaching law.
Here (e = x - x_ref, the gap acceleration is ``g - F/m``):

* ``surface="pd"`` (default): ``s = c1 e + c2 de/dt``; on s = 0 the error decays
  at ``c1/c2 = 4`` 1/s, which matches the paper's 1.05 s settling time;
* ``surface="pid"``: ``s = de/dt + c1 e + c2 int e`` (the issue's example; on s = 0
  the slow root of ``s^2 + 20 s + 5`` is -0.25 1/s, a 16 s settling time);
* reaching law ``ds/dt = -k_smc psi(s) - xi_smc s`` with ``psi = sgn`` (default:
  the paper reports chattering) or ``sat(s/phi)`` (``switching="sat"``).

The force follows from the nominal model; for ``"pd"``
``F = m_hat (g + (c1 de/dt + k psi(s) + xi s) / c2)``, for ``"pid"``
``F = m_hat (g + c1 de/dt + c2 e + k psi(s) + xi s)``; current by Eq. 12.
``units="si"`` (default) measures e in m: then ``k_smc/c2 = 3 m/s^2`` of switching
(300 N, chattering); ``units="mm"`` makes it 0.3 N. Signals: ``sliding_variable`` (s),
``force_cmd_N``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import ParameterError, check_nonnegative, check_positive
from ..plants import PlantModel
from ..plants._magnet import force_to_current
from ._base import Controller, force_law_tf, row_indices
from ._common import SWITCH_CODES, switch_fn
from ._registry import register_controller

__all__ = ["SMCController"]

# packed parameter rows: the table, then the constants the law reads
PACKED_ROWS = (("c1", "", "surface coefficient"), ("c2", "", "surface coefficient"),
               ("k_smc", "", "switching gain"), ("xi_smc", "", "proportional reaching gain"),
               ("error_unit_m", "m", "the error's unit: 1 (SI) or 1e-3 (mm)"),
               ("mass_kg", "kg", "nominal mass"), ("gravity_m_s2", "m/s^2", "g"),
               ("force_constant", "N m^2/A^2", "k_F of Eq. 12"),
               ("boundary_layer", "", "phi of sat/tanh"),
               ("switching_kind", "", "0 sgn, 1 sat, 2 tanh"),
               ("pid_surface", "", "1: s = de/dt + c1 e + c2 int e; 0: s = c1 e + c2 de/dt"),
               ("period_s", "s", "controller period"))
(_C1, _C2, _K, _XI, _L, _M, _G, _KF, _PHI, _KIND, _PIDSURF, _T) = row_indices(
    PACKED_ROWS, "c1", "c2", "k_smc", "xi_smc", "error_unit_m", "mass_kg", "gravity_m_s2",
    "force_constant", "boundary_layer", "switching_kind", "pid_surface", "period_s")
_NP = len(PACKED_ROWS)


@njit(cache=True, error_model="numpy", inline="always")
def smc_kernel(p, s, sig, t, y, ref, cmd):
    """State row 0: integral of e (pid surface)."""
    for r in range(cmd.shape[0]):
        e = (y[0, r] - ref[r]) / p[_L, r]
        ed = y[1, r] / p[_L, r]
        c1 = p[_C1, r]
        c2 = p[_C2, r]
        if p[_PIDSURF, r] > 0.0:
            sv = ed + c1 * e + c2 * s[0, r]
            acc = c1 * ed + c2 * e
        else:
            sv = c1 * e + c2 * ed
            acc = c1 * ed / c2
        reach = p[_K, r] * switch_fn(int(p[_KIND, r]), sv, p[_PHI, r]) + p[_XI, r] * sv
        if p[_PIDSURF, r] == 0.0:
            reach = reach / c2
        s[0, r] += p[_T, r] * e
        # accelerations in design units: back to m/s^2
        force = p[_M, r] * (p[_G, r] + (acc + reach) * p[_L, r])
        sig[0, r] = sv
        sig[1, r] = force
        cmd[r] = force_to_current(force, y[0, r], p[_KF, r])


@register_controller
class SMCController(Controller):
    """Sliding-mode control (see the module docs).

    Parameters
    ----------
    c1, c2 : float
        Surface coefficients (> 0), default 20 and 5.
    k_smc, xi_smc : float
        Reaching-law gains (>= 0), default 15 and 20.
    surface : {"pd", "pid"}
    switching : {"sgn", "sat", "tanh"}
    boundary_layer : float
        phi > 0 for sat/tanh, in units of s.
    units : {"si", "mm"}
    """

    name = "smc"
    description = "sliding-mode control with the paper's c1, c2, k_smc, xi_smc"
    signal_names = ("sliding_variable", "force_cmd_N")
    n_state = 1
    params_spec = {"c1": 20.0, "c2": 5.0, "k_smc": 15.0, "xi_smc": 20.0, "surface": "pd",
                   "switching": "sgn", "boundary_layer": 0.01, "units": "si"}
    kernel = staticmethod(smc_kernel)

    def parameter_units(self) -> dict[str, str]:
        """Units of the surface and reaching-law gains under ``surface`` and ``units``
        (the error e in m or mm; ``c2`` of the ``pd`` surface is dimensionless).

        Returns
        -------
        dict of str to str
            Parameter name to unit.
        """
        e = "m" if self.params["units"] == "si" else "mm"
        pd = self.params["surface"] == "pd"
        return {"c1": "1/s", "c2": "1" if pd else "1/s^2", "k_smc": f"{e}/s^2",
                "xi_smc": "1/s", "boundary_layer": f"{e}/s"}
    packed_rows = PACKED_ROWS
    state_rows = (("integral_e", "unit s", "integral of the error (pid surface)"),)

    def _validate(self, params):
        out = dict(params)
        out["c1"] = check_positive("smc.c1", out["c1"])
        out["c2"] = check_positive("smc.c2", out["c2"])
        out["k_smc"] = check_nonnegative("smc.k_smc", out["k_smc"])
        out["xi_smc"] = check_nonnegative("smc.xi_smc", out["xi_smc"])
        out["boundary_layer"] = check_positive("smc.boundary_layer", out["boundary_layer"])
        for k, allowed in (("surface", ("pd", "pid")), ("switching", tuple(SWITCH_CODES)),
                           ("units", ("si", "mm"))):
            if out[k] not in allowed:
                raise ParameterError(f"smc.{k} must be one of {allowed}, got {out[k]!r}")
        return out

    def linearise(self, plant, period_s=1e-4):
        m = plant.params.mass_kg
        c1, c2 = self.params["c1"], self.params["c2"]
        k, xi = self.params["k_smc"], self.params["xi_smc"]
        notes = []
        if self.params["switching"] == "sgn":
            slope = 0.0
            notes.append("sgn has no linearisation: its term k sgn(s) is left out (a "
                         "describing-function analysis would be needed for the chattering)")
        else:
            slope = 1.0 / self.params["boundary_layer"]
            if self.params["units"] == "mm":
                slope *= 1.0  # s and phi are both in design units: the slope is unit-free
        g = xi + k * slope
        if self.params["surface"] == "pd":
            Fn = (m / c2) * np.array([c1 + g * c2, g * c1])  # (m/c2)(c1 s + g (c1 + c2 s))
            Fd = np.array([1.0])
        else:
            # m (c1 s + c2 + g (s + c1 + c2/s)) over s
            Fn = m * np.array([c1 + g, c2 + g * c1, g * c2])
            Fd = np.array([1.0, 0.0])
        num, den = force_law_tf(Fn, Fd, plant)
        return num, den, notes

    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        ep = plant.params
        p = np.zeros(_NP)
        p[_C1], p[_C2] = self.params["c1"], self.params["c2"]
        p[_K], p[_XI] = self.params["k_smc"], self.params["xi_smc"]
        p[_L] = 1e-3 if self.params["units"] == "mm" else 1.0
        p[_M], p[_G], p[_KF] = ep.mass_kg, ep.gravity_m_per_s2, ep.force_constant
        p[_PHI] = self.params["boundary_layer"]
        p[_KIND] = SWITCH_CODES[self.params["switching"]]
        p[_PIDSURF] = 1.0 if self.params["surface"] == "pid" else 0.0
        p[_T] = period_s
        return p
