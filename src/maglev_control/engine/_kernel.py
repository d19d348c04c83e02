"""The compiled sampled-data simulation kernel (numba, nopython, cached).

One function, :func:`run_chunk`, advances R runs in lockstep: they share the
time grid (dt, controller period, actuation delay, duration) and the plant input
model, and differ in everything else (plant parameters, initial state, target,
controller parameters, delays, noise). :func:`run_parallel` splits a batch into
chunks and runs them on all cores. A single simulation is a chunk of one.

Per controller tick ``j`` (time ``t_j = j T``):

1. measurement: state at ``t_j - age_j`` from the history ring (exact at step
   multiples, cubic Hermite in between), plus counter-based Gaussian noise and
   quantisation;
2. the controller law (compiled dispatch on ``cid``) -> current command, queued;
3. ``T/dt`` RK4 steps; the command queued ``k_act`` steps earlier takes effect
   when its time comes (zero-order hold, actuation delay).

History: for every step node ``n`` the ring stores the state just before any
jump at that node (``xm``), just after (``xp``), and the right-hand sides with the
old (``dm``) and new (``dp``) command, so interpolation on ``[t_n, t_n+1]`` uses
``xp[n], dp[n], xm[n+1], dm[n+1]`` and stays fourth order across command switches.
The end-of-step right-hand side doubles as the next step's first stage (FSAL)
when nothing switched. When the runs of a chunk share one row of ages and have no
A2 term, only the nodes a measurement will read reach the ring (marked a few
ticks ahead); every step works on a pair of nodes that stays in the L1 cache.

Events end a run: the gap reaching the rail (``rail_contact``) or, once lifted,
the skids (``skid_contact``), located inside the step by bisection on the Hermite
interpolant; a non-finite state (``diverged``) restores the last finite one. The
state never runs past a limit and no NaN reaches the outputs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from . import _layout as L
from ._physics import a2_terms, hermite, is_time_varying, rhs, rk4, skid_accel, stage_coeffs
from ._rng import normal

_OPTS = dict(cache=True, error_model="numpy", nogil=True)


def controller_update(cid, p, s, sig, t, y, ref, cmd):  # pragma: no cover - replaced
    """Placeholder: :func:`._dispatch.sealed_kernel` sets the generated dispatch before
    the kernel's first compilation."""
    raise RuntimeError("the compiled kernel is used through engine._dispatch.sealed_kernel()")

_STAGE = 32  # records staged per block before they are copied out (see run_chunk)

# history ring slots (second index of the ring array)
_XM, _XP, _DM, _DP = 0, 3, 6, 9


@njit(cache=True, inline="always")
def _weights(qf, M, dt, jumped):
    """Where step position ``qf`` lies in the ring, and its Hermite weights.

    Returns ``(kind, s0, s1, w00, w10, w01, w11, b0)``: kind 0 = before the start
    (initial state), 1 = exactly node ``s0``, 2 = inside ``[s0, s1]``; ``b0`` is where
    the left node's after-jump values live (``_XP`` if something jumped there, else
    they equal the before-jump ones at ``_XM`` and were not stored twice).
    """
    if qf <= 0.0:
        return 0, 0, 0, 0.0, 0.0, 0.0, 0.0, _XM
    nr = math.floor(qf + 0.5)
    if abs(qf - nr) <= 1e-7:
        return 1, int(nr) % M, 0, 0.0, 0.0, 0.0, 0.0, _XM
    n = int(math.floor(qf))
    th = qf - n
    th2 = th * th
    th3 = th2 * th
    s0 = n % M
    s1 = s0 + 1
    if s1 == M:
        s1 = 0
    # the same basis as physics.hermite, derivative weights scaled by the step
    return (2, s0, s1, 2.0 * th3 - 3.0 * th2 + 1.0, (th3 - 2.0 * th2 + th) * dt,
            -2.0 * th3 + 3.0 * th2, (th3 - th2) * dt, _XP if jumped[s0] else _XM)


@njit(cache=True, inline="always")
def _interp(H, r, x0T, c, w):
    """Component ``c`` of run ``r``'s state at the position described by ``w``."""
    kind = w[0]
    if kind == 0:
        return x0T[c, r]
    if kind == 1:
        return H[w[1], _XM + c, r]
    s0 = w[1]
    s1 = w[2]
    b0 = w[7]
    return (w[3] * H[s0, b0 + c, r] + w[4] * H[s0, b0 + 6 + c, r] + w[5] * H[s1, _XM + c, r]
            + w[6] * H[s1, _DM + c, r])


