"""A vehicle on girders as a compiled plant plug of the one engine (its Python half:
:class:`maglev_control.guideway.GirderPlant`).

The equations are :mod:`maglev_control.guideway.model`'s (that numpy model is this
plug's reference for a vehicle at rest on one span), extended to a vehicle moving at
speed ``V`` over ``K`` independent simply supported spans with a vertical track profile
``r(x)``. The vehicle is any linear carrier of ``D`` degrees of freedom whose first
``P`` are the magnets (V1: ``P = 1, D = 2``; V2: ``2, 3``; V3: ``4, 8``): its mass
(diagonal), stiffness and damping matrices are packed. State
(``N = 2 D + 2 K J + 2 P``)::

    [y (D), v (D), q (K J: span-major), p (K J), i (P), delta (P)]

Point ``j`` at ``x_j(t) = x_j0 + V t`` on span ``k = floor(x_j / L)`` (none when off the
``K`` spans: rigid ground) sees the girder ``w_j = sum_n phi_n q_kn`` and the profile
``r_j``; its gap obeys ``d(delta_j)/dt = v_j - dw_j/dt - V r'(x_j)`` with
``dw_j/dt = sum_n phi_n p_kn + V sum_n phi_n' q_kn``: the gaps are states, integrated
with the rest, so a delayed measurement reads the gap as it was (``delta_j = delta_0 +
y_j - w_j - r_j`` holds to the integration's accuracy; exactly, to rounding, at rest,
where it is a linear invariant of RK4). The mode shapes, their slopes and the profile
at the step's three stage times are coefficients (:func:`coeffs`), the profile a table
of values and slopes interpolated by cubic Hermite.

The girder's load from point ``j`` is ``MAG (dF_j + (1 - LOADREF) F_j*) + P_j``:
``LOADREF = 1`` — girder coordinates are increments about the loaded equilibrium (a
vehicle at rest: zero increments are an exact fixed point); ``0`` — absolute (unloaded
girder at zero: a moving vehicle). ``MAG = 0`` takes the magnets' force off the girder
and the magnets (the girder alone under the constant forces ``P_j``: Fryba's moving
force).

Lanes (one column per run)::

    S rows 0..N-1 the state, N..2N-1 its first stage (FSAL), 2N..3N-1 a stage's state,
           3N.. 4N.. 5N.. the stages k2, k3, k4 (the generic step's scratch: only rows
           0..2N-1 are read outside a step)
    Q row 0 live, rows 1..HEAD the packed head, then per coefficient block (the step's
           three stage times; a sub-step's three) and point j the span index,
           phi_1..J, phi'_1..J, r, r', x, then the P commands

Any number of modes, spans, points and degrees of freedom runs through one compiled
generic step (loops over the rows). The two-point unit at rest on one span of two modes
(flag ``FAST``, set by the Python half) runs a second one on scalars: the same
arithmetic in the same order, so the same bits, at a third of the cost; a batch runs
that step vectorised across its runs (:func:`step_lanes`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import jit, njit

from ..engine import _layout as EL
from ..engine._noalias import LANES

# ---- the packed parameter head (GirderPlant.pack): scalars, then omega_n (J), 1/mass
# (D), K (D x D, row-major), C (D x D), F* (P), x_j0 (P), P_j (P); then the profile
# table: r at x0 + k h (IRR_N values), then r' there (IRR_N values)
(CE, D0, KI, ZETA, MN, NJ, IMAX, SKID, VEL, XMIN, NK, SPAN, SPEED, LOADREF, MAG, IRR_N,
 IRR_X0, IRR_H, FLEX, IMN, KI2CE, ND, NP, ACC, UNIT2, FAST) = range(26)
# IMN = 1 / M_n, KI2CE = k_I / (2 C_e); UNIT2 = 1: the two-point unit's layout (two
# magnets each linked to the common mass only), whose right-hand side is unrolled;
# FAST: the two-point unit at rest on one span of two modes, stepped on scalars
# (FAST_FLEX: on the girder, FAST_RIGID: a rigid guideway; 0: the generic step)
HEAD0 = 26
FAST_FLEX, FAST_RIGID = 1.0, 2.0
VEL_MAGNET, VEL_GAP = 0.0, 1.0

_JIT = dict(cache=True, error_model="numpy", inline="always")
# the large internals are compiled once and called, not inlined into every hook of every
# kernel phase: inlined, the right-hand side's copies made the engine's cold compile
# 6.5 instead of about 2 minutes
_CALL = dict(cache=True, error_model="numpy", _nrt=False)  # no refcounting per call
# Their integer arguments are passed as int64 (``np.int64(0)``, not ``0``; a bool as
# ``np.bool_``): numba compiles a called function once more for every literal value a
# call site passes (the right-hand side had 14 versions, 30 s of the cold compile). The
# run index stays a literal 0 where a single run's hook passes it: two versions. Measured
# (bench_guideway, the single run on the generic step, two processes each): 48.1-49.7 ms
# per simulated second with every literal, 49.9-51.0 with none, 44.0-44.3 as here


@njit(**_JIT)
def head_len(J, D, P):
    """Length of the packed head (before the profile table)."""
    return HEAD0 + J + D + 2 * D * D + 3 * P


@njit(**_JIT)
def offsets(J, D, P):
    """Head offsets of omega, 1/mass, K, C, F*, x0, P_j."""
    om = HEAD0
    im = om + J
    km = im + D
    cm = km + D * D
    fs = cm + D * D
    return om, im, km, cm, fs, fs + P, fs + 2 * P


@njit(**_JIT)
def stage_width(J):
    """Rows of one point's coefficients: span, phi_1..J, phi'_1..J, r, r', x."""
    return 4 + 2 * J


N_BLOCKS = 6  # coefficient blocks: the step's three stage times, a sub-step's three


def n_state(J: int, K: int, D: int, P: int) -> int:
    return 2 * D + 2 * K * J + 2 * P


def n_q(J: int, D: int, P: int) -> int:
    return 1 + head_len(J, D, P) + N_BLOCKS * P * stage_width(J) + P


