"""A/B: the engine of this checkout against another commit, measured in one run.

``.venv/bin/python benchmarks/ab_engine.py --base REF`` checks ``REF`` out into a
temporary git worktree and times, alternately in fresh processes of this
interpreter (so neither side owns a warmer machine), the two figures of
``bench_engine.py``: the 5 s single run (PD at 10 kHz, dt 10 us, 1 ms delay, from the
skids; ``--input`` picks the plant's input model) and the 1000-run batch (kp varied,
record every 10th tick). Prints each
round and the medians with the ratio new / base. The machines here are shared and
noisy: compare the ratio, not the absolute figures across sessions.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_CHILD = r"""
import json, statistics, sys, time
import maglev_control as mc
from maglev_control import RunSpec, TimeGrid, simulate, simulate_batch
plant = mc.PlantModel(input="__INPUT__")
kw = dict(duration_s=5.0, dt_s=1e-5, controller_rate_Hz=1e4, delay=1e-3)
simulate("pd", plant, **kw)  # load the cached kernel (or compile it)
ts = []
for _ in range(__REPS__):
    t0 = time.perf_counter(); simulate("pd", plant, **kw); ts.append(time.perf_counter() - t0)
grid = TimeGrid(duration_s=5.0, dt_s=1e-5, controller_rate_Hz=1e4, record_every=10)
n = __NBATCH__
specs = [RunSpec(controller=mc.get_controller("pd", kp_N_per_m=9e4 * (0.8 + 0.4 * k / n)),
                 plant=plant, delay=1e-3) for k in range(n)]
simulate_batch(specs[:32], grid)
tb = []
for _ in range(__BREPS__):
    t0 = time.perf_counter(); simulate_batch(specs, grid); tb.append(time.perf_counter() - t0)
print(json.dumps({"file": mc.__file__, "single": statistics.median(ts),
                  "batch": statistics.median(tb)}))
"""


def _measure(src: Path, reps: int, nbatch: int, breps: int, inp: str = "current") -> dict:
    env = dict(os.environ, PYTHONPATH=str(src))
    code = (_CHILD.replace("__REPS__", str(reps)).replace("__NBATCH__", str(nbatch))
            .replace("__BREPS__", str(breps)).replace("__INPUT__", inp))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout
    d = json.loads(out.strip().splitlines()[-1])
    if not d["file"].startswith(str(src)):
        raise RuntimeError(f"imported {d['file']}, expected a file under {src}")
    return d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--base", required=True, help="git ref of the base engine (e.g. HEAD~3)")
    ap.add_argument("--new", default=None,
                    help="git ref of the new engine (default: this working tree)")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds (default 5)")
    ap.add_argument("--reps", type=int, default=7, help="single runs per round (median)")
    ap.add_argument("--batch", type=int, default=1000, help="runs in the batch (1000)")
    ap.add_argument("--batch-reps", type=int, default=3, help="batches per round (median)")
    ap.add_argument("--input", default="current", choices=("current", "current_lag", "voltage"),
                    help="the plant's input model (default current)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="maglev-ab-") as tmp:
        wt = Path(tmp) / "base"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(wt),
                        args.base], check=True, capture_output=True)
        wn = Path(tmp) / "new"
        if args.new:  # a commit, so that editing this tree meanwhile changes nothing
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(wn),
                            args.new], check=True, capture_output=True)
        try:
            sides = {"base": wt / "src", "new": (wn if args.new else ROOT) / "src"}
            for side, src in sides.items():  # compile both kernels before timing
                _measure(src, 1, 32, 1, args.input)
                print(f"{side}: {src} ready", file=sys.stderr)
            res: dict[str, list[dict]] = {"base": [], "new": []}
            for k in range(args.rounds):
                order = ("base", "new") if k % 2 == 0 else ("new", "base")
                for side in order:
                    d = _measure(sides[side], args.reps, args.batch, args.batch_reps,
                                 args.input)
                    res[side].append(d)
                    print(f"round {k + 1} {side:4s}: single {d['single'] * 1e3:6.1f} ms   "
                          f"batch of {args.batch} {d['batch']:6.3f} s")
        finally:
            for w in (wt, wn):
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                str(w)], check=False, capture_output=True)
    for key, unit, scale in (("single", "ms", 1e3), ("batch", "s", 1.0)):
        b = statistics.median(d[key] for d in res["base"])
        n = statistics.median(d[key] for d in res["new"])
        print(f"{key:6s}: base {b * scale:.3f} {unit}, new {n * scale:.3f} {unit}; "
              f"new / base = {n / b:.3f} (medians of {args.rounds} rounds)")


if __name__ == "__main__":
    main()
