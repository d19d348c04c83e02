"""The single magnet's compiled plug: its physics and the engine's hooks.

One levitation point is one magnet with state ``(x, v, i)`` (gap [m], gap velocity
[m/s], coil current [A]); a run of ``P`` points holds ``P`` independent copies (a test
plant of the multi-point machinery: each point has its own controller, delay and
actuation). The three input models (ideal current source, first-order current loop,
coil + chopper, ``VARIANTS``) are one plug: the model is data (row ``Q_MODEL``, the
same for every run of a chunk), read once per hook; the vectorised step is specialised
per model at compile time (:func:`step_lanes`).

The right-hand side is split for speed: the time-dependent part (disturbance
force, mass step) enters through two stage coefficients,

* ``ge = g + f_d(t) / m(t)``  [m/s^2], and
* ``km = k_F / m(t)``         [m^3/(A^2 s^2)],

computed per step for the runs whose force or mass vary in time (:func:`coeffs`;
constant otherwise), so that :func:`rhs` needs one
division and no transcendental function and the step vectorises across runs.

Lanes. The engine keeps a chunk's plant in two matrices with one column per run:
``S`` (state ``x, v, i`` of point ``p`` in rows ``3p .. 3p+2``, their first stage in
rows ``N + 3p ..``, ``N = 3P``, and the smallest gap so far of point ``p`` in row
``2N + p``) and ``Q`` (row 0: the run is live; rows 1-23: coefficients, limits, the
model and the A2 term's matrix, shared by its points; then :data:`QP` rows per point).
Every function here is ``njit``; the plain-Python reference engine calls :func:`rhs`
and the small helpers through ``.py_func``, so both evaluate the same formulas.
"""

from __future__ import annotations

import math

import numpy as np
from numba import jit, njit

from ..engine import _layout as EL
from ..engine._noalias import LANES
from ..engine._rk4 import midpoint, rk4_for

# ---- the packed parameter vector of one run (PlantModel.pack) -----------------------
KF = 0  # force constant mu0*A*N^2/4                [N m^2 / A^2]
M_ACT = 1  # actual levitated mass m + dm            [kg]
G = 2  # gravitational acceleration                   [m/s^2]
RES = 3  # coil resistance                            [ohm]
LC = 4  # inductance constant mu0*N^2*A/2, L(x)=LC/x  [H m]
TLAG = 5  # current-loop time constant (lag model)    [s]
KC = 6  # chopper current-loop gain (voltage model)   [V/A]
UMAX = 7  # chopper voltage limit                     [V]
IMAX = 8  # coil current limit                        [A]
RAIL = 9  # gap at which the magnet touches the rail  [m]
SKID = 10  # gap at which it rests on its skids       [m]
D_AMP = 11  # disturbance: amplitude of A e^{-a t} sin(w t + phi)   [N]
D_DECAY = 12  # disturbance decay rate a              [1/s]
D_OMEGA = 13  # disturbance angular frequency w       [rad/s]
D_PHASE = 14  # disturbance phase phi                 [rad]
D_STEP = 15  # step force                             [N]
D_STEP_T = 16  # time of the step force               [s]
M_STEP = 17  # mass step (passengers boarding)        [kg]
M_STEP_T = 18  # time of the mass step                [s]
A2_11 = 19  # delayed-state matrix A2 of Eq. 17       [1/s]
A2_12 = 20
A2_21 = 21
A2_22 = 22
A2_TAU = 23  # its delay tau (0: term off)            [s]
A2_FORM = 24  # 0: A2 (X(t-tau) - X_d), 1: A2 X(t-tau) literally
A2_XREF = 25  # target gap used by the deviation form [m]
XMIN = 26  # floor of the gap inside the force law   [m]
LIFT = 27  # gap below which the magnet counts as lifted off its skids [m]
MODEL = 28  # the input model (MODEL_*)
N_PLANT = 29

# ---- the input models (the plug's variants) ------------------------------------------
MODEL_CURRENT = 0  # ideal current source: i follows the command at once (Eq. 11)
MODEL_CURRENT_LAG = 1  # first-order current loop di/dt = (i_cmd - i)/T
MODEL_VOLTAGE = 2  # coil dynamics Eq. 8/10 behind a chopper with a P current loop
VARIANTS = {"current": MODEL_CURRENT, "current_lag": MODEL_CURRENT_LAG,
            "voltage": MODEL_VOLTAGE}

# ---- lane matrix Q ------------------------------------------------------------------
Q_LIVE = EL.Q_LIVE  # 1 while the run goes on (the engine's convention: row 0)
Q_GE0, Q_KM0, Q_GE1, Q_KM1, Q_GE2, Q_KM2 = 1, 2, 3, 4, 5, 6  # at t, t + dt/2, t + dt
Q_XMIN, Q_INVT, Q_RES, Q_KC, Q_UMAX, Q_INVLC = 7, 8, 9, 10, 11, 12
Q_RAIL, Q_SKID, Q_LIFT, Q_IMAX, Q_MODEL = 13, 14, 15, 16, 17
# the A2 term's matrix, its reference offset (``A2_XREF (1 - A2_FORM)``) and 1 where the
# run has the term: lane rows, so that a batch's :func:`sd_lanes` (:func:`_sd_rows`)
# reads no parameter row per run
Q_A11, Q_A12, Q_A21, Q_A22, Q_A2X, Q_A2ON = 18, 19, 20, 21, 22, 23
Q_SHARED = 24
# per point p, at Q_SHARED + QP p: the held command, resting (0) or free (1), and the
# A2 term's rows at the step's three stage times
QP_U, QP_FREE, QP_AX0, QP_AV0, QP_AXH, QP_AVH, QP_AX1, QP_AV1 = range(8)
QP = 8

_JIT = dict(cache=True, error_model="numpy", inline="always")
_OPTS = dict(cache=True, error_model="numpy", nogil=True, _nrt=False)  # nothing allocates


def n_q(points: int) -> int:
    """Rows of the lane matrix Q for ``points`` magnets."""
    return Q_SHARED + QP * points


def n_srows(points: int) -> int:
    """Rows of the lane state S: states, first stages, smallest gaps."""
    return 7 * points


# ---- scalar physics (also the reference engine's, through .py_func) -----------------
@njit(**_JIT)
def disturbance_force(p, t):
    """External force f_d(t) [N] (positive opens the gap)."""
    f = 0.0
    if p[D_AMP] != 0.0:
        f = p[D_AMP] * math.exp(-p[D_DECAY] * t) * math.sin(p[D_OMEGA] * t + p[D_PHASE])
    if p[D_STEP] != 0.0 and t >= p[D_STEP_T]:
        f += p[D_STEP]
    return f


@njit(**_JIT)
def stage_coeffs(p, t):
    """``(ge, km)`` at time t: ``g + f_d(t)/m(t)`` and ``k_F/m(t)``."""
    m = p[M_ACT]
    if p[M_STEP] != 0.0 and t >= p[M_STEP_T]:
        m += p[M_STEP]
    return p[G] + disturbance_force(p, t) / m, p[KF] / m


@njit(**_JIT)
def is_time_varying(p):
    """True when f_d or the mass change with time (stage coefficients not constant)."""
    return p[D_AMP] != 0.0 or p[D_STEP] != 0.0 or p[M_STEP] != 0.0


