"""Simulate the paper's Case 1 and compare controllers.

    python examples/simulate_case1.py [OUT]

Case 1 (the shipped scenario ``case1``): lift from the skids (16 mm) to 8.5 mm, the gap
sensor's frame on a 500 kbit/s CAN bus at 60 % load, the paper's A2 X(t - tau) term.
Each controller runs on the same scenario; the table prints the step metrics
(``metrics.step_info``, about the target) and the figure overlays the runs.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import maglev_control as mc
from maglev_control.metrics import steady_state_error, step_info
from maglev_control.plotting import plot_overlay
from maglev_control.scenario import load_scenario


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    quick = bool(os.environ.get("MAGLEV_EXAMPLE_QUICK"))
    sc = load_scenario("case1")
    grid = sc.grid(duration_s=1.5 if quick else 5.0)
    names = ("pid", "smc", "arc", "arc-yt")
    # one batch per controller (a batch runs one law); each is the scenario's own run
    runs = [mc.simulate_batch([sc.run_spec(sc.controller(n))], grid)[0] for n in names]
    print(f"{sc.title}\n{'controller':10s} {'status':10s} {'rise [s]':>9s} {'settling [s]':>13s}"
          f" {'overshoot':>10s} {'error [mm]':>11s}")
    for n, r in zip(names, runs, strict=True):
        si = step_info(r)
        print(f"{n:10s} {r.status:10s} {si['rise_time_s']:9.3f} {si['settling_time_s']:13.3f}"
              f" {si['overshoot_percent']:9.2f}% {steady_state_error(r) * 1e3:11.4f}")
    plot_overlay(dict(zip(names, runs, strict=True)), out / "case1_controllers.png",
                 title=sc.title)
    print(f"wrote {out / 'case1_controllers.png'}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples"))