def n_srows(J: int, K: int, D: int, P: int) -> int:
    return 6 * n_state(J, K, D, P)


@njit(**_JIT)
def _dims(Q, r):
    J = int(Q[1 + NJ, r])
    K = int(Q[1 + NK, r])
    D = int(Q[1 + ND, r])
    P = int(Q[1 + NP, r])
    return J, K, D, P, 2 * D + 2 * K * J + 2 * P


@njit(**_JIT)
def _stage_row(J, D, P, s, j):
    """First Q row of stage ``s``'s coefficients of point ``j``."""
    return 1 + head_len(J, D, P) + (P * s + j) * stage_width(J)


@njit(**_JIT)
def _u_row(J, D, P):
    return 1 + head_len(J, D, P) + N_BLOCKS * P * stage_width(J)


@njit(**_JIT)
def _point(Q, S, r, src, dst, c, J, KJ, g0, V, load, vj):
    """Point coupling: the girder under the point gets ``load`` [N / M_n] on the span of
    coefficient rows ``c``; returns the point's gap rate (``g0``: the girder's first
    state row)."""
    k = int(Q[c, r])
    wd = 0.0
    if k >= 0:
        q0 = src + g0 + k * J
        p0 = src + g0 + KJ + k * J
        d0 = dst + g0 + KJ + k * J
        for n in range(J):
            ph = Q[c + 1 + n, r]
            wd += ph * S[p0 + n, r] + V * Q[c + 1 + J + n, r] * S[q0 + n, r]
            S[d0 + n, r] += ph * load
    return vj - wd - V * Q[c + 2 + 2 * J, r]


@njit(**_JIT)
def _rhs_unit2(Q, S, r, src, dst, s, J, KJ):
    """The right-hand side of the two-point unit (``UNIT2``), unrolled: the generic
    loops of :func:`_rhs` cost it 2.2x per step (a step measured 902 against 410 ns). The
    same equations; the links read from the packed matrices (``K[0, 1] = K[1, 0] = 0``,
    which the Python half checks before it sets the flag)."""
    b = 1
    om0, im0, km0, cm0, fs0, _, px0 = offsets(J, 3, 2)
    ce = Q[b + CE, r]
    V = Q[b + SPEED, r]
    mag = Q[b + MAG, r]
    xmin = Q[b + XMIN, r]
    i0 = 6 + 2 * KJ
    i1 = S[src + i0, r]
    i2 = S[src + i0 + 1, r]
    d1 = max(S[src + i0 + 2, r], xmin)
    d2 = max(S[src + i0 + 3, r], xmin)
    r1 = i1 * (1.0 / d1)
    r2 = i2 * (1.0 / d2)
    dF1 = mag * (ce * r1 * r1 - Q[b + fs0, r])
    dF2 = mag * (ce * r2 * r2 - Q[b + fs0 + 1, r])
    z1 = S[src, r]
    z2 = S[src + 1, r]
    zc = S[src + 2, r]
    v1 = S[src + 3, r]
    v2 = S[src + 4, r]
    vc = S[src + 5, r]
    k = b + km0
    c = b + cm0
    S[dst, r] = v1
    S[dst + 1, r] = v2
    S[dst + 2, r] = vc
    S[dst + 3, r] = -(Q[k, r] * z1 + Q[k + 2, r] * zc + Q[c, r] * v1 + Q[c + 2, r] * vc
                      + dF1) * Q[b + im0, r]
    S[dst + 4, r] = -(Q[k + 4, r] * z2 + Q[k + 5, r] * zc + Q[c + 4, r] * v2
                      + Q[c + 5, r] * vc + dF2) * Q[b + im0 + 1, r]
    S[dst + 5, r] = -(Q[k + 6, r] * z1 + Q[k + 7, r] * z2 + Q[k + 8, r] * zc
                      + Q[c + 6, r] * v1 + Q[c + 7, r] * v2 + Q[c + 8, r] * vc) \
        * Q[b + im0 + 2, r]
    z2w = 2.0 * Q[b + ZETA, r]
    for n in range(J):
        om = Q[b + om0 + n, r]
        cp = z2w * om
        om2 = om * om
        for m in range(n, KJ, J):
            p = S[src + 6 + KJ + m, r]
            S[dst + 6 + m, r] = p
            S[dst + 6 + KJ + m, r] = -cp * p - om2 * S[src + 6 + m, r]
    unl = (1.0 - Q[b + LOADREF, r]) * mag
    imn = Q[b + IMN, r]
    c1 = _stage_row(J, 3, 2, s, 0)
    rate1 = _point(Q, S, r, src, dst, c1, J, KJ, 6, V,
                   (dF1 + unl * Q[b + fs0, r] + Q[b + px0, r]) * imn, v1)
    rate2 = _point(Q, S, r, src, dst, c1 + stage_width(J), J, KJ, 6, V,
                   (dF2 + unl * Q[b + fs0 + 1, r] + Q[b + px0 + 1, r]) * imn, v2)
    kc = Q[b + KI2CE, r]
    u = _u_row(J, 3, 2)
    S[dst + i0, r] = kc * d1 * (Q[u, r] - i1) + i1 * (1.0 / d1) * rate1
    S[dst + i0 + 1, r] = kc * d2 * (Q[u + 1, r] - i2) + i2 * (1.0 / d2) * rate2
    S[dst + i0 + 2, r] = rate1
    S[dst + i0 + 3, r] = rate2
    return 10 + 2 * KJ