@njit(**_JIT)
def rhs(model, ge, km, xmin, inv_t, res, kc, umax, inv_lc,
        x, v, i, icmd, a2x, a2v, free, live):
    """Right-hand side ``(dx/dt, dv/dt, di/dt)`` of one magnet.

    ``icmd`` is the clipped current command [A]; ``a2x, a2v`` the rows of
    ``A2 (X(t - tau) - X_d)`` (0 when off); ``free`` is 0 while the magnet rests on
    its skids, else 1; ``live`` is 0 once a run has ended (freezes the state).
    """
    xf = max(x, xmin)
    # free and live are 0 or 1: a select, not a product, holds a resting magnet and an
    # ended run still (a product put a multiply on the step's critical path, four cycles
    # in each of its four stages; the values are the same for finite inputs, save the
    # sign of a zero, and non-finite ones give 0, not NaN). The current rates of the
    # other input models keep their products (measured only for the ideal source)
    on = free * live > 0.0
    dx = (v + a2x) if on else 0.0
    # the A2 input joins g_e first, off the critical path (a run without it adds -0.0:
    # the same bits; with it, the last bit of a rate may round otherwise). The force
    # term as (k_m i^2) / x^2: with the current held over a step (the ideal source) the
    # numerator is the same in every stage and leaves the step's dependency chain, which
    # keeps one multiply and the divide; as k_m (i / x)^2 the chain had a divide and
    # three multiplies (measured: the 5 s PD loop of ``benchmarks/bench_floor.py``
    # alone 11.0 against 12.7 ms; the vectorised step of 160 runs 4.3 against 5.0-5.3 ns
    # per step and run; the engine's single run within noise. The last bit of a rate
    # rounds otherwise than before)
    dv = ((ge + a2v) - (km * i * i) / (xf * xf)) if on else 0.0
    if model == MODEL_CURRENT:
        di = 0.0
    elif model == MODEL_CURRENT_LAG:
        di = (icmd - i) * inv_t * live
    else:
        u = res * icmd + kc * (icmd - i)
        u = min(max(u, -umax), umax)
        di = (xf * inv_lc * (u - res * i) + v * free * (i / xf)) * live
        if i <= 0.0:
            di = max(di, 0.0)
    return dx, dv, di


@njit(**_JIT)
def _rhs_lane(c, s):
    """:func:`rhs` in the engine's ``rhs(c, x)`` form (see ``engine._rk4``). ``c[0]`` is the
    input model as a float: in one tuple of floats with the rest, so that the step
    vectorises (an int in the tuple kept it from vectorising: 15 instead of 2.4 ns per
    step and run), and a constant where the step is specialised per model."""
    return rhs(int(c[0]), c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], s[0], s[1], s[2],
               c[9], c[10], c[11], c[12], c[13])


@njit(**_JIT)
def _rhs_held(c, s):
    """:func:`rhs` of the ideal current source on ``(x, v)`` alone, the current held at
    ``c[14]`` (its derivative is zero)."""
    d = rhs(MODEL_CURRENT, c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], s[0], s[1], c[14],
            c[9], c[10], c[11], c[12], c[13])
    return d[0], d[1]


_rk4 = rk4_for(3, _rhs_lane)  # the engine's RK4 on one magnet's (x, v, i)
# ... and with the current held (the ideal source): no stage arithmetic on a constant
# (i + h k with k = 0 cannot be folded away; measured: it cost about 0.3 ns of the
# 5 ns batch step per run, 160 runs)
_rk4_held = rk4_for(2, _rhs_held)


@njit(**_JIT)
def skid_accel(ge, km, xmin, x, i):
    """Acceleration the magnet would have at rest on its skids (> 0: pressed down)."""
    xf = max(x, xmin)
    return ge - (km * i * i) / (xf * xf)  # the force term exactly as in :func:`rhs`


@njit(**_JIT)
def a2_terms(p, xd, vd):
    """Rows of ``A2 (X(t - tau) - X_d)`` (deviation form) or ``A2 X(t - tau)`` (absolute),
    from the packed parameters (the offset as :func:`init` stores it in ``Q_A2X``)."""
    return _a2_pair(p[A2_11], p[A2_12], p[A2_21], p[A2_22],
                    p[A2_XREF] * (1.0 - p[A2_FORM]), xd, vd)


@njit(**_JIT)
def _a2_pair(c11, c12, c21, c22, xo, x, v):
    """The rows of ``A2 (X - X_off)`` from a delayed gap ``x`` and rate ``v``: the one
    scalar form of the term's products (:func:`a2_terms` from the parameters;
    :func:`_sd_one` and :func:`sd_block` from ``Q``; :func:`_sd_rows` writes the same
    operations out on the lane rows), so that every path gives the same bits."""
    ex = x - xo
    return c11 * ex + c12 * v, c21 * ex + c22 * v


@njit(**_JIT)
def force_to_current(force, gap, kf):
    """Eq. 12, the one implementation: the current [A] that makes the force ``force``
    [N] at the gap ``gap`` [m], ``gap sqrt(F / k_F)``; no current for a negative demand
    (an attracting magnet cannot push) or a non-positive gap."""
    return max(gap, 0.0) * math.sqrt(max(force, 0.0) / kf)


@njit(**_JIT)
def clip_region(i, icmd, res, kc, umax):
    """Where the chopper's drive ``u = R i_cmd + k_C (i_cmd - i)`` of :func:`rhs` is at
    current ``i``: 0 clipped at ``+u_max``, 1 inside, 2 clipped at ``-u_max`` (a step
    that changes it crosses a kink of the right-hand side: :func:`resolve` splits it
    there)."""
    u = res * icmd + kc * (icmd - i)
    return 0 if u > umax else (2 if u < -umax else 1)


@njit(**_JIT)
def on_rail(x, v, rail, dt):
    """On the rail, or closing on it so fast that a step covers more than
    :data:`NEAR_RAIL` of the gap left: ``x + min(v, 0) dt / NEAR_RAIL <= rail`` (one
    multiply-add and a compare in the vectorised step: written as two tests it cost
    about 10 % of the batch step)."""
    return x + min(v, 0.0) * (dt * (1.0 / NEAR_RAIL)) <= rail


@njit(**_JIT)
def _is_event(x, v, i, rail, skid, free, live, coil, dt):
    """1 if a live magnet touched the rail, or the skids while free, or went non-finite
    (``s <= 1e300`` is false for inf and NaN alike), or (``coil``: the voltage model) its
    current fell below zero (the callers add a change of the chopper's clip), or it
    closes on the rail so fast that a step covers more than :data:`NEAR_RAIL` of what is
    left of its gap (where the 1/x^2 force outruns the step: :func:`resolve` integrates
    such a step again finely), else 0."""
    bad = on_rail(x, v, rail, dt) | ((free > 0.0) & (x >= skid)) | \
        (not (abs(x) + abs(v) + abs(i) <= 1e300)) | (coil & (i < 0.0))
    return np.int64(bad & (live > 0.0))


# ---- the stage inputs of one magnet (the "c" tuples of engine._rk4) ------------------
@njit(**_JIT)
def _c(model, Q, r, b, ge, km, ax, av, fr, lv):
    return (float(model), ge, km, Q[Q_XMIN, r], Q[Q_INVT, r], Q[Q_RES, r], Q[Q_KC, r],
            Q[Q_UMAX, r], Q[Q_INVLC, r], Q[b + QP_U, r], ax, av, fr, lv)


@njit(**_JIT)
def _first_point(model, S, Q, P, r, p, end):
    """Right-hand side of magnet ``p`` of run ``r`` into its first-stage rows: at the
    step start (``end`` False) or, after a landing, at the step's end."""
    N = 3 * P
    b = Q_SHARED + QP * p
    k = 4 if end else 0  # GE2/KM2 and AX1/AV1 rows, or GE0/KM0 and AX0/AV0
    c = _c(model, Q, r, b, Q[Q_GE0 + k, r], Q[Q_KM0 + k, r], Q[b + QP_AX0 + k, r],
           Q[b + QP_AV0 + k, r], Q[b + QP_FREE, r], Q[Q_LIVE, r])
    d = _rhs_lane(c, (S[3 * p, r], S[3 * p + 1, r], S[3 * p + 2, r]))
    S[N + 3 * p, r] = d[0]
    S[N + 3 * p + 1, r] = d[1]
    S[N + 3 * p + 2, r] = d[2]


