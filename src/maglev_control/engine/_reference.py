"""Plain-Python reference implementation of the engine loop (one run).

Written independently of the compiled kernel's data layout (a growing list of
history nodes instead of a ring, one run instead of lockstep chunks) but with
the same numerical method, so the tests can demand agreement to 1e-12. It also
runs controllers that exist only in Python (a user's subclass).
"""

from __future__ import annotations

import math

import numpy as np

from ..controllers import Controller, ControllerState, LawRunner
from . import _layout as L
from ._physics import a2_terms, hermite, rhs, skid_accel, stage_coeffs
from ._rng import normal_py

_rhs = rhs.py_func
_herm = hermite.py_func
_skid_accel = skid_accel.py_func
_coeffs = stage_coeffs.py_func
_a2 = a2_terms.py_func


class _History:
    """State history at step nodes: values before/after jumps and both derivatives."""

    def __init__(self, x0: np.ndarray, d0: tuple[float, float, float], dt: float) -> None:
        self.x0 = [float(v) for v in x0]
        self.dt = dt
        self.xm = [list(self.x0)]
        self.dm = [list(d0)]
        self.xp: list[list[float]] = []
        self.dp: list[list[float]] = []

    def at(self, pos: float) -> list[float]:
        """State at step position ``pos`` (time / dt)."""
        if pos <= 0.0:
            return list(self.x0)
        nr = math.floor(pos + 0.5)
        if abs(pos - nr) <= 1e-7:
            return list(self.xm[int(nr)])
        n = int(math.floor(pos))
        th = pos - n
        return [_herm(self.xp[n][c], self.dp[n][c], self.xm[n + 1][c], self.dm[n + 1][c],
                      self.dt, th) for c in range(3)]


def _cross(y0, d0, y1, d1, dt, level):
    lo, hi = 0.0, 1.0
    f_lo = y0 - level
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        f_mid = _herm(y0, d0, y1, d1, dt, mid) - level
        if (f_mid > 0.0) == (f_lo > 0.0):
            lo, f_lo = mid, f_mid
        else:
            hi = mid
    return hi