@njit(**_CALL)
def _rhs(Q, S, r, src, dst, s):
    """``dx/dt`` of run ``r`` from the state in rows ``src ..`` into rows ``dst ..``, with
    coefficient block ``s`` (0: t, 1: t + dt/2, 2: t + dt; 3-5: a sub-step's)."""
    b = 1
    J, K, D, P, N = _dims(Q, r)
    KJ = K * J
    if Q[b + UNIT2, r] == 1.0:
        return _rhs_unit2(Q, S, r, src, dst, s, J, KJ)
    om0, im0, km0, cm0, fs0, _, px0 = offsets(J, D, P)
    ce = Q[b + CE, r]
    V = Q[b + SPEED, r]
    mag = Q[b + MAG, r]
    xmin = Q[b + XMIN, r]
    g0 = 2 * D
    i0 = g0 + 2 * KJ
    d0 = i0 + P
    for j in range(P):  # the force increments, parked in the gap-rate rows
        rr = S[src + i0 + j, r] * (1.0 / max(S[src + d0 + j, r], xmin))
        S[dst + d0 + j, r] = mag * (ce * rr * rr - Q[b + fs0 + j, r])
    for a in range(D):
        S[dst + a, r] = S[src + D + a, r]
    for a in range(D):
        acc = 0.0
        ka = b + km0 + a * D
        ca = b + cm0 + a * D
        for c in range(D):
            acc += Q[ka + c, r] * S[src + c, r] + Q[ca + c, r] * S[src + D + c, r]
        if a < P:
            acc += S[dst + d0 + a, r]
        S[dst + D + a, r] = -acc * Q[b + im0 + a, r]
    z2w = 2.0 * Q[b + ZETA, r]
    for n in range(J):
        om = Q[b + om0 + n, r]
        cp = z2w * om
        om2 = om * om
        for m in range(n, KJ, J):
            p = S[src + g0 + KJ + m, r]
            S[dst + g0 + m, r] = p
            S[dst + g0 + KJ + m, r] = -cp * p - om2 * S[src + g0 + m, r]
    unl = (1.0 - Q[b + LOADREF, r]) * mag
    imn = Q[b + IMN, r]
    kc = Q[b + KI2CE, r]  # k_I / (2 C_e): k_I / L_e = kc delta
    u = _u_row(J, D, P)
    for j in range(P):
        dF = S[dst + d0 + j, r]
        c = _stage_row(J, D, P, s, j)
        rate = _point(Q, S, r, src, dst, c, J, KJ, g0, V,
                      (dF + unl * Q[b + fs0 + j, r] + Q[b + px0 + j, r]) * imn,
                      S[src + D + j, r])
        i = S[src + i0 + j, r]
        dl = max(S[src + d0 + j, r], xmin)
        S[dst + i0 + j, r] = kc * dl * (Q[u + j, r] - i) + i * (1.0 / dl) * rate
        S[dst + d0 + j, r] = rate
    return N


@njit(**_CALL)
def _events(Q, S, r):
    """How many points of run ``r`` are on the rail, on their skids, or not finite."""
    J, K, D, P, N = _dims(Q, r)
    sk = Q[1 + SKID, r]
    n = 0
    if Q[1 + MAG, r] == 0.0:  # the girder alone: the magnets' gaps play no part
        for a in range(N):
            if not math.isfinite(S[a, r]):
                return 1
        return 0
    for j in range(P):
        g = S[N - P + j, r]
        if not (0.0 < g < sk):  # NaN counts
            n += 1
    return n


@njit(**_CALL)
def _rk4(Q, S, r, N, h, b0, b1, b2, fresh):
    """One classic RK4 step of ``h`` of run ``r`` with coefficient blocks ``b0`` (start),
    ``b1`` (midpoint), ``b2`` (end); ``fresh``: compute the first stage (else rows
    N..2N-1 hold it)."""
    if fresh:
        _rhs(Q, S, r, np.int64(0), N, b0)
    h2 = 0.5 * h
    for a in range(N):
        S[2 * N + a, r] = S[a, r] + h2 * S[N + a, r]
    _rhs(Q, S, r, 2 * N, 3 * N, b1)
    for a in range(N):
        S[2 * N + a, r] = S[a, r] + h2 * S[3 * N + a, r]
    _rhs(Q, S, r, 2 * N, 4 * N, b1)
    for a in range(N):
        S[2 * N + a, r] = S[a, r] + h * S[4 * N + a, r]
    _rhs(Q, S, r, 2 * N, 5 * N, b2)
    h6 = h / 6.0
    for a in range(N):
        S[a, r] = S[a, r] + h6 * (S[N + a, r] + 2.0 * S[3 * N + a, r] + 2.0 * S[4 * N + a, r]
                                  + S[5 * N + a, r])


@njit(**_CALL)
def _crossing(Q, r, J, D, P, j):
    """The step fraction at which point ``j`` crosses a span end in this step (a
    support: the gap rate has a kink there), or 2.0 when it does not."""
    c0 = _stage_row(J, D, P, 0, j)
    c2 = _stage_row(J, D, P, 2, j)
    if Q[c0, r] == Q[c2, r]:
        return 2.0
    x0 = Q[c0 + 3 + 2 * J, r]
    x2 = Q[c2 + 3 + 2 * J, r]
    L = Q[1 + SPAN, r]
    xb = math.floor(x2 / L) * L  # the support passed (V > 0)
    if x2 == x0:
        return 2.0
    return min(max((xb - x0) / (x2 - x0), 0.0), 1.0)


@njit(**_JIT)
def _span_shapes(Q, r, c, J, K, L, on_girder, x, x_span):
    """Write a point's span index (from its position ``x_span``; -1 off the spans or on
    a rigid guideway), its mode shapes and their slopes at ``x`` into coefficient rows
    ``c ..``."""
    k = int(math.floor(x_span / L))
    on = on_girder and 0 <= k < K and x_span > 0.0
    Q[c, r] = float(k) if on else -1.0
    xi = x - k * L
    for n in range(J):
        a = (n + 1) * math.pi / L
        Q[c + 1 + n, r] = math.sin(a * xi) if on else 0.0
        Q[c + 1 + J + n, r] = a * math.cos(a * xi) if on else 0.0