@njit(**_JIT)
def _first(model, S, Q, P, r):
    """First stage (right-hand side at the step start) of every point of run ``r``."""
    for p in range(P):
        _first_point(model, S, Q, P, r, p, False)


@njit(**_JIT)
def _point_rk4(model, plain, dt, ge1, km1, ge2, km2, xmin, invt, res, kc, umax, invlc, u, axh,
               avh, ax1, av1, fr, lv, x, k1):
    """One RK4 step of one magnet on scalars: ``(x_new, rhs_at_x_new)``. ``plain``: no A2
    term and constant coefficients (adding -0.0 changes no bit, so LLVM drops it where
    ``plain`` is a constant). Selects, not branches: one RK4 in the compiled code (each
    copy cost about a second of compile time)."""
    m = float(model)
    ge2 = ge1 if plain else ge2
    km2 = km1 if plain else km2
    axh = -0.0 if plain else axh
    avh = -0.0 if plain else avh
    ax1 = -0.0 if plain else ax1
    av1 = -0.0 if plain else av1
    if model == MODEL_CURRENT:  # the current stays as it is; every stage sees it exactly
        i = x[2]
        xn, e = _rk4_held(
            dt, (m, ge1, km1, xmin, invt, res, kc, umax, invlc, u, axh, avh, fr, lv, i),
            (m, ge2, km2, xmin, invt, res, kc, umax, invlc, u, ax1, av1, fr, lv, i),
            (x[0], x[1]), (k1[0], k1[1]))
        return (xn[0], xn[1], i), (e[0], e[1], 0.0)
    return _rk4(dt, (m, ge1, km1, xmin, invt, res, kc, umax, invlc, u, axh, avh, fr, lv),
                (m, ge2, km2, xmin, invt, res, kc, umax, invlc, u, ax1, av1, fr, lv), x, k1)


@njit(**_JIT)
def _step_point(model, plain, dt, S, Q, P, r, p):
    """One RK4 step of magnet ``p`` of run ``r`` in place; returns 1 if it flagged an
    event (also lowers its smallest gap). The scalar form (one run)."""
    b = Q_SHARED + QP * p
    return _step_point_in(model, plain, dt, S, Q, P, r, p, Q[b + QP_AXH, r], Q[b + QP_AVH, r],
                          Q[b + QP_AX1, r], Q[b + QP_AV1, r])


@njit(**_JIT)
def _step_point_in(model, plain, dt, S, Q, P, r, p, axh, avh, ax1, av1):
    """:func:`_step_point` with the step's A2 inputs at its middle and end given."""
    N = 3 * P
    b = Q_SHARED + QP * p
    x0 = 3 * p
    fr = Q[b + QP_FREE, r]
    lv = Q[Q_LIVE, r]
    i0 = S[x0 + 2, r]
    xn, e = _point_rk4(model, plain, dt, Q[Q_GE1, r], Q[Q_KM1, r], Q[Q_GE2, r], Q[Q_KM2, r],
                       Q[Q_XMIN, r], Q[Q_INVT, r], Q[Q_RES, r], Q[Q_KC, r], Q[Q_UMAX, r],
                       Q[Q_INVLC, r], Q[b + QP_U, r], axh, avh, ax1, av1, fr, lv,
                       (S[x0, r], S[x0 + 1, r], S[x0 + 2, r]),
                       (S[N + x0, r], S[N + x0 + 1, r], S[N + x0 + 2, r]))
    S[x0, r] = xn[0]
    S[x0 + 1, r] = xn[1]
    S[N + x0, r] = e[0]
    S[N + x0 + 1, r] = e[1]
    if model != MODEL_CURRENT:  # (else i and its zero derivative stay as they are)
        S[x0 + 2, r] = xn[2]
        S[N + x0 + 2, r] = e[2]
    g = 2 * N + p
    S[g, r] = min(S[g, r], xn[0])
    ev = _is_event(xn[0], xn[1], xn[2], Q[Q_RAIL, r], Q[Q_SKID, r], fr, lv,
                   model == MODEL_VOLTAGE, dt)
    if model == MODEL_VOLTAGE:
        u = Q[b + QP_U, r]
        ev |= np.int64((clip_region(i0, u, Q[Q_RES, r], Q[Q_KC, r], Q[Q_UMAX, r])
                        != clip_region(xn[2], u, Q[Q_RES, r], Q[Q_KC, r], Q[Q_UMAX, r]))
                       & (lv > 0.0))
    return ev


@njit(**_JIT)
def _step_run(model, plain, dt, S, Q, P, r):
    """One RK4 step of every magnet of run ``r``; returns how many flagged."""
    n = 0
    for p in range(P):
        n += _step_point(model, plain, dt, S, Q, P, r, p)
    return n


@njit(**_JIT)
def _lanes(model, plain, dt, S, Q, P):
    """:func:`_step_point` for every run of a chunk: free of history stores and branches
    on data, so that LLVM vectorises it across runs. Its loop body reads and writes the
    lane rows itself through views and calls only functions of scalars: an inlined
    function that takes the arrays brings reference counting into the loop and kept it
    from vectorising (measured: 15 instead of 2.4 ns per step and run). Called through
    the wrappers below, which make ``model`` and ``plain`` compile-time constants: LLVM
    then folds the model branches of :func:`rhs` away (measured: 7.0 -> 4.1 ns per step
    and run for the ideal current source, 160 runs; with ``model`` a run-time value it
    computes the unused current dynamics)."""
    n = 0
    N = 3 * P
    ge1 = Q[Q_GE1]
    km1 = Q[Q_KM1]
    ge2 = Q[Q_GE2]
    km2 = Q[Q_KM2]
    xmin = Q[Q_XMIN]
    invt = Q[Q_INVT]
    res = Q[Q_RES]
    kc = Q[Q_KC]
    umax = Q[Q_UMAX]
    invlc = Q[Q_INVLC]
    rail = Q[Q_RAIL]
    skid = Q[Q_SKID]
    live = Q[Q_LIVE]
    for p in range(P):  # runs innermost: the loop LLVM vectorises
        b = Q_SHARED + QP * p
        u = Q[b + QP_U]
        free = Q[b + QP_FREE]
        axh = Q[b + QP_AXH]
        avh = Q[b + QP_AVH]
        ax1 = Q[b + QP_AX1]
        av1 = Q[b + QP_AV1]
        x = S[3 * p]
        v = S[3 * p + 1]
        cur = S[3 * p + 2]
        fx = S[N + 3 * p]
        fv = S[N + 3 * p + 1]
        fi = S[N + 3 * p + 2]
        gmin = S[2 * N + p]
        for r in range(x.shape[0]):
            fr = free[r]
            lv = live[r]
            if plain:  # (a constant here) read no rows it does not need: 4.0 -> 3.6 ns
                xn, e = _point_rk4(model, True, dt, ge1[r], km1[r], 0.0, 0.0, xmin[r],
                                   invt[r], res[r], kc[r], umax[r], invlc[r], u[r], 0.0, 0.0,
                                   0.0, 0.0, fr, lv, (x[r], v[r], cur[r]),
                                   (fx[r], fv[r], fi[r]))
            else:
                xn, e = _point_rk4(model, False, dt, ge1[r], km1[r], ge2[r], km2[r], xmin[r],
                                   invt[r], res[r], kc[r], umax[r], invlc[r], u[r], axh[r],
                                   avh[r], ax1[r], av1[r], fr, lv, (x[r], v[r], cur[r]),
                                   (fx[r], fv[r], fi[r]))
            x[r] = xn[0]
            v[r] = xn[1]
            fx[r] = e[0]
            fv[r] = e[1]
            if model == MODEL_VOLTAGE:  # a change of the chopper's clip inside the step
                n += np.int64((clip_region(cur[r], u[r], res[r], kc[r], umax[r])
                               != clip_region(xn[2], u[r], res[r], kc[r], umax[r]))
                              & (lv > 0.0))
            if model != MODEL_CURRENT:  # (else i and its zero derivative stay as they are)
                cur[r] = xn[2]
                fi[r] = e[2]
            gmin[r] = min(gmin[r], xn[0])
            n += _is_event(xn[0], xn[1], xn[2], rail[r], skid[r], fr, lv, model == MODEL_VOLTAGE,
                           dt)
    return n


