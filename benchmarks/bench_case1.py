"""The paper's case 1 against the simple run, one 5 s run each, and what each part costs.

``.venv/bin/python benchmarks/bench_case1.py [--reps 9] [--batch N] [--processes K]``

Every variant is the ``case1`` scenario's run (5 s, dt = 10 us, 10 kHz, from the skids)
through ``simulate_batch([spec])``, changed one part at a time:

* ``pd const``: PD, 1 ms constant delay, no A2 term (the reference of the ratios);
* ``pd +A2``: the same with the scenario's A2 X(t - tau) term (tau = 1 ms);
* ``arc const`` / ``arc +A2`` / ``arc +CAN``: ARC, each part alone;
* ``case1``: ARC, the gap-sensor frame on a 500 kbit/s bus at 60 %, and the A2 term.

The variants are timed in turns (one of each per round) so that the machine's drift
hits them alike; medians over ``--reps`` rounds; ratios in this one process. Issue 14's
targets: case 1 at most 1.5x the PD run; the A2 term adds at most 20 % to a run.
``--batch N`` times each variant as one ``simulate_batch`` of N runs instead (seeds
1000 .. 1000 + N - 1, so that every run draws its own bus): wall time over N, the
batch's chunks running on every numba thread (so not comparable with the single-run
figures; take N of some hundreds, so that each chunk holds many runs).

A single run's times move by up to 20 % from one process to the next on the same
compiled code (measured here: the same kernel ran the plain PD run in 37 ms in one
process and in 47-48 ms in the next two), so one process's ratio can mislead.
``--processes K`` runs the whole measurement in K fresh processes, one after the
other, and prints each one's ratios and their median and range.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time

import numba
from _processes import add_options, check_counts, in_processes

from maglev_control import get_controller, simulate_batch
from maglev_control.delay import ConstantDelay
from maglev_control.plants import StateDelayTerm
from maglev_control.scenario import load_scenario


def variants() -> tuple[dict, object]:
    """The specs by name, and the grid they share."""
    sc = load_scenario("case1")
    base = sc.run_spec()
    no_a2 = dataclasses.replace(base.plant, state_delay=StateDelayTerm())
    pd = get_controller("pd")
    const = ConstantDelay(1e-3)
    return {
        "pd const": dataclasses.replace(base, controller=pd, plant=no_a2, delay=const),
        "pd +A2": dataclasses.replace(base, controller=pd, delay=const),
        "arc const": dataclasses.replace(base, plant=no_a2, delay=const),
        "arc +A2": dataclasses.replace(base, delay=const),
        "arc +CAN": dataclasses.replace(base, plant=no_a2),
        "case1": base,
    }, sc.grid()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=9, help="rounds (default 9)")
    ap.add_argument("--batch", type=int, default=1,
                    help="runs per variant, one simulate_batch call (default 1)")
    add_options(ap)
    args = ap.parse_args()
    check_counts(ap, args, ("reps", "batch", "processes"))
    if args.processes > 1:
        return _in_processes(args)
    specs, grid = variants()
    n = args.batch
    runs = {k: [s] if n == 1 else [dataclasses.replace(s, seed=1000 + i) for i in range(n)]
            for k, s in specs.items()}
    for b in runs.values():  # compile or load the kernel, draw the designs once
        simulate_batch(b[:2], grid)
    times: dict[str, list[float]] = {k: [] for k in specs}
    for _ in range(args.reps):
        for k, b in runs.items():
            t0 = time.perf_counter()
            res = simulate_batch(b, grid)
            times[k].append((time.perf_counter() - t0) / n)
            bad = [r.status for r in res if r.status != "completed"]
            assert not bad, (k, bad)
    med = {k: statistics.median(v) for k, v in times.items()}
    if args.json:
        print(json.dumps(med))
        return
    ref = med["pd const"]
    what = "one 5 s run each" if n == 1 else \
        f"batches of {n} runs of 5 s on {numba.get_num_threads()} threads, wall time / {n}"
    print(f"{what}, median of {args.reps} rounds (this process):")
    for k, v in med.items():
        print(f"  {k:10s} {v * 1e3:7.1f} ms  {v / ref:5.2f}x pd const")
    print(f"A2 term: {(med['pd +A2'] / ref - 1) * 100:+.0f} % on PD, "
          f"{(med['arc +A2'] / med['arc const'] - 1) * 100:+.0f} % on ARC (target <= 20 %)")
    print(f"case1 / pd const = {med['case1'] / ref:.2f} (target <= 1.5)")


def _ratios(med: dict[str, float]) -> dict[str, float]:
    ref = med["pd const"]
    return {"case1 / pd const": med["case1"] / ref, "A2 on PD": med["pd +A2"] / ref - 1,
            "A2 on ARC": med["arc +A2"] / med["arc const"] - 1}


def _in_processes(args: argparse.Namespace) -> None:
    """The measurement in ``args.processes`` fresh processes, one after the other."""
    meds = []
    argv = ["--reps", str(args.reps), "--batch", str(args.batch)]
    for k, med in enumerate(in_processes(__file__, argv, args.processes)):
        meds.append(med)
        r = _ratios(meds[-1])
        print(f"process {k + 1}: pd const {meds[-1]['pd const'] * 1e3:.1f} ms, case1 / pd "
              f"{r['case1 / pd const']:.2f}, A2 {r['A2 on PD'] * 100:+.0f} % on PD, "
              f"{r['A2 on ARC'] * 100:+.0f} % on ARC", flush=True)
    for name, target, pct in (("case1 / pd const", "<= 1.5", False),
                              ("A2 on PD", "<= +20 %", True), ("A2 on ARC", "<= +20 %", True)):
        v = sorted(_ratios(m)[name] for m in meds)
        f = (lambda x: f"{x * 100:+.0f} %") if pct else (lambda x: f"{x:.2f}")
        print(f"{name}: median {f(statistics.median(v))}, range {f(v[0])} .. {f(v[-1])} over "
              f"{len(v)} processes (target {target})")


if __name__ == "__main__":
    main()
