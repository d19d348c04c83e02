"""CAN bus simulation speed, and the same model written with SimPy for comparison.

``.venv/bin/python benchmarks/bench_canbus.py`` (``make bench`` installs SimPy).
Prints frames simulated per second of wall time for 20 s of traffic on a
500 kbit/s bus at loads 0.3/0.6/0.9 (median of 3), for the compiled bus and the Python
reference in the same run (issue 14: 20 s at 0.9 in at most 0.05 s, >= 2 million
frames/s), and the gap-sensor delay statistics at both priorities.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from maglev_control.canbus import CanBus, background_messages, loop_messages, response_times
from maglev_control.canbus.frames import stuffed_body_bits


def simpy_bus(messages, bitrate, duration, seed=0):
    """The same bus in SimPy: one process per message, a bus process arbitrating."""
    import simpy

    env = simpy.Environment()
    rng = np.random.default_rng(seed)
    pending: dict[int, list] = {m.can_id: [] for m in messages}
    wake = {"ev": env.event()}
    sent = [0]

    def source(m):
        yield env.timeout(m.phase_s)
        while True:
            data = rng.integers(0, 256, m.n_bytes, dtype=np.uint8)
            q = pending[m.can_id]
            if m.buffer == "overwrite" and q:
                q.pop(0)
            q.append((env.now, stuffed_body_bits(m.can_id, data) + 13))
            if not wake["ev"].triggered:
                wake["ev"].succeed()
            yield env.timeout(m.period_s)

    def bus():
        while True:
            ready = [cid for cid, q in pending.items() if q]
            if not ready:
                wake["ev"] = env.event()
                yield wake["ev"]
                continue
            cid = min(ready)
            _, bits = pending[cid].pop(0)
            yield env.timeout(bits / bitrate)
            sent[0] += 1

    for m in messages:
        env.process(source(m))
    env.process(bus())
    t0 = time.perf_counter()
    env.run(until=duration)
    return sent[0], time.perf_counter() - t0


def main() -> None:
    rate = 500_000
    print("20 s of traffic on a 500 kbit/s bus, periodic background, sensor frame every 1 ms")
    print("| load | priority | offered / carried | frames | compiled [s] (median of 5) | "
          "frames/s | python [s] | python / compiled | mean [ms] | p50 | p99 | max | "
          "bound [ms] | lost |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for pr in ("lowest", "highest"):
        for load in (0.3, 0.6, 0.9):
            loop = loop_messages(1e-3, pr)
            bg = background_messages(rate, load, reserved=loop, seed=0)
            bus = CanBus(loop + bg, rate, hop_latency_s=20e-6, seed=1)
            bus.run(0.1, engine="compiled")  # compiled once (cached on disk)
            walls, res = [], None
            for _ in range(5):
                res = bus.run(20.0, engine="compiled")
                walls.append(res.wall_s)
            w = statistics.median(walls)
            ref = bus.run(20.0, engine="python")
            assert np.array_equal(ref.logs["GapSensor"].reception,
                                  res.logs["GapSensor"].reception, equal_nan=True)
            log = res.logs["GapSensor"]
            d = res.delays("GapSensor")[~log.lost] * 1e3
            R = (response_times(bus.messages, rate)["GapSensor"].R_s + res.hop_latency_s) * 1e3
            print(f"| {load} | {pr} | {res.offered_load:.4f} / {res.load:.4f} | "
                  f"{res.frames_sent} | {w:.4f} | "
                  f"{res.frames_sent / w:.0f} | {ref.wall_s:.2f} | {ref.wall_s / w:.0f} | "
                  f"{d.mean():.4f} | {np.median(d):.4f} | "
                  f"{np.percentile(d, 99):.4f} | {d.max():.4f} | {R:.4f} | "
                  f"{int(log.lost.sum())} |")
    try:
        loop = loop_messages(1e-3, "lowest")
        msgs = loop + background_messages(rate, 0.9, reserved=loop, seed=0)
        n_simpy, w_simpy = simpy_bus(msgs, rate, 20.0)
        own = CanBus(msgs, rate, seed=1).run(20.0, engine="python")
        print(f"SimPy version of the same bus (no jitter/errors/logs), load 0.9: {n_simpy} "
              f"frames in {w_simpy:.2f} s = {n_simpy / w_simpy:.0f} frames/s; the Python "
              f"reference loop: {own.frames_sent / own.wall_s:.0f} frames/s "
              f"({(own.frames_sent / own.wall_s) / (n_simpy / w_simpy):.1f}x)")
    except ImportError:
        print("SimPy not installed: pip install simpy to compare")


if __name__ == "__main__":
    main()
