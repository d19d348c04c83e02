"""Compiled dispatch from a controller's ``kernel_id`` to its law.

The engine kernel calls :func:`controller_update` with an integer id, so one
cached kernel serves every built-in controller (a factory closing over the law
would let numba's on-disk cache, which keys on the function, load one
controller's code for another). A new built-in adds one branch here.
"""

from __future__ import annotations

from numba import njit

from .arc import arc_kernel
from .lqr import lqr_kernel
from .openloop import constant_kernel
from .pd import pd_kernel
from .pid import pid_kernel
from .smc import smc_kernel


@njit(cache=True, inline="always")
def controller_update(cid, p, s, sig, t, y_gap, y_vel, y_cur, ref, cmd):
    """Run the law of controller ``cid`` for every run of a chunk.

    ``p`` (parameters), ``s`` (state) and ``sig`` (signals) are (quantity x runs)
    arrays; the measurements, the reference and the output ``cmd`` [A] have one entry
    per run. Each law loops over the runs itself so that LLVM can vectorise it."""
    if cid == 0:
        constant_kernel(p, s, sig, t, y_gap, y_vel, y_cur, ref, cmd)
    elif cid == 1:
        pd_kernel(p, s, sig, t, y_gap, y_vel, y_cur, ref, cmd)
    elif cid == 2:
        arc_kernel(p, s, sig, t, y_gap, y_vel, y_cur, ref, cmd)
    elif cid == 3:
        pid_kernel(p, s, sig, t, y_gap, y_vel, y_cur, ref, cmd)
    elif cid == 4:
        smc_kernel(p, s, sig, t, y_gap, y_vel, y_cur, ref, cmd)
    elif cid == 5:
        lqr_kernel(p, s, sig, t, y_gap, y_vel, y_cur, ref, cmd)