@njit(**_OPTS)
def _lanes_current(dt, S, Q, P):
    return _lanes(MODEL_CURRENT, False, dt, S, Q, P)


@njit(**_OPTS)
def _lanes_lag(dt, S, Q, P):
    return _lanes(MODEL_CURRENT_LAG, False, dt, S, Q, P)


@njit(**_OPTS)
def _lanes_voltage(dt, S, Q, P):
    return _lanes(MODEL_VOLTAGE, False, dt, S, Q, P)


@njit(**_OPTS)
def _lanes_current_plain(dt, S, Q, P):
    return _lanes(MODEL_CURRENT, True, dt, S, Q, P)


@njit(**_OPTS)
def _lanes_lag_plain(dt, S, Q, P):
    return _lanes(MODEL_CURRENT_LAG, True, dt, S, Q, P)


@njit(**_OPTS)
def _lanes_voltage_plain(dt, S, Q, P):
    return _lanes(MODEL_VOLTAGE, True, dt, S, Q, P)


@njit(**_JIT)
def _first_rows(model, S, Q, P):
    """The first stage of every magnet of every run, runs innermost over row views
    (vectorised like :func:`_lanes`)."""
    N = 3 * P
    ge = Q[Q_GE0]
    km = Q[Q_KM0]
    xmin = Q[Q_XMIN]
    invt = Q[Q_INVT]
    res = Q[Q_RES]
    kc = Q[Q_KC]
    umax = Q[Q_UMAX]
    invlc = Q[Q_INVLC]
    live = Q[Q_LIVE]
    m = float(model)
    for p in range(P):
        b = Q_SHARED + QP * p
        u = Q[b + QP_U]
        free = Q[b + QP_FREE]
        ax = Q[b + QP_AX0]
        av = Q[b + QP_AV0]
        x = S[3 * p]
        v = S[3 * p + 1]
        cur = S[3 * p + 2]
        fx = S[N + 3 * p]
        fv = S[N + 3 * p + 1]
        fi = S[N + 3 * p + 2]
        for r in range(x.shape[0]):
            d = _rhs_lane((m, ge[r], km[r], xmin[r], invt[r], res[r], kc[r], umax[r],
                           invlc[r], u[r], ax[r], av[r], free[r], live[r]),
                          (x[r], v[r], cur[r]))
            fx[r] = d[0]
            fv[r] = d[1]
            fi[r] = d[2]


@njit(**_OPTS)
def _first_lanes(model, S, Q, P):
    """First stage of every run (once per controller tick, at the command switch), with
    the model a compile-time constant in each branch: written as a loop over runs with
    the points inside and a run-time model, it ran scalar (measured, PD at 10 kHz,
    160 runs: the whole batch step went from about 7.0 to 6.5 ns per step and run)."""
    if model == MODEL_CURRENT:
        _first_rows(MODEL_CURRENT, S, Q, P)
    elif model == MODEL_CURRENT_LAG:
        _first_rows(MODEL_CURRENT_LAG, S, Q, P)
    else:
        _first_rows(MODEL_VOLTAGE, S, Q, P)


# ---- the engine's hooks (see plants._base for the contract) ---------------------------
# One kernel for the three input models: the model is data (Q_MODEL, the same for every
# run of a chunk), read once per hook; the vectorised step is specialised per model
# (step_lanes). Three kernels, one per model, tripled what the generated dispatch
# inlines into the engine's kernel and its compile time with it.
@njit(**_JIT)
def _model(Q):
    return int(Q[Q_MODEL, 0])



@njit(**_JIT)
def init(v, pp, x0, S, Q, P):
    """Fill the lanes of every run from its parameters and initial state; returns
    ``(any_tv, any_sd, n_pinned)``: some run's coefficients vary in time, some run has
    the A2 term, how many magnets rest on their skids."""
    R = pp.shape[0]
    N = 3 * P
    any_tv = False
    any_sd = False
    n_pinned = 0
    for r in range(R):
        p = pp[r]
        Q[Q_LIVE, r] = 1.0
        Q[Q_XMIN, r] = p[XMIN]
        Q[Q_INVT, r] = 1.0 / p[TLAG]
        Q[Q_RES, r] = p[RES]
        Q[Q_KC, r] = p[KC]
        Q[Q_UMAX, r] = p[UMAX]
        Q[Q_INVLC, r] = 1.0 / p[LC]
        Q[Q_RAIL, r] = p[RAIL]
        Q[Q_SKID, r] = p[SKID]
        Q[Q_LIFT, r] = p[LIFT]
        Q[Q_IMAX, r] = p[IMAX]
        Q[Q_MODEL, r] = p[MODEL]
        Q[Q_A11, r] = p[A2_11]
        Q[Q_A12, r] = p[A2_12]
        Q[Q_A21, r] = p[A2_21]
        Q[Q_A22, r] = p[A2_22]
        Q[Q_A2X, r] = p[A2_XREF] * (1.0 - p[A2_FORM])
        Q[Q_A2ON, r] = 1.0 if p[A2_TAU] > 0.0 else 0.0
        if is_time_varying(p):
            any_tv = True
        if p[A2_TAU] > 0.0:
            any_sd = True
        g, k = stage_coeffs(p, 0.0)
        Q[Q_GE0, r] = g
        Q[Q_GE1, r] = g
        Q[Q_GE2, r] = g
        Q[Q_KM0, r] = k
        Q[Q_KM1, r] = k
        Q[Q_KM2, r] = k
        for q in range(P):
            b = Q_SHARED + QP * q
            x = x0[r, 3 * q]
            vel = x0[r, 3 * q + 1]
            i = x0[r, 3 * q + 2]
            S[3 * q, r] = x
            S[3 * q + 1, r] = vel
            S[3 * q + 2, r] = i
            S[2 * N + q, r] = x
            Q[b + QP_U, r] = min(max(i, 0.0), p[IMAX])
            fr = 1.0
            if x >= p[SKID] and vel == 0.0:
                fr = 0.0
                n_pinned += 1
            Q[b + QP_FREE, r] = fr
            a_x = 0.0
            a_v = 0.0
            if p[A2_TAU] > 0.0 and x < p[LIFT]:
                a_x, a_v = a2_terms(p, x, vel)
            d = rhs(int(p[MODEL]), g, k, p[XMIN], 1.0 / p[TLAG], p[RES], p[KC], p[UMAX],
                    1.0 / p[LC],
                    x, vel, i, Q[b + QP_U, r], a_x, a_v, fr, 1.0)
            S[N + 3 * q, r] = d[0]
            S[N + 3 * q + 1, r] = d[1]
            S[N + 3 * q + 2, r] = d[2]
    return any_tv, any_sd, n_pinned


@njit(**_JIT)
def commands(v, cmd, S, Q, P):
    """A new command takes effect: clip to ``[0, current_limit]``; the ideal current
    source's current jumps to it. ``cmd`` has one entry per lane ``p R + r``."""
    R = S.shape[1]
    ideal = _model(Q) == MODEL_CURRENT
    imax = Q[Q_IMAX]
    live = Q[Q_LIVE]
    for p in range(P):  # over row views, runs innermost: vectorised
        u = Q[Q_SHARED + QP * p + QP_U]
        cur = S[3 * p + 2]
        for r in range(R):
            u[r] = min(max(cmd[p * R + r], 0.0), imax[r])
        if ideal:
            for r in range(R):
                cur[r] = u[r] if live[r] == 1.0 else cur[r]