@njit(cache=True, inline="always")
def _interp_lanes(H, x0T, c, w, out):
    """Component ``c`` of every run at one shared position ``w`` (vectorisable)."""
    kind = w[0]
    R = out.shape[0]
    if kind == 0:
        for r in range(R):
            out[r] = x0T[c, r]
    elif kind == 1:
        s0 = w[1]
        for r in range(R):
            out[r] = H[s0, _XM + c, r]
    else:
        s0 = w[1]
        s1 = w[2]
        b0 = w[7]
        for r in range(R):
            out[r] = (w[3] * H[s0, b0 + c, r] + w[4] * H[s0, b0 + 6 + c, r]
                      + w[5] * H[s1, _XM + c, r] + w[6] * H[s1, _DM + c, r])


@njit(cache=True, inline="always")
def _delayed_xv(H, M, r, qf, x0T, dt, jumped):
    w = _weights(qf, M, dt, jumped)
    return _interp(H, r, x0T, 0, w), _interp(H, r, x0T, 1, w)


@njit(cache=True, error_model="numpy", nogil=True)
def _store(H, slot, base, S):
    """History node ``slot``: the values (rows 0-2 of ``S``) at ``base``, the first
    stage (rows 3-5) at ``base + 6``. Not inlined: inlined, its loop is not vectorised."""
    Hs = H[slot]
    for q in range(3):
        src = S[q]
        dst = Hs[base + q]
        dsrc = S[3 + q]
        ddst = Hs[base + 6 + q]
        for r in range(src.shape[0]):
            dst[r] = src[r]
            ddst[r] = dsrc[r]


@njit(cache=True, error_model="numpy", inline="always")
def _copy_node(H, slot, B, ws, base, derivs):
    """Copy history node ``ws`` of ``B`` (values at ``base``, and with ``derivs`` the
    first stage at ``base + 6``) into node ``slot`` of ``H``. Inlined: it runs once per
    tick, and a call (reference counts of its arrays) cost a single run more."""
    for q in range(3):
        src = B[ws, base + q]
        dst = H[slot, base + q]
        for r in range(src.shape[0]):
            dst[r] = src[r]
    if derivs:
        for q in range(3):
            src = B[ws, base + 6 + q]
            dst = H[slot, base + 6 + q]
            for r in range(src.shape[0]):
                dst[r] = src[r]


@njit(cache=True, inline="always")
def _mark(need, M, qf):
    """Mark the ring nodes that :func:`_weights` will read for step position ``qf``:
    1 = the values at the node, 2 = values and first stages, after-jump ones included."""
    if qf <= 0.0:
        return
    nr = math.floor(qf + 0.5)
    if abs(qf - nr) <= 1e-7:
        s = int(nr) % M
        need[s] = max(need[s], 1)
        return
    n = int(math.floor(qf))
    need[n % M] = 2
    need[(n + 1) % M] = 2


@njit(cache=True)
def _cross(y0, d0, y1, d1, dt, level):
    """Fraction of the step at which the Hermite interpolant crosses ``level``."""
    lo, hi = 0.0, 1.0
    f_lo = y0 - level
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        f_mid = hermite(y0, d0, y1, d1, dt, mid) - level
        if (f_mid > 0.0) == (f_lo > 0.0):
            lo, f_lo = mid, f_mid
        else:
            hi = mid
    return hi


# rows of the per-run "lane" matrix read by the vectorised step
_U, _FREE, _LIVE, _GE1, _KM1, _GE2, _KM2, _XMIN, _INVT, _RES, _KC, _UMAX, _INVLC, \
    _AXH, _AVH, _AX1, _AV1, _RAIL, _SKID, _GE0, _KM0, _AX0, _AV0, _LIFT = range(24)
_NLANE = 24


@njit(cache=True, error_model="numpy", inline="always")
def _step(model, dt, r, x, v, cur, f1x, f1v, f1i, P):
    """One RK4 step of run ``r``, in place.

    ``f1*`` hold the first stage: the last step's end derivative (FSAL), or a
    fresh one from :func:`_first_stage` after the command switched.
    """
    xn, vn, inn, e1x, e1v, e1i = rk4(
        model, dt, P[_GE1, r], P[_KM1, r], P[_GE2, r], P[_KM2, r], P[_XMIN, r], P[_INVT, r],
        P[_RES, r], P[_KC, r], P[_UMAX, r], P[_INVLC, r], x[r], v[r], cur[r],
        f1x[r], f1v[r], f1i[r], P[_U, r], P[_AXH, r], P[_AVH, r], P[_AX1, r], P[_AV1, r],
        P[_FREE, r], P[_LIVE, r])
    x[r] = xn
    v[r] = vn
    cur[r] = inn
    f1x[r] = e1x
    f1v[r] = e1v
    f1i[r] = e1i


