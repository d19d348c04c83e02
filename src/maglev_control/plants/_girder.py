"""The two-point unit on a girder as a compiled plant plug of the one engine (its Python
half: :class:`maglev_control.guideway.TwoPointGirderPlant`).

The equations are :mod:`maglev_control.guideway.model`'s (that numpy model is this
plug's reference): state
``x = [z1, z2, zc, v1, v2, vc, q1..qJ, p1..pJ, i1, i2]`` (``N = 8 + 2J``), two
levitation points, each with its own controller whose current command ``i_ref`` drives
the chopper's proportional current loop ``di/dt = (k_I / L_e)(i_ref - i) + (i/delta)
d(delta)/dt``. A point whose gap reaches the rail (0) or its skids ends the run.

Lanes (one column per run)::

    S rows 0..N-1 the state, N..2N-1 its first stage (FSAL), 2N..3N-1 a stage's state,
           3N.. 4N.. 5N.. the stages k2, k3, k4
    Q row 0 live, rows 1..NPP the packed parameters (pack), then the two held commands

Any number of modes ``J`` runs through one compiled step (loops over the rows; the
mode count is data).
"""

from __future__ import annotations

from numba import njit

from ..engine import _layout as EL

# ---- the packed parameter vector (TwoPointGirderPlant.pack) --------------------------
CE, D0, KI, M1, M2, MC, K1, K2, C1, C2, F1, F2, ZETA, MN, NJ, IMAX, SKID, VEL, XMIN = range(19)
MODE0 = 19  # then per mode n: omega_n, phi_n(x1), phi_n(x2)
MODE_W = 3
VEL_MAGNET, VEL_GAP = 0.0, 1.0

_JIT = dict(cache=True, error_model="numpy", inline="always")


@njit(**_JIT)
def n_params(J):
    """Length of the packed parameter vector for ``J`` modes."""
    return MODE0 + MODE_W * J


def n_state(J: int) -> int:
    return 8 + 2 * J


def n_q(J: int) -> int:
    return 1 + n_params(J) + 2


def n_srows(J: int) -> int:
    return 6 * n_state(J)


@njit(**_JIT)
def _J(Q, r):
    return int(Q[1 + NJ, r])


@njit(**_JIT)
def _rhs(Q, S, r, src, dst):
    """``dx/dt`` of run ``r`` from the state in rows ``src ..`` into rows ``dst ..``
    (the held commands are Q's last two rows)."""
    J = _J(Q, r)
    N = 8 + 2 * J
    b = 1
    ce = Q[b + CE, r]
    z1 = S[src, r]
    z2 = S[src + 1, r]
    zc = S[src + 2, r]
    v1 = S[src + 3, r]
    v2 = S[src + 4, r]
    vc = S[src + 5, r]
    i1 = S[src + 6 + 2 * J, r]
    i2 = S[src + 7 + 2 * J, r]
    w1 = 0.0
    w2 = 0.0
    wd1 = 0.0
    wd2 = 0.0
    for n in range(J):
        m = b + MODE0 + MODE_W * n
        q = S[src + 6 + n, r]
        p = S[src + 6 + J + n, r]
        w1 += Q[m + 1, r] * q
        w2 += Q[m + 2, r] * q
        wd1 += Q[m + 1, r] * p
        wd2 += Q[m + 2, r] * p
    xmin = Q[b + XMIN, r]
    d1 = max(Q[b + D0, r] + z1 - w1, xmin)
    d2 = max(Q[b + D0, r] + z2 - w2, xmin)
    dF1 = ce * i1 * i1 / (d1 * d1) - Q[b + F1, r]
    dF2 = ce * i2 * i2 / (d2 * d2) - Q[b + F2, r]
    l1 = Q[b + K1, r] * (z1 - zc) + Q[b + C1, r] * (v1 - vc)
    l2 = Q[b + K2, r] * (z2 - zc) + Q[b + C2, r] * (v2 - vc)
    S[dst, r] = v1
    S[dst + 1, r] = v2
    S[dst + 2, r] = vc
    S[dst + 3, r] = (-dF1 - l1) / Q[b + M1, r]
    S[dst + 4, r] = (-dF2 - l2) / Q[b + M2, r]
    S[dst + 5, r] = (l1 + l2) / Q[b + MC, r]
    zeta = Q[b + ZETA, r]
    mn = Q[b + MN, r]
    for n in range(J):
        m = b + MODE0 + MODE_W * n
        om = Q[m, r]
        q = S[src + 6 + n, r]
        p = S[src + 6 + J + n, r]
        S[dst + 6 + n, r] = p
        S[dst + 6 + J + n, r] = (-2.0 * zeta * om * p - om * om * q
                                 + (Q[m + 1, r] * dF1 + Q[m + 2, r] * dF2) / mn)
    ki = Q[b + KI, r]
    u = 1 + n_params(J)
    S[dst + 6 + 2 * J, r] = ki / (2.0 * ce / d1) * (Q[u, r] - i1) + i1 / d1 * (v1 - wd1)
    S[dst + 7 + 2 * J, r] = ki / (2.0 * ce / d2) * (Q[u + 1, r] - i2) + i2 / d2 * (v2 - wd2)
    return N