@njit(**_JIT)
def coeffs(v, pp, t, dt, Q):
    """Stage coefficients at ``t``, ``t + dt/2``, ``t + dt`` of the runs whose force or
    mass change with time."""
    h2 = 0.5 * dt
    for r in range(Q.shape[1]):
        p = pp[r]
        if is_time_varying(p):
            Q[Q_GE0, r], Q[Q_KM0, r] = stage_coeffs(p, t)
            Q[Q_GE1, r], Q[Q_KM1, r] = stage_coeffs(p, t + h2)
            Q[Q_GE2, r], Q[Q_KM2, r] = stage_coeffs(p, t + dt)


@njit(**_JIT)
def sd_tau(v, pp, r, S, Q, P):
    """The delay of run ``r``'s delayed-state term now (0: off): on once a magnet has
    lifted off its skids."""
    tau = pp[r, A2_TAU]
    if tau <= 0.0:
        return 0.0
    N = 3 * P
    for p in range(P):
        if S[2 * N + p, r] < Q[Q_LIFT, r]:
            return tau
    return 0.0


@njit(**_JIT)
def sd_input(v, pp, r, k, xd, Q, S, P):
    """Stage ``k`` (0: t, 1: t + dt/2, 2: t + dt) of the A2 term of run ``r`` from its
    state ``xd`` at ``t_k - tau``; a magnet still on its skids gets none."""
    N = 3 * P
    for p in range(P):
        if S[2 * N + p, r] < Q[Q_LIFT, r]:
            ax, av = a2_terms(pp[r], xd[3 * p], xd[3 * p + 1])
            b = Q_SHARED + QP * p + QP_AX0 + 2 * k
            Q[b, r] = ax
            Q[b + 1, r] = av


@njit(**_JIT)
def sd_fixed(v, pp, r):
    """Run ``r``'s delayed-state delay whenever its term is on (0: never): the parameter
    itself, the same throughout the run (:func:`sd_tau` is it or 0)."""
    tau = pp[r, A2_TAU]
    return tau if tau > 0.0 else 0.0


@jit(**LANES)
def _sd_rows(x0, v0, xh, vh, x1, v1, gmin, lift, a11, a12, a21, a22, xoff, on,
             ax0, av0, axh, avh, ax1, av1):
    """The A2 term of one magnet of every run at the three stage times: :func:`a2_terms`
    written out on the lane rows (the same operations in the same order, so the same
    bits), each row a view of its own (noalias: the six written rows are Q's, the rows
    read are other rows of Q, S and the engine's history; see ``engine._noalias``),
    stored through a select: a magnet without the term gets 0, the value its rows hold
    until it lifts (the engine's ``Q`` starts zeroed; only :func:`sd_input`,
    :func:`sd_lanes` and :func:`sd_take` write those rows, each only for a lifted magnet
    whose run has the term; and a lifted magnet stays lifted: ``gmin`` only falls).
    Branch-free and reading no parameter row, the loop vectorises across runs. The three
    stages in one pass read the coefficient rows once (as three calls, one per stage, the
    hook cost a batch about 2.5 ns a step and run, 128 runs, measured alone)."""
    for r in range(ax0.shape[0]):
        lit = (gmin[r] < lift[r]) & (on[r] > 0.0)
        c11 = a11[r]
        c12 = a12[r]
        c21 = a21[r]
        c22 = a22[r]
        xo = xoff[r]
        ex = x0[r] - xo
        nx = c11 * ex + c12 * v0[r]
        nv = c21 * ex + c22 * v0[r]
        ax0[r] = nx if lit else 0.0
        av0[r] = nv if lit else 0.0
        ex = xh[r] - xo
        nx = c11 * ex + c12 * vh[r]
        nv = c21 * ex + c22 * vh[r]
        axh[r] = nx if lit else 0.0
        avh[r] = nv if lit else 0.0
        ex = x1[r] - xo
        nx = c11 * ex + c12 * v1[r]
        nv = c21 * ex + c22 * v1[r]
        ax1[r] = nx if lit else 0.0
        av1[r] = nv if lit else 0.0


@njit(**_JIT)
def _sd_one(X0, XH, X1, Q, S, P):
    """:func:`sd_lanes` for a single run, on scalars: :func:`_sd_rows`'s arithmetic (so
    :func:`a2_terms`'s bits), the three stages in one pass, each coefficient read once
    per point (with three passes of :func:`a2_terms`, the kernel's read of the delayed
    nodes and this hook took 19.5 ns a step, this way 16.5, measured alone). A magnet
    that has not lifted yet keeps the zeros its rows hold (see :func:`_sd_rows`)."""
    N = 3 * P
    if Q[Q_A2ON, 0] > 0.0:
        for p in range(P):
            if S[2 * N + p, 0] < Q[Q_LIFT, 0]:
                c11 = Q[Q_A11, 0]
                c12 = Q[Q_A12, 0]
                c21 = Q[Q_A21, 0]
                c22 = Q[Q_A22, 0]
                xo = Q[Q_A2X, 0]
                b = Q_SHARED + QP * p + QP_AX0
                x = 3 * p
                Q[b, 0], Q[b + 1, 0] = _a2_pair(c11, c12, c21, c22, xo, X0[x, 0], X0[x + 1, 0])
                Q[b + 2, 0], Q[b + 3, 0] = _a2_pair(c11, c12, c21, c22, xo, XH[x, 0],
                                                    XH[x + 1, 0])
                Q[b + 4, 0], Q[b + 5, 0] = _a2_pair(c11, c12, c21, c22, xo, X1[x, 0],
                                                    X1[x + 1, 0])


@njit(**_JIT)
def sd_lanes(v, pp, X0, XH, X1, Q, S, P):
    """:func:`sd_input` for every run at once, all three stages, from the delayed states
    ``X0, XH, X1 (N, R)`` at ``t - tau``, ``t + dt/2 - tau``, ``t + dt - tau``: a magnet
    gets the term once it lifted, in a run whose term is on. A batch calls
    :func:`_sd_rows`; a single run (inlined into the kernel's step loop) keeps its scalar
    code (the call stays in that loop's code, never taken there: inlined, the vectorised
    loops in that loop ran the plain 5 s PD run about 15 % slower, measured over several
    processes)."""
    N = 3 * P
    if S.shape[1] > 1:
        for p in range(P):
            b = Q_SHARED + QP * p + QP_AX0
            _sd_rows(X0[3 * p], X0[3 * p + 1], XH[3 * p], XH[3 * p + 1], X1[3 * p],
                     X1[3 * p + 1], S[2 * N + p], Q[Q_LIFT], Q[Q_A11], Q[Q_A12], Q[Q_A21],
                     Q[Q_A22], Q[Q_A2X], Q[Q_A2ON], Q[b], Q[b + 1], Q[b + 2], Q[b + 3],
                     Q[b + 4], Q[b + 5])
        return
    _sd_one(X0, XH, X1, Q, S, P)


