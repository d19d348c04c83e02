"""Compiled dispatch from a controller's ``kernel_id`` to its law.

The engine kernel calls :func:`controller_update` with an integer id, so one
cached kernel serves every built-in controller (a factory closing over the law
would let numba's on-disk cache, which keys on the function, load one
controller's code for another). A new built-in adds one branch here.
"""

from __future__ import annotations

from numba import njit

from .openloop import constant_kernel
from .pd import pd_kernel


@njit(cache=True)
def controller_update(cid, p, s, t, y_gap, y_vel, y_cur, ref, sig):
    """Run the law of controller ``cid``; mutates ``s`` and ``sig``, returns i_cmd [A]."""
    if cid == 0:
        return constant_kernel(p, s, t, y_gap, y_vel, y_cur, ref, sig)
    elif cid == 1:
        return pd_kernel(p, s, t, y_gap, y_vel, y_cur, ref, sig)
    return 0.0
