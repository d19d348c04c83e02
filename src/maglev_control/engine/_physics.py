"""Scalar physics shared by the compiled kernel and the plain-Python reference.

Every function here is a numba ``njit`` function; the reference engine calls the
same source through ``.py_func`` so both paths evaluate identical formulas.

The right-hand side is split for speed: the time-dependent part (disturbance
force, mass step) enters through two stage coefficients computed by
:func:`stage_coeffs`,

* ``ge = g + f_d(t) / m(t)``  [m/s^2], and
* ``km = k_F / m(t)``         [m^3/(A^2 s^2)],

so that :func:`rhs` needs one division and no transcendental function, and the
compiled kernel can vectorise it across runs.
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
def stage_coeffs(p, t):
    """``(ge, km)`` at time t: ``g + f_d(t)/m(t)`` and ``k_F/m(t)``."""
    m = p[L.M_ACT]
    if p[L.M_STEP] != 0.0 and t >= p[L.M_STEP_T]:
        m += p[L.M_STEP]
    return p[L.G] + disturbance_force(p, t) / m, p[L.KF] / m


@njit(**_JIT)
def is_time_varying(p):
    """True when f_d or the mass change with time (stage coefficients not constant)."""
    return p[L.D_AMP] != 0.0 or p[L.D_STEP] != 0.0 or p[L.M_STEP] != 0.0


@njit(**_JIT)
def rhs(model, ge, km, xmin, inv_t, res, kc, umax, inv_lc,
        x, v, i, icmd, a2x, a2v, free, live):
    """Right-hand side ``(dx/dt, dv/dt, di/dt)``.

    ``icmd`` is the clipped current command [A]; ``a2x, a2v`` the rows of
    ``A2 (X(t - tau) - X_d)`` (0 when off); ``free`` is 0 while the magnet rests on
    its skids, else 1; ``live`` is 0 once a run has ended (freezes the state).
    """
    xf = max(x, xmin)
    ix = 1.0 / xf
    r = i * ix
    # free and live are 0 or 1, so grouping them changes no bit; as one factor the
    # compiler computes it once for all four stages of a step
    fl = free * live
    dx = (v + a2x) * fl
    dv = (ge - km * r * r + a2v) * fl
    if model == L.MODEL_CURRENT:
        di = 0.0
    elif model == L.MODEL_CURRENT_LAG:
        di = (icmd - i) * inv_t * live
    else:
        u = res * icmd + kc * (icmd - i)
        u = min(max(u, -umax), umax)
        di = (xf * inv_lc * (u - res * i) + v * free * r) * live
        if i <= 0.0:
            di = max(di, 0.0)
    return dx, dv, di


@njit(**_JIT)
def rk4(model, dt, ge1, km1, ge2, km2, xmin, inv_t, res, kc, umax, inv_lc,
        x, v, i, k1x, k1v, k1i, icmd, axh, avh, ax1, av1, free, live):
    """One classical RK4 step of :func:`rhs` from ``(x, v, i)`` with first stage ``k1``.

    ``ge1, km1, axh, avh`` act at the half step, ``ge2, km2, ax1, av1`` at its end.
    Returns the new state and the right-hand side there (the next step's first stage
    when nothing switches). The ideal current source has di/dt = 0: its current stays
    as it is and every stage sees it exactly.
    """
    h2 = 0.5 * dt
    s6 = dt / 6.0
    ideal = model == L.MODEL_CURRENT
    k2x, k2v, k2i = rhs(model, ge1, km1, xmin, inv_t, res, kc, umax, inv_lc,
                        x + h2 * k1x, v + h2 * k1v, i if ideal else i + h2 * k1i, icmd,
                        axh, avh, free, live)
    k3x, k3v, k3i = rhs(model, ge1, km1, xmin, inv_t, res, kc, umax, inv_lc,
                        x + h2 * k2x, v + h2 * k2v, i if ideal else i + h2 * k2i, icmd,
                        axh, avh, free, live)
    k4x, k4v, k4i = rhs(model, ge2, km2, xmin, inv_t, res, kc, umax, inv_lc,
                        x + dt * k3x, v + dt * k3v, i if ideal else i + dt * k3i, icmd,
                        ax1, av1, free, live)
    xn = x + s6 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
    vn = v + s6 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    inn = i if ideal else i + s6 * (k1i + 2.0 * k2i + 2.0 * k3i + k4i)
    e1x, e1v, e1i = rhs(model, ge2, km2, xmin, inv_t, res, kc, umax, inv_lc,
                        xn, vn, inn, icmd, ax1, av1, free, live)
    return xn, vn, inn, e1x, e1v, e1i


@njit(**_JIT)
def skid_accel(ge, km, xmin, x, i):
    """Acceleration the magnet would have at rest on its skids (> 0: pressed down)."""
    r = i / max(x, xmin)
    return ge - km * r * r


@njit(**_JIT)
def a2_terms(p, xd, vd):
    """Rows of ``A2 (X(t - tau) - X_d)`` (deviation form) or ``A2 X(t - tau)`` (absolute)."""
    ex = xd - p[L.A2_XREF] * (1.0 - p[L.A2_FORM])
    return p[L.A2_11] * ex + p[L.A2_12] * vd, p[L.A2_21] * ex + p[L.A2_22] * vd


@njit(**_JIT)
def force_to_current(force, gap, kf):
    """Eq. 12, the one implementation: the current [A] that makes the force ``force``
    [N] at the gap ``gap`` [m], ``gap sqrt(F / k_F)``; no current for a negative demand
    (an attracting magnet cannot push) or a non-positive gap."""
    return max(gap, 0.0) * math.sqrt(max(force, 0.0) / kf)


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


def plant_rhs_py(model: int, p, t: float, x: float, v: float, i: float, icmd: float,
                 xd: float, vd: float, pinned: float) -> tuple[float, float, float]:
    """Convenience: the full right-hand side from a packed parameter vector (Python)."""
    ge, km = stage_coeffs.py_func(p, t)
    a2x, a2v = (a2_terms.py_func(p, xd, vd) if p[L.A2_TAU] > 0.0 else (0.0, 0.0))
    return rhs.py_func(model, ge, km, p[L.XMIN], 1.0 / p[L.TLAG], p[L.RES], p[L.KC], p[L.UMAX],
                       1.0 / p[L.LC], x, v, i, icmd, a2x, a2v, 1.0 - pinned, 1.0)