@njit(**_CALL)
def _sub_block(Q, r, J, D, P, blk, s, smid):
    """Fill coefficient block ``blk`` at step fraction ``s`` for a sub-step whose
    midpoint is ``smid`` (the span each point is on inside the sub-step): the mode
    shapes from the position, the profile by the quadratic through the step's three
    stage values."""
    L = Q[1 + SPAN, r]
    K = int(Q[1 + NK, r])
    flex = Q[1 + FLEX, r] == 1.0
    for j in range(P):
        c0 = _stage_row(J, D, P, 0, j)
        c1 = _stage_row(J, D, P, 1, j)
        c2 = _stage_row(J, D, P, 2, j)
        c = _stage_row(J, D, P, blk, j)
        x0 = Q[c0 + 3 + 2 * J, r]
        x2 = Q[c2 + 3 + 2 * J, r]
        x = x0 + s * (x2 - x0)
        _span_shapes(Q, r, c, J, K, L, flex, x, x0 + smid * (x2 - x0))
        # Lagrange through s = 0, 1/2, 1
        l0 = 2.0 * (s - 0.5) * (s - 1.0)
        l1 = -4.0 * s * (s - 1.0)
        l2 = 2.0 * s * (s - 0.5)
        for e in (1 + 2 * J, 2 + 2 * J):
            Q[c + e, r] = l0 * Q[c0 + e, r] + l1 * Q[c1 + e, r] + l2 * Q[c2 + e, r]
        Q[c + 3 + 2 * J, r] = x


@njit(**_CALL)
def _step_run(dt, S, Q, r):
    """One classic RK4 step of run ``r`` (its first stage is in rows N..2N-1); the first
    stage of the new state afterwards. A step in which a point passes a span's support
    (where the gap rate has a kink: the girder's slope changes) is split there into
    RK4 sub-steps, so the joint costs no order. Returns the points that flagged an
    event."""
    if Q[EL.Q_LIVE, r] != 1.0:
        return 0
    J, K, D, P, N = _dims(Q, r)
    first = 2.0
    if Q[1 + SPEED, r] != 0.0:
        for j in range(P):
            first = min(first, _crossing(Q, r, J, D, P, j))
    if first > 1.0:
        _rk4(Q, S, r, N, dt, np.int64(0), np.int64(1), np.int64(2), np.bool_(False))
    else:
        a = 0.0
        while a < 1.0:  # sub-steps between the crossings, in their order
            b = 1.0
            for j in range(P):
                sj = _crossing(Q, r, J, D, P, j)
                if a < sj < b:
                    b = sj
            m = 0.5 * (a + b)
            _sub_block(Q, r, J, D, P, np.int64(3), a, m)
            _sub_block(Q, r, J, D, P, np.int64(4), m, m)
            _sub_block(Q, r, J, D, P, np.int64(5), b, m)
            _rk4(Q, S, r, N, (b - a) * dt, np.int64(3), np.int64(4), np.int64(5), np.bool_(True))
            a = b
    _rhs(Q, S, r, np.int64(0), N, np.int64(2))
    return _events(Q, S, r)


# ---- the two-point unit at rest on one span of two modes: the fast step ----------------
# (FAST, set by the Python half: the configuration of the stability studies.) Its
# coefficients are constant, so the whole RK4 step runs on scalars: the 14 states and
# their first stage in registers, the constants read once per step. The same arithmetic
# in the same order as :func:`_rk4` with :func:`_rhs_unit2`, so the same bits (tested);
# measured 402 -> 118 ns a step of the plant alone.


@njit(**_JIT)
def _fast_consts(Q, r):
    """The constants of the fast step of run ``r`` (J = 2, D = 3, P = 2; each point's
    coefficient rows c + 1 .. c + 4 are phi_1, phi_2, phi'_1, phi'_2, c + 6 is r')."""
    b = 1
    om0, im0, km0, cm0, fs0, _, px0 = offsets(2, 3, 2)
    k = b + km0
    c = b + cm0
    c1 = _stage_row(2, 3, 2, 0, 0)
    c2 = c1 + stage_width(2)
    mag = Q[b + MAG, r]
    om1 = Q[b + om0, r]
    om2 = Q[b + om0 + 1, r]
    z2w = 2.0 * Q[b + ZETA, r]
    u = _u_row(2, 3, 2)
    return (Q[b + CE, r], Q[b + SPEED, r], mag, Q[b + XMIN, r], Q[b + fs0, r],
            Q[b + fs0 + 1, r], Q[k, r], Q[k + 2, r], Q[k + 4, r], Q[k + 5, r], Q[k + 6, r],
            Q[k + 7, r], Q[k + 8, r], Q[c, r], Q[c + 2, r], Q[c + 4, r], Q[c + 5, r],
            Q[c + 6, r], Q[c + 7, r], Q[c + 8, r], Q[b + im0, r], Q[b + im0 + 1, r],
            Q[b + im0 + 2, r], z2w * om1, om1 * om1, z2w * om2, om2 * om2,
            (1.0 - Q[b + LOADREF, r]) * mag, Q[b + IMN, r], Q[b + KI2CE, r],
            Q[b + px0, r], Q[b + px0 + 1, r], Q[u, r], Q[u + 1, r],
            Q[c1 + 1, r], Q[c1 + 2, r], Q[c1 + 3, r], Q[c1 + 4, r], Q[c1 + 6, r],
            Q[c2 + 1, r], Q[c2 + 2, r], Q[c2 + 3, r], Q[c2 + 4, r], Q[c2 + 6, r],
            Q[b + SKID, r])


@njit(**_JIT)
def _fast_point(ph1, ph2, sl1, sl2, rs, load, vj, V, q1, q2, p1, p2, f8, f9):
    """:func:`_point` on scalars: the point's gap rate, and the modes' rates ``f8``,
    ``f9`` with its ``load`` added (the same operations in the same order)."""
    wd = 0.0
    wd += ph1 * p1 + V * sl1 * q1
    f8 += ph1 * load
    wd += ph2 * p2 + V * sl2 * q2
    f9 += ph2 * load
    return vj - wd - V * rs, f8, f9


@njit(**_JIT)
def _rows14(S, r, a0):
    """Rows ``a0 .. a0 + 13`` of run ``r`` as a tuple (the fast step's state, or its
    first stage)."""
    return (S[a0, r], S[a0 + 1, r], S[a0 + 2, r], S[a0 + 3, r], S[a0 + 4, r], S[a0 + 5, r],
            S[a0 + 6, r], S[a0 + 7, r], S[a0 + 8, r], S[a0 + 9, r], S[a0 + 10, r],
            S[a0 + 11, r], S[a0 + 12, r], S[a0 + 13, r])