@njit(**_JIT)
def sd_block(v, pp, H, s0, M, jumped, h8, B, S, Q, P):
    """The A2 term of run 0 for ``K`` steps at once, read from the history's slots
    ``s0, s0 + 1, ..`` (see the contract) into column ``k`` of ``B`` (``Q``'s rows): done,
    and True, only where every magnet has lifted and the run has the term, so that each
    of the steps gets it whole (a lifted magnet stays lifted: ``gmin`` only falls); else
    False, nothing written (the engine then asks :func:`sd_lanes` step by step). The
    engine's midpoint and :func:`_sd_one`'s products (:func:`_a2_pair`), so the same
    bits; only the gap and its rate are read, and a node's product serves the step that
    ends on it and the one that starts there."""
    N = 3 * P
    D = 2 * N
    if not Q[Q_A2ON, 0] > 0.0:
        return False
    for p in range(P):
        if not S[2 * N + p, 0] < Q[Q_LIFT, 0]:
            return False
    c11 = Q[Q_A11, 0]
    c12 = Q[Q_A12, 0]
    c21 = Q[Q_A21, 0]
    c22 = Q[Q_A22, 0]
    xo = Q[Q_A2X, 0]
    K = B.shape[1]
    for p in range(P):
        b = Q_SHARED + QP * p + QP_AX0
        x = 3 * p
        ax0 = B[b]
        av0 = B[b + 1]
        axh = B[b + 2]
        avh = B[b + 3]
        ax1 = B[b + 4]
        av1 = B[b + 5]
        s = s0
        h0 = H[s]  # a slot's rows as a view (4N, 1): an index is one add, not a product
        nx, nv = _a2_pair(c11, c12, c21, c22, xo, h0[x, 0], h0[x + 1, 0])
        # a node's before-jump values and derivatives, carried to the step that starts
        # there (read again only where something jumped at it)
        y0x, d0x, y0v, d0v = h0[x, 0], h0[x + D, 0], h0[x + 1, 0], h0[x + 1 + D, 0]
        for k in range(K):
            s1 = s + 1
            if s1 == M:
                s1 = 0
            h1 = H[s1]
            if jumped[s]:
                j = x + N
                y0x, d0x, y0v, d0v = h0[j, 0], h0[j + D, 0], h0[j + 1, 0], h0[j + 1 + D, 0]
            y1x, d1x, y1v, d1v = h1[x, 0], h1[x + D, 0], h1[x + 1, 0], h1[x + 1 + D, 0]
            xh = midpoint(y0x, d0x, y1x, d1x, h8)
            vh = midpoint(y0v, d0v, y1v, d1v, h8)
            ax0[k] = nx
            av0[k] = nv
            axh[k], avh[k] = _a2_pair(c11, c12, c21, c22, xo, xh, vh)
            nx, nv = _a2_pair(c11, c12, c21, c22, xo, y1x, y1v)
            ax1[k] = nx
            av1[k] = nv
            y0x, d0x, y0v, d0v = y1x, d1x, y1v, d1v
            s = s1
            h0 = h1
    return True


@njit(**_JIT)
def sd_take(v, B, k, Q, P):
    """Step ``k``'s A2 inputs, as :func:`sd_block` wrote them, into run 0's rows."""
    for p in range(P):
        b = Q_SHARED + QP * p + QP_AX0
        for i in range(6):
            Q[b + i, 0] = B[b + i, k]


@njit(**_JIT)
def unpin(v, S, Q, P, flag):
    """Free the resting magnets whose force now exceeds their weight (before a step),
    each with its first stage afresh; flags their runs and returns how many lifted off."""
    n = 0
    model = _model(Q)
    for r in range(S.shape[1]):
        flag[r] = 0
        if Q[Q_LIVE, r] != 1.0:
            continue
        for p in range(P):
            b = Q_SHARED + QP * p
            if Q[b + QP_FREE, r] == 0.0 and skid_accel(
                    Q[Q_GE0, r], Q[Q_KM0, r], Q[Q_XMIN, r], S[3 * p, r], S[3 * p + 2, r]) < 0.0:
                Q[b + QP_FREE, r] = 1.0
                _first_point(model, S, Q, P, r, p, False)
                flag[r] = 1
                n += 1
    return n


@njit(**_JIT)
def first_stage(v, S, Q, P, r):
    """The first stage of run ``r`` afresh (after something in it jumped)."""
    _first(_model(Q), S, Q, P, r)


@njit(**_JIT)
def first_stage_lanes(v, S, Q, P):
    """The first stage of every run afresh (a command switch)."""
    _first_lanes(_model(Q), S, Q, P)


@njit(**_JIT)
def step_one(v, plain, dt, S, Q, P):
    """One RK4 step of run 0 (a single-run chunk: inlined, no call per step). The ideal
    current source, the commonest model, has a step of its own for either value of
    ``plain``, compiled for it (the same operations, so the same bits: the generic step
    adds -0.0 where ``plain``, which changes no bit): with the model and ``plain`` read at
    run time, the step alone took 22.7 ms for 500 000 steps, compiled for them 17.0 ms
    (plain) and 17.8 ms (not plain: here the A2 term), measured alone, one magnet; the
    steps of the 5 s PD run from 9 mm (that run with the law at 100 Hz, so that its steps
    dominate) took 23.6-24.5 ms before, 20.4-23.0 after (minimum of 25 runs, processes
    in turns; 18.9-19.6 ms with the select of :func:`rhs`). The price: two more copies of the
    held-current step in the compiled code (see :func:`_point_rk4`), part of the 6 %
    the engine's first compile grew with this change and the inlined tick phases."""
    model = _model(Q)
    if model == MODEL_CURRENT:
        if plain:
            return _step_run(MODEL_CURRENT, True, dt, S, Q, P, 0)
        return _step_run(MODEL_CURRENT, False, dt, S, Q, P, 0)
    return _step_run(model, plain, dt, S, Q, P, 0)


@njit(**_JIT)
def _steps(model, plain, blk, dt, n, k, S, Q, P, B, W, w, L):
    """:func:`steps_one` for one input model, with or without the term's inputs and for
    a number of points (constants where :func:`steps_one` calls it for the commonest
    cases: then LLVM keeps no per-point loop and no dead pointers in the step)."""
    N = 3 * P
    b = Q_SHARED
    for i in range(n):
        if blk and P == 1:  # one magnet: the step's inputs read where sd_block put them
            # (their rows of Q are written only for a step that flags, for resolve)
            nflag = _step_point_in(model, plain, dt, S, Q, 1, 0, 0, B[b + QP_AXH, k + i],
                                   B[b + QP_AVH, k + i], B[b + QP_AX1, k + i],
                                   B[b + QP_AV1, k + i])
            if nflag > 0:
                sd_take(0, B, k + i, Q, P)
        else:
            if blk:
                sd_take(0, B, k + i, Q, P)
            nflag = _step_run(model, plain, dt, S, Q, P, 0)
        if nflag > 0:
            return i, nflag
        w += 1
        if w == L:
            w = 0
        for q in range(N):
            W[w, q, 0] = S[q, 0]
            W[w, 2 * N + q, 0] = S[N + q, 0]
    return n, np.int64(0)


@njit(**_JIT)
def steps_one(v, plain, dt, n, k, S, Q, P, B, blk, W, w, L):
    """Up to ``n`` steps of run 0 in which nothing but the step happens (the hook's
    contract: :mod:`._base`), in loops compiled for the ideal current source with one
    magnet (with and without the A2 term, and taking it a period at a time), so that no
    other model's step shares their registers; every other case in one general loop.
    Counted with callgrind on the 1 s PD run: inside the engine's step loop a step
    executed 327 instructions, about 70 of them the RK4's arithmetic."""
    model = _model(Q)
    if model == MODEL_CURRENT and P == 1:
        if plain:
            return _steps(MODEL_CURRENT, True, False, dt, n, k, S, Q, 1, B, W, w, L)
        if blk:
            return _steps(MODEL_CURRENT, False, True, dt, n, k, S, Q, 1, B, W, w, L)
        return _steps(MODEL_CURRENT, False, False, dt, n, k, S, Q, 1, B, W, w, L)
    return _steps(model, plain, blk, dt, n, k, S, Q, P, B, W, w, L)


@njit(**_JIT)
def step_lanes(v, plain, dt, S, Q, P):
    """One RK4 step of every run of the chunk (the specialised, vectorised step);
    returns how many magnets flagged an event."""
    model = _model(Q)
    if plain:
        if model == MODEL_CURRENT:
            return _lanes_current_plain(dt, S, Q, P)
        if model == MODEL_CURRENT_LAG:
            return _lanes_lag_plain(dt, S, Q, P)
        return _lanes_voltage_plain(dt, S, Q, P)
    if model == MODEL_CURRENT:
        return _lanes_current(dt, S, Q, P)
    if model == MODEL_CURRENT_LAG:
        return _lanes_lag(dt, S, Q, P)
    return _lanes_voltage(dt, S, Q, P)


