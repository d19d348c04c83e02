"""The engine against its floor: a bare numba RK4 of the same delayed PD loop.

``.venv/bin/python benchmarks/bench_floor.py [--batch 1000] [--reps 7] [--processes K]``

The bare loop is the least any engine must do for this run: the ideal current source,
RK4 at dt = 10 us on (gap, velocity), PD (Eq. 12) at 10 kHz under zero-order hold, the
measurement 1 ms (ten ticks) old from a ring of tick states, no events, no records, no
phases; the force term in the same arithmetic as the magnet plug's, so that the ratio
measures what the engine adds, not how the force is written. The engine's run is
``simulate("pd", delay=1e-3)`` from 9 mm (no contact, nothing lands) recording every
tick; the batch is ``simulate_batch`` of ``--batch`` runs with kp varied, recording
every 10th tick, against the bare loop vectorised across the same runs. Both anchors
are checked to compute the same trajectory (final gap to 1e-9 relative) before they are
timed; medians, ratios in one run (issue 14: at most 1.3x for the single run, 1.5x for
the batch). ``--processes K`` repeats the whole measurement in K fresh processes, one
after the other, and prints each one's ratios and their median and range (why:
``_processes``).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import numpy as np
from _processes import add_options, check_counts, in_processes
from numba import njit, prange

import maglev_control as mc
from maglev_control import RunSpec, TimeGrid, simulate, simulate_batch

X0 = 0.009  # [m]: a start that lifts nothing and touches nothing


@njit(cache=True, error_model="numpy")
def _rhs(x, v, i, g, km, xmin):
    xf = max(x, xmin)  # the force term as the magnet plug writes it (plants._magnet.rhs)
    return v, g - (km * i * i) / (xf * xf)


@njit(cache=True, error_model="numpy")
def bare_single(x0, v0, kp, kd, ff, kf, km, g, xmin, xref, dt, spt, n_ticks, d_ticks):
    """One run: returns the final gap."""
    L = d_ticks + 1
    rx = np.empty(L)
    rv = np.empty(L)
    x, v = x0, v0
    h2 = 0.5 * dt
    s6 = dt / 6.0
    for j in range(n_ticks):
        rx[j % L] = x
        rv[j % L] = v
        if j >= d_ticks:
            y, yd = rx[(j - d_ticks) % L], rv[(j - d_ticks) % L]
        else:
            y, yd = x0, v0
        force = ff + kp * (y - xref) + kd * yd
        i = max(y, 0.0) * math.sqrt(max(force, 0.0) / kf)
        for _ in range(spt):
            a1, b1 = _rhs(x, v, i, g, km, xmin)
            a2, b2 = _rhs(x + h2 * a1, v + h2 * b1, i, g, km, xmin)
            a3, b3 = _rhs(x + h2 * a2, v + h2 * b2, i, g, km, xmin)
            a4, b4 = _rhs(x + dt * a3, v + dt * b3, i, g, km, xmin)
            x = x + s6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            v = v + s6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
    return x


@njit(cache=True, error_model="numpy")
def _bare_lanes(x0, v0, kp, kd, ff, kf, km, g, xmin, xref, dt, spt, n_ticks, d_ticks, out):
    R = kp.shape[0]
    L = d_ticks + 1
    rx = np.empty((L, R))
    rv = np.empty((L, R))
    x = np.full(R, x0)
    v = np.full(R, v0)
    cur = np.empty(R)
    h2 = 0.5 * dt
    s6 = dt / 6.0
    for j in range(n_ticks):
        w = j % L
        q = (j - d_ticks) % L
        for r in range(R):
            rx[w, r] = x[r]
            rv[w, r] = v[r]
        for r in range(R):
            y = rx[q, r] if j >= d_ticks else x0
            yd = rv[q, r] if j >= d_ticks else v0
            force = ff + kp[r] * (y - xref) + kd * yd
            cur[r] = max(y, 0.0) * math.sqrt(max(force, 0.0) / kf)
        for _ in range(spt):
            for r in range(R):  # runs innermost: vectorised
                xr, vr, i = x[r], v[r], cur[r]
                a1, b1 = _rhs(xr, vr, i, g, km, xmin)
                a2, b2 = _rhs(xr + h2 * a1, vr + h2 * b1, i, g, km, xmin)
                a3, b3 = _rhs(xr + h2 * a2, vr + h2 * b2, i, g, km, xmin)
                a4, b4 = _rhs(xr + dt * a3, vr + dt * b3, i, g, km, xmin)
                x[r] = xr + s6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
                v[r] = vr + s6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
    out[:] = x


@njit(cache=True, error_model="numpy", parallel=True)
def bare_batch(x0, v0, kp, kd, ff, kf, km, g, xmin, xref, dt, spt, n_ticks, d_ticks, chunk):
    """Every run, in chunks of ``chunk`` across the cores; returns the final gaps."""
    R = kp.shape[0]
    out = np.empty(R)
    n_chunks = (R + chunk - 1) // chunk
    for c in prange(n_chunks):
        a = c * chunk
        b = min(R, a + chunk)
        _bare_lanes(x0, v0, kp[a:b], kd, ff, kf, km, g, xmin, xref, dt, spt, n_ticks,
                    d_ticks, out[a:b])
    return out


def measure(reps: int, n: int) -> dict[str, float]:
    """Median times [s] of the engine and the bare loop, single and batch, in this
    process (each pair timed in turns)."""
    plant = mc.PlantModel()
    ep = plant.params
    kf, m, g = ep.force_constant, ep.mass_kg, ep.gravity_m_per_s2
    xmin = float(plant.pack()[26])
    kd = 5.4e3
    i0 = ep.current_for_force(m * g, X0)
    dt, spt, T = 1e-5, 10, 5.0
    n_ticks = int(round(T / (dt * spt)))
    common = (X0, 0.0)
    consts = (kd, m * g, kf, kf / m, g, xmin, 0.0085, dt, spt, n_ticks, 10)

    def engine_single():
        return simulate("pd", delay=1e-3, duration_s=T, initial_state=[X0, 0.0, i0])

    r = engine_single()
    xb = bare_single(*common, 9.0e4, *consts)
    assert r.status == "completed" and abs(r.gap[-1] - xb) <= 1e-9 * xb, (r.gap[-1], xb)
    te, tb = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        engine_single()
        te.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        bare_single(*common, 9.0e4, *consts)
        tb.append(time.perf_counter() - t0)
    out = {"single": statistics.median(te), "single bare": statistics.median(tb)}

    kps = 9e4 * (0.8 + 0.4 * np.arange(n) / n)
    grid = TimeGrid(duration_s=T, dt_s=dt, controller_rate_Hz=1e4, record_every=10)
    specs = [RunSpec(controller=mc.get_controller("pd", kp_N_per_m=float(k)), delay=1e-3,
                     initial_state=[X0, 0.0, i0]) for k in kps]
    import numba

    chunk = max(1, math.ceil(n / numba.get_num_threads()))
    chunk = max(1, math.ceil(chunk / math.ceil(chunk / 160)))
    batch = simulate_batch(specs, grid)
    xs = bare_batch(*common, kps, *consts, chunk)
    got = np.array([r.gap[-1] for r in batch])
    assert np.all(np.abs(got - xs) <= 1e-9 * xs)
    te, tb = [], []
    for _ in range(max(3, reps // 2)):
        t0 = time.perf_counter()
        simulate_batch(specs, grid)
        te.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        bare_batch(*common, kps, *consts, chunk)
        tb.append(time.perf_counter() - t0)
    out.update({"batch": statistics.median(te), "batch bare": statistics.median(tb)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=1000, help="runs in the batch (1000)")
    ap.add_argument("--reps", type=int, default=7, help="single runs timed (7)")
    add_options(ap)
    args = ap.parse_args()
    check_counts(ap, args, ("batch", "reps", "processes"))
    if args.processes > 1:
        return _in_processes(args)
    d = measure(args.reps, args.batch)
    if args.json:
        print(json.dumps(d))
        return
    n = args.batch
    e1, b1, e2, b2 = d["single"], d["single bare"], d["batch"], d["batch bare"]
    print(f"single 5 s run: engine {e1 * 1e3:.1f} ms, bare RK4 loop {b1 * 1e3:.1f} ms; "
          f"engine / bare = {e1 / b1:.2f} (target <= 1.3)")
    print(f"batch of {n}: engine {e2:.3f} s ({e2 / n * 1e3:.2f} ms/run), bare vectorised "
          f"{b2:.3f} s ({b2 / n * 1e3:.2f} ms/run); engine / bare = {e2 / b2:.2f} "
          f"(target <= 1.5)")


def _in_processes(args: argparse.Namespace) -> None:
    """The measurement in ``args.processes`` fresh processes (see ``_processes``)."""
    ds = []
    argv = ["--reps", str(args.reps), "--batch", str(args.batch)]
    for k, d in enumerate(in_processes(__file__, argv, args.processes)):
        ds.append(d)
        print(f"process {k + 1}: single {d['single'] * 1e3:.1f} ms / bare "
              f"{d['single bare'] * 1e3:.1f} ms = {d['single'] / d['single bare']:.2f}, "
              f"batch {d['batch']:.3f} s / bare {d['batch bare']:.3f} s = "
              f"{d['batch'] / d['batch bare']:.2f}", flush=True)
    for key, target in (("single", "1.3"), ("batch", "1.5")):
        v = sorted(d[key] / d[key + " bare"] for d in ds)
        print(f"{key} engine / bare: median {statistics.median(v):.2f}, range {v[0]:.2f} .. "
              f"{v[-1]:.2f} over {len(v)} processes (target <= {target})")


if __name__ == "__main__":
    main()