@njit(**_JIT)
def _fast_rhs(flex, c, x):
    """:func:`_rhs_unit2` for J = 2, K = 1 on scalars (``flex``: both points on the
    span, else none)."""
    (ce, V, mag, xmin, fs1, fs2, k0, k2, k4, k5, k6, k7, k8, c0, c2, c4, c5, c6, c7, c8,
     im1, im2, im3, cp1, w1, cp2, w2, unl, imn, kc, px1, px2, u1, u2,
     a10, a11, s10, s11, rs1, a20, a21, s20, s21, rs2, _) = c
    z1, z2, zc, v1, v2, vc, q1, q2, p1, p2, i1, i2, g1, g2 = x
    d1 = max(g1, xmin)
    d2 = max(g2, xmin)
    r1 = i1 * (1.0 / d1)
    r2 = i2 * (1.0 / d2)
    dF1 = mag * (ce * r1 * r1 - fs1)
    dF2 = mag * (ce * r2 * r2 - fs2)
    f3 = -(k0 * z1 + k2 * zc + c0 * v1 + c2 * vc + dF1) * im1
    f4 = -(k4 * z2 + k5 * zc + c4 * v2 + c5 * vc + dF2) * im2
    f5 = -(k6 * z1 + k7 * z2 + k8 * zc + c6 * v1 + c7 * v2 + c8 * vc) * im3
    f8 = -cp1 * p1 - w1 * q1
    f9 = -cp2 * p2 - w2 * q2
    if flex:
        rate1, f8, f9 = _fast_point(a10, a11, s10, s11, rs1, (dF1 + unl * fs1 + px1) * imn,
                                    v1, V, q1, q2, p1, p2, f8, f9)
        rate2, f8, f9 = _fast_point(a20, a21, s20, s21, rs2, (dF2 + unl * fs2 + px2) * imn,
                                    v2, V, q1, q2, p1, p2, f8, f9)
    else:
        rate1 = v1 - 0.0 - V * rs1
        rate2 = v2 - 0.0 - V * rs2
    f10 = kc * d1 * (u1 - i1) + i1 * (1.0 / d1) * rate1
    f11 = kc * d2 * (u2 - i2) + i2 * (1.0 / d2) * rate2
    return (v1, v2, vc, f3, f4, f5, p1, p2, f8, f9, f10, f11, rate1, rate2)


@njit(**_JIT)
def _axpy(x, h, k):
    return (x[0] + h * k[0], x[1] + h * k[1], x[2] + h * k[2], x[3] + h * k[3],
            x[4] + h * k[4], x[5] + h * k[5], x[6] + h * k[6], x[7] + h * k[7],
            x[8] + h * k[8], x[9] + h * k[9], x[10] + h * k[10], x[11] + h * k[11],
            x[12] + h * k[12], x[13] + h * k[13])


@njit(**_JIT)
def _comb(x, h6, a, b, c, d):
    return (x[0] + h6 * (a[0] + 2.0 * b[0] + 2.0 * c[0] + d[0]),
            x[1] + h6 * (a[1] + 2.0 * b[1] + 2.0 * c[1] + d[1]),
            x[2] + h6 * (a[2] + 2.0 * b[2] + 2.0 * c[2] + d[2]),
            x[3] + h6 * (a[3] + 2.0 * b[3] + 2.0 * c[3] + d[3]),
            x[4] + h6 * (a[4] + 2.0 * b[4] + 2.0 * c[4] + d[4]),
            x[5] + h6 * (a[5] + 2.0 * b[5] + 2.0 * c[5] + d[5]),
            x[6] + h6 * (a[6] + 2.0 * b[6] + 2.0 * c[6] + d[6]),
            x[7] + h6 * (a[7] + 2.0 * b[7] + 2.0 * c[7] + d[7]),
            x[8] + h6 * (a[8] + 2.0 * b[8] + 2.0 * c[8] + d[8]),
            x[9] + h6 * (a[9] + 2.0 * b[9] + 2.0 * c[9] + d[9]),
            x[10] + h6 * (a[10] + 2.0 * b[10] + 2.0 * c[10] + d[10]),
            x[11] + h6 * (a[11] + 2.0 * b[11] + 2.0 * c[11] + d[11]),
            x[12] + h6 * (a[12] + 2.0 * b[12] + 2.0 * c[12] + d[12]),
            x[13] + h6 * (a[13] + 2.0 * b[13] + 2.0 * c[13] + d[13]))


@njit(**_JIT)
def _fast_rk4(flex, dt, c, x, k1):
    """One RK4 step and the first stage at its end (``(x_new, rhs(x_new))``)."""
    h2 = 0.5 * dt
    k2 = _fast_rhs(flex, c, _axpy(x, h2, k1))
    k3 = _fast_rhs(flex, c, _axpy(x, h2, k2))
    k4 = _fast_rhs(flex, c, _axpy(x, dt, k3))
    xn = _comb(x, dt / 6.0, k1, k2, k3, k4)
    return xn, _fast_rhs(flex, c, xn)


@njit(**_JIT)
def _fast_events(sk, g1, g2):
    """The points off ``(0, sk)`` (NaN counts), as :func:`_events`."""
    return (0 if 0.0 < g1 < sk else 1) + (0 if 0.0 < g2 < sk else 1)


@njit(**_JIT)
def _fast_one(flex, dt, S, Q, r):
    """The fast step of run ``r`` in place; returns the points that flagged an event."""
    c = _fast_consts(Q, r)
    xn, e = _fast_rk4(flex, dt, c, _rows14(S, r, 0), _rows14(S, r, 14))
    for a in range(14):
        S[a, r] = xn[a]
        S[14 + a, r] = e[a]
    return _fast_events(c[44], xn[12], xn[13])


@njit(**_CALL)
def _fast_flex(dt, S, Q, r):
    return _fast_one(True, dt, S, Q, r)


@njit(**_CALL)
def _fast_rigid(dt, S, Q, r):
    return _fast_one(False, dt, S, Q, r)