@njit(**_JIT)
def flags(v, dt, W, ws, b0, S, Q, P, flag):
    """Flag the live runs with a magnet on the rail, or on the skids while free, or a
    non-finite state (called when the step counted some)."""
    coil = _model(Q) == MODEL_VOLTAGE
    for r in range(S.shape[1]):
        f = 0
        for p in range(P):
            f += _is_event(S[3 * p, r], S[3 * p + 1, r], S[3 * p + 2, r], Q[Q_RAIL, r],
                           Q[Q_SKID, r], Q[Q_SHARED + QP * p + QP_FREE, r], Q[Q_LIVE, r],
                           coil, dt)
            if coil:
                b = Q_SHARED + QP * p
                f += int((clip_region(W[ws, b0 + 3 * p + 2, r], Q[b + QP_U, r], Q[Q_RES, r],
                                      Q[Q_KC, r], Q[Q_UMAX, r])
                          != clip_region(S[3 * p + 2, r], Q[b + QP_U, r], Q[Q_RES, r], Q[Q_KC, r],
                                         Q[Q_UMAX, r])) & (Q[Q_LIVE, r] > 0.0))
        flag[r] = f


# ---- a contact inside a step, integrated again finely ---------------------------------
# The step that crosses the rail or the skids went past them: its last stages saw the
# 1/x^2 force far inside the limit (floored at XMIN), so neither its end state nor an
# interpolant through it says how the magnet arrived (measured before this was done, the
# ideal current source, PD at 30 ms delay: impact speed -24 / -19 / -652 m/s at dt 10 /
# 50 / 250 us; the voltage model +6e7 m/s and 4e7 A at 250 us). The step is integrated
# again from its start with m = 1, 2, 4 .. CONTACT_MAX_SUB substeps (the stage
# coefficients and A2 inputs, known at the step's fractions 0, 1/2 and 1, interpolated by
# the quadratic through them; exact where they are constant) until the located time and
# the state there agree between m and 2m; the crossing is bisected inside the substep
# that makes it.
CONTACT_MAX_SUB = 4096
NEAR_RAIL = 0.1  # a step closing more than this share of the gap left is integrated again
CONTACT_TOL_TIME = 1e-9  # of the step
CONTACT_TOL_REL = 1e-6  # of the velocity and current at contact


@njit(**_JIT)
def lagrange3(y0, yh, y1, s):
    """The quadratic through a step's stage values at fractions 0, 1/2 and 1, at fraction
    ``s`` (a constant stays bit for bit itself)."""
    if y0 == yh and yh == y1:
        return y0
    return 2.0 * (s - 0.5) * (s - 1.0) * y0 - 4.0 * s * (s - 1.0) * yh \
        + 2.0 * s * (s - 0.5) * y1


@njit(cache=True, error_model="numpy")
def _sub_step(model, Q, r, p, dt, s0, h, x, k1):
    """One RK4 step of ``h`` (a fraction of the step ``dt``) of magnet ``p`` of run ``r``
    from the fraction ``s0``, state ``x`` with first stage ``k1``; ``(x_new, rhs there)``."""
    b = Q_SHARED + QP * p
    sh = s0 + 0.5 * h
    s1 = s0 + h
    ge1 = lagrange3(Q[Q_GE0, r], Q[Q_GE1, r], Q[Q_GE2, r], sh)
    km1 = lagrange3(Q[Q_KM0, r], Q[Q_KM1, r], Q[Q_KM2, r], sh)
    ge2 = lagrange3(Q[Q_GE0, r], Q[Q_GE1, r], Q[Q_GE2, r], s1)
    km2 = lagrange3(Q[Q_KM0, r], Q[Q_KM1, r], Q[Q_KM2, r], s1)
    axh = lagrange3(Q[b + QP_AX0, r], Q[b + QP_AXH, r], Q[b + QP_AX1, r], sh)
    avh = lagrange3(Q[b + QP_AV0, r], Q[b + QP_AVH, r], Q[b + QP_AV1, r], sh)
    ax1 = lagrange3(Q[b + QP_AX0, r], Q[b + QP_AXH, r], Q[b + QP_AX1, r], s1)
    av1 = lagrange3(Q[b + QP_AV0, r], Q[b + QP_AVH, r], Q[b + QP_AV1, r], s1)
    return _point_rk4(model, False, h * dt, ge1, km1, ge2, km2, Q[Q_XMIN, r], Q[Q_INVT, r],
                      Q[Q_RES, r], Q[Q_KC, r], Q[Q_UMAX, r], Q[Q_INVLC, r], Q[b + QP_U, r],
                      axh, avh, ax1, av1, Q[b + QP_FREE, r], Q[Q_LIVE, r], x, k1)


@njit(cache=True, error_model="numpy")
def _start(W, ws, b0, N, p, r):
    x = (W[ws, b0 + 3 * p, r], W[ws, b0 + 3 * p + 1, r], W[ws, b0 + 3 * p + 2, r])
    k = (W[ws, b0 + 2 * N + 3 * p, r], W[ws, b0 + 2 * N + 3 * p + 1, r],
         W[ws, b0 + 2 * N + 3 * p + 2, r])
    return x, k


@njit(cache=True, error_model="numpy")
def _locate_fine(model, W, ws, b0, Q, P, r, p, m, ci, level, down, dt):
    """Magnet ``p`` integrated over the step in ``m`` substeps: ``(found, fraction, state)``
    at the first crossing of ``level`` by its state component ``ci`` (``down``: falling
    to it), or ``(False, 1, end state)``."""
    x, k = _start(W, ws, b0, 3 * P, p, r)
    h = 1.0 / m
    for j in range(m):
        s0 = j * h
        xn, kn = _sub_step(model, Q, r, p, dt, s0, h, x, k)
        if (xn[ci] <= level) if down else (xn[ci] >= level):
            lo, hi = 0.0, 1.0
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                xm, _k = _sub_step(model, Q, r, p, dt, s0, mid * h, x, k)
                if (xm[ci] <= level) if down else (xm[ci] >= level):
                    hi = mid
                else:
                    lo = mid
            xe, _k = _sub_step(model, Q, r, p, dt, s0, hi * h, x, k)
            return True, s0 + hi * h, xe
        x, k = xn, kn
    return False, 1.0, x


@njit(cache=True, error_model="numpy")
def _advance_fine(model, W, ws, b0, Q, P, r, p, m, th, dt):
    """Magnet ``p``'s state at the fraction ``th`` of the step, in substeps of ``1/m``."""
    x, k = _start(W, ws, b0, 3 * P, p, r)
    h = 1.0 / m
    j = 0
    while (j + 1) * h <= th:
        x, k = _sub_step(model, Q, r, p, dt, j * h, h, x, k)
        j += 1
    rest = th - j * h
    if rest > 0.0:
        x, k = _sub_step(model, Q, r, p, dt, j * h, rest, x, k)
    return x


@njit(cache=True, error_model="numpy")
def _close(a, b):
    return abs(a - b) <= CONTACT_TOL_REL * max(abs(a), abs(b)) + 1e-12


@njit(cache=True, error_model="numpy")
def contact_fine(model, W, ws, b0, Q, P, r, p, ci, level, down, dt):
    """``(found, fraction, state, m)``: the crossing of ``level`` by state component
    ``ci`` of magnet ``p`` inside the step, with the substeps doubled until two agree
    (see ``CONTACT_MAX_SUB``)."""
    m = 1
    ok, th, xe = _locate_fine(model, W, ws, b0, Q, P, r, p, m, ci, level, down, dt)
    while m < CONTACT_MAX_SUB:
        m *= 2
        ok2, th2, xe2 = _locate_fine(model, W, ws, b0, Q, P, r, p, m, ci, level, down, dt)
        # (a crossing inside the first substep at both m is the same single RK4 step of
        # the same size both times: agreement there proves nothing)
        same = ok2 == ok and th2 * m >= 1.0 and abs(th2 - th) <= CONTACT_TOL_TIME \
            and _close(xe[1], xe2[1]) and _close(xe[2], xe2[2])
        ok, th, xe = ok2, th2, xe2
        if same:
            break
    return ok, th, xe, m