@njit(cache=True, error_model="numpy", inline="always")
def _first_stage(model, r, x, v, cur, f1x, f1v, f1i, P):
    """Right-hand side of run ``r`` at the step start, into ``f1*``."""
    f1x[r], f1v[r], f1i[r] = rhs(
        model, P[_GE0, r], P[_KM0, r], P[_XMIN, r], P[_INVT, r], P[_RES, r], P[_KC, r],
        P[_UMAX, r], P[_INVLC, r], x[r], v[r], cur[r], P[_U, r], P[_AX0, r], P[_AV0, r],
        P[_FREE, r], P[_LIVE, r])


@njit(cache=True, error_model="numpy", nogil=True)
def _first_stage_lanes(model, S, P):
    """:func:`_first_stage` for every run, once per controller tick (vectorised like
    :func:`_lanes`; not specialised per model: it runs a tenth as often)."""
    x = S[0]
    v = S[1]
    cur = S[2]
    f1x = S[3]
    f1v = S[4]
    f1i = S[5]
    for r in range(x.shape[0]):
        _first_stage(model, r, x, v, cur, f1x, f1v, f1i, P)


@njit(cache=True, error_model="numpy", inline="always")
def _is_event(x, v, i, rail, skid, free, live):
    """1 if a live run touched the rail, or the skids while free, or went non-finite
    (``s <= 1e300`` is false for inf and NaN alike), else 0."""
    bad = (x <= rail) | ((free > 0.0) & (x >= skid)) | \
        (not (abs(x) + abs(v) + abs(i) <= 1e300))
    return np.int64(bad & (live > 0.0))


@njit(cache=True, error_model="numpy", inline="always")
def _lanes(model, plain, dt, S, P):
    """One RK4 step of every run of a chunk, in place; returns how many live runs
    touched the rail or the skids or went non-finite (their flags: :func:`_events`).

    Also lowers each run's smallest gap (row 6 of ``S``: has it lifted off its skids?).
    Free of branches and history stores, with every read-only input in one matrix
    ``P`` (rows ``_U`` ..), so that LLVM vectorises it across runs: with many separate
    arrays its run-time aliasing checks give up. Called through the wrappers below,
    which make ``model`` and ``plain`` compile-time constants: ``plain`` (no A2 term,
    constant stage coefficients) reads the stage coefficients once and no A2 rows.
    """
    x = S[0]
    v = S[1]
    cur = S[2]
    f1x = S[3]
    f1v = S[4]
    f1i = S[5]
    gmin = S[6]
    n = 0
    # _step's arithmetic (physics.rk4) on scalars: inlining _step itself, which indexes
    # its arrays, kept LLVM from vectorising the loop (measured: 13 ns instead of 5 ns
    # per step and run). The batch-equals-single-run tests check that both give the
    # same bits.
    for r in range(x.shape[0]):
        fr = P[_FREE, r]
        lv = P[_LIVE, r]
        ge1 = P[_GE1, r]
        km1 = P[_KM1, r]
        if plain:  # no A2 term: adding -0.0 changes no bit, so the compiler drops it
            ge2 = ge1
            km2 = km1
            axh = -0.0
            avh = -0.0
            ax1 = -0.0
            av1 = -0.0
        else:
            ge2 = P[_GE2, r]
            km2 = P[_KM2, r]
            axh = P[_AXH, r]
            avh = P[_AVH, r]
            ax1 = P[_AX1, r]
            av1 = P[_AV1, r]
        xn, vn, inn, e1x, e1v, e1i = rk4(
            model, dt, ge1, km1, ge2, km2, P[_XMIN, r], P[_INVT, r], P[_RES, r], P[_KC, r],
            P[_UMAX, r], P[_INVLC, r], x[r], v[r], cur[r], f1x[r], f1v[r], f1i[r], P[_U, r],
            axh, avh, ax1, av1, fr, lv)
        x[r] = xn
        v[r] = vn
        f1x[r] = e1x
        f1v[r] = e1v
        if model != L.MODEL_CURRENT:  # (else i and its zero derivative stay as they are)
            cur[r] = inn
            f1i[r] = e1i
        gmin[r] = min(gmin[r], xn)
        n += _is_event(xn, vn, inn, P[_RAIL, r], P[_SKID, r], fr, lv)
    return n


