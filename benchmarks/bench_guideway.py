"""The two-point unit on a girder in the compiled engine against the single magnet.

Issue 13's target: a 10 s run of the two-point unit on a 2-mode girder at dt = 10 us
with 10 kHz control costs at most 3x per simulated second what the single magnet
costs (ratio in one run); a 1000-run batch goes parallel like the magnet's. Also
times the same run on the generic step (the kernel's fast step for the unit at rest on
one span of two modes switched off), which moving units and other shapes take.

Prints medians of repeated runs (this machine is shared: compare the ratios).

    python benchmarks/bench_guideway.py [--runs 1000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np

import maglev_control as mc
from maglev_control.engine.api import RunSpec, TimeGrid, simulate_batch
from maglev_control.guideway import LI2015_TWO_POINT, GirderPlant, current_pd_for


def _medians(fns, repeat):
    """Median time of each function, timed in turns (so that the machine's load
    drifting over the run falls on all of them alike), and the median of the per-turn
    ratios to the last function."""
    out = [[] for _ in fns]
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            t = time.perf_counter()
            fn()
            out[k].append(time.perf_counter() - t)
    ratios = [statistics.median(a / b for a, b in zip(o, out[-1], strict=True)) for o in out]
    return [statistics.median(o) for o in out], ratios


@dataclasses.dataclass(frozen=True)
class _GenericStep(GirderPlant):
    """The unit with the kernel's fast step switched off."""

    def pack(self):
        from maglev_control.plants import _girder as G

        p = super().pack()
        p[G.FAST] = 0.0
        return p


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--duration", type=float, default=10.0)
    a = ap.parse_args()
    grid = TimeGrid(duration_s=a.duration, dt_s=1e-5, controller_rate_Hz=1e4)
    case = LI2015_TWO_POINT.with_(k_I_V_A=80.0)
    plant = GirderPlant(case)
    x0 = plant.initial_state()
    x0[0] += 1e-4
    gw = RunSpec(controller=current_pd_for(case), plant=plant, initial_state=x0, delay=2e-4)
    gen = dataclasses.replace(gw, plant=_GenericStep(case))
    mag = RunSpec(controller=mc.get_controller("pd"), plant=mc.PlantModel(), delay=2e-4)
    for spec in (gw, gen, mag):
        simulate_batch([spec], TimeGrid(duration_s=0.01))  # compile / load
    (t_gw, t_gen, t_mag), (r_gw, r_gen, _) = _medians(
        [lambda s=s: simulate_batch([s], grid) for s in (gw, gen, mag)], a.repeat)
    print(f"one {a.duration:g} s run, dt 10 us, 10 kHz control, 0.2 ms delay "
          f"(medians of {a.repeat}, timed in turns; ratios: medians of the turns'):")
    print(f"  single magnet (pd):          {t_mag / a.duration * 1e3:7.2f} ms per simulated s")
    print(f"  two-point unit, 2 modes:     {t_gw / a.duration * 1e3:7.2f} ms per simulated s")
    print(f"  ratio {r_gw:.2f} (target <= 3)")
    print(f"  the same on the generic step:{t_gen / a.duration * 1e3:7.2f} ms per simulated s "
          f"(ratio {r_gen:.2f})")
    short = TimeGrid(duration_s=1.0, dt_s=1e-5, controller_rate_Hz=1e4, record_every=10)
    rng = np.random.default_rng(0)
    specs_gw, specs_mag = [], []
    for _ in range(a.runs):
        x = plant.initial_state()
        x[0] += rng.uniform(-2e-4, 2e-4)
        specs_gw.append(RunSpec(controller=current_pd_for(case), plant=plant, initial_state=x,
                                delay=float(rng.uniform(0, 4e-4))))
        specs_mag.append(RunSpec(controller=mc.get_controller("pd"), plant=mc.PlantModel(),
                                 delay=float(rng.uniform(0, 4e-4))))
    (tb_gw, tb_mag), (rb, _) = _medians(
        [lambda: simulate_batch(specs_gw, short), lambda: simulate_batch(specs_mag, short)],
        max(1, a.repeat // 2))
    print(f"batch of {a.runs} runs of 1 s (both cores):")
    print(f"  single magnet: {tb_mag / a.runs * 1e3:6.3f} ms per run")
    print(f"  two-point unit: {tb_gw / a.runs * 1e3:6.3f} ms per run  (ratio {rb:.2f})")


if __name__ == "__main__":
    main()