@njit(**_JIT)
def _step_any(dt, S, Q, r):
    """One step of run ``r`` by the fast step where its flag allows, else the generic
    one; returns the points that flagged an event."""
    if Q[EL.Q_LIVE, r] != 1.0:
        return 0
    f = Q[1 + FAST, r]
    if f == FAST_FLEX:
        return _fast_flex(dt, S, Q, r)
    if f == FAST_RIGID:
        return _fast_rigid(dt, S, Q, r)
    return _step_run(dt, S, Q, r)


# ---- the fast step across a batch's runs ----------------------------------------------
# The same scalar functions in a loop over runs, the runs' 28 rows passed as views to a
# function whose pointer arguments are noalias (engine._noalias.LANES): LLVM vectorises
# the loop across runs (4 runs to a vector with AVX2), and each run's arithmetic is
# still the scalar step's, so its bits are (tested against runs alone). Sound: the 28
# rows are distinct rows of one chunk's S and Q is only read; the loops count no
# references (a test checks their IR). Without noalias LLVM wanted 1638 run-time overlap
# checks (28 written rows against each other and 45 rows of constants), over its limit
# of 128; with the limit raised it entered the vector loop only from about 70 runs.
# Measured on the step alone, 125 runs: 126 -> 32 ns a step and run (all of a chunk's
# runs fast), 48 where some runs are masked out (ended, or on another step); the scalar
# loop over the same views, without noalias: 106.


@njit(**_JIT)
def _rows28(S):
    """The fast step's lane rows as views: the 14 states, then their first stage."""
    return (S[0], S[1], S[2], S[3], S[4], S[5], S[6], S[7], S[8], S[9], S[10], S[11],
            S[12], S[13], S[14], S[15], S[16], S[17], S[18], S[19], S[20], S[21], S[22],
            S[23], S[24], S[25], S[26], S[27])


@njit(**_JIT)
def _at(V, r):
    """Run ``r``'s values in the 14 row views ``V``."""
    return (V[0][r], V[1][r], V[2][r], V[3][r], V[4][r], V[5][r], V[6][r], V[7][r],
            V[8][r], V[9][r], V[10][r], V[11][r], V[12][r], V[13][r])


@njit(**_JIT)
def _put(V, r, m, y):
    """Store ``y`` into run ``r`` of the 14 row views ``V`` where ``m``; elsewhere the
    rows keep what they hold (a select, not a branch: the loop stays vectorised; the
    indices are constants: a tuple indexed at run time is a switch)."""
    V[0][r] = y[0] if m else V[0][r]
    V[1][r] = y[1] if m else V[1][r]
    V[2][r] = y[2] if m else V[2][r]
    V[3][r] = y[3] if m else V[3][r]
    V[4][r] = y[4] if m else V[4][r]
    V[5][r] = y[5] if m else V[5][r]
    V[6][r] = y[6] if m else V[6][r]
    V[7][r] = y[7] if m else V[7][r]
    V[8][r] = y[8] if m else V[8][r]
    V[9][r] = y[9] if m else V[9][r]
    V[10][r] = y[10] if m else V[10][r]
    V[11][r] = y[11] if m else V[11][r]
    V[12][r] = y[12] if m else V[12][r]
    V[13][r] = y[13] if m else V[13][r]


@njit(**_JIT)
def _step_rows(flex, masked, want, dt, X, Q):
    """The fast step of every run of the chunk (``masked``: only the live runs whose
    flag is ``want``); returns the points that flagged an event."""
    xs = X[:14]
    es = X[14:]
    live = Q[EL.Q_LIVE]
    fast = Q[1 + FAST]
    n = 0
    for r in range(X[0].shape[0]):
        m = (live[r] == 1.0) & (fast[r] == want) if masked else True
        c = _fast_consts(Q, r)
        xn, e = _fast_rk4(flex, dt, c, _at(xs, r), _at(es, r))
        _put(xs, r, m, xn)
        _put(es, r, m, e)
        n += _fast_events(c[44], xn[12], xn[13]) if m else 0
    return n


# one compiled entry point per (model, mask) pair, its flags constants of the inlined
# body (numba caches functions on disk, not closures a factory would make)
@jit(**LANES)
def _lanes_flex(dt, X, Q):
    return _step_rows(True, False, FAST_FLEX, dt, X, Q)


@jit(**LANES)
def _lanes_rigid(dt, X, Q):
    return _step_rows(False, False, FAST_RIGID, dt, X, Q)


@jit(**LANES)
def _lanes_flex_masked(dt, X, Q):
    return _step_rows(True, True, FAST_FLEX, dt, X, Q)


@jit(**LANES)
def _lanes_rigid_masked(dt, X, Q):
    return _step_rows(False, True, FAST_RIGID, dt, X, Q)


@njit(**_JIT)
def _first_rows(flex, masked, want, X, Q):
    """The first stage of every run whose flag is ``want`` (all: not ``masked``)."""
    xs = X[:14]
    es = X[14:]
    fast = Q[1 + FAST]
    for r in range(X[0].shape[0]):
        e = _fast_rhs(flex, _fast_consts(Q, r), _at(xs, r))
        _put(es, r, fast[r] == want if masked else True, e)


@jit(**LANES)
def _first_flex(X, Q):
    _first_rows(True, False, FAST_FLEX, X, Q)


@jit(**LANES)
def _first_rigid(X, Q):
    _first_rows(False, False, FAST_RIGID, X, Q)


@jit(**LANES)
def _first_flex_masked(X, Q):
    _first_rows(True, True, FAST_FLEX, X, Q)


@jit(**LANES)
def _first_rigid_masked(X, Q):
    _first_rows(False, True, FAST_RIGID, X, Q)


@njit(**_JIT)
def _census(Q, live_only):
    """How many runs take the fast step on the girder, on rigid ground, and the generic
    step (``live_only``: count only the live runs)."""
    nf = 0
    nr = 0
    ng = 0
    for r in range(Q.shape[1]):
        if live_only and Q[EL.Q_LIVE, r] != 1.0:
            continue
        f = Q[1 + FAST, r]
        if f == FAST_FLEX:
            nf += 1
        elif f == FAST_RIGID:
            nr += 1
        else:
            ng += 1
    return nf, nr, ng