@njit(cache=True, error_model="numpy")
def _split(model, W, ws, b0, S, Q, P, r, p, dt, level, down, floor):
    """Magnet ``p``'s step split where its current crosses ``level`` (``down``: falling
    to it): the crossing located as a contact is (fine substeps), the rest of the step
    one RK4 step from there (``floor``: with the current put exactly at ``level``); the
    end state and its first stage replace the step's."""
    ok, th, xe, m = contact_fine(model, W, ws, b0, Q, P, r, p, 2, level, down, dt)
    if ok and th < 1.0:
        b = Q_SHARED + QP * p
        x = (xe[0], xe[1], level if floor else xe[2])
        c = _c(model, Q, r, b, lagrange3(Q[Q_GE0, r], Q[Q_GE1, r], Q[Q_GE2, r], th),
               lagrange3(Q[Q_KM0, r], Q[Q_KM1, r], Q[Q_KM2, r], th),
               lagrange3(Q[b + QP_AX0, r], Q[b + QP_AXH, r], Q[b + QP_AX1, r], th),
               lagrange3(Q[b + QP_AV0, r], Q[b + QP_AVH, r], Q[b + QP_AV1, r], th),
               Q[b + QP_FREE, r], Q[Q_LIVE, r])
        xe, _k = _sub_step(model, Q, r, p, dt, th, 1.0 - th, x, _rhs_lane(c, x))
    S[3 * p, r] = xe[0]
    S[3 * p + 1, r] = xe[1]
    S[3 * p + 2, r] = max(xe[2], 0.0)
    _first_point(model, S, Q, P, r, p, True)


@njit(cache=True, error_model="numpy")
def _current_floor(model, W, ws, b0, S, Q, P, r, p, dt):
    """The coil current of magnet ``p`` fell below zero in this step (the voltage model):
    the chopper cannot reverse it. Split at the zero crossing; from there the current
    starts exactly at 0, where the right-hand side holds it while the drive pulls it
    down."""
    _split(model, W, ws, b0, S, Q, P, r, p, dt, 0.0, True, True)


@njit(cache=True, error_model="numpy")
def _clip_split(model, W, ws, b0, S, Q, P, r, p, dt):
    """The chopper's drive of magnet ``p`` entered or left its clip ``|u| = u_max`` in
    this step, a kink of the right-hand side across which RK4 falls to low order
    (measured before this split: errors shrinking 2-4x, not 16x, per halving of dt).
    Split at the first crossing of the current through the clip's level (the drive
    ``u`` falls as the current rises)."""
    b = Q_SHARED + QP * p
    u = Q[b + QP_U, r]
    res = Q[Q_RES, r]
    kc = Q[Q_KC, r]
    umax = Q[Q_UMAX, r]
    i0 = W[ws, b0 + 3 * p + 2, r]
    z0 = clip_region(i0, u, res, kc, umax)
    z1 = clip_region(S[3 * p + 2, r], u, res, kc, umax)
    if z0 == z1 or kc <= 0.0:
        return
    up = z1 > z0  # the current rose through the level
    plus = (z0 == 0) if up else (z0 == 1)  # the first level crossed: u = +u_max (or -u_max)
    lvl = (res * u + kc * u - (umax if plus else -umax)) / kc
    _split(model, W, ws, b0, S, Q, P, r, p, dt, lvl, not up, False)


@njit(**_JIT)
def resolve(v, r, t, dt, W, ws, b0, S, Q, P):
    """What a flagged (finite) run ``r`` does after the step from ``t``.

    A magnet that touches its skids before it ever lifted lands inelastically: it
    rests there again and the run goes on. A magnet that touches the rail, or its skids
    once lifted, ends the run: the step is integrated again finely from its start
    (``W[ws]``: values from row ``b0``, first stage ``2N`` rows further; see
    :func:`contact_fine`) and every magnet's state is put at the first located contact,
    the touching one exactly at its limit. Where the fine integration finds no contact
    in this step (the coarse step overshot), the magnet takes the fine state at the
    step's end and the run goes on. Without a contact, the voltage model's magnets whose
    current fell below zero or whose chopper drive entered or left its clip have their
    step split there (:func:`_current_floor`, :func:`_clip_split`). Returns ``(code,
    t_event, n)``: code 0 (go on; ``n`` magnets landed) or the contact status with the
    touching magnet ``n``.
    """
    N = 3 * P
    model = _model(Q)
    rail = Q[Q_RAIL, r]
    skid = Q[Q_SKID, r]
    lift = Q[Q_LIFT, r]
    landed = 0
    best = 2.0
    hit = -1
    code = 0
    level = 0.0
    m_hit = 1
    x_hit = (0.0, 0.0, 0.0)
    mask = np.int64(0)  # points that landed in this step (P <= 64)
    for p in range(P):
        b = Q_SHARED + QP * p
        x = S[3 * p, r]
        fr = Q[b + QP_FREE, r]
        if fr > 0.0 and x >= skid and S[2 * N + p, r] >= lift:
            # not lifted yet: an inelastic landing, it rests on the skids again
            S[3 * p, r] = skid
            S[3 * p + 1, r] = 0.0
            Q[b + QP_FREE, r] = 0.0
            _first_point(model, S, Q, P, r, p, True)
            landed += 1
            mask |= np.int64(1) << np.int64(p)
            continue
        if on_rail(x, S[3 * p + 1, r], rail, dt):
            lv = rail
            c = EL.ST_RAIL
        elif fr > 0.0 and x >= skid:
            lv = skid
            c = EL.ST_SKID
        else:
            continue
        ok, th, xe, m = contact_fine(model, W, ws, b0, Q, P, r, p, 0, lv, c == EL.ST_RAIL, dt)
        if not ok:  # the coarse step overshot: the fine end state, and the run goes on
            S[3 * p, r] = xe[0]
            S[3 * p + 1, r] = xe[1]
            S[3 * p + 2, r] = xe[2]
            _first_point(model, S, Q, P, r, p, True)
            continue
        if th < best:
            best = th
            hit = p
            code = c
            level = lv
            m_hit = m
            x_hit = xe
    if hit < 0:
        if model == MODEL_VOLTAGE:
            for p in range(P):
                if (mask >> np.int64(p)) & np.int64(1):
                    continue
                if S[3 * p + 2, r] < 0.0:
                    _current_floor(model, W, ws, b0, S, Q, P, r, p, dt)
                else:
                    _clip_split(model, W, ws, b0, S, Q, P, r, p, dt)
        return 0, t, landed
    for p in range(P):  # every magnet at the located instant (a landed one where it landed)
        if (mask >> np.int64(p)) & np.int64(1):
            continue
        xe = x_hit if p == hit else _advance_fine(model, W, ws, b0, Q, P, r, p, m_hit, best, dt)
        for c in range(3):
            S[3 * p + c, r] = xe[c]
    S[3 * hit, r] = level
    return code, t + best * dt, hit


@njit(**_JIT)
def outputs(v, j, XD, Q, Y, l0, P):
    """Measured gap, gap rate and current of point ``j`` from the (delayed) states
    ``XD`` of every run, into lanes ``l0 ..`` of ``Y``."""
    for r in range(XD.shape[1]):
        Y[0, l0 + r] = XD[3 * j, r]
        Y[1, l0 + r] = XD[3 * j + 1, r]
        Y[2, l0 + r] = XD[3 * j + 2, r]
