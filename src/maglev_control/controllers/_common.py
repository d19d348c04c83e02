"""Small compiled helpers shared by the controller laws (Eq. 12 is
:func:`maglev_control.plants._magnet.force_to_current`)."""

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