@njit(**_JIT)
def _gaps(Q, S, r, row0, J):
    """The two gaps from the state at rows ``row0 ..`` of S."""
    b = 1
    w1 = 0.0
    w2 = 0.0
    for n in range(J):
        m = b + MODE0 + MODE_W * n
        q = S[row0 + 6 + n, r]
        w1 += Q[m + 1, r] * q
        w2 += Q[m + 2, r] * q
    return Q[b + D0, r] + S[row0, r] - w1, Q[b + D0, r] + S[row0 + 1, r] - w2


@njit(**_JIT)
def _events(Q, S, r):
    """How many points of run ``r`` are on the rail, on their skids, or not finite."""
    J = _J(Q, r)
    g1, g2 = _gaps(Q, S, r, 0, J)
    sk = Q[1 + SKID, r]
    n = 0
    for g in (g1, g2):
        if not (0.0 < g < sk):  # NaN counts
            n += 1
    return n


@njit(**_JIT)
def _step_run(dt, S, Q, r):
    """One classic RK4 step of run ``r`` (its first stage is in rows N..2N-1); the first
    stage of the new state afterwards. Returns the points that flagged an event."""
    if Q[EL.Q_LIVE, r] != 1.0:
        return 0
    J = _J(Q, r)
    N = 8 + 2 * J
    h2 = 0.5 * dt
    for a in range(N):
        S[2 * N + a, r] = S[a, r] + h2 * S[N + a, r]
    _rhs(Q, S, r, 2 * N, 3 * N)
    for a in range(N):
        S[2 * N + a, r] = S[a, r] + h2 * S[3 * N + a, r]
    _rhs(Q, S, r, 2 * N, 4 * N)
    for a in range(N):
        S[2 * N + a, r] = S[a, r] + dt * S[4 * N + a, r]
    _rhs(Q, S, r, 2 * N, 5 * N)
    h6 = dt / 6.0
    for a in range(N):
        S[a, r] = S[a, r] + h6 * (S[N + a, r] + 2.0 * S[3 * N + a, r] + 2.0 * S[4 * N + a, r]
                                  + S[5 * N + a, r])
    _rhs(Q, S, r, 0, N)
    return _events(Q, S, r)


# ---- the hooks (plants._base.HOOKS) ---------------------------------------------------
@njit(**_JIT)
def init(v, pp, x0, S, Q, P):
    R = pp.shape[0]
    for r in range(R):
        Q[EL.Q_LIVE, r] = 1.0
        npp = pp.shape[1]
        for k in range(npp):
            Q[1 + k, r] = pp[r, k]
        J = int(pp[r, NJ])
        N = 8 + 2 * J
        u = 1 + n_params(J)
        for a in range(N):
            S[a, r] = x0[r, a]
        Q[u, r] = min(max(x0[r, 6 + 2 * J], 0.0), pp[r, IMAX])  # held: the initial currents
        Q[u + 1, r] = min(max(x0[r, 7 + 2 * J], 0.0), pp[r, IMAX])
        _rhs(Q, S, r, 0, N)
    return False, False, 0


@njit(**_JIT)
def commands(v, cmd, S, Q, P):
    R = S.shape[1]
    for r in range(R):
        u = 1 + n_params(_J(Q, r))
        imax = Q[1 + IMAX, r]
        Q[u, r] = min(max(cmd[r], 0.0), imax)
        Q[u + 1, r] = min(max(cmd[R + r], 0.0), imax)


