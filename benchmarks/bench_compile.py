"""The first compile of the engine's kernel, with a cold cache: numba's inliner against ours.

``.venv/bin/python benchmarks/bench_compile.py [--copies shared,numba] [--scenario case1]``

Each measurement is a fresh process with an empty cache directory of its own
(``XDG_CACHE_HOME``): it imports the package, then times its first compiled run of the
scenario (``simulate_batch([spec])``: the kernel, its tick loop with every plant's and
law's dispatch, compiled once), then a batch of two of it (the plants' lane steps, on
what the first compiled) and the one run again (the kernel loaded). ``--copies`` names
the inliner's copy for each process in turn (``engine/_inline_copy.py``: ``shared``
copies a callee's variable table once per call site, ``numba`` once per block, as numba
does); both give the same machine code. Minutes per process on this machine: run it
alone.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import maglev_control as mc
from maglev_control.scenario import load_scenario, scenario_path
from maglev_control.engine import _inline_copy
t_import = time.perf_counter() - t0
spec = load_scenario(scenario_path(sys.argv[1])).run_spec()
t0 = time.perf_counter(); mc.simulate_batch([spec]); t_first = time.perf_counter() - t0
t0 = time.perf_counter(); mc.simulate_batch([spec, spec]); t_two = time.perf_counter() - t0
t0 = time.perf_counter(); mc.simulate_batch([spec]); t_warm = time.perf_counter() - t0
print(json.dumps({"wrapped": _inline_copy.installed(), "import": t_import,
                  "first": t_first, "two": t_two, "warm": t_warm}))
"""


def measure(copy_mode: str, scenario: str) -> dict:
    """One cold process (see the module docs); its timings in seconds."""
    with tempfile.TemporaryDirectory(prefix="maglev-cold-") as cache:
        env = dict(os.environ, XDG_CACHE_HOME=cache, MAGLEV_CONTROL_INLINE_COPY=copy_mode)
        env.pop("NUMBA_CACHE_DIR", None)
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", _CHILD, scenario], env=env,
                             capture_output=True, text=True)
        wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"the {copy_mode} process failed:\n{out.stderr[-4000:]}")
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["process"] = wall
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--copies", default="shared,numba",
                    help="the inliner's copy of each process, in turn (default shared,numba)")
    ap.add_argument("--scenario", default="case1", help="a shipped scenario (default case1)")
    args = ap.parse_args(argv)
    modes = [m.strip() for m in args.copies.split(",") if m.strip()]
    bad = [m for m in modes if m not in ("shared", "numba")]
    if bad or not modes:
        ap.error(f"--copies: {args.copies!r}: each one of shared, numba")
    print(f"cold compile, scenario {args.scenario!r}, one fresh process and cache each "
          f"({os.cpu_count()} cores)")
    print(f"{'copy':8s} {'first run':>10s} {'then two':>10s} {'warm run':>9s} "
          f"{'process':>9s}")
    for mode in modes:
        r = measure(mode, args.scenario)
        if r["wrapped"] != (mode == "shared"):
            raise SystemExit(f"the {mode} process ran with the wrap {r['wrapped']}")
        print(f"{mode:8s} {r['first']:9.1f}s {r['two']:9.1f}s {r['warm']:8.3f}s "
              f"{r['process']:8.1f}s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