@njit(**_CALL)
def _profile(pp, r, x):
    """The track profile and its slope at ``x`` (cubic Hermite on the table)."""
    n = int(pp[r, IRR_N])
    if n < 2:
        return 0.0, 0.0
    t0 = head_len(int(pp[r, NJ]), int(pp[r, ND]), int(pp[r, NP]))
    h = pp[r, IRR_H]
    uu = (x - pp[r, IRR_X0]) / h
    if uu < 0.0:  # before the table: its first value, level
        return pp[r, t0], 0.0
    if uu > n - 1:  # past it: its last value, level
        return pp[r, t0 + n - 1], 0.0
    i = min(int(math.floor(uu)), n - 2)
    s = uu - i
    y0 = pp[r, t0 + i]
    y1 = pp[r, t0 + i + 1]
    m0 = pp[r, t0 + n + i] * h
    m1 = pp[r, t0 + n + i + 1] * h
    s2 = s * s
    s3 = s2 * s
    val = ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * y1
           + (s3 - s2) * m1)
    der = ((6 * s2 - 6 * s) * y0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * y1
           + (3 * s2 - 2 * s) * m1) / h
    return val, der


@njit(**_CALL)
def _set_stage(pp, r, Q, s, t):
    """Stage ``s``'s coefficients of run ``r`` at time ``t``: each point's span, mode
    shapes and slopes there, the profile and its slope."""
    J = int(pp[r, NJ])
    K = int(pp[r, NK])
    D = int(pp[r, ND])
    P = int(pp[r, NP])
    x0 = offsets(J, D, P)[5]
    L = pp[r, SPAN]
    V = pp[r, SPEED]
    for j in range(P):
        c = _stage_row(J, D, P, s, j)
        x = pp[r, x0 + j] + V * t
        _span_shapes(Q, r, c, J, K, L, pp[r, FLEX] == 1.0, x, x)
        val, der = _profile(pp, r, x)
        Q[c + 1 + 2 * J, r] = val
        Q[c + 2 + 2 * J, r] = der
        Q[c + 3 + 2 * J, r] = x


@njit(**_JIT)
def _moving(pp, r):
    return pp[r, SPEED] != 0.0 or pp[r, IRR_N] > 0.0


# ---- the hooks (plants._base.HOOKS) ---------------------------------------------------
@njit(**_JIT)
def init(v, pp, x0, S, Q, P):
    R = pp.shape[0]
    any_tv = False
    for r in range(R):
        Q[EL.Q_LIVE, r] = 1.0
        J = int(pp[r, NJ])
        K = int(pp[r, NK])
        D = int(pp[r, ND])
        NP_ = int(pp[r, NP])
        for k in range(head_len(J, D, NP_)):
            Q[1 + k, r] = pp[r, k]
        for s in range(3):
            _set_stage(pp, r, Q, s, 0.0)
        if _moving(pp, r):
            any_tv = True
        N = 2 * D + 2 * K * J + 2 * NP_
        u = _u_row(J, D, NP_)
        for a in range(N):
            S[a, r] = x0[r, a]
        for j in range(NP_):  # held: the start currents
            Q[u + j, r] = min(max(x0[r, N - 2 * NP_ + j], 0.0), pp[r, IMAX])
        _rhs(Q, S, np.int64(r), np.int64(0), N, np.int64(0))
    return any_tv, False, 0


@njit(**_JIT)
def commands(v, cmd, S, Q, P):
    R = S.shape[1]
    for r in range(R):
        J, K, D, NP_, N = _dims(Q, r)
        u = _u_row(J, D, NP_)
        imax = Q[1 + IMAX, r]
        for j in range(NP_):
            Q[u + j, r] = min(max(cmd[j * R + r], 0.0), imax)


@njit(**_JIT)
def coeffs(v, pp, t, dt, Q):
    """The step's stage coefficients of the moving runs: its start is the last step's
    end (block 2, also what that step's closing first stage used), so it is copied;
    the midpoint and the end are computed."""
    for r in range(Q.shape[1]):
        if _moving(pp, r):
            J = int(pp[r, NJ])
            D = int(pp[r, ND])
            NP_ = int(pp[r, NP])
            c0 = _stage_row(J, D, NP_, 0, 0)
            c2 = _stage_row(J, D, NP_, 2, 0)
            for a in range(NP_ * stage_width(J)):  # every point's rows
                Q[c0 + a, r] = Q[c2 + a, r]
            _set_stage(pp, r, Q, np.int64(1), t + 0.5 * dt)
            _set_stage(pp, r, Q, np.int64(2), t + dt)


@njit(**_JIT)
def sd_tau(v, pp, r, S, Q, P):
    return 0.0


@njit(**_JIT)
def sd_input(v, pp, r, k, xd, Q, S, P):
    pass


@njit(**_JIT)
def sd_fixed(v, pp, r):
    return 0.0


@njit(**_JIT)
def sd_lanes(v, pp, X0, XH, X1, Q, S, P):
    pass


@njit(**_JIT)
def sd_block(v, pp, H, s0, M, jumped, h8, B, S, Q, P):
    return False


@njit(**_JIT)
def sd_take(v, B, k, Q, P):
    pass


@njit(**_JIT)
def unpin(v, S, Q, P, flag):
    for r in range(S.shape[1]):
        flag[r] = 0
    return 0


@njit(**_CALL)
def _first_any(S, Q, r):
    """The first stage of run ``r`` into rows N..2N-1 (by the fast step's right-hand
    side where its flag allows: the same bits)."""
    f = Q[1 + FAST, r]
    if f == 0.0:
        _rhs(Q, S, r, np.int64(0), _dims(Q, r)[4], np.int64(0))
        return
    e = _fast_rhs(f == FAST_FLEX, _fast_consts(Q, r), _rows14(S, r, 0))
    for a in range(14):
        S[14 + a, r] = e[a]


@njit(**_JIT)
def first_stage(v, S, Q, P, r):
    _first_any(S, Q, r)


