"""The industrial current law of EMS levitation units (Li et al. 2015, Eq. 13).

The current command is linear in the gap error and a velocity, about the equilibrium
current at the target gap::

    i_ref = i_0(x_ref) + k_p (y - x_ref) + k_d y'      [A]
    i_0(x) = x sqrt(m g / k_F)                         (the plant's equilibrium current)

``y`` is the measured gap and ``y'`` the plant's rate channel: the gap rate for the
single magnet; for the two-point unit on a girder (:mod:`maglev_control.guideway`) the
magnet's absolute velocity or the gap rate, as the plant's ``velocity`` option says.
With the chopper as a proportional current loop of gain ``k_I`` (the plant's), this
is the law whose self-excitation on a flexible girder issue 13 studies.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..errors import check_finite
from ..plants import PlantModel
from ._base import Controller
from ._registry import register_controller

__all__ = ["CurrentPD"]


@njit(cache=True, error_model="numpy", inline="always")
def current_pd_kernel(p, s, sig, t, y, ref, cmd):
    """Rows of p: k_p [A/m], k_d [A s/m], sqrt(m g / k_F) [A/m]."""
    for r in range(cmd.shape[0]):
        cmd[r] = ref[r] * p[2, r] + p[0, r] * (y[0, r] - ref[r]) + p[1, r] * y[1, r]


@register_controller
class CurrentPD(Controller):
    """The current law ``i = i_0 + k_p (y - x_ref) + k_d y'`` (no force conversion).

    Parameters
    ----------
    k_p_A_per_m : float
        Gap gain [A/m], finite (default 5500: Li et al. 2015).
    k_d_A_s_per_m : float
        Velocity gain [A s/m], finite (default 50; positive damps with the plant's
        down-positive rate).

    Examples
    --------
    >>> c = CurrentPD()
    >>> round(c.update(c.init(), 0.0, (0.0085, 0.0, 0.0), 0.0085)[0], 4)  # i_0 at 8.5 mm
    9.9786
    """

    name = "current-pd"
    description = "current law i0 + kp e + kd v (EMS industrial law; chopper gain in the plant)"
    params_spec = {"k_p_A_per_m": 5500.0, "k_d_A_s_per_m": 50.0}
    param_units = {"k_p_A_per_m": "A/m", "k_d_A_s_per_m": "A s/m"}
    kernel = staticmethod(current_pd_kernel)
    packed_rows = (("k_p_A_per_m", "A/m", "gap gain"), ("k_d_A_s_per_m", "A s/m", "velocity gain"),
                   ("i0_per_gap_A_per_m", "A/m", "sqrt(m g / k_F): i_0 = x_ref * this"))

    def _validate(self, params):
        return {"k_p_A_per_m": check_finite("current-pd.k_p_A_per_m", params["k_p_A_per_m"]),
                "k_d_A_s_per_m": check_finite("current-pd.k_d_A_s_per_m",
                                              params["k_d_A_s_per_m"])}

    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        ep = plant.params
        return np.array([self.params["k_p_A_per_m"], self.params["k_d_A_s_per_m"],
                         math.sqrt(ep.mass_kg * ep.gravity_m_per_s2 / ep.force_constant)])