def run_reference(controller: Controller, model: int, grid, pk, out: dict, r: int) -> None:
    """Simulate one packed run; write into row ``r`` of the output arrays."""
    p = pk.pp
    dt = grid.dt_s
    spt = grid.steps_per_tick
    k_act = grid.actuation_steps
    n_ticks = grid.n_ticks
    seed = int(pk.seed)
    sens = pk.sens
    nsig = len(controller.signal_names)
    law = LawRunner(controller, ControllerState(params=pk.cp, values=pk.cs,
                                                period_s=grid.period_s), compiled=False)

    x, v, i = (float(c) for c in pk.x0)
    u = min(max(i, 0.0), p[L.IMAX])
    free = 0.0 if (x >= p[L.SKID] and v == 0.0) else 1.0
    gmin = x
    tau = float(p[L.A2_TAU])
    consts = (p[L.XMIN], 1.0 / p[L.TLAG], p[L.RES], p[L.KC], p[L.UMAX], 1.0 / p[L.LC])

    def f(ge_km, xs, vs, is_, a2):
        return _rhs(model, ge_km[0], ge_km[1], *consts, xs, vs, is_, u, a2[0], a2[1], free, 1.0)

    a2_init = _a2(p, x, v) if (tau > 0.0 and x < p[L.LIFT]) else (0.0, 0.0)
    d0 = f(_coeffs(p, 0.0), x, v, i, a2_init)
    hist = _History(pk.x0, d0, dt)
    fsal = d0
    commands: list[float] = []
    sig = law.signal_values
    meas = [0.0, 0.0, 0.0]
    last_cmd = 0.0
    last_age = 0.0
    k_rec = 0
    status = L.ST_COMPLETED
    t_end = n_ticks * spt * dt

    def record(t, xs, vs, is_):
        nonlocal k_rec
        out["out_time"][r, k_rec] = t
        out["out_state"][r, k_rec] = (xs, vs, is_)
        out["out_meas"][r, k_rec] = meas
        out["out_cmd"][r, k_rec] = last_cmd
        out["out_age"][r, k_rec] = last_age
        out["out_sig"][r, k_rec] = sig[:nsig]
        k_rec += 1

    def a2_at(pos):
        if tau <= 0.0 or gmin >= p[L.LIFT]:  # the A2 term acts once lifted off the skids
            return 0.0, 0.0
        s = hist.at(pos)
        return _a2(p, s[0], s[1])

    ages = pk.ages
    alive = True
    for j in range(n_ticks):
        n0 = j * spt
        tj = n0 * dt
        a = float(ages[j] if ages.shape[0] > 1 else ages[0])
        y = hist.at(n0 - a / dt)
        for c in range(3):
            if sens[c] > 0.0:
                y[c] += sens[c] * normal_py(seed, j * 3 + c)
            if sens[3 + c] > 0.0:
                y[c] = math.floor(y[c] / sens[3 + c] + 0.5) * sens[3 + c]
        meas = y
        cmd = law.step(tj, y[0], y[1], y[2], pk.ref)
        if not math.isfinite(cmd):  # the kernel's rule: a non-finite command ends the run
            last_cmd, last_age = 0.0, a  # recorded: no command, no signals; never NaN
            sig[:] = 0.0
            status, t_end, alive = L.ST_BAD_COMMAND, tj, False
            record(tj, x, v, i)
            break
        commands.append(cmd)
        last_cmd, last_age = cmd, a
        if j % grid.record_every == 0:
            record(tj, x, v, i)
        for k in range(spt):
            n = n0 + k
            t = n * dt
            fresh = False
            if n >= k_act and (n - k_act) % spt == 0:
                u = min(max(commands[(n - k_act) // spt], 0.0), p[L.IMAX])
                if model == L.MODEL_CURRENT:
                    i = u
                fresh = True
            c0, ch, c1 = _coeffs(p, t), _coeffs(p, t + 0.5 * dt), _coeffs(p, t + dt)
            pos = n - tau / dt
            a0, ah, a1 = a2_at(pos), a2_at(pos + 0.5), a2_at(pos + 1.0)
            if free == 0.0 and _skid_accel(c0[0], c0[1], p[L.XMIN], x, i) < 0.0:
                free = 1.0
                fresh = True
            k1 = f(c0, x, v, i, a0) if fresh else fsal
            hist.xp.append([x, v, i])
            hist.dp.append(list(k1))
            h2 = 0.5 * dt
            k2 = f(ch, x + h2 * k1[0], v + h2 * k1[1], i + h2 * k1[2], ah)
            k3 = f(ch, x + h2 * k2[0], v + h2 * k2[1], i + h2 * k2[2], ah)
            k4 = f(c1, x + dt * k3[0], v + dt * k3[1], i + dt * k3[2], a1)
            s6 = dt / 6.0
            xn = x + s6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            vn = v + s6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            # the ideal current source has di/dt = 0: its current stays as it is
            inn = i if model == L.MODEL_CURRENT else i + s6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2]
                                                               + k4[2])
            if not (math.isfinite(xn) and math.isfinite(vn) and math.isfinite(inn)):
                status, t_end, alive = L.ST_DIVERGED, t, False
                record(t, x, v, i)
                break
            e1 = f(c1, xn, vn, inn, a1)
            gmin = min(gmin, xn)
            if free == 1.0 and xn >= p[L.SKID] and gmin >= p[L.LIFT] and xn > p[L.RAIL]:
                # not lifted yet: an inelastic landing, it rests on the skids again
                x, v, i, free = p[L.SKID], 0.0, inn, 0.0
                fsal = f(c1, x, v, i, a1)
                hist.xm.append([x, v, i])
                hist.dm.append(list(fsal))
                continue
            hit = -1
            if xn <= p[L.RAIL]:
                hit, level = L.ST_RAIL, p[L.RAIL]
            elif free == 1.0 and xn >= p[L.SKID]:
                hit, level = L.ST_SKID, p[L.SKID]
            if hit >= 0:
                fr = _cross(x, k1[0], xn, e1[0], dt, level)
                te = t + fr * dt
                ve = _herm(v, k1[1], vn, e1[1], dt, fr)
                ie = _herm(i, k1[2], inn, e1[2], dt, fr)
                status, t_end, alive = hit, te, False
                record(te, level, ve, ie)
                break
            x, v, i = xn, vn, inn
            fsal = e1
            hist.xm.append([x, v, i])
            hist.dm.append(list(e1))
        if not alive:
            break
    if alive:
        record(n_ticks * spt * dt, x, v, i)
    out["status"][r] = status
    out["t_end"][r] = t_end
    out["n_valid"][r] = k_rec
