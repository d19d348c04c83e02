"""A Monte Carlo sweep from Python: the same draws for ARC and arc-yt.

    python examples/monte_carlo.py [OUT]

Loads ``sweep_arc.toml`` and its counterpart ``sweep_arc_yt.toml`` (same seed, same
distributions: mass -20 .. +20 kg, bus load 0.3 .. 0.9, gap noise, the paper's A2),
runs both into resumable stores and prints the failure probabilities with their 95 %
intervals: ARC keeps a steady offset under an unknown mass (no integral action), arc-yt
(our design) estimates the mass.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

from maglev_control.sweep import SweepStore, load_sweep, run_sweep, summarize

HERE = Path(__file__).resolve().parent


def main(out: Path) -> None:
    runs = 16 if os.environ.get("MAGLEV_EXAMPLE_QUICK") else 200
    for f in ("sweep_arc.toml", "sweep_arc_yt.toml"):
        sw = dataclasses.replace(load_sweep(HERE / f), runs=runs)
        where = out / sw.name
        path = run_sweep(sw, where, resume=(where / "results.sqlite").exists(), progress=False)
        store = SweepStore(path, sw, resume=True)
        try:
            s = summarize(store.iter_rows())
        finally:
            store.close()
        lo, hi = s["failure_ci95"]
        print(f"{sw.controller:7s}: {s['failures']} of {s['runs']} runs fail (steady-state "
              f"error above {sw.failure_sse_m * 1e3:g} mm or contact): probability "
              f"{s['failure_probability']:.3f}, 95 % interval {lo:.3f} .. {hi:.3f}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples"))
