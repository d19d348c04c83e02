"""PD on the gap error with gravity feed-forward (the engine's baseline law).

Force demand and current (Eq. 12, with the *measured* gap ``y``)::

    e   = y - x_ref                     [m]   (positive: too far from the rail)
    F*  = m_hat g + kp e + kd de/dt     [N]
    i   = y sqrt(max(F*, 0) / k_F)      [A]

With an ideal current source, exact measurements and continuous control the
loop is exactly linear, ``m e'' + kd e' + kp e = 0`` (feedback linearisation by
Eq. 12), which the tests use as an analytic reference.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import check_nonnegative, check_positive
from ..plants import PlantModel
from ..plants._magnet import force_to_current
from ._base import Controller, force_law_tf
from ._registry import register_controller

__all__ = ["PDController"]


@njit(cache=True, error_model="numpy", inline="always")
def pd_kernel(p, s, sig, t, y, ref, cmd):
    """Rows of p: kp [N/m], kd [N s/m], feed-forward [N], k_F [N m^2/A^2]."""
    for r in range(cmd.shape[0]):
        force = p[2, r] + p[0, r] * (y[0, r] - ref[r]) + p[1, r] * y[1, r]
        sig[0, r] = force
        cmd[r] = force_to_current(force, y[0, r], p[3, r])


@register_controller
class PDController(Controller):
    """PD on the gap error plus gravity feed-forward, force -> current by Eq. 12.

    Parameters
    ----------
    kp_N_per_m : float
        Proportional gain [N/m], > 0. Default ``m omega_n^2`` with
        ``omega_n = 30 rad/s`` for the 100 kg magnet.
    kd_N_s_per_m : float
        Derivative gain on the measured gap velocity [N s/m], >= 0. Default
        ``2 zeta omega_n m`` with ``zeta = 0.9``.
    feedforward : bool
        Add the nominal weight ``m g`` to the force demand (default True).

    Examples
    --------
    >>> c = PDController(kp_N_per_m=9.0e4, kd_N_s_per_m=5.4e3)
    >>> st = c.init()
    >>> cmd, st, sig = c.update(st, 0.0, (0.0085, 0.0, 9.98), 0.0085)
    >>> round(cmd, 2)  # the equilibrium current
    9.98
    """

    name = "pd"
    description = "PD on gap error with gravity feed-forward; force to current by Eq. 12"
    signal_names = ("force_cmd_N",)
    param_units = {"kp_N_per_m": "N/m", "kd_N_s_per_m": "N s/m"}
    n_state = 0
    params_spec = {"kp_N_per_m": 9.0e4, "kd_N_s_per_m": 5.4e3, "feedforward": True}
    kernel = staticmethod(pd_kernel)
    packed_rows = (("kp_N_per_m", "N/m", "proportional gain"),
                   ("kd_N_s_per_m", "N s/m", "derivative gain on the measured gap velocity"),
                   ("feedforward_N", "N", "force feed-forward (nominal weight m g, or 0)"),
                   ("force_constant", "N m^2/A^2", "k_F of Eq. 12"))

    def _validate(self, params):
        return {
            "kp_N_per_m": check_positive("pd.kp_N_per_m", params["kp_N_per_m"], "N/m"),
            "kd_N_s_per_m": check_nonnegative("pd.kd_N_s_per_m", params["kd_N_s_per_m"], "N s/m"),
            "feedforward": bool(params["feedforward"]),
        }

    def linearise(self, plant, period_s=1e-4):
        num, den = force_law_tf([self.params["kd_N_s_per_m"], self.params["kp_N_per_m"]], [1.0],
                                plant)
        notes = [] if self.params["feedforward"] else [
            "without feed-forward the equilibrium needs F = kp e != 0: linearised at e = 0 "
            "anyway"]
        return num, den, notes

    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        ep = plant.params
        ff = ep.weight_N if self.params["feedforward"] else 0.0
        return np.array([self.params["kp_N_per_m"], self.params["kd_N_s_per_m"], ff,
                         ep.force_constant])