# The plant input model and ``plain`` as compile-time constants: LLVM folds the model
# branches of rhs away (measured: 7.0 -> 4.1 ns per step and run for the ideal current
# source, 160 runs; with ``model`` a run-time value it computes the unused current
# dynamics and loads their inputs).
@njit(cache=True, error_model="numpy", nogil=True)
def _lanes_current(dt, S, P):
    return _lanes(L.MODEL_CURRENT, False, dt, S, P)


@njit(cache=True, error_model="numpy", nogil=True)
def _lanes_lag(dt, S, P):
    return _lanes(L.MODEL_CURRENT_LAG, False, dt, S, P)


@njit(cache=True, error_model="numpy", nogil=True)
def _lanes_voltage(dt, S, P):
    return _lanes(L.MODEL_VOLTAGE, False, dt, S, P)


@njit(cache=True, error_model="numpy", nogil=True)
def _lanes_current_plain(dt, S, P):
    return _lanes(L.MODEL_CURRENT, True, dt, S, P)


@njit(cache=True, error_model="numpy", nogil=True)
def _lanes_lag_plain(dt, S, P):
    return _lanes(L.MODEL_CURRENT_LAG, True, dt, S, P)


@njit(cache=True, error_model="numpy", nogil=True)
def _lanes_voltage_plain(dt, S, P):
    return _lanes(L.MODEL_VOLTAGE, True, dt, S, P)


@njit(cache=True, error_model="numpy", inline="always")
def _lanes_any(model, plain, dt, S, P):
    """Dispatch to the specialised step; returns the number of flagged runs."""
    if plain:
        if model == L.MODEL_CURRENT:
            return _lanes_current_plain(dt, S, P)
        if model == L.MODEL_CURRENT_LAG:
            return _lanes_lag_plain(dt, S, P)
        return _lanes_voltage_plain(dt, S, P)
    if model == L.MODEL_CURRENT:
        return _lanes_current(dt, S, P)
    if model == L.MODEL_CURRENT_LAG:
        return _lanes_lag(dt, S, P)
    return _lanes_voltage(dt, S, P)


@njit(cache=True, error_model="numpy", inline="always")
def _event_flag(r, x, v, cur, P):
    return _is_event(x[r], v[r], cur[r], P[_RAIL, r], P[_SKID, r], P[_FREE, r], P[_LIVE, r])


@njit(cache=True, error_model="numpy", nogil=True)
def _events(S, P, flag):
    """Flag the live runs that touched the rail or the skids or went non-finite
    (called when :func:`_lanes` counted some)."""
    x = S[0]
    v = S[1]
    cur = S[2]
    for r in range(x.shape[0]):
        flag[r] = _event_flag(r, x, v, cur, P)


