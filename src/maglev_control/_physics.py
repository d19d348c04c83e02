"""Scalar physics shared by the compiled kernel and the plain-Python reference.

Every function here is a numba ``njit`` function; the reference engine calls the
same source through ``.py_func`` so both paths evaluate identical formulas.
"""

from __future__ import annotations

import math

from numba import njit

from . import _layout as L

_JIT = dict(cache=True, error_model="numpy", inline="always")


@njit(**_JIT)
def disturbance_force(p, t):
    """External force f_d(t) [N] (positive opens the gap)."""
    f = 0.0
    if p[L.D_AMP] != 0.0:
        f = p[L.D_AMP] * math.exp(-p[L.D_DECAY] * t) * math.sin(p[L.D_OMEGA] * t + p[L.D_PHASE])
    if p[L.D_STEP] != 0.0 and t >= p[L.D_STEP_T]:
        f += p[L.D_STEP]
    return f


@njit(**_JIT)
def actual_mass(p, t):
    """Levitated mass [kg] at time t, including a mass step."""
    m = p[L.M_ACT]
    if p[L.M_STEP] != 0.0 and t >= p[L.M_STEP_T]:
        m += p[L.M_STEP]
    return m


@njit(**_JIT)
def plant_deriv(model, p, t, x, v, i, icmd, xd, vd, pinned):
    """Right-hand side (dx/dt, dv/dt, di/dt) of the plant.

    ``icmd`` is the current command already clipped to [0, I_max]; ``xd, vd`` is
    X(t - tau) for the A2 term (ignored when A2_TAU == 0); ``pinned`` is 1.0 while
    the magnet rests on its skids (no motion), else 0.0.
    """
    xf = max(x, p[L.XMIN])
    r = i / xf
    force = p[L.KF] * r * r
    m = actual_mass(p, t)
    dx = v
    dv = p[L.G] + (disturbance_force(p, t) - force) / m
    if p[L.A2_TAU] > 0.0:
        ex = xd - p[L.A2_XREF] * (1.0 - p[L.A2_FORM])
        dx += p[L.A2_11] * ex + p[L.A2_12] * vd
        dv += p[L.A2_21] * ex + p[L.A2_22] * vd
    free = 1.0 - pinned
    dx *= free
    dv *= free
    if model == L.MODEL_CURRENT:
        di = 0.0
    elif model == L.MODEL_CURRENT_LAG:
        di = (icmd - i) / p[L.TLAG]
    else:
        u = p[L.RES] * icmd + p[L.KC] * (icmd - i)
        u = min(max(u, -p[L.UMAX]), p[L.UMAX])
        di = (xf / p[L.LC]) * (u - p[L.RES] * i) + v * free * i / xf
        if i <= 0.0 and di < 0.0:
            di = 0.0
    return dx, dv, di


@njit(**_JIT)
def net_accel_on_skids(p, t, x, i):
    """Acceleration the magnet would have at rest on its skids (> 0: pressed down)."""
    xf = max(x, p[L.XMIN])
    r = i / xf
    return p[L.G] + (disturbance_force(p, t) - p[L.KF] * r * r) / actual_mass(p, t)


@njit(**_JIT)
def hermite(y0, d0, y1, d1, h, th):
    """Cubic Hermite interpolant on [0, h] at fraction th in [0, 1]."""
    th2 = th * th
    th3 = th2 * th
    h00 = 2.0 * th3 - 3.0 * th2 + 1.0
    h10 = th3 - 2.0 * th2 + th
    h01 = -2.0 * th3 + 3.0 * th2
    h11 = th3 - th2
    return h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1


@njit(**_JIT)
def magnetic_force(p, x, i):
    """Magnetic force [N] at gap x and current i."""
    xf = max(x, p[L.XMIN])
    r = i / xf
    return p[L.KF] * r * r
