"""Engine speed: single run, plain-Python reference, cold start from the cache, batch.

Run with ``make bench`` or ``.venv/bin/python benchmarks/bench_engine.py [--quick]``.
Prints medians of repeated runs; the machines here are shared and noisy, so
compare ratios measured in one run rather than absolute figures across runs.

The case (issue 2): 5 s simulated, dt = 10 us (500 000 RK4 steps), PD at 10 kHz,
constant 1 ms measurement delay, start on the skids.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

import numpy as np

import maglev_control as mc
from maglev_control import RunSpec, TimeGrid, simulate, simulate_batch


def _median_time(fn, repeats: int) -> tuple[float, list[float]]:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), ts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer repeats and a smaller batch")
    args = ap.parse_args()
    reps = 5 if args.quick else 9
    n_batch = 200 if args.quick else 1000

    kw = dict(duration_s=5.0, dt_s=1e-5, controller_rate_Hz=1e4, delay=1e-3)
    t0 = time.perf_counter()
    simulate("pd", **kw)
    print(f"first call in this process (compile or cache load): {time.perf_counter() - t0:.2f} s")

    med, ts = _median_time(lambda: simulate("pd", **kw), reps)
    print(f"single run, 5 s at dt 10 us, PD 10 kHz, 1 ms delay: median {med * 1e3:.1f} ms "
          f"over {reps} (min {min(ts) * 1e3:.1f}, max {max(ts) * 1e3:.1f}); "
          f"{med / 5e5 * 1e9:.0f} ns/step")
    rec = simulate("pd", record_every=10, **kw)
    med10, _ = _median_time(lambda: simulate("pd", record_every=10, **kw), reps)
    print(f"  same, recording every 10th tick: median {med10 * 1e3:.1f} ms")

    # plain-Python reference: the same loop, 0.2 s simulated, scaled to 5 s
    ref_s = 0.2
    t0 = time.perf_counter()
    ref = simulate("pd", engine="python", **{**kw, "duration_s": ref_s})
    t_ref = (time.perf_counter() - t0) * (5.0 / ref_s)
    comp = simulate("pd", **{**kw, "duration_s": ref_s})
    gap_diff = float(np.max(np.abs(ref.gap - comp.gap)))
    print(f"plain-Python reference of the same loop: {t_ref:.1f} s per 5 s (measured on "
          f"{ref_s} s, scaled); compiled is {t_ref / med:.0f}x faster; max |gap difference| "
          f"{gap_diff:.1e} m")

    # a second process: import + first simulate, with the on-disk cache warm
    code = ("import time; t0 = time.perf_counter(); import maglev_control as mc; t1 = "
            "time.perf_counter(); mc.simulate('pd', duration_s=0.1, delay=1e-3); "
            "print(f'{t1 - t0:.3f} {time.perf_counter() - t1:.3f}')")
    cold = []
    for _ in range(3):
        t0 = time.perf_counter()
        outp = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              check=True).stdout.split()
        cold.append((float(outp[0]), float(outp[1]), time.perf_counter() - t0))
    imp, first, total = (statistics.median(c[k] for c in cold) for k in range(3))
    print(f"second process: import {imp:.2f} s + first simulate {first:.2f} s "
          f"(process total {total:.2f} s incl. interpreter start), median of 3")

    # batch: N runs that differ in their proportional gain
    grid = TimeGrid(duration_s=5.0, dt_s=1e-5, controller_rate_Hz=1e4, record_every=10)
    specs = [RunSpec(controller=mc.get_controller("pd", kp_N_per_m=9e4 * (0.8 + 0.4 * k / n_batch)),
                     delay=1e-3) for k in range(n_batch)]
    simulate_batch(specs[:32], grid)  # load the kernel (and start its threads)
    med_b, ts_b = _median_time(lambda: simulate_batch(specs, grid), 5)
    print(f"batch of {n_batch} runs (5 s each, differing kp), all cores: median {med_b:.2f} s "
          f"over 5 (min {min(ts_b):.2f}); {med_b / n_batch * 1e3:.2f} ms/run, "
          f"{med / (med_b / n_batch):.1f}x the single-run throughput")
    assert rec.status == "completed"


if __name__ == "__main__":
    main()