@njit(**_OPTS)
def run_chunk(model, n_ticks, spt, dt, k_act, rec_every, ring,
              pp, x0, ref, cid, cp, cs, ages, sens, seeds,
              out_time, out_state, out_meas, out_cmd, out_age, out_sig,
              status, t_end, n_valid):
    """Simulate R runs in lockstep; see the module docstring. Outputs are filled in place."""
    R = pp.shape[0]
    nsig = out_sig.shape[2]
    # the working pair of history nodes (step start and end; see "sparse" below)
    B = np.zeros((2, 12, R))
    QL = k_act // spt + 2
    cmdq = np.zeros((QL, R))
    # controller inputs and outputs, one row per quantity, contiguous across runs
    cpT = np.ascontiguousarray(cp.T)
    csT = np.ascontiguousarray(cs.T)
    sigT = np.zeros((max(nsig, 1), R))
    x0T = np.ascontiguousarray(x0.T)
    Y = np.zeros((3, R))
    cmdv = np.zeros(R)
    agev = np.zeros(R)
    any_noise = False
    for r in range(R):
        for c in range(6):
            if sens[r, c] > 0.0:
                any_noise = True
    # state and first stage of every run, rows of one matrix (see _lanes)
    S = np.empty((7, R))
    x = S[0]
    v = S[1]
    cur = S[2]
    f1x = S[3]
    f1v = S[4]
    f1i = S[5]
    flag = np.zeros(R, dtype=np.int64)
    gmin = S[6]
    ridx = np.zeros(R, dtype=np.int64)
    # per-run inputs of the vectorised step, one matrix (see _lanes); named views
    P = np.zeros((_NLANE, R))
    u = P[_U]
    free = P[_FREE]
    live = P[_LIVE]
    ge1 = P[_GE1]
    km1 = P[_KM1]
    ge2 = P[_GE2]
    km2 = P[_KM2]
    xmin = P[_XMIN]
    inv_t = P[_INVT]
    res = P[_RES]
    kc = P[_KC]
    umax = P[_UMAX]
    inv_lc = P[_INVLC]
    axh = P[_AXH]
    avh = P[_AVH]
    ax1 = P[_AX1]
    av1 = P[_AV1]
    rail = P[_RAIL]
    skid = P[_SKID]
    free[:] = 1.0
    live[:] = 1.0
    ge0 = P[_GE0]
    km0 = P[_KM0]
    imax = np.empty(R)
    ax0 = P[_AX0]
    av0 = P[_AV0]
    Ra = ages.shape[0]
    Ta = ages.shape[1]
    inv_dt = 1.0 / dt
    h2 = 0.5 * dt
    any_tv = False
    any_a2 = False
    n_pinned = 0

    for r in range(R):
        p = pp[r]
        xmin[r] = p[L.XMIN]
        inv_t[r] = 1.0 / p[L.TLAG]
        res[r] = p[L.RES]
        kc[r] = p[L.KC]
        umax[r] = p[L.UMAX]
        imax[r] = p[L.IMAX]
        inv_lc[r] = 1.0 / p[L.LC]
        rail[r] = p[L.RAIL]
        skid[r] = p[L.SKID]
        P[_LIFT, r] = p[L.LIFT]
        gmin[r] = x0[r, 0]
        if is_time_varying(p):
            any_tv = True
        if p[L.A2_TAU] > 0.0:
            any_a2 = True
        g, k = stage_coeffs(p, 0.0)
        ge0[r] = g
        ge1[r] = g
        ge2[r] = g
        km0[r] = k
        km1[r] = k
        km2[r] = k
        x[r] = x0[r, 0]
        v[r] = x0[r, 1]
        cur[r] = x0[r, 2]
        u[r] = min(max(x0[r, 2], 0.0), p[L.IMAX])
        if x[r] >= skid[r] and v[r] == 0.0:
            free[r] = 0.0
            n_pinned += 1
        a_x = 0.0
        a_v = 0.0
        if p[L.A2_TAU] > 0.0 and x[r] < p[L.LIFT]:
            a_x, a_v = a2_terms(p, x[r], v[r])
        d0, d1, d2 = rhs(model, g, k, xmin[r], inv_t[r], res[r], kc[r], umax[r], inv_lc[r],
                         x[r], v[r], cur[r], u[r], a_x, a_v, free[r], 1.0)
        B[0, _XM, r] = x[r]
        B[0, _XM + 1, r] = v[r]
        B[0, _XM + 2, r] = cur[r]
        B[0, _DM, r] = d0
        B[0, _DM + 1, r] = d1
        B[0, _DM + 2, r] = d2
        f1x[r] = d0
        f1v[r] = d1
        f1i[r] = d2
        status[r] = L.ST_COMPLETED
        t_end[r] = n_ticks * spt * dt

    plain = not any_tv and not any_a2
    # History. Dense: every node goes into the ring H (the A2 term reads it in every
    # stage; per-run ages read any node). Sparse (shared ages, no A2 term): only the
    # nodes a measurement will read are copied into H, marked ``look`` ticks ahead;
    # every step works on the pair B (step start for the event location, step end).
    # Storing every node of a ring that outgrows the L1 cache cost about a fifth of
    # the batch step (measured: 1.5 ns per step and run at 160 runs).
    dense = Ra > 1 or any_a2
    M = ring
    look = 0
    if not dense:
        max_steps = 0
        for jt in range(Ta):
            max_steps = max(max_steps, int(math.ceil(ages[0, jt] * inv_dt)))
        look = (max_steps + 2) // spt + 2
        M = max(ring, look * spt + max_steps + 4)
    H = np.zeros((M, 12, R))
    H[0] = B[0]
    jumped = np.zeros(M, dtype=np.bool_)
    need = np.zeros(M, dtype=np.uint8)
    if not dense:
        for jt in range(min(look, n_ticks)):
            _mark(need, M, jt * spt - ages[0, jt if Ta > 1 else 0] * inv_dt)
    Wk = H if dense else B
    slot = 0
    next_switch = k_act
    jq = 0  # j % QL, kept as counters: integer division is slow in this loop
    jj = 0  # queue slot of the next command to take effect
    rec_count = 0
    n_live = R
    STG = np.empty((_STAGE, 8 + nsig, R))
    stg_t = np.empty(_STAGE)
    nfill = 0  # records staged in STG and not yet copied out
    for j in range(n_ticks):
        n0 = j * spt
        tj = n0 * dt
        record = rec_count == 0
        rec_count += 1
        if rec_count == rec_every:
            rec_count = 0
        if look > 0 and j + look < n_ticks:
            ja = j + look
            _mark(need, M, ja * spt - ages[0, ja if Ta > 1 else 0] * inv_dt)
        # ---- 1-2: measurement and control -------------------------------------
        if Ra == 1:
            age = ages[0, j if Ta > 1 else 0]
            w = _weights(n0 - age * inv_dt, M, dt, jumped)
            for c in range(3):
                _interp_lanes(H, x0T, c, w, Y[c])
            for r in range(R):
                agev[r] = age
        else:
            for r in range(R):
                age = ages[r, j if Ta > 1 else 0]
                agev[r] = age
                w = _weights(n0 - age * inv_dt, M, dt, jumped)
                for c in range(3):
                    Y[c, r] = _interp(H, r, x0T, c, w)
        if any_noise:
            for r in range(R):
                for c in range(3):
                    y = Y[c, r]
                    sd = sens[r, c]
                    if sd > 0.0:
                        y += sd * normal(seeds[r], np.uint64(j * 3 + c))
                    q = sens[r, 3 + c]
                    if q > 0.0:
                        y = math.floor(y / q + 0.5) * q
                    Y[c, r] = y
        controller_update(cid, cpT, csT, sigT, tj, Y, ref, cmdv)
        n_bad = 0
        for r in range(R):
            if not math.isfinite(cmdv[r]) and live[r] == 1.0:
                n_bad += 1
        if n_bad > 0:  # no law, or a law that returned NaN/inf: the run ends here
            for r in range(R):
                if math.isfinite(cmdv[r]) or live[r] == 0.0:
                    continue
                live[r] = 0.0
                n_live -= 1
                status[r] = L.ST_BAD_COMMAND
                t_end[r] = tj
                # recorded: the state, no command (0 A), no signals; never NaN
                cmdv[r] = 0.0
                for c in range(nsig):
                    sigT[c, r] = 0.0
                _flush_run(r, nfill, STG, stg_t, ridx, nsig, out_time, out_state, out_meas,
                           out_cmd, out_age, out_sig)
                _final_record(r, tj, x[r], v[r], cur[r], Y, cmdv, agev, sigT, nsig,
                              ridx, out_time, out_state, out_meas, out_cmd, out_age, out_sig)
            if n_live == 0:
                break
        for r in range(R):
            cmdq[jq, r] = cmdv[r]
        jq += 1
        if jq == QL:
            jq = 0
        if record and R == 1:  # one run: its rows are contiguous, written in place
            if live[0] == 1.0:
                _final_record(0, tj, x[0], v[0], cur[0], Y, cmdv, agev, sigT, nsig,
                              ridx, out_time, out_state, out_meas, out_cmd, out_age, out_sig)
        elif record:
            # staged across runs, copied out per run a block at a time: written
            # directly, every record touches a page per run and output array (measured:
            # recording every tick cost 55 ns per record and run at 160 runs)
            stg_t[nfill] = tj
            for r in range(R):
                STG[nfill, 0, r] = x[r]
                STG[nfill, 1, r] = v[r]
                STG[nfill, 2, r] = cur[r]
                STG[nfill, 3, r] = Y[0, r]
                STG[nfill, 4, r] = Y[1, r]
                STG[nfill, 5, r] = Y[2, r]
                STG[nfill, 6, r] = cmdv[r]
                STG[nfill, 7, r] = agev[r]
            for c in range(nsig):
                for r in range(R):
                    STG[nfill, 8 + c, r] = sigT[c, r]
            for r in range(R):
                if live[r] == 1.0:
                    ridx[r] += 1
            nfill += 1
            if nfill == _STAGE:
                for r in range(R):
                    if live[r] == 1.0:
                        _flush_run(r, nfill, STG, stg_t, ridx, nsig, out_time, out_state,
                                   out_meas, out_cmd, out_age, out_sig)
                nfill = 0
        # ---- 3: integrate one controller period --------------------------------
        for k in range(spt):
            n = n0 + k
            t = n * dt
            slot1 = slot + 1
            if slot1 == M:
                slot1 = 0
            if dense:
                ws = slot
                ws1 = slot1
            else:
                ws = n & 1
                ws1 = 1 - ws
            switch = n == next_switch
            if switch:
                next_switch += spt
                for r in range(R):
                    uc = min(max(cmdq[jj, r], 0.0), imax[r])
                    u[r] = uc
                    if model == L.MODEL_CURRENT and live[r] == 1.0:
                        cur[r] = uc
                jj += 1
                if jj == QL:
                    jj = 0
            if any_tv:
                for r in range(R):
                    p = pp[r]
                    if is_time_varying(p):
                        ge0[r], km0[r] = stage_coeffs(p, t)
                        ge1[r], km1[r] = stage_coeffs(p, t + h2)
                        ge2[r], km2[r] = stage_coeffs(p, t + dt)
            if any_a2:
                for r in range(R):
                    p = pp[r]
                    tau = p[L.A2_TAU]
                    if tau > 0.0 and gmin[r] < P[_LIFT, r]:  # on once lifted off the skids
                        qt = n - tau * inv_dt
                        xd, vd = _delayed_xv(H, M, r, qt, x0T, dt, jumped)
                        ax0[r], av0[r] = a2_terms(p, xd, vd)
                        xd, vd = _delayed_xv(H, M, r, qt + 0.5, x0T, dt, jumped)
                        axh[r], avh[r] = a2_terms(p, xd, vd)
                        xd, vd = _delayed_xv(H, M, r, qt + 1.0, x0T, dt, jumped)
                        ax1[r], av1[r] = a2_terms(p, xd, vd)
            node_jump = switch
            if n_pinned > 0:
                for r in range(R):
                    if free[r] == 0.0 and live[r] == 1.0 and \
                            skid_accel(ge0[r], km0[r], xmin[r], x[r], cur[r]) < 0.0:
                        free[r] = 1.0
                        n_pinned -= 1
                        node_jump = True
                        if not switch:
                            _first_stage(model, r, x, v, cur, f1x, f1v, f1i, P)
            if switch:
                if R == 1:
                    _first_stage(model, 0, x, v, cur, f1x, f1v, f1i, P)
                else:
                    _first_stage_lanes(model, S, P)
            # history stores live in their own copy loops: inside the step loop they
            # would keep LLVM from vectorising it across runs (aliasing checks). The
            # after-jump values are stored only where something jumped.
            jumped[slot] = node_jump
            if node_jump:
                if R == 1:
                    for q in range(3):
                        Wk[ws, _XP + q, 0] = S[q, 0]
                        Wk[ws, _DP + q, 0] = S[3 + q, 0]
                else:
                    _store(Wk, ws, _XP, S)
            if not dense and need[slot] > 0:
                if node_jump and need[slot] == 2:
                    _copy_node(H, slot, B, ws, _XP, True)
                need[slot] = 0
            if R == 1:  # the same arithmetic, inlined: no call overhead for one run
                _step(model, dt, 0, x, v, cur, f1x, f1v, f1i, P)
                nflag = _event_flag(0, x, v, cur, P)
                flag[0] = nflag
                gmin[0] = min(gmin[0], x[0])
            else:
                # two array arguments only: every array argument costs reference counting
                # at the call, which dominates for chunks of a few dozen runs
                nflag = _lanes_any(model, plain, dt, S, P)
                if nflag > 0:
                    _events(S, P, flag)
            if R == 1:  # scalar stores, inlined (nothing to vectorise for one run)
                for q in range(3):
                    Wk[ws1, _XM + q, 0] = S[q, 0]
                    Wk[ws1, _DM + q, 0] = S[3 + q, 0]
            else:
                _store(Wk, ws1, _XM, S)
            if nflag > 0:
                for r in range(R):
                    if flag[r] == 0:
                        continue
                    if x[r] >= skid[r] and gmin[r] >= P[_LIFT, r] and math.isfinite(v[r]) \
                            and math.isfinite(cur[r]):
                        # not lifted yet: an inelastic landing, it rests on the skids again
                        x[r] = skid[r]
                        v[r] = 0.0
                        free[r] = 0.0
                        n_pinned += 1
                        _first_stage(model, r, x, v, cur, f1x, f1v, f1i, P)
                        Wk[ws1, _XM, r] = x[r]
                        Wk[ws1, _XM + 1, r] = 0.0
                        Wk[ws1, _DM, r] = f1x[r]
                        Wk[ws1, _DM + 1, r] = f1v[r]
                        Wk[ws1, _DM + 2, r] = f1i[r]
                        continue
                    live[r] = 0.0
                    n_live -= 1
                    b0 = _XP if node_jump else _XM
                    xr = Wk[ws, b0, r]
                    vr = Wk[ws, b0 + 1, r]
                    ir = Wk[ws, b0 + 2, r]
                    xn = x[r]
                    vn = v[r]
                    inn = cur[r]
                    finite = math.isfinite(xn) and math.isfinite(vn) and math.isfinite(inn)
                    if not finite:
                        status[r] = L.ST_DIVERGED
                        t_end[r] = t
                        x[r] = xr
                        v[r] = vr
                        cur[r] = ir
                        _flush_run(r, nfill, STG, stg_t, ridx, nsig, out_time, out_state,
                                   out_meas, out_cmd, out_age, out_sig)
                        _final_record(r, t, xr, vr, ir, Y, cmdv, agev, sigT, nsig,
                                      ridx, out_time, out_state, out_meas, out_cmd, out_age,
                                      out_sig)
                        continue
                    if xn <= rail[r]:
                        hit = L.ST_RAIL
                        level = rail[r]
                    else:
                        hit = L.ST_SKID
                        level = skid[r]
                    th = _cross(xr, Wk[ws, b0 + 6, r], xn, f1x[r], dt, level)
                    te = t + th * dt
                    ve = hermite(vr, Wk[ws, b0 + 7, r], vn, f1v[r], dt, th)
                    ie = hermite(ir, Wk[ws, b0 + 8, r], inn, f1i[r], dt, th)
                    status[r] = hit
                    t_end[r] = te
                    x[r] = level
                    v[r] = ve
                    cur[r] = ie
                    _flush_run(r, nfill, STG, stg_t, ridx, nsig, out_time, out_state,
                               out_meas, out_cmd, out_age, out_sig)
                    _final_record(r, te, level, ve, ie, Y, cmdv, agev, sigT, nsig,
                                  ridx, out_time, out_state, out_meas, out_cmd, out_age, out_sig)
            if not dense and need[slot1] > 0:
                _copy_node(H, slot1, B, ws1, _XM, need[slot1] == 2)
            slot = slot1
        if n_live == 0:  # every run has ended: nothing left to integrate
            break

    tf = n_ticks * spt * dt
    for r in range(R):
        if live[r] == 1.0:
            _flush_run(r, nfill, STG, stg_t, ridx, nsig, out_time, out_state, out_meas,
                       out_cmd, out_age, out_sig)
            _final_record(r, tf, x[r], v[r], cur[r], Y, cmdv, agev, sigT, nsig,
                          ridx, out_time, out_state, out_meas, out_cmd, out_age, out_sig)
        n_valid[r] = ridx[r]
        for c in range(cs.shape[1]):
            cs[r, c] = csT[c, r]


