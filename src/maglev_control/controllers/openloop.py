"""Open-loop constant current: no feedback (tests, free fall, lift-off studies)."""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import check_nonnegative
from ..plants import PlantModel
from ._base import Controller
from ._registry import register_controller

__all__ = ["ConstantCurrent"]


@njit(cache=True, inline="always")
def constant_kernel(p, s, sig, t, y, ref, cmd):
    """Row 0 of p: the current [A]."""
    for r in range(cmd.shape[0]):
        cmd[r] = p[0, r]


@register_controller
class ConstantCurrent(Controller):
    """Commands a constant coil current.

    Parameters
    ----------
    current_A : float
        The commanded current [A], >= 0 (the plant clips it to its current limit).

    Examples
    --------
    >>> c = ConstantCurrent(current_A=5.0)
    >>> c.update(c.init(), 0.0, (0.01, 0.0, 0.0), 0.0085)[0]
    5.0
    """

    name = "constant"
    description = "open loop: constant current command"
    params_spec = {"current_A": 0.0}
    param_units = {"current_A": "A"}
    kernel = staticmethod(constant_kernel)
    packed_rows = (("current_A", "A", "the commanded current"),)

    def _validate(self, params):
        return {"current_A": check_nonnegative("constant.current_A", params["current_A"], "A")}

    def linearise(self, plant, period_s=1e-4):
        return np.zeros(1), np.ones(1), ["open loop: no feedback"]

    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        return np.array([self.params["current_A"]])
