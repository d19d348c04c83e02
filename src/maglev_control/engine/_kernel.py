"""The compiled sampled-data simulation kernel (numba, nopython, cached).

:func:`run_chunk` advances ``R`` runs in lockstep: they share the time grid (dt,
controller period, actuation delay, duration), the plant model and the controller
law, and differ in everything else (parameters, initial state, targets, gains,
delays, noise). A run has ``P >= 1`` levitation points, each with its own
controller instance, measurement delay and actuation: the controllers work on
*lanes* ``l = p R + r``. The engine (``api._run_compiled``) splits a batch into chunks
and runs them on numba's thread count of Python threads (the kernel lets go of the
GIL); a single simulation is a chunk of one.

One controller tick ``j`` (time ``t_j = j T``), in named phases:

1. **measure** (:func:`_measure`): each point's measurement is the plant state at
   ``t_j - age`` read from the history (exact at step nodes, cubic Hermite in
   between), turned into gap, gap rate and current by the plant's ``outputs`` hook,
   plus counter-based Gaussian noise and quantisation;
2. **control** (:func:`_control`): the generated dispatch runs the controller law on
   every lane; a non-finite command ends its run (``diverged``);
3. **record** (:func:`_record`);
4. **advance**: ``T/dt`` steps (the inner loop of :func:`_run_ticks`), each: the
   command queued ``k_act`` steps earlier takes effect when its time comes (zero-order
   hold, actuation delay) with the plant's first stage afresh, time-varying
   coefficients, the delayed-state term (:func:`_delayed_state`; a single run's a
   period at a time where it can, see the plug's ``sd_block``), supports released,
   history stores, the plant's RK4 step (a single run's steps in which nothing else
   happens in stretches, :func:`_stretch`: the plug's ``steps_one`` loop), and **events**
   (:func:`_events`): a contact located inside the step ends its run; a non-finite
   state restores the step start and ends it ``diverged``.

The plant and the controller are reached only through the dispatch functions below
(``plant_*``, ``controller_update``), which :mod:`._dispatch` generates from the
registries and sets before the first compilation. The plant hooks' contract is in
:mod:`maglev_control.plants._base`.

History: for every step node ``n`` the ring stores the state just before any jump
at that node (rows ``0..N-1``), just after it (rows ``N..2N-1``, stored only where
something jumped), and the right-hand sides with the old and the new command (rows
``2N..``), so interpolation on ``[t_n, t_n+1]`` uses node ``n``'s after-jump values
and node ``n+1``'s before-jump ones and stays fourth order across command switches.
The end-of-step right-hand side doubles as the next step's first stage (FSAL) when
nothing switched. When the runs of a chunk share their ages and have no
delayed-state term, only the nodes a measurement will read reach the ring (marked
a few ticks ahead); every step works on a pair of nodes that stays in the L1 cache.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from . import _layout as EL
from ._noalias import NoAliasCompiler
from ._rk4 import midpoint
from ._rng import normal

_OPTS = dict(cache=True, error_model="numpy", nogil=True)
_INL = dict(cache=True, error_model="numpy", inline="always")
# The tick loop and its phases are compiled without numba's reference counting
# (``_nrt=False``, a flag numba's own string helpers are compiled with): they take arrays, and with
# reference counting every array argument cost two atomic operations per call that numba
# could not prune across the phases' loops (measured: a phase taking a tuple of 8 arrays,
# 91 ns per call with, 1.5 ns without). They allocate nothing, so they need none: the
# arrays are made by run_chunk, which owns them (a compiled law must not allocate
# either). Measure and control are inlined into the tick loop (a run ending on a bad
# command is a call of its own, ``_bad_commands``); a batch's records (``_record``) and
# history stores (``_store``), events and the delayed-state term's general path
# (``_delayed_state``) are functions of their own. A call's cost grows with its array
# arguments (numba passes each array's fields): negligible per run of a chunk of many,
# not for a single run. Measured on the 5 s PD run (dt 10 us, 10 kHz): recording
# through ``_record`` cost it 50 ns a tick, so a single run's record is inlined; with
# measure and control as calls (about 30 arrays each), the ticks' share of the run (the
# run at 10 kHz less the run at 100 Hz, minimum of 25 in a process, three processes in
# turns) was 15-16 ms, inlined 5.5-5.8 ms (the whole run 39-41 -> 26-27 ms, with the
# magnet's single-run step compiled for its model, see ``plants._magnet.step_one``). A
# batch of 128 PD runs on one thread was unchanged (3.74-4.24 against 4.07-4.22 ms a
# run, minimum of 9, three processes each), and the first compile grew by 6 % (508
# against 481 s, both compiling at once). (Inlining measure, control and record had
# once been tried for the batch, which was no faster, and compiled 88 instead of 81 s.)
_PHASE = dict(cache=True, error_model="numpy", nogil=True, _nrt=False)

_STAGE = 32  # records staged per block before they are copied out (see _record)

#: The time grid and the chunk's dimensions (ints but ``dt``).
Grid = namedtuple("Grid", ["n_ticks", "spt", "dt", "k_act", "rec_every", "ring", "n_points",
                           "n_state", "n_srows", "n_q"])
#: Per-run inputs, first axis the run: plant parameters ``pp (R, .)``, initial state
#: ``x0 (R, N)``, per point ``(R, P, .)``: controller parameters ``cp`` and state ``cs``
#: (written back at the end), targets ``ref (R, P)``, sensor settings ``sens (R, P, 6)``,
#: noise streams ``seeds (R, P)``; ``ages (Ra, P, Ta)`` with ``Ra`` 1 (shared by the
#: runs) or R and ``Ta`` 1 (constant) or the number of ticks; ``orow (P, K)`` the state
#: rows each point's outputs read.
Inputs = namedtuple("Inputs", ["pp", "x0", "cp", "cs", "ref", "ages", "sens", "seeds",
                               "orow"])
#: Outputs, filled in place: records ``time (R, n)``, ``state (R, n, N)``, per point
#: ``meas (R, n, P, 3)``, ``cmd``, ``age (R, n, P)``, ``sig (R, n, P, nsig)``; per run
#: ``status``, ``t_end``, ``n_valid`` (records written) and ``where`` (the point of the
#: event that ended it, -1: none).
Outputs = namedtuple("Outputs", ["time", "state", "meas", "cmd", "age", "sig", "status",
                                 "t_end", "n_valid", "where"])
# working arrays (made inside the kernel)
_Plant = namedtuple("_Plant", ["S", "Q", "flag", "x0T", "XD", "xd", "XA", "QB"])
_Ctl = namedtuple("_Ctl", ["cp", "cs", "sig", "Y", "cmd", "age", "ref", "queue"])
_Hist = namedtuple("_Hist", ["H", "B", "jumped", "need"])
_Rec = namedtuple("_Rec", ["stg", "stg_t", "ridx"])
# the loop's counters, one int64 array the phases update in place (as values passed and
# returned, numba compiled each phase twice: for a literal 0 and for int64)
_FILL, _LIVE, _PINNED = 0, 1, 2  # records staged, runs going on, points resting


# ---- the generated dispatch (set by engine._dispatch before the first compilation) ----
def _unsealed(*args):  # pragma: no cover - replaced before any compilation
    raise RuntimeError("the compiled kernel is used through engine._dispatch.sealed_kernel()")


#: the kernel's compiled entry points and phases that inline the generated dispatch
#: (cached per registry tables; ``_measure`` and ``_control`` are inlined into
#: ``_run_ticks`` and listed as they were phases of their own)
SEALED = ("run_chunk", "_run_ticks", "_measure", "_control", "_stretch", "_sd_block",
          "_delayed_state", "_events", "plant_setup", "plant_command", "plant_advance")

controller_update = plant_init = plant_commands = plant_coeffs = plant_sd_tau = \
    plant_sd_fixed = plant_sd_input = plant_sd_lanes = plant_sd_block = plant_sd_take = \
    plant_unpin = plant_first_stage = \
    plant_first_stage_lanes = plant_step_one = plant_step_lanes = plant_flags = \
    plant_resolve = plant_outputs = plant_steps_one = _unsealed


# ---- history --------------------------------------------------------------------------
@njit(**_INL)
def _weights(qf, M, dt, jumped, N):
    """Where step position ``qf`` lies in the ring, and its Hermite weights.

    Returns ``(kind, s0, s1, w00, w10, w01, w11, b0)``: kind 0 = before the start
    (initial state), 1 = exactly node ``s0``, 2 = inside ``[s0, s1]``; ``b0`` is where
    the left node's after-jump values live (``XP = N`` if something jumped there, else
    they equal the before-jump ones at ``XM = 0`` and were not stored twice).
    """
    if qf <= 0.0:
        return 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0
    nr = math.floor(qf + 0.5)
    if abs(qf - nr) <= 1e-7:
        return 1, int(nr) % M, 0, 0.0, 0.0, 0.0, 0.0, 0
    n = int(math.floor(qf))
    th = qf - n
    th2 = th * th
    th3 = th2 * th
    s0 = n % M
    s1 = s0 + 1
    if s1 == M:
        s1 = 0
    # the same basis as _rk4.hermite, derivative weights scaled by the step
    return (2, s0, s1, 2.0 * th3 - 3.0 * th2 + 1.0, (th3 - 2.0 * th2 + th) * dt,
            -2.0 * th3 + 3.0 * th2, (th3 - th2) * dt, N if jumped[s0] else 0)


@njit(**_INL)
def _interp(H, r, x0T, c, w, D):
    """Component ``c`` of run ``r``'s state at the position ``w`` (derivatives ``D`` rows
    after the values)."""
    kind = w[0]
    if kind == 0:
        return x0T[c, r]
    if kind == 1:
        return H[w[1], c, r]
    s0 = w[1]
    s1 = w[2]
    b0 = w[7]
    return (w[3] * H[s0, b0 + c, r] + w[4] * H[s0, b0 + D + c, r] + w[5] * H[s1, c, r]
            + w[6] * H[s1, D + c, r])


@njit(**_INL)
def _interp_lanes(H, x0T, c, w, D, out):
    """Component ``c`` of every run at one shared position ``w`` (vectorisable)."""
    kind = w[0]
    R = out.shape[0]
    if kind == 0:
        for r in range(R):
            out[r] = x0T[c, r]
    elif kind == 1:
        s0 = w[1]
        for r in range(R):
            out[r] = H[s0, c, r]
    else:
        s0 = w[1]
        s1 = w[2]
        b0 = w[7]
        for r in range(R):
            out[r] = (w[3] * H[s0, b0 + c, r] + w[4] * H[s0, b0 + D + c, r]
                      + w[5] * H[s1, c, r] + w[6] * H[s1, D + c, r])


@njit(**_PHASE)
def _store(H, slot, base, S, N):
    """History node ``slot``: the values (rows ``0..N-1`` of ``S``) at ``base``, the first
    stage (rows ``N..2N-1``) at ``base + 2N``. Not inlined: inlined, its loop is not
    vectorised."""
    Hs = H[slot]
    for q in range(N):
        src = S[q]
        dst = Hs[base + q]
        dsrc = S[N + q]
        ddst = Hs[base + 2 * N + q]
        for r in range(src.shape[0]):
            dst[r] = src[r]
            ddst[r] = dsrc[r]


@njit(**_INL)
def _store_node(H, slot, base, S, N, R):
    if R == 1:  # scalar stores, inlined (nothing to vectorise for one run)
        for q in range(N):
            H[slot, base + q, 0] = S[q, 0]
            H[slot, base + 2 * N + q, 0] = S[N + q, 0]
    else:
        _store(H, slot, base, S, N)


@njit(**_INL)
def _copy_node(H, slot, B, ws, base, derivs, N):
    """Copy history node ``ws`` of ``B`` (values at ``base``, and with ``derivs`` the
    first stage at ``base + 2N``) into node ``slot`` of ``H``. Inlined: it runs once per
    tick, and a call (reference counts of its arrays) cost a single run more."""
    for q in range(N):
        src = B[ws, base + q]
        dst = H[slot, base + q]
        for r in range(src.shape[0]):
            dst[r] = src[r]
    if derivs:
        for q in range(N):
            src = B[ws, base + 2 * N + q]
            dst = H[slot, base + 2 * N + q]
            for r in range(src.shape[0]):
                dst[r] = src[r]


@njit(**_INL)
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


@njit(**_INL)
def _mark_tick(need, M, ages, ja, spt, inv_dt, P):
    Ta = ages.shape[2]
    for p in range(P):
        _mark(need, M, ja * spt - ages[0, p, ja if Ta > 1 else 0] * inv_dt)


# ---- records ----------------------------------------------------------------------------
@njit(**_INL)
def _final_record(O, r, t, S, N, ctl, P, R, nsig, ridx):
    """Record ``k = ridx[r]`` of run ``r`` at time ``t``: its state now and each point's
    measurement, command, age and signals of this tick."""
    k = ridx[r]
    O.time[r, k] = t
    for c in range(N):
        O.state[r, k, c] = S[c, r]
    for p in range(P):
        lane = p * R + r
        for c in range(3):
            O.meas[r, k, p, c] = ctl.Y[c, lane]
        O.cmd[r, k, p] = ctl.cmd[lane]
        O.age[r, k, p] = ctl.age[lane]
        for c in range(nsig):
            O.sig[r, k, p, c] = ctl.sig[c, lane]
    ridx[r] = k + 1


@njit(**_INL)
def _flush_run(O, r, nfill, rec, N, P, nsig):
    """Copy run ``r``'s ``nfill`` staged records to its output rows (the last ones
    counted in ``rec.ridx[r]``)."""
    k0 = rec.ridx[r] - nfill
    W = 5 + nsig
    for b in range(nfill):
        k = k0 + b
        O.time[r, k] = rec.stg_t[b]
        for c in range(N):
            O.state[r, k, c] = rec.stg[b, c, r]
        for p in range(P):
            o = N + p * W
            for c in range(3):
                O.meas[r, k, p, c] = rec.stg[b, o + c, r]
            O.cmd[r, k, p] = rec.stg[b, o + 3, r]
            O.age[r, k, p] = rec.stg[b, o + 4, r]
            for c in range(nsig):
                O.sig[r, k, p, c] = rec.stg[b, o + 5 + c, r]


@njit(**_PHASE)
def _record(O, tj, S, N, ctl, P, R, nsig, rec, cnt, live):
    """Record tick ``tj`` of every live run of a chunk of several (one run records in
    place, see ``_run_ticks``)."""
    nfill = cnt[_FILL]
    # staged across runs, copied out per run a block at a time: written directly, every
    # record touches a page per run and output array (measured: recording every tick
    # cost 55 ns per record and run at 160 runs)
    W = 5 + nsig
    rec.stg_t[nfill] = tj
    stg = rec.stg[nfill]
    for c in range(N):
        for r in range(R):
            stg[c, r] = S[c, r]
    for p in range(P):
        o = N + p * W
        l0 = p * R
        for c in range(3):
            for r in range(R):
                stg[o + c, r] = ctl.Y[c, l0 + r]
        for r in range(R):
            stg[o + 3, r] = ctl.cmd[l0 + r]
            stg[o + 4, r] = ctl.age[l0 + r]
        for c in range(nsig):
            for r in range(R):
                stg[o + 5 + c, r] = ctl.sig[c, l0 + r]
    for r in range(R):
        if live[r] == 1.0:
            rec.ridx[r] += 1
    nfill += 1
    if nfill == _STAGE:
        for r in range(R):
            if live[r] == 1.0:
                _flush_run(O, r, nfill, rec, N, P, nsig)
        nfill = 0
    cnt[_FILL] = nfill


@njit(**_INL)
def _end_run(O, r, t, code, where, S, N, ctl, P, R, nsig, rec, nfill):
    """Run ``r`` ends at ``t`` with status ``code``: its staged records and a final one."""
    O.status[r] = code
    O.t_end[r] = t
    O.where[r] = where
    _flush_run(O, r, nfill, rec, N, P, nsig)
    _final_record(O, r, t, S, N, ctl, P, R, nsig, rec.ridx)


# ---- the phases of a tick ---------------------------------------------------------------
@njit(**_INL)
def _measure(mid, j, n0, dt, inv_dt, I, pl, ctl, hist, M, N, P, R, any_noise):
    """Phase 1: every lane's measurement (delayed state -> outputs, noise, quantisation).
    Inlined into the tick loop (see ``_PHASE``)."""
    ages = I.ages
    Ra = ages.shape[0]
    jt = j if ages.shape[2] > 1 else 0
    orow = I.orow
    K = orow.shape[1]
    XD = pl.XD
    H = hist.H
    D = 2 * N
    for p in range(P):
        l0 = p * R
        if Ra == 1:
            age = ages[0, p, jt]
            w = _weights(n0 - age * inv_dt, M, dt, hist.jumped, N)
            for k in range(K):
                c = orow[p, k]
                _interp_lanes(H, pl.x0T, c, w, D, XD[c])
            for r in range(R):
                ctl.age[l0 + r] = age
        else:
            for r in range(R):
                age = ages[r, p, jt]
                ctl.age[l0 + r] = age
                w = _weights(n0 - age * inv_dt, M, dt, hist.jumped, N)
                for k in range(K):
                    c = orow[p, k]
                    XD[c, r] = _interp(H, r, pl.x0T, c, w, D)
        plant_outputs(mid, p, XD, pl.Q, ctl.Y, l0, P)
    if any_noise:
        Y = ctl.Y
        for p in range(P):
            for r in range(R):
                lane = p * R + r
                for c in range(3):
                    y = Y[c, lane]
                    sd = I.sens[r, p, c]
                    if sd > 0.0:
                        y += sd * normal(I.seeds[r, p], np.uint64(j * 3 + c))
                    q = I.sens[r, p, 3 + c]
                    if q > 0.0:
                        y = math.floor(y / q + 0.5) * q
                    Y[c, lane] = y


@njit(**_INL)
def _control(cid, tj, ctl, O, pl, N, P, R, nsig, rec, cnt):
    """Phase 2: the law on every lane. A run with a non-finite command (no law, or a
    law that divided by zero) ends here, recorded with no command and no signals.
    Inlined into the tick loop (see ``_PHASE``); the rare ending is a call of its own."""
    controller_update(cid, ctl.cp, ctl.cs, ctl.sig, tj, ctl.Y, ctl.ref, ctl.cmd)
    n_bad = 0
    for lane in range(ctl.cmd.shape[0]):
        if not math.isfinite(ctl.cmd[lane]):
            n_bad += 1
    if n_bad > 0:
        _bad_commands(tj, ctl, O, pl, N, P, R, nsig, rec, cnt)


@njit(**_PHASE)
def _bad_commands(tj, ctl, O, pl, N, P, R, nsig, rec, cnt):
    """End every live run of the chunk whose command is not finite (see
    :func:`_control`)."""
    live = pl.Q[EL.Q_LIVE]
    for r in range(R):
        bad = False
        for p in range(P):
            if not math.isfinite(ctl.cmd[p * R + r]):
                bad = True
        if not bad or live[r] == 0.0:
            continue
        for p in range(P):
            ctl.cmd[p * R + r] = 0.0
            for c in range(nsig):
                ctl.sig[c, p * R + r] = 0.0
        live[r] = 0.0
        cnt[_LIVE] -= 1
        _end_run(O, r, tj, EL.ST_BAD_COMMAND, -1, pl.S, N, ctl, P, R, nsig, rec, cnt[_FILL])


@njit(**_INL)
def _whole_steps(tau, inv_dt):
    """``tau`` in steps if it is a whole number of them (within 1e-7 of a step), else -1:
    the one rule by which every path of the delayed-state term reads nodes directly."""
    steps = tau * inv_dt
    d = math.floor(steps + 0.5)
    return int(d) if abs(steps - d) <= 1e-7 else -1


@njit(**_INL)
def _delayed_nodes(mid, pp, s0, M, h8, S, Q, XA, H, jumped, N, P):
    """The delayed-state term of every run at once when their delay is one whole number
    of steps ``d``: its stage times ``t``, ``t + dt/2`` and ``t + dt`` fall on nodes
    ``n - d`` (ring slot ``s0``) and ``n - d + 1`` and their midpoint, whose Hermite
    weights are fixed (1/2, dt/8, 1/2, -dt/8: the general ones at theta = 1/2, bit for
    bit). The nodes' values (before any jump) go to the plug as views of the ring, the
    midpoint of all runs is computed into ``XA`` (vectorised), and the plug's lanes hook
    takes the three stages of every run at once; it changes only the runs whose term is
    on. (Before, three calls, one per stage, on copies of the nodes; with the per-step
    scan of the runs' delays gone too, a batch of 128 PD runs with the term, one thread,
    saved about 5 ns a step and run, the scan alone about 3, measured apart.)"""
    D = 2 * N
    R = S.shape[1]
    s1 = s0 + 1
    if s1 == M:
        s1 = 0
    b0 = N if jumped[s0] else 0
    for c in range(N):
        y0 = H[s0, b0 + c]
        d0 = H[s0, b0 + D + c]
        y1 = H[s1, c]
        d1 = H[s1, D + c]
        dst = XA[c]
        for r in range(R):
            dst[r] = midpoint(y0[r], d0[r], y1[r], d1[r], h8)
    plant_sd_lanes(mid, pp, H[s0, 0:N], XA, H[s1, 0:N], Q, S, P)


@njit(**_INL)
def _delayed_nodes_one(mid, pp, s0, M, h8, S, Q, XA, H, jumped, N, P):
    """:func:`_delayed_nodes` for a single run, on scalars (inlined into the step loop:
    the same values, bit for bit). As a call, with the delay found afresh in every
    step, the term cost a 5 s run more than the rest of its step (measured, PD with A2
    at 1 ms: 41 -> 101 ms; this way about 1.45x the run without the term)."""
    D = 2 * N
    s1 = s0 + 1
    if s1 == M:
        s1 = 0
    b0 = N if jumped[s0] else 0
    for c in range(N):
        XA[c, 0] = midpoint(H[s0, b0 + c, 0], H[s0, b0 + D + c, 0], H[s1, c, 0],
                            H[s1, D + c, 0], h8)
    plant_sd_lanes(mid, pp, H[s0, 0:N], XA, H[s1, 0:N], Q, S, P)


@njit(**_PHASE)
def _delayed_state(mid, n, inv_dt, dt, pp, S, Q, xd, XA, x0T, H, jumped, M, N, P, d_fix):
    """The delayed-state term's inputs at the step's three stage times, for every run
    that has it now (read from the dense history). Called every step, so it takes the
    arrays it reads, not the tuples that hold them (a call passes every field of every
    array: measured, PD with A2 at 1 ms, the tuples cost about 20 ns a step). ``d_fix``:
    the chunk's delay in whole steps where every run's term has one fixed delay (the
    plug's ``sd_fixed``) and the runs with a nonzero one share it, else -1 (from step
    ``d + 1`` the nodes are then read in every step, whether a run's term is on yet or
    not: a chunk whose magnets never lift computes zeros)."""
    D = 2 * N
    h8 = 0.125 * dt
    R = S.shape[1]
    if d_fix >= 0 and n - d_fix >= 1:
        # every run's term, when on, reads nodes n - d and n - d + 1: no need to ask each
        # run for its delay now (measured, 128 runs: that scan cost about 3 ns a step and
        # run, a quarter of what the term added to a batch's step)
        _delayed_nodes(mid, pp, (n - d_fix) % M, M, h8, S, Q, XA, H, jumped, N, P)
        return
    # the usual case: every run whose term is on now has the same delay, a whole number
    # of steps: :func:`_delayed_nodes` (measured, a batch of 256 PD runs with A2 at
    # 1 ms: the run-by-run path below cost 11 ms of a run's 14.6)
    d_all = -1
    mixed = False
    for r in range(R):
        tau = plant_sd_tau(mid, pp, r, S, Q, P)
        if tau > 0.0:
            d = _whole_steps(tau, inv_dt)
            if d < 0 or (d_all >= 0 and d != d_all):
                mixed = True
                break
            d_all = d
    if not mixed:
        if d_all < 0:
            return  # no run has the term on yet
        if n - d_all >= 1:
            _delayed_nodes(mid, pp, (n - d_all) % M, M, h8, S, Q, XA, H, jumped, N, P)
            return
    for r in range(R):
        tau = plant_sd_tau(mid, pp, r, S, Q, P)
        if tau > 0.0:
            steps = tau * inv_dt
            d = _whole_steps(tau, inv_dt)
            if d >= 0 and n - d >= 1:
                # a whole number of steps (the usual case: tau = 1 ms at dt = 10 us): the
                # stage times t and t + dt fall on nodes n - d and n - d + 1, and t + dt/2
                # on their midpoint, whose Hermite weights are fixed (1/2, dt/8, 1/2,
                # -dt/8: the general ones at theta = 1/2, bit for bit). Measured, PD with
                # A2 at 1 ms: the general path's weights cost about 12 ns a step
                s0 = int(n - d) % M
                s1 = s0 + 1
                if s1 == M:
                    s1 = 0
                b0 = N if jumped[s0] else 0
                for c in range(N):
                    xd[c] = H[s0, c, r]
                plant_sd_input(mid, pp, r, 0, xd, Q, S, P)
                for c in range(N):
                    xd[c] = midpoint(H[s0, b0 + c, r], H[s0, b0 + D + c, r], H[s1, c, r],
                                     H[s1, D + c, r], h8)
                plant_sd_input(mid, pp, r, 1, xd, Q, S, P)
                for c in range(N):
                    xd[c] = H[s1, c, r]
                plant_sd_input(mid, pp, r, 2, xd, Q, S, P)
                continue
            qt = n - steps
            for k in range(3):
                w = _weights(qt + 0.5 * k, M, dt, jumped, N)
                for c in range(N):
                    xd[c] = _interp(H, r, x0T, c, w, D)
                plant_sd_input(mid, pp, r, k, xd, Q, S, P)


@njit(**_PHASE)
def _events(mid, t, dt, Wk, ws, node_jump, O, pl, ctl, N, P, R, nsig, rec, cnt):
    """Flagged runs after a step: a landing goes on; a contact (located by the plant)
    or a non-finite state (the step start restored) ends the run (counters updated)."""
    S = pl.S
    Q = pl.Q
    b0 = N if node_jump else 0
    for r in range(R):
        if pl.flag[r] == 0:
            continue
        finite = True
        for c in range(N):
            if not math.isfinite(S[c, r]):
                finite = False
        if finite:
            code, te, where = plant_resolve(mid, r, t, dt, Wk, ws, b0, S, Q, P)
            if code == 0:  # landed on its supports: it rests there again and goes on
                cnt[_PINNED] += where
                continue
        else:
            code = EL.ST_DIVERGED
            te = t
            where = -1
            for c in range(N):
                S[c, r] = Wk[ws, b0 + c, r]
        Q[EL.Q_LIVE, r] = 0.0
        cnt[_LIVE] -= 1
        _end_run(O, r, te, code, where, S, N, ctl, P, R, nsig, rec, cnt[_FILL])


# ---- set-up -----------------------------------------------------------------------------
@njit(**_INL)
def _controller_lanes(I, P, R, nsig, QL):
    """Controller inputs and outputs with one column per lane ``p R + r``."""
    L = P * R
    NC = I.cp.shape[2]
    NS = I.cs.shape[2]
    cp = np.empty((NC, L))
    cs = np.empty((NS, L))
    ref = np.empty(L)
    for p in range(P):
        for r in range(R):
            lane = p * R + r
            for k in range(NC):
                cp[k, lane] = I.cp[r, p, k]
            for k in range(NS):
                cs[k, lane] = I.cs[r, p, k]
            ref[lane] = I.ref[r, p]
    return _Ctl(cp, cs, np.zeros((max(nsig, 1), L)), np.zeros((3, L)), np.zeros(L),
                np.zeros(L), ref, np.zeros((QL, L)))


@njit(**_INL)
def _history(ring, ages, S, N, R, P, dense, spt, n_ticks, inv_dt):
    """The ring ``H``, the working pair ``B`` (step start and end; the ring itself when
    dense), and with sparse storage the look-ahead in ticks and the ring size."""
    M = ring
    look = 0
    if not dense:
        max_steps = 0
        Ta = ages.shape[2]
        for p in range(P):
            for jt in range(Ta):
                max_steps = max(max_steps, int(math.ceil(ages[0, p, jt] * inv_dt)))
        look = (max_steps + 2) // spt + 2
        M = max(ring, look * spt + max_steps + 4)
    B = np.zeros((2, 4 * N, R))
    for q in range(N):
        for r in range(R):
            B[0, q, r] = S[q, r]
            B[0, 2 * N + q, r] = S[N + q, r]
    H = np.zeros((M, 4 * N, R))
    H[0] = B[0]
    hist = _Hist(H, B, np.zeros(M, dtype=np.bool_), np.zeros(M, dtype=np.uint8))
    if not dense:
        for jt in range(min(look, n_ticks)):
            _mark_tick(hist.need, M, ages, jt, spt, inv_dt, P)
    return hist, M, look


@njit(**_INL)
def _fixed_steps(mid, pp, R, inv_dt):
    """The chunk's delayed-state delay in whole steps where every run's term has one
    fixed delay (the plug's ``sd_fixed``) and the runs with the term share it, else -1
    (also where no run has it)."""
    d_all = -1
    for r in range(R):
        tau = plant_sd_fixed(mid, pp, r)
        if tau < 0.0:
            return -1
        if tau > 0.0:
            d = _whole_steps(tau, inv_dt)
            if d < 0 or (d_all >= 0 and d != d_all):
                return -1
            d_all = d
    return d_all


@njit(**_OPTS)
def run_chunk(mid, cid, G, I, O):
    """Simulate the chunk's runs in lockstep; see the module docstring. ``mid``: the plant
    kernel's id, ``cid``: the law's. Outputs are filled in place."""
    R = I.pp.shape[0]
    P = G.n_points
    N = G.n_state
    n_ticks = G.n_ticks
    spt = G.spt
    dt = G.dt
    inv_dt = 1.0 / dt
    nsig = O.sig.shape[3]
    # ---- set-up ---------------------------------------------------------------------
    S = np.zeros((G.n_srows, R))
    Q = np.zeros((G.n_q, R))
    any_tv, any_sd, n_pinned = plant_init(mid, I.pp, I.x0, S, Q, P)
    plain = not any_tv and not any_sd  # constant coefficients, no delayed-state term
    # a single run with the delayed-state term: its inputs a controller period at a time
    # (see _run_ticks), one column per step
    K = spt if R == 1 and any_sd else 1
    pl = _Plant(S, Q, np.zeros(R, dtype=np.int64), np.ascontiguousarray(I.x0.T),
                np.zeros((N, R)), np.zeros(N), np.zeros((N, R)), np.zeros((G.n_q, K)))
    ctl = _controller_lanes(I, P, R, nsig, G.k_act // spt + 2)
    any_noise = False
    for r in range(R):
        for p in range(P):
            for c in range(6):
                if I.sens[r, p, c] > 0.0:
                    any_noise = True
        O.status[r] = EL.ST_COMPLETED
        O.t_end[r] = n_ticks * spt * dt
        O.where[r] = -1
    # History. Dense: every node goes into the ring H (the delayed-state term reads it in
    # every stage; per-run ages read any node). Sparse (shared ages, no such term): only
    # the nodes a measurement will read are copied into H, marked ``look`` ticks ahead;
    # every step works on the pair B (step start for the event location, step end).
    # Storing every node of a ring that outgrows the L1 cache cost about a fifth of the
    # batch step (measured: 1.5 ns per step and run at 160 runs).
    dense = I.ages.shape[0] > 1 or any_sd
    hist, M, look = _history(G.ring, I.ages, S, N, R, P, dense, spt, n_ticks, inv_dt)
    rec = _Rec(np.empty((_STAGE, N + P * (5 + nsig), R)), np.empty(_STAGE),
               np.zeros(R, dtype=np.int64))
    # the set-up's findings travel in an array: as arguments numba compiled the tick loop
    # once more for each combination of literal and run-time values (four times, measured)
    found = np.array([M, look, dense, plain, any_tv, any_sd, any_noise,
                      _fixed_steps(mid, I.pp, R, inv_dt) if any_sd else -1], dtype=np.int64)
    cnt = np.zeros(3, dtype=np.int64)
    cnt[_LIVE] = R
    cnt[_PINNED] = n_pinned
    _run_ticks(mid, cid, G, I, O, pl, ctl, hist, rec, found, cnt)


@njit(**_PHASE, pipeline_class=NoAliasCompiler)
def _sd_block(mid, pp, H, s0, M, jumped, h8, QB, S, Q, P):
    """The plug's ``sd_block`` (a single run's delayed-state inputs for a period), as a
    function of its own for the reason :func:`_stretch` is one (callgrind, the 1 s PD
    run with the A2 term: the term added 850 instructions a tick to the tick loop, where
    it was inlined). ``noalias``: ``pp``, ``H``, ``jumped``, ``QB``, ``S`` and ``Q`` are
    distinct arrays."""
    return plant_sd_block(mid, pp, H, s0, M, jumped, h8, QB, S, Q, P)


@njit(**_PHASE, pipeline_class=NoAliasCompiler)
def _stretch(mid, plain, dt, m, k, S, Q, P, QB, blk, W, w, L):
    """A single run's stretch of ``m`` steps from step ``k`` of a period in which nothing
    but the step happens: the plug's ``steps_one`` (see :func:`_run_ticks`). A function
    of its own, not inlined: inlined into the tick loop, whose registers every phase,
    law and hook share, its loop still reloaded pointers and strides from the stack in
    every step (callgrind, the 1 s PD run: 300 instructions a step, against 327 in the
    step loop; here 165, and 150 with ``noalias``). Compiled with every pointer argument
    ``noalias`` (``engine._noalias``): sound, as ``S``, ``Q``, ``QB`` and ``W`` (the ring
    or the working pair) are four distinct arrays of the chunk, and nothing here counts
    references."""
    return plant_steps_one(mid, plain, dt, m, k, S, Q, P, QB, blk, W, w, L)


@njit(**_PHASE)
def _run_ticks(mid, cid, G, I, O, pl, ctl, hist, rec, found, cnt):
    """The ticks of :func:`run_chunk` (see the module docstring), then the final records."""
    M = found[0]
    look = found[1]
    dense = found[2] != 0
    plain = found[3] != 0
    any_tv = found[4] != 0
    any_sd = found[5] != 0
    any_noise = found[6] != 0
    d_fix = found[7]

    R = I.pp.shape[0]
    P = G.n_points
    N = G.n_state
    n_ticks = G.n_ticks
    spt = G.spt
    dt = G.dt
    inv_dt = 1.0 / dt
    nsig = O.sig.shape[3]
    S = pl.S
    Q = pl.Q
    live = Q[EL.Q_LIVE]
    QL = ctl.queue.shape[0]
    Wk = hist.H if dense else hist.B
    slot = 0
    sd_tau = 0.0  # a single run's delayed-state delay as last found (0: off), and in
    sd_d = -1  # steps (-1: not a whole number of them, or off)
    h8 = 0.125 * dt
    next_switch = G.k_act
    jq = 0  # j % QL, kept as counters: integer division is slow in this loop
    jj = 0  # queue slot of the next command to take effect
    rec_count = 0
    for j in range(n_ticks):
        n0 = j * spt
        tj = n0 * dt
        record = rec_count == 0
        rec_count += 1
        if rec_count == G.rec_every:
            rec_count = 0
        if look > 0 and j + look < n_ticks:
            _mark_tick(hist.need, M, I.ages, j + look, spt, inv_dt, P)
        # ---- 1-3: measure, control, record ------------------------------------------------
        _measure(mid, j, n0, dt, inv_dt, I, pl, ctl, hist, M, N, P, R, any_noise)
        _control(cid, tj, ctl, O, pl, N, P, R, nsig, rec, cnt)
        if cnt[_LIVE] == 0:
            break
        q = ctl.queue[jq]
        for lane in range(q.shape[0]):
            q[lane] = ctl.cmd[lane]
        jq += 1
        if jq == QL:
            jq = 0
        if record:
            if R == 1:  # one run: its rows are contiguous, written in place (inlined: as a
                # call with its two dozen array arguments it cost a single run 50 ns a record)
                if live[0] == 1.0:
                    _final_record(O, 0, tj, S, N, ctl, P, R, nsig, rec.ridx)
            else:
                _record(O, tj, S, N, ctl, P, R, nsig, rec, cnt, live)
        # ---- 4: advance one controller period ------------------------------------------
        # A single run whose term has one delay of d >= spt whole steps: the period's
        # delayed nodes are all stored by now, so the plug makes its inputs for the whole
        # period at once where it can (the magnet: every magnet lifted, so the term stays
        # on), reading the ring itself, and each step takes its own (the same bits as
        # step by step, in a loop of their own: step by step, inside the step loop, the
        # term cost the 5 s PD run about 40 % more)
        blk = False
        if any_sd and R == 1 and d_fix >= spt and n0 - d_fix >= 1:
            if plant_sd_tau(mid, I.pp, 0, S, Q, P) > 0.0:
                s0 = slot - d_fix
                if s0 < 0:
                    s0 += M
                blk = _sd_block(mid, I.pp, hist.H, s0, M, hist.jumped, h8, pl.QB, S, Q, P)
        k = 0
        while k < spt:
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
            if switch:  # the command queued k_act steps ago takes effect
                next_switch += spt
                plant_commands(mid, ctl.queue[jj], S, Q, P)
                jj += 1
                if jj == QL:
                    jj = 0
            if any_tv:
                plant_coeffs(mid, I.pp, t, dt, Q)
            if blk:
                plant_sd_take(mid, pl.QB, k, Q, P)
            elif any_sd:
                if R == 1:  # one run: its delay in steps is found again only if it changes
                    tau = plant_sd_tau(mid, I.pp, 0, S, Q, P)
                    if tau != sd_tau:
                        sd_tau = tau
                        sd_d = _whole_steps(tau, inv_dt) if tau > 0.0 else -1
                    if sd_d >= 0 and n - sd_d >= 1:
                        s0 = slot - sd_d  # the ring slot of node n - d (slot is n mod M)
                        if s0 < 0:
                            s0 += M
                        _delayed_nodes_one(mid, I.pp, s0, M, h8, S, Q, pl.XA, hist.H,
                                           hist.jumped, N, P)
                    elif tau > 0.0:  # a fraction of a step, or the first steps
                        # (an int64, not the literal -1: numba would compile the phase
                        # once more for it)
                        _delayed_state(mid, n, inv_dt, dt, I.pp, S, Q, pl.xd, pl.XA, pl.x0T,
                                       hist.H, hist.jumped, M, N, P, np.int64(-1))
                else:
                    _delayed_state(mid, n, inv_dt, dt, I.pp, S, Q, pl.xd, pl.XA, pl.x0T,
                                   hist.H, hist.jumped, M, N, P, d_fix)
            node_jump = switch
            if cnt[_PINNED] > 0:  # resting points whose force now exceeds their weight lift
                n_up = plant_unpin(mid, S, Q, P, pl.flag)
                if n_up > 0:
                    cnt[_PINNED] -= n_up
                    node_jump = True
            if switch:
                if R == 1:
                    plant_first_stage(mid, S, Q, P, 0)
                else:
                    plant_first_stage_lanes(mid, S, Q, P)
            # history stores live in their own copy loops: inside the step loop they would
            # keep LLVM from vectorising it across runs (aliasing checks). The after-jump
            # values are stored only where something jumped.
            hist.jumped[slot] = node_jump
            if node_jump:
                _store_node(Wk, ws, N, S, N, R)
            if not dense and hist.need[slot] > 0:
                if node_jump and hist.need[slot] == 2:
                    _copy_node(hist.H, slot, hist.B, ws, N, True, N)
                hist.need[slot] = 0
            if R == 1 and not any_tv and (blk or not any_sd) and cnt[_PINNED] == 0:
                # A single run: this step and those after it in which nothing but the
                # step happens (no command takes effect, nothing rests, constant
                # coefficients, the term a period at a time), up to the next command's
                # step, the period's end or the first end node a measurement will read,
                # in the plug's steps_one, a loop compiled for its model (here, where
                # every phase, law and hook is inlined, a step reloaded its pointers and
                # flags from the stack: callgrind, the 1 s PD run, 327 instructions a
                # step, about 70 of them the RK4's; in the stretch 150)
                m = (next_switch - n0 if next_switch < n0 + spt else spt) - k
                if not dense:
                    s1 = slot
                    for i in range(m):  # the end node of step k + i is slot + i + 1
                        s1 += 1
                        if s1 == M:
                            s1 = 0
                        if hist.need[s1] > 0:
                            m = i + 1
                            break
                done, nflag = _stretch(mid, plain, dt, m, k, S, Q, P, pl.QB, blk, Wk, ws,
                                       M if dense else 2)
                pl.flag[0] = nflag
                if done > 0:  # steps k .. k + done - 1 made, their end nodes stored
                    s1 = slot  # the starts of steps k + 1 .. (step k's is set above)
                    for _ in range(done - 1):
                        s1 += 1
                        if s1 == M:
                            s1 = 0
                        hist.jumped[s1] = False
                    slot = s1 + 1
                    if slot == M:
                        slot = 0
                    k += done
                    if nflag == 0:
                        if not dense and hist.need[slot] > 0:  # the stretch's last node
                            _copy_node(hist.H, slot, hist.B, (n0 + k) & 1, 0,
                                       hist.need[slot] == 2, N)
                        continue  # k is now the next command's step or the period's end
                    n = n0 + k  # step k flagged: its events and stores below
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
                    node_jump = False
                    hist.jumped[slot] = False
            elif R == 1:  # the plant's step inlined: no call per step for one run
                nflag = plant_step_one(mid, plain, dt, S, Q, P)
                pl.flag[0] = nflag
            else:
                nflag = plant_step_lanes(mid, plain, dt, S, Q, P)
                if nflag > 0:
                    plant_flags(mid, dt, Wk, ws, N if node_jump else 0, S, Q, P, pl.flag)
            if nflag > 0:
                _events(mid, t, dt, Wk, ws, node_jump, O, pl, ctl, N, P, R, nsig, rec, cnt)
            _store_node(Wk, ws1, 0, S, N, R)
            if not dense and hist.need[slot1] > 0:
                _copy_node(hist.H, slot1, hist.B, ws1, 0, hist.need[slot1] == 2, N)
            slot = slot1
            k += 1
        if cnt[_LIVE] == 0:  # every run has ended: nothing left to integrate
            break

    tf = n_ticks * spt * dt
    for r in range(R):
        if live[r] == 1.0:
            _flush_run(O, r, cnt[_FILL], rec, N, P, nsig)
            _final_record(O, r, tf, S, N, ctl, P, R, nsig, rec.ridx)
        O.n_valid[r] = rec.ridx[r]
        for p in range(P):
            for c in range(I.cs.shape[2]):
                I.cs[r, p, c] = ctl.cs[c, p * R + r]


# ---- the plant alone, advanced under a held command (the bench's emulator) --------------
@njit(cache=True, error_model="numpy")
def plant_setup(mid, pp, x0, S, Q, P):
    """The plant's lanes for one run (the bench emulator); returns
    ``(any_tv, any_sd, n_pinned)``."""
    return plant_init(mid, pp, x0, S, Q, P)


@njit(cache=True, error_model="numpy")
def plant_command(mid, cmd, S, Q, P):
    """A new command for every point takes effect from the next step (a jump: the first
    stage afresh)."""
    plant_commands(mid, cmd, S, Q, P)
    plant_first_stage(mid, S, Q, P, 0)


@njit(cache=True, error_model="numpy")
def plant_advance(mid, pp, S, Q, P, W, t0, n, dt, any_tv, n_pinned, flag):
    """``n`` steps of run 0 from ``t0`` under the held command: the kernel's advance
    phase without the history (coefficients, supports released, the plant's step, its
    events: landings, located contacts, non-finite states). Returns
    ``(status, t, n_pinned)``; the state stops at the event."""
    N = W.shape[1] // 4
    plain = not any_tv
    for k in range(n):
        t = t0 + k * dt
        if Q[EL.Q_LIVE, 0] != 1.0:
            return EL.ST_COMPLETED, t, n_pinned
        if any_tv:
            plant_coeffs(mid, pp, t, dt, Q)
        if n_pinned > 0:
            n_pinned -= plant_unpin(mid, S, Q, P, flag)
        for q in range(N):  # the step start, for the event location
            W[0, q, 0] = S[q, 0]
            W[0, 2 * N + q, 0] = S[N + q, 0]
        nflag = plant_step_one(mid, plain, dt, S, Q, P)
        if nflag > 0:
            finite = True
            for c in range(N):
                if not math.isfinite(S[c, 0]):
                    finite = False
            if not finite:
                for c in range(N):
                    S[c, 0] = W[0, c, 0]
                Q[EL.Q_LIVE, 0] = 0.0
                return EL.ST_DIVERGED, t, n_pinned
            code, te, where = plant_resolve(mid, 0, t, dt, W, 0, 0, S, Q, P)
            if code == 0:
                n_pinned += where
                continue
            Q[EL.Q_LIVE, 0] = 0.0
            return code, te, n_pinned
    return EL.ST_COMPLETED, t0 + n * dt, n_pinned
