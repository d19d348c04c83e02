"""Plain-Python reference implementation of the engine loop (one run of the magnet plug).

Written independently of the compiled kernel's data layout (a growing list of
history nodes instead of a ring, one run instead of lockstep chunks, one list per
magnet instead of lane matrices), with its own RK4 and its own contact and landing
rules, but the same numerical method, so the tests can demand agreement to 1e-12. It
runs the magnet plug (:class:`~maglev_control.plants.PlantModel`, any number of
independent points), also with controllers that exist only in Python (a user's
subclass). The magnet's formulas (right-hand side, coefficients, A2 term) are shared
with the compiled plug through ``.py_func``; everything around them is this file's.
"""

from __future__ import annotations

import math

from ..controllers import ControllerState, LawRunner
from ..errors import ConfigurationError
from ..plants import PlantModel
from ..plants import _magnet as M
from . import _layout as EL
from ._rk4 import hermite
from ._rng import normal_py

_rhs = M.rhs.py_func
_herm = hermite.py_func
_skid_accel = M.skid_accel.py_func
_coeffs = M.stage_coeffs.py_func
_a2 = M.a2_terms.py_func
_lag = M.lagrange3.py_func
_region = M.clip_region.py_func
_on_rail = M.on_rail.py_func


class _History:
    """State history at step nodes: values before/after jumps and both derivatives."""

    def __init__(self, x0: list[float], d0: list[float], dt: float) -> None:
        self.x0 = list(x0)
        self.dt = dt
        self.xm = [list(x0)]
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
                      self.dt, th) for c in range(len(self.x0))]


def _fine_contact(f_sub, level: float, down: bool, ci: int = 0):
    """The reference's own fine integration of a contact step (the compiled plug's rule,
    written again): ``f_sub(s0, h, x, k) -> (x_new, k_new)`` is one RK4 step of ``h``
    from the step fraction ``s0``. Substeps 1, 2, 4 .. until two agree; the crossing
    bisected inside the substep that makes it; ``ci``: the state component that crosses
    ``level``. Returns ``(found, fraction, state, m)``."""
    def hit(x):
        return x[ci] <= level if down else x[ci] >= level

    def locate(m):
        x, k = f_sub.start()
        h = 1.0 / m
        for j in range(m):
            s0 = j * h
            xn, kn = f_sub(s0, h, x, k)
            if hit(xn):
                lo, hi = 0.0, 1.0
                for _ in range(60):
                    mid = 0.5 * (lo + hi)
                    if hit(f_sub(s0, mid * h, x, k)[0]):
                        hi = mid
                    else:
                        lo = mid
                return True, s0 + hi * h, f_sub(s0, hi * h, x, k)[0]
            x, k = xn, kn
        return False, 1.0, x

    def close(a, b):
        return abs(a - b) <= M.CONTACT_TOL_REL * max(abs(a), abs(b)) + 1e-12

    m = 1
    ok, th, xe = locate(m)
    while m < M.CONTACT_MAX_SUB:
        m *= 2
        ok2, th2, xe2 = locate(m)
        # a crossing in the first substep at both m: the same single step, proves nothing
        same = (ok2 == ok and th2 * m >= 1.0 and abs(th2 - th) <= M.CONTACT_TOL_TIME
                and close(xe[1], xe2[1]) and close(xe[2], xe2[2]))
        ok, th, xe = ok2, th2, xe2
        if same:
            break
    return ok, th, xe, m


def _advance(f_sub, m: int, th: float) -> list[float]:
    """State at the fraction ``th`` of the step in substeps of ``1/m``."""
    x, k = f_sub.start()
    h = 1.0 / m
    j = 0
    while (j + 1) * h <= th:
        x, k = f_sub(j * h, h, x, k)
        j += 1
    if th - j * h > 0.0:
        x, k = f_sub(j * h, th - j * h, x, k)
    return x


def _clip(i, icmd, p) -> int:
    return _region(i, icmd, p[M.RES], p[M.KC], p[M.UMAX])


def _split(sub, level: float, down: bool, floor: bool) -> list[float]:
    """The step split where the current crosses ``level``: the end state."""
    ok, th, xe, _m = _fine_contact(sub, level, down, ci=2)
    if ok and th < 1.0:
        xz = [xe[0], xe[1], level if floor else xe[2]]
        cz, az = sub.inputs(th)
        xe, _k = sub(th, 1.0 - th, xz, sub.f(sub.q, cz, xz, az))
    return [xe[0], xe[1], max(xe[2], 0.0)]