@njit(**_JIT)
def first_stage_lanes(v, S, Q, P):
    """The first stage of every run: the fast step's runs vectorised across runs (every
    run, live or not, as :func:`_first_any` does for one), the others one by one."""
    R = S.shape[1]
    nf, nr, ng = _census(Q, False)
    if R == 0:
        return
    if nf == R:
        _first_flex(_rows28(S), Q)
    elif nr == R:
        _first_rigid(_rows28(S), Q)
    else:
        if nf > 0:
            _first_flex_masked(_rows28(S), Q)
        if nr > 0:
            _first_rigid_masked(_rows28(S), Q)
        if ng > 0:
            for r in range(R):
                f = Q[1 + FAST, r]
                if f != FAST_FLEX and f != FAST_RIGID:  # (what _census counts as generic)
                    _first_any(S, Q, r)


@njit(**_JIT)
def step_one(v, plain, dt, S, Q, P):
    return _step_any(dt, S, Q, 0)


@njit(**_JIT)
def step_lanes(v, plain, dt, S, Q, P):
    """Every live run of the chunk (its rows are columns: lane-major): the fast step's
    runs vectorised across runs (unmasked where every run of the chunk is live and on
    the same one), the generic step's one by one."""
    R = S.shape[1]
    nf, nr, ng = _census(Q, True)
    n = 0
    if R == 0:
        return n
    if nf == R:
        n += _lanes_flex(dt, _rows28(S), Q)
    elif nr == R:
        n += _lanes_rigid(dt, _rows28(S), Q)
    else:
        if nf > 0:
            n += _lanes_flex_masked(dt, _rows28(S), Q)
        if nr > 0:
            n += _lanes_rigid_masked(dt, _rows28(S), Q)
        if ng > 0:
            for r in range(R):
                f = Q[1 + FAST, r]
                if Q[EL.Q_LIVE, r] == 1.0 and f != FAST_FLEX and f != FAST_RIGID:
                    n += _step_run(dt, S, Q, r)
    return n


@njit(**_JIT)
def flags(v, dt, W, ws, b0, S, Q, P, flag):
    for r in range(S.shape[1]):
        flag[r] = _events(Q, S, r) if Q[EL.Q_LIVE, r] == 1.0 else 0


@njit(**_JIT)
def _hermite(y0, d0, y1, d1, s, dt):
    """The cubic through values ``y0``, ``y1`` and slopes ``d0``, ``d1`` (per second)
    over a step ``dt``, at the fraction ``s``."""
    s2 = s * s
    s3 = s2 * s
    return ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * dt * d0
            + (-2 * s3 + 3 * s2) * y1 + (s3 - s2) * dt * d1)


@njit(**_JIT)
def resolve(v, r, t, dt, W, ws, b0, S, Q, P):
    """A point left ``(0, skid)`` in the step from ``t``: the crossing is located on the
    cubic Hermite interpolant of its gap over the step (third order in ``dt``; bisection
    to 2e-13 of the step), every state is put there and the touching gap at its limit."""
    N = _dims(Q, r)[4]
    NP_ = int(Q[1 + NP, r])
    g0 = N - NP_
    sk = Q[1 + SKID, r]
    best = 2.0
    hit = -1
    code = 0
    level = 0.0
    for j in range(NP_):
        a = g0 + j
        g_end = S[a, r]
        if g_end <= 0.0:
            lv = 0.0
            c = EL.ST_RAIL
        elif g_end >= sk:
            lv = sk
            c = EL.ST_SKID
        else:
            continue
        y0 = W[ws, b0 + a, r]
        m0 = W[ws, b0 + 2 * N + a, r]
        m1 = S[N + a, r]
        sgn = 1.0 if y0 > lv else -1.0
        lo = 0.0
        hi = 1.0
        for _ in range(42):
            mid = 0.5 * (lo + hi)
            if sgn * (_hermite(y0, m0, g_end, m1, mid, dt) - lv) > 0.0:
                lo = mid
            else:
                hi = mid
        if hi < best:
            best = hi
            hit = j
            code = c
            level = lv
    if hit < 0:
        return 0, t, 0
    for a in range(N):
        S[a, r] = _hermite(W[ws, b0 + a, r], W[ws, b0 + 2 * N + a, r], S[a, r], S[N + a, r],
                           best, dt)
    S[g0 + hit, r] = level
    return code, t + best * dt, hit


@njit(**_CALL)
def _acceleration(Q, XD, r, j):
    """The magnet ``j``'s absolute acceleration at the (delayed) state ``XD``: its row
    of the carrier's equations (an accelerometer on the magnet)."""
    b = 1
    J, K, D, NP_, N = _dims(Q, r)
    om0, im0, km0, cm0, fs0, _, _ = offsets(J, D, NP_)
    rr = XD[N - 2 * NP_ + j, r] * (1.0 / max(XD[N - NP_ + j, r], Q[b + XMIN, r]))
    acc = Q[b + MAG, r] * (Q[b + CE, r] * rr * rr - Q[b + fs0 + j, r])
    for c in range(D):
        acc += Q[b + km0 + j * D + c, r] * XD[c, r] + Q[b + cm0 + j * D + c, r] * XD[D + c, r]
    return -acc * Q[b + im0 + j, r]


@njit(**_JIT)
def outputs(v, j, XD, Q, Y, l0, P):
    """Point ``j``'s measured gap (its state), rate (the magnet's velocity, or the gap
    rate: a vehicle at rest on one span, which the Python half enforces; or with
    ``ACC`` the magnet's acceleration) and current."""
    for r in range(XD.shape[1]):
        J, K, D, NP_, N = _dims(Q, r)
        KJ = K * J
        Y[0, l0 + r] = XD[N - NP_ + j, r]
        Y[2, l0 + r] = XD[N - 2 * NP_ + j, r]
        if Q[1 + ACC, r] == 1.0:
            Y[1, l0 + r] = _acceleration(Q, XD, r, j)
            continue
        rate = XD[D + j, r]
        if Q[1 + VEL, r] == VEL_GAP:
            c = _stage_row(J, D, NP_, 0, j)
            k = int(Q[c, r])
            if k >= 0:
                for n in range(J):
                    rate -= Q[c + 1 + n, r] * XD[2 * D + KJ + k * J + n, r]
        Y[1, l0 + r] = rate