@njit(cache=True, inline="always")
def _flush_run(r, nfill, STG, stg_t, ridx, nsig, out_time, out_state, out_meas, out_cmd,
               out_age, out_sig):
    """Copy run ``r``'s ``nfill`` staged records to its output rows (the last ones
    counted in ``ridx[r]``)."""
    k0 = ridx[r] - nfill
    for b in range(nfill):
        k = k0 + b
        out_time[r, k] = stg_t[b]
        for c in range(3):
            out_state[r, k, c] = STG[b, c, r]
            out_meas[r, k, c] = STG[b, 3 + c, r]
        out_cmd[r, k] = STG[b, 6, r]
        out_age[r, k] = STG[b, 7, r]
        for c in range(nsig):
            out_sig[r, k, c] = STG[b, 8 + c, r]


@njit(cache=True, inline="always")
def _final_record(r, t, xr, vr, ir, Y, cmdv, agev, sigT, nsig,
                  ridx, out_time, out_state, out_meas, out_cmd, out_age, out_sig):
    k = ridx[r]
    out_time[r, k] = t
    out_state[r, k, 0] = xr
    out_state[r, k, 1] = vr
    out_state[r, k, 2] = ir
    for c in range(3):
        out_meas[r, k, c] = Y[c, r]
    out_cmd[r, k] = cmdv[r]
    out_age[r, k] = agev[r]
    for c in range(nsig):
        out_sig[r, k, c] = sigT[c, r]
    ridx[r] = k + 1


@njit(cache=True, parallel=True, error_model="numpy")
def run_parallel(model, n_ticks, spt, dt, k_act, rec_every, ring, bounds,
                 pp, x0, ref, cid, cp, cs, ages, sens, seeds,
                 out_time, out_state, out_meas, out_cmd, out_age, out_sig,
                 status, t_end, n_valid):
    """Run chunks ``bounds[c] .. bounds[c+1]`` of a batch in parallel."""
    n_chunks = bounds.shape[0] - 1
    per_run_ages = ages.shape[0] > 1
    for c in prange(n_chunks):
        a = bounds[c]
        b = bounds[c + 1]
        ag = ages[a:b] if per_run_ages else ages
        run_chunk(model, n_ticks, spt, dt, k_act, rec_every, ring,
                  pp[a:b], x0[a:b], ref[a:b], cid, cp[a:b], cs[a:b], ag, sens[a:b], seeds[a:b],
                  out_time[a:b], out_state[a:b], out_meas[a:b], out_cmd[a:b], out_age[a:b],
                  out_sig[a:b], status[a:b], t_end[a:b], n_valid[a:b])
