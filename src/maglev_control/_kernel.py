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
when nothing switched.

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
from ._physics import hermite, net_accel_on_skids, plant_deriv
from ._rng import normal
from .controllers._dispatch import controller_update

_OPTS = dict(cache=True, error_model="numpy", nogil=True)

# history ring slots (second index of the ring array)
_XM, _XP, _DM, _DP = 0, 3, 6, 9


@njit(cache=True, inline="always")
def _hist_read(H, M, r, qf, x0, c, dt):
    """Component ``c`` of the state at step position ``qf`` (float, in steps)."""
    if qf <= 0.0:
        return x0[r, c]
    nr = math.floor(qf + 0.5)
    if abs(qf - nr) <= 1e-7:
        return H[int(nr) % M, _XM + c, r]
    n = int(math.floor(qf))
    th = qf - n
    s0 = n % M
    s1 = (n + 1) % M
    return hermite(H[s0, _XP + c, r], H[s0, _DP + c, r], H[s1, _XM + c, r], H[s1, _DM + c, r],
                   dt, th)


@njit(cache=True, inline="always")
def _delayed_xv(H, M, r, qf, x0, dt):
    return _hist_read(H, M, r, qf, x0, 0, dt), _hist_read(H, M, r, qf, x0, 1, dt)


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