@njit(**_JIT)
def coeffs(v, pp, t, dt, Q):
    pass


@njit(**_JIT)
def sd_tau(v, pp, r, S, Q, P):
    return 0.0


@njit(**_JIT)
def sd_input(v, pp, r, k, xd, Q, S, P):
    pass


@njit(**_JIT)
def sd_lanes(v, pp, k, XD, Q, S, P):
    pass


@njit(**_JIT)
def unpin(v, S, Q, P, flag):
    for r in range(S.shape[1]):
        flag[r] = 0
    return 0


@njit(**_JIT)
def first_stage(v, S, Q, P, r):
    _rhs(Q, S, r, 0, 8 + 2 * _J(Q, r))


@njit(**_JIT)
def first_stage_lanes(v, S, Q, P):
    for r in range(S.shape[1]):
        _rhs(Q, S, r, 0, 8 + 2 * _J(Q, r))


@njit(**_JIT)
def step_one(v, plain, dt, S, Q, P):
    return _step_run(dt, S, Q, 0)


@njit(**_JIT)
def step_lanes(v, plain, dt, S, Q, P):
    n = 0
    for r in range(S.shape[1]):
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
def _gap_at(W, ws, b0, S, Q, r, j, s, dt, N, J):
    """Point ``j``'s gap at fraction ``s`` of the step, from the cubic Hermite
    interpolant of the state (start: ``W[ws]``; end: ``S``)."""
    b = 1
    z = _hermite(W[ws, b0 + j, r], W[ws, b0 + 2 * N + j, r], S[j, r], S[N + j, r], s, dt)
    w = 0.0
    for n in range(J):
        a = 6 + n
        q = _hermite(W[ws, b0 + a, r], W[ws, b0 + 2 * N + a, r], S[a, r], S[N + a, r], s, dt)
        w += Q[b + MODE0 + MODE_W * n + 1 + j, r] * q
    return Q[b + D0, r] + z - w


@njit(**_JIT)
def resolve(v, r, t, dt, W, ws, b0, S, Q, P):
    """A point left ``(0, skid)`` in the step from ``t``: the crossing is located on the
    cubic Hermite interpolant of the step (third order in ``dt``; bisection to 1e-12 of
    the step), every state is put there and the touching gap exactly at its limit."""
    J = _J(Q, r)
    N = 8 + 2 * J
    sk = Q[1 + SKID, r]
    best = 2.0
    hit = -1
    code = 0
    level = 0.0
    for j in range(2):
        g_end = _gaps(Q, S, r, 0, J)[j]
        if g_end <= 0.0:
            lv = 0.0
            c = EL.ST_RAIL
        elif g_end >= sk:
            lv = sk
            c = EL.ST_SKID
        else:
            continue
        lo = 0.0
        hi = 1.0
        sgn = 1.0 if _gap_at(W, ws, b0, S, Q, r, j, 0.0, dt, N, J) > lv else -1.0
        for _ in range(42):
            mid = 0.5 * (lo + hi)
            if sgn * (_gap_at(W, ws, b0, S, Q, r, j, mid, dt, N, J) - lv) > 0.0:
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
    w = 0.0
    for n in range(J):
        w += Q[1 + MODE0 + MODE_W * n + 1 + hit, r] * S[6 + n, r]
    S[hit, r] = level - Q[1 + D0, r] + w  # the touching gap exactly at its limit
    return code, t + best * dt, hit


@njit(**_JIT)
def outputs(v, j, XD, Q, Y, l0, P):
    """Point ``j``'s measured gap, rate (the magnet's velocity or the gap rate, as the
    plant's ``velocity`` says) and current from the states ``XD``."""
    for r in range(XD.shape[1]):
        J = _J(Q, r)
        w = 0.0
        wd = 0.0
        for n in range(J):
            ph = Q[1 + MODE0 + MODE_W * n + 1 + j, r]
            w += ph * XD[6 + n, r]
            wd += ph * XD[6 + J + n, r]
        Y[0, l0 + r] = Q[1 + D0, r] + XD[j, r] - w
        rate = XD[3 + j, r]
        if Q[1 + VEL, r] == VEL_GAP:
            rate -= wd
        Y[1, l0 + r] = rate
        Y[2, l0 + r] = XD[6 + 2 * J + j, r]
