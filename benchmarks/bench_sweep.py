"""Monte Carlo sweep throughput: runs per second in-process, against a single run.

``.venv/bin/python benchmarks/bench_sweep.py [--runs N]`` (default 2000; the issue's
figure is 10 000 runs). Each run: the ``nominal`` scenario, 5 s at dt = 10 us, PD at 10 kHz,
1 ms constant delay, random kp and mass, records every 10th tick (the batch kernel's
path); the store and the metrics are included, as in `maglev sweep`. Scenarios with
the paper's A2 term or a CAN bus cost more per run (history reads in every RK4 stage;
a bus simulation per run). ``--case1`` also runs, in the same process, as many
``case1``-style runs (the scenario's ARC, random bus load 0.3-0.9, the paper's A2 drawn
per run, mass +-20 kg) and prints the ratio (issue 14's target: at most 3x).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import maglev_control as mc
from maglev_control.sweep import Sweep, run_sweep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=2000)
    ap.add_argument("--case1", action="store_true",
                    help="also time case1-style runs (CAN bus, A2, ARC) and print the ratio")
    args = ap.parse_args()
    sw = Sweep.from_dict({
        "name": "bench", "scenario": "nominal", "controller": "pd", "runs": args.runs,
        "seed": 1, "duration_s": 5.0, "record_every": 10,
        "params": {"delay_s": {"dist": "constant", "value": 1e-3},
                   "mass_offset_kg": {"dist": "uniform", "low": -10.0, "high": 10.0},
                   "controller.kp_N_per_m": {"dist": "uniform", "low": 7e4, "high": 1.1e5}}})
    with tempfile.TemporaryDirectory() as d:
        warm = {k: getattr(sw, k) for k in ("name", "scenario", "controller", "seed",
                                            "record_every", "params")}
        run_sweep(Sweep.from_dict({**warm, "runs": 64, "duration_s": 5.0}), d + "/warm",
                  progress=False)  # compile / load the kernels
        t0 = time.perf_counter()
        run_sweep(sw, d + "/run", progress=True)  # the default blocks, as `maglev sweep`
        wall = time.perf_counter() - t0
    kw = dict(delay=1e-3, duration_s=5.0, start="skids", record_every=10)
    mc.simulate("pd", **kw)  # load the single-run kernel
    singles = []
    for _ in range(5):
        t1 = time.perf_counter()
        mc.simulate("pd", **kw)
        singles.append(time.perf_counter() - t1)
    single = statistics.median(singles)
    print(f"{args.runs} runs of 5 s in-process: {wall:.1f} s = {args.runs / wall:.1f} runs/s, "
          f"{wall / args.runs * 1e3:.2f} ms per run; a single run alone takes "
          f"{single * 1e3:.1f} ms, median of 5 ({single / (wall / args.runs):.1f}x the "
          f"per-run cost)")
    if args.case1:
        c1 = Sweep.from_dict({
            "name": "bench-case1", "scenario": "case1", "runs": args.runs, "seed": 1,
            "duration_s": 5.0, "record_every": 10,
            "params": {"bus_load": {"dist": "uniform", "low": 0.3, "high": 0.9},
                       "a2": {"dist": "paper"},
                       "mass_offset_kg": {"dist": "uniform", "low": -20.0, "high": 20.0}}})
        with tempfile.TemporaryDirectory() as d:
            warm = {**{k: getattr(c1, k) for k in ("name", "scenario", "seed", "params")},
                    "runs": 64, "duration_s": 5.0, "record_every": 10}
            run_sweep(Sweep.from_dict(warm), d + "/warm", progress=False)
            t0 = time.perf_counter()
            run_sweep(c1, d + "/run", progress=True)
            w1 = time.perf_counter() - t0
        print(f"{args.runs} case1-style runs (ARC, CAN bus at load 0.3-0.9, A2 drawn, mass "
              f"+-20 kg): {w1:.1f} s = {w1 / args.runs * 1e3:.2f} ms per run; "
              f"{w1 / wall:.2f}x the PD sweep above (target: at most 3x)")


if __name__ == "__main__":
    main()
