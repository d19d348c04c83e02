"""Small compiled helpers shared by the controller laws."""

from __future__ import annotations

import math

from numba import njit

SWITCH_SGN = 0
SWITCH_SAT = 1
SWITCH_TANH = 2
SWITCH_CODES = {"sgn": SWITCH_SGN, "sat": SWITCH_SAT, "tanh": SWITCH_TANH}


@njit(cache=True, inline="always")
def switch_fn(kind, s, phi):
    """sgn(s), sat(s/phi) or tanh(s/phi)."""
    if kind == SWITCH_SGN:
        if s > 0.0:
            return 1.0
        if s < 0.0:
            return -1.0
        return 0.0
    if kind == SWITCH_SAT:
        z = s / phi
        return min(max(z, -1.0), 1.0)
    return math.tanh(s / phi)


@njit(cache=True, inline="always")
def force_to_current(force, gap, kf):
    """Eq. 12 with the measured gap; no current for a negative demand or gap."""
    return max(gap, 0.0) * math.sqrt(max(force, 0.0) / kf)