class _SubStep:
    """RK4 steps of part of one step of one magnet, its stage inputs interpolated by the
    quadratic through their values at the step's fractions 0, 1/2 and 1."""

    def __init__(self, f, q, x0, k0, c0, ch, c1, a0, ah, a1, dt, ideal):
        self.f, self.q, self.x0, self.k0 = f, q, x0, k0
        self.c, self.a, self.dt, self.ideal = (c0, ch, c1), (a0, ah, a1), dt, ideal

    def start(self):
        return list(self.x0), list(self.k0)

    def inputs(self, s):
        c0, ch, c1 = self.c
        a0, ah, a1 = self.a
        return ((_lag(c0[0], ch[0], c1[0], s), _lag(c0[1], ch[1], c1[1], s)),
                (_lag(a0[0], ah[0], a1[0], s), _lag(a0[1], ah[1], a1[1], s)))

    def __call__(self, s0, h, x, k1):
        f, q = self.f, self.q
        cm, am = self.inputs(s0 + 0.5 * h)
        ce, ae = self.inputs(s0 + h)
        d = h * self.dt
        h2 = 0.5 * d
        k2 = f(q, cm, [x[c] + h2 * k1[c] for c in range(3)], am)
        k3 = f(q, cm, [x[c] + h2 * k2[c] for c in range(3)], am)
        k4 = f(q, ce, [x[c] + d * k3[c] for c in range(3)], ae)
        s6 = d / 6.0
        xn = [x[c] + s6 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c]) for c in range(3)]
        if self.ideal:
            xn[2] = x[2]
        kn = f(q, ce, xn, ae)
        if self.ideal:
            kn[2] = 0.0
        return xn, kn


def law_runner(controller, state, law_impl: str, *, warm_at_m: float | None = None):
    """How a law is stepped outside the compiled kernel (the reference engine, the
    bench's controller node): its Python source (``"python"``: the compiled kernel is
    checked against plain Python arithmetic), the numba law (``"numba"``), or the law
    exported to C and compiled by the system compiler (``"c"``, ``"c-float32"``:
    :mod:`maglev_control.export`; compiled here, in the constructor).

    ``warm_at_m``: compile or load the numba law now, by one step at rest at this gap
    on a scratch runner (its own copy of the state), so that the first real step does
    not pay for it (the bench starts its clock after this)."""
    if law_impl in ("c", "c-float32"):
        from ..export import CLawRunner

        return CLawRunner(controller, state,
                          float_type="float32" if law_impl == "c-float32" else "float64")
    compiled = law_impl == "numba"
    if warm_at_m is not None and compiled:
        LawRunner(controller, state, compiled=True).step(0.0, warm_at_m, 0.0, 0.0, warm_at_m)
    return LawRunner(controller, state, compiled=compiled)


