"""What the real-time bench sustains on this machine: achieved rate, tick jitter,
latencies and missed deadlines at several controller rates, on the in-process
virtual bus and across processes over udp_multicast (loopback).

    .venv/bin/python benchmarks/bench_realtime.py [--seconds 3] [--rates 500 1000 2000]
        [--scheduling auto normal]

Prints one line per (interface, rate, spin, scheduling) — scheduling only matters for
node processes (udp_multicast) — with the longest pause of each node loop (plant /
controller); each run is a PD controller holding the magnet for ``--seconds`` of wall
clock. Real time on a shared 2-core machine: quote
medians and p99, and expect the worst case to move from run to run.
"""

from __future__ import annotations

import argparse
import tempfile

from maglev_control.bench import BenchConfig, run_bench


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[500.0, 1000.0, 2000.0])
    ap.add_argument("--interfaces", nargs="+", default=["virtual", "udp_multicast"])
    ap.add_argument("--spins", type=float, nargs="+", default=[0.0, 3e-4])
    ap.add_argument("--scheduling", nargs="+", default=["auto"],
                    choices=["auto", "realtime", "normal"])
    args = ap.parse_args()
    print(f"{'interface':14s} {'rate':>6s} {'spin':>6s} {'status':>10s} {'achieved':>9s} "
          f"{'jit med':>8s} {'jit p99':>8s} {'jit max':>8s} {'loop med':>9s} {'loop p99':>9s} "
          f"{'loop max':>9s} {'missed':>6s} {'skipped':>7s} {'stall p/c':>12s}  scheduling")
    runs = [(i, r, s, m) for i in args.interfaces for r in args.rates for s in args.spins
            for m in (args.scheduling if i != "virtual" else args.scheduling[:1])]
    for iface, rate, spin, sched in runs:
        spin_eff = min(spin, 0.3 / rate)
        with tempfile.TemporaryDirectory() as d:
            cfg = BenchConfig(controller="pd", duration_s=args.seconds, rate_Hz=rate,
                              interface=iface, spin_s=spin_eff, scheduling=sched)
            r = run_bench(cfg, d, live=False)
        t = r.timing
        j, ll = t["tick_jitter"], t["loop_latency"]
        st = t["stalls"]
        got = r.node_status.get("controller", {}).get("scheduling", "?")
        print(f"{iface:14s} {rate:6.0f} {spin_eff * 1e6:4.0f}us {r.status[:10]:>10s} "
              f"{t['achieved_rate_Hz']:8.1f}  {j['median'] * 1e6:6.0f}us "
              f"{j['p99'] * 1e6:6.0f}us {j['max'] * 1e6:6.0f}us "
              f"{ll['median'] * 1e3:7.3f}ms {ll['p99'] * 1e3:7.3f}ms "
              f"{ll['max'] * 1e3:7.3f}ms {t['missed_deadlines']:6d} "
              f"{t['skipped_ticks']:7d} {st['plant']['max_s'] * 1e3:5.1f}/"
              f"{st['controller']['max_s'] * 1e3:4.1f}ms  {got}", flush=True)


if __name__ == "__main__":
    main()