@njit(**_OPTS)
def run_chunk(model, n_ticks, spt, dt, k_act, rec_every, ring,
              pp, x0, ref, cid, cp, cs, ages, sens, seeds,
              out_time, out_state, out_meas, out_cmd, out_age, out_sig,
              status, t_end, n_valid):
    """Simulate R runs in lockstep; see the module docstring. Outputs are filled in place."""
    R = pp.shape[0]
    M = ring
    nsig = out_sig.shape[2]
    H = np.zeros((M, 12, R))
    QL = k_act // spt + 2
    cmdq = np.zeros((R, QL))
    sig = np.zeros((R, max(nsig, 1)))
    meas = np.zeros((R, 3))
    cmd_last = np.zeros(R)
    age_last = np.zeros(R)
    x = np.empty(R)
    v = np.empty(R)
    cur = np.empty(R)
    u = np.empty(R)
    pinned = np.zeros(R)
    alive = np.ones(R, dtype=np.bool_)
    fsal = np.zeros((R, 3))
    ridx = np.zeros(R, dtype=np.int64)
    Ra = ages.shape[0]
    Ta = ages.shape[1]
    inv_dt = 1.0 / dt

    for r in range(R):
        p = pp[r]
        x[r] = x0[r, 0]
        v[r] = x0[r, 1]
        cur[r] = x0[r, 2]
        u[r] = min(max(x0[r, 2], 0.0), p[L.IMAX])
        if x[r] >= p[L.SKID] and v[r] == 0.0:
            pinned[r] = 1.0
        xd = x[r]
        vd = v[r]
        d0, d1, d2 = plant_deriv(model, p, 0.0, x[r], v[r], cur[r], u[r], xd, vd, pinned[r])
        H[0, _XM, r] = x[r]
        H[0, _XM + 1, r] = v[r]
        H[0, _XM + 2, r] = cur[r]
        H[0, _DM, r] = d0
        H[0, _DM + 1, r] = d1
        H[0, _DM + 2, r] = d2
        fsal[r, 0] = d0
        fsal[r, 1] = d1
        fsal[r, 2] = d2
        status[r] = L.ST_COMPLETED
        t_end[r] = n_ticks * spt * dt

    for j in range(n_ticks):
        n0 = j * spt
        tj = n0 * dt
        record = (j % rec_every) == 0
        # ---- 1-2: measurement and control -------------------------------------
        for r in range(R):
            if not alive[r]:
                continue
            a = ages[r if Ra > 1 else 0, j if Ta > 1 else 0]
            qf = n0 - a * inv_dt
            for c in range(3):
                y = _hist_read(H, M, r, qf, x0, c, dt)
                sd = sens[r, c]
                if sd > 0.0:
                    y += sd * normal(seeds[r], np.uint64(j * 3 + c))
                q = sens[r, 3 + c]
                if q > 0.0:
                    y = math.floor(y / q + 0.5) * q
                meas[r, c] = y
            cmd = controller_update(cid, cp[r], cs[r], tj, meas[r, 0], meas[r, 1], meas[r, 2],
                                    ref[r], sig[r])
            cmdq[r, j % QL] = cmd
            cmd_last[r] = cmd
            age_last[r] = a
            if record:
                k = ridx[r]
                out_time[r, k] = tj
                out_state[r, k, 0] = x[r]
                out_state[r, k, 1] = v[r]
                out_state[r, k, 2] = cur[r]
                for c in range(3):
                    out_meas[r, k, c] = meas[r, c]
                out_cmd[r, k] = cmd
                out_age[r, k] = a
                for c in range(nsig):
                    out_sig[r, k, c] = sig[r, c]
                ridx[r] = k + 1
        # ---- 3: integrate one controller period --------------------------------
        for k in range(spt):
            n = n0 + k
            t = n * dt
            switch = n >= k_act and (n - k_act) % spt == 0
            if switch:
                jj = (n - k_act) // spt
                for r in range(R):
                    uc = min(max(cmdq[r, jj % QL], 0.0), pp[r, L.IMAX])
                    u[r] = uc
                    if model == L.MODEL_CURRENT and alive[r]:
                        cur[r] = uc
            slot = n % M
            slot1 = (n + 1) % M
            for r in range(R):
                if not alive[r]:
                    continue
                p = pp[r]
                fresh = switch
                if pinned[r] == 1.0 and net_accel_on_skids(p, t, x[r], cur[r]) < 0.0:
                    pinned[r] = 0.0
                    fresh = True
                tau = p[L.A2_TAU]
                xd0 = 0.0
                vd0 = 0.0
                xdh = 0.0
                vdh = 0.0
                xd1 = 0.0
                vd1 = 0.0
                if tau > 0.0:
                    qt = n - tau * inv_dt
                    xd0, vd0 = _delayed_xv(H, M, r, qt, x0, dt)
                    xdh, vdh = _delayed_xv(H, M, r, qt + 0.5, x0, dt)
                    xd1, vd1 = _delayed_xv(H, M, r, qt + 1.0, x0, dt)
                pin = pinned[r]
                xr = x[r]
                vr = v[r]
                ir = cur[r]
                ur = u[r]
                if fresh:
                    k1x, k1v, k1i = plant_deriv(model, p, t, xr, vr, ir, ur, xd0, vd0, pin)
                else:
                    k1x = fsal[r, 0]
                    k1v = fsal[r, 1]
                    k1i = fsal[r, 2]
                H[slot, _XP, r] = xr
                H[slot, _XP + 1, r] = vr
                H[slot, _XP + 2, r] = ir
                H[slot, _DP, r] = k1x
                H[slot, _DP + 1, r] = k1v
                H[slot, _DP + 2, r] = k1i
                h2 = 0.5 * dt
                th = t + h2
                k2x, k2v, k2i = plant_deriv(model, p, th, xr + h2 * k1x, vr + h2 * k1v,
                                            ir + h2 * k1i, ur, xdh, vdh, pin)
                k3x, k3v, k3i = plant_deriv(model, p, th, xr + h2 * k2x, vr + h2 * k2v,
                                            ir + h2 * k2i, ur, xdh, vdh, pin)
                t1 = t + dt
                k4x, k4v, k4i = plant_deriv(model, p, t1, xr + dt * k3x, vr + dt * k3v,
                                            ir + dt * k3i, ur, xd1, vd1, pin)
                s6 = dt / 6.0
                xn = xr + s6 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
                vn = vr + s6 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
                if model == L.MODEL_CURRENT:
                    inn = ir
                else:
                    inn = ir + s6 * (k1i + 2.0 * k2i + 2.0 * k3i + k4i)
                if not (math.isfinite(xn) and math.isfinite(vn) and math.isfinite(inn)):
                    status[r] = L.ST_DIVERGED
                    t_end[r] = t
                    alive[r] = False
                    _final_record(r, t, xr, vr, ir, meas, cmd_last, age_last, sig, nsig,
                                  ridx, out_time, out_state, out_meas, out_cmd, out_age, out_sig)
                    continue
                e1x, e1v, e1i = plant_deriv(model, p, t1, xn, vn, inn, ur, xd1, vd1, pin)
                hit = -1
                level = 0.0
                if xn <= p[L.RAIL]:
                    hit = L.ST_RAIL
                    level = p[L.RAIL]
                elif pin == 0.0 and xn >= p[L.SKID]:
                    hit = L.ST_SKID
                    level = p[L.SKID]
                if hit >= 0:
                    fr = _cross(xr, k1x, xn, e1x, dt, level)
                    te = t + fr * dt
                    ve = hermite(vr, k1v, vn, e1v, dt, fr)
                    ie = hermite(ir, k1i, inn, e1i, dt, fr)
                    status[r] = hit
                    t_end[r] = te
                    alive[r] = False
                    x[r] = level
                    v[r] = ve
                    cur[r] = ie
                    _final_record(r, te, level, ve, ie, meas, cmd_last, age_last, sig, nsig,
                                  ridx, out_time, out_state, out_meas, out_cmd, out_age, out_sig)
                    continue
                x[r] = xn
                v[r] = vn
                cur[r] = inn
                fsal[r, 0] = e1x
                fsal[r, 1] = e1v
                fsal[r, 2] = e1i
                H[slot1, _XM, r] = xn
                H[slot1, _XM + 1, r] = vn
                H[slot1, _XM + 2, r] = inn
                H[slot1, _DM, r] = e1x
                H[slot1, _DM + 1, r] = e1v
                H[slot1, _DM + 2, r] = e1i

    tf = n_ticks * spt * dt
    for r in range(R):
        if alive[r]:
            _final_record(r, tf, x[r], v[r], cur[r], meas, cmd_last, age_last, sig, nsig,
                          ridx, out_time, out_state, out_meas, out_cmd, out_age, out_sig)
        n_valid[r] = ridx[r]


@njit(cache=True, inline="always")
def _final_record(r, t, xr, vr, ir, meas, cmd_last, age_last, sig, nsig,
                  ridx, out_time, out_state, out_meas, out_cmd, out_age, out_sig):
    k = ridx[r]
    out_time[r, k] = t
    out_state[r, k, 0] = xr
    out_state[r, k, 1] = vr
    out_state[r, k, 2] = ir
    for c in range(3):
        out_meas[r, k, c] = meas[r, c]
    out_cmd[r, k] = cmd_last[r]
    out_age[r, k] = age_last[r]
    for c in range(nsig):
        out_sig[r, k, c] = sig[r, c]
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