def run_reference(spec, grid, pk, out, r: int, law_impl: str = "python") -> None:
    """Simulate one packed run of ``spec``; write into row ``r`` of the outputs
    (``law_impl``: see :func:`law_runner`)."""
    plant = spec.plant
    if not isinstance(plant, PlantModel):
        raise ConfigurationError(f"the plain-Python reference engine runs the magnet plug "
                                 f"(PlantModel); {type(plant).__name__} has no reference: "
                                 f"use engine='compiled'")
    model = plant.model_code
    p = pk.pp
    P = plant.n_points
    dt = grid.dt_s
    spt = grid.steps_per_tick
    k_act = grid.actuation_steps
    n_ticks = grid.n_ticks
    seeds = [int(s) for s in pk.seeds]
    laws = [law_runner(spec.controllers[q], ControllerState(
        params=pk.cp[q], values=pk.cs[q][:spec.controllers[q].n_state],
        period_s=grid.period_s), law_impl) for q in range(P)]
    consts = (p[M.XMIN], 1.0 / p[M.TLAG], p[M.RES], p[M.KC], p[M.UMAX], 1.0 / p[M.LC])
    ideal = model == M.MODEL_CURRENT
    tau = float(p[M.A2_TAU])

    # per magnet: state, held command, resting or free, smallest gap
    X = [[float(pk.x0[3 * q + c]) for c in range(3)] for q in range(P)]
    u = [min(max(X[q][2], 0.0), p[M.IMAX]) for q in range(P)]
    free = [0.0 if (X[q][0] >= p[M.SKID] and X[q][1] == 0.0) else 1.0 for q in range(P)]
    gmin = [X[q][0] for q in range(P)]

    def f(q, ge_km, s, a2):
        return list(_rhs(model, ge_km[0], ge_km[1], *consts, s[0], s[1], s[2], u[q], a2[0],
                         a2[1], free[q], 1.0))

    d0 = []
    for q in range(P):
        a2_init = _a2(p, X[q][0], X[q][1]) if (tau > 0.0 and X[q][0] < p[M.LIFT]) else (0.0, 0.0)
        d0 += f(q, _coeffs(p, 0.0), X[q], a2_init)
    hist = _History(sum(X, []), d0, dt)
    fsal = [d0[3 * q:3 * q + 3] for q in range(P)]
    commands: list[list[float]] = [[] for _ in range(P)]
    meas = [[0.0, 0.0, 0.0] for _ in range(P)]
    last_cmd = [0.0] * P
    last_age = [0.0] * P
    k_rec = 0
    status = EL.ST_COMPLETED
    where = -1
    t_end = n_ticks * spt * dt

    def record(t, state):
        nonlocal k_rec
        out.time[r, k_rec] = t
        out.state[r, k_rec] = state
        for q in range(P):
            out.meas[r, k_rec, q] = meas[q]
            out.cmd[r, k_rec, q] = last_cmd[q]
            out.age[r, k_rec, q] = last_age[q]
            out.sig[r, k_rec, q] = laws[q].signal_values
        k_rec += 1

    def a2_at(q, pos):
        if tau <= 0.0 or gmin[q] >= p[M.LIFT]:  # the A2 term acts once lifted off the skids
            return 0.0, 0.0
        s = hist.at(pos)
        return _a2(p, s[3 * q], s[3 * q + 1])

    alive = True
    for j in range(n_ticks):
        n0 = j * spt
        tj = n0 * dt
        cmds = []
        for q in range(P):
            a = float(pk.ages[q, j] if pk.ages.shape[1] > 1 else pk.ages[q, 0])
            y = hist.at(n0 - a / dt)[3 * q:3 * q + 3]
            sens = pk.sens[q]
            for c in range(3):
                if sens[c] > 0.0:
                    y[c] += sens[c] * normal_py(seeds[q], j * 3 + c)
                if sens[3 + c] > 0.0:
                    y[c] = math.floor(y[c] / sens[3 + c] + 0.5) * sens[3 + c]
            meas[q] = y
            last_age[q] = a
            cmds.append(laws[q].step(tj, y[0], y[1], y[2], float(pk.ref[q])))
        if not all(math.isfinite(c) for c in cmds):
            # the kernel's rule: a non-finite command ends the run; recorded without
            # commands and signals (never NaN)
            for q in range(P):
                last_cmd[q] = 0.0
                laws[q].signal_values[:] = 0.0
            status, t_end, alive = EL.ST_BAD_COMMAND, tj, False
            record(tj, sum(X, []))
            break
        for q in range(P):
            commands[q].append(cmds[q])
            last_cmd[q] = cmds[q]
        if j % grid.record_every == 0:
            record(tj, sum(X, []))
        for k in range(spt):
            n = n0 + k
            t = n * dt
            fresh = [False] * P
            if n >= k_act and (n - k_act) % spt == 0:
                for q in range(P):
                    u[q] = min(max(commands[q][(n - k_act) // spt], 0.0), p[M.IMAX])
                    if ideal:
                        X[q][2] = u[q]
                    fresh[q] = True
            c0, ch, c1 = _coeffs(p, t), _coeffs(p, t + 0.5 * dt), _coeffs(p, t + dt)
            pos = n - tau / dt
            a0 = [a2_at(q, pos) for q in range(P)]
            ah = [a2_at(q, pos + 0.5) for q in range(P)]
            a1 = [a2_at(q, pos + 1.0) for q in range(P)]
            for q in range(P):
                if free[q] == 0.0 and _skid_accel(c0[0], c0[1], p[M.XMIN], X[q][0],
                                                  X[q][2]) < 0.0:
                    free[q] = 1.0
                    fresh[q] = True
            k1 = [f(q, c0, X[q], a0[q]) if fresh[q] else fsal[q] for q in range(P)]
            hist.xp.append(sum(X, []))
            hist.dp.append(sum(k1, []))
            h2 = 0.5 * dt
            s6 = dt / 6.0
            Xn, E1 = [], []
            for q in range(P):
                x, v, i = X[q]
                k2 = f(q, ch, [x + h2 * k1[q][0], v + h2 * k1[q][1], i + h2 * k1[q][2]], ah[q])
                k3 = f(q, ch, [x + h2 * k2[0], v + h2 * k2[1], i + h2 * k2[2]], ah[q])
                k4 = f(q, c1, [x + dt * k3[0], v + dt * k3[1], i + dt * k3[2]], a1[q])
                xn = x + s6 * (k1[q][0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
                vn = v + s6 * (k1[q][1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
                # the ideal current source has di/dt = 0: its current stays as it is
                inn = i if ideal else i + s6 * (k1[q][2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
                Xn.append([xn, vn, inn])
            if not all(math.isfinite(c) for s in Xn for c in s):
                status, t_end, alive = EL.ST_DIVERGED, t, False
                record(t, sum(X, []))
                break
            for q in range(P):
                E1.append(f(q, c1, Xn[q], a1[q]))
                gmin[q] = min(gmin[q], Xn[q][0])
            best, hit, level, code = 2.0, -1, 0.0, EL.ST_COMPLETED
            landed, subs, m_hit, x_hit = set(), {}, 1, None
            for q in range(P):
                xn = Xn[q][0]
                if free[q] == 1.0 and xn >= p[M.SKID] and gmin[q] >= p[M.LIFT] \
                        and xn > p[M.RAIL]:
                    # not lifted yet: an inelastic landing, it rests on the skids again
                    Xn[q] = [p[M.SKID], 0.0, Xn[q][2]]
                    free[q] = 0.0
                    E1[q] = f(q, c1, Xn[q], a1[q])
                    landed.add(q)
                    continue
                if _on_rail(xn, Xn[q][1], p[M.RAIL], dt):
                    # on the rail, or closing on it faster than a step resolves
                    lv, c = p[M.RAIL], EL.ST_RAIL
                elif free[q] == 1.0 and xn >= p[M.SKID]:
                    lv, c = p[M.SKID], EL.ST_SKID
                else:
                    continue
                sub = _SubStep(f, q, X[q], k1[q], c0, ch, c1, a0[q], ah[q], a1[q], dt, ideal)
                subs[q] = sub
                ok, fr, xe, m = _fine_contact(sub, lv, c == EL.ST_RAIL)
                if not ok:  # the coarse step overshot: the fine end state; the run goes on
                    Xn[q] = list(xe)
                    E1[q] = f(q, c1, Xn[q], a1[q])
                    if ideal:
                        E1[q][2] = 0.0
                    continue
                if fr < best:
                    best, hit, level, code, m_hit, x_hit = fr, q, lv, c, m, xe
            if hit < 0 and model == M.MODEL_VOLTAGE:
                for q in range(P):
                    if q in landed:
                        continue
                    sub = _SubStep(f, q, X[q], k1[q], c0, ch, c1, a0[q], ah[q], a1[q], dt, ideal)
                    if Xn[q][2] < 0.0:
                        # the chopper cannot reverse the current: split at its zero, the
                        # rest of the step from exactly 0
                        Xn[q] = _split(sub, 0.0, True, True)
                    else:
                        z0 = _clip(X[q][2], u[q], p)
                        z1 = _clip(Xn[q][2], u[q], p)
                        if z0 == z1 or p[M.KC] <= 0.0:
                            continue
                        # the chopper's drive entered or left its clip |u| = u_max: split
                        # where the current crosses that level (u falls as i rises)
                        up = z1 > z0
                        plus = (z0 == 0) if up else (z0 == 1)
                        lvl = (p[M.RES] * u[q] + p[M.KC] * u[q]
                               - (p[M.UMAX] if plus else -p[M.UMAX])) / p[M.KC]
                        Xn[q] = _split(sub, lvl, not up, False)
                    E1[q] = f(q, c1, Xn[q], a1[q])
            if hit >= 0:
                te = t + best * dt
                state = []
                for q in range(P):
                    if q in landed:
                        state += Xn[q]
                    elif q == hit:
                        state += list(x_hit)
                    else:
                        sub = subs.get(q) or _SubStep(f, q, X[q], k1[q], c0, ch, c1, a0[q],
                                                      ah[q], a1[q], dt, ideal)
                        state += _advance(sub, m_hit, best)
                state[3 * hit] = level
                status, t_end, where, alive = code, te, hit, False
                record(te, state)
                break
            X = Xn
            fsal = E1
            hist.xm.append(sum(X, []))
            hist.dm.append(sum(fsal, []))
        if not alive:
            break
    if alive:
        record(n_ticks * spt * dt, sum(X, []))
    out.status[r] = status
    out.t_end[r] = t_end
    out.n_valid[r] = k_rec
    out.where[r] = where
