"""Instructions the compiled kernel executes, per function, counted by valgrind.

``.venv/bin/python benchmarks/count_instructions.py [--variant "pd const"] [--seconds 1]``

Timings on this shared machine move by 10-20 % between processes and days; the number
of instructions a run executes does not (the same build, the same run: the same count).
A child process runs one of :mod:`bench_case1`'s variants (``--seconds`` of simulated
time, twice: the second counts as the first) under ``valgrind --tool=callgrind``; the
kernel's compiled functions are found as in :mod:`profile_kernel` (the object code in
numba's cache entry of ``run_chunk``, its symbol table, and the address the entry was
loaded at), and each instruction's count is attributed to its function. Printed: the
instructions per function and in all, per run and per step of the run, and how many
distinct instructions ran once per step and once per controller tick.

The child runs with ``NUMBA_CPU_NAME`` and ``NUMBA_CPU_FEATURES`` set to this machine's
own, so that under valgrind (which reports another processor) numba loads the kernel
compiled here instead of compiling it again; run a simulation once outside valgrind
first if the cache is cold. Needs ``valgrind`` and ``objdump`` (binutils). Measured
with it (issue 14, the 1 s PD run from 9 mm at dt = 10 us, 10 kHz): 97.4 million kernel
instructions per two runs before a single run's quiet steps went into the plug's
``steps_one`` loop, 64.4 million after (327 instructions a step in the tick loop's step,
150 in the stretch).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from profile_kernel import _short, kernel_object

HERE = Path(__file__).resolve().parent

_CHILD = """
import dataclasses, json, sys
sys.path.insert(0, {here!r})
from bench_case1 import variants
from maglev_control import simulate_batch
from maglev_control.engine._dispatch import sealed_kernel
specs, grid = variants()
grid = dataclasses.replace(grid, duration_s={seconds!r})
for _ in range(2):
    r = simulate_batch([specs[{variant!r}]], grid)[0]
kern = sealed_kernel().run_chunk
(cres,) = kern.overloads.values()
print("MAP " + json.dumps({{
    "base": cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name),
    "name": cres.fndesc.llvm_func_name, "cache": kern._cache.cache_path,
    "steps": int(round(grid.duration_s / grid.dt_s)),
    "ticks": int(round(grid.duration_s * grid.controller_rate_Hz)), "status": r.status}}))
"""


def _host_cpu() -> dict[str, str]:
    """This machine's CPU name and features as numba's code generator sees them."""
    import llvmlite.binding as ll
    from numba.core import codegen

    return {"NUMBA_CPU_NAME": ll.get_host_cpu_name(),
            "NUMBA_CPU_FEATURES": codegen.get_host_cpu_features()}


def _costs(path: Path) -> collections.Counter:
    """Self cost (instructions executed) per instruction address of a callgrind file
    written with ``--dump-instr=yes`` (positions ``instr line``; a ``calls=`` line's
    next cost line is the call's inclusive cost and is skipped)."""
    cost: collections.Counter = collections.Counter()
    addr = line = 0
    skip = False

    def pos(tok: str, prev: int) -> int:
        if tok == "*":
            return prev
        if tok[0] in "+-":
            return prev + int(tok, 0)
        return int(tok, 0)

    with open(path) as f:
        for ln in f:
            c = ln[:1]
            if c.isdigit() or c in "+-*":
                parts = ln.split()
                addr = pos(parts[0], addr)
                if len(parts) > 2:
                    line = pos(parts[1], line)
                if skip:
                    skip = False
                    continue
                cost[addr] += int(parts[-1])
            elif ln.startswith("calls="):
                skip = True
    return cost


def count(variant: str, seconds: float, work: Path) -> dict:
    """Run the variant under callgrind; the kernel's instructions per function and per
    instruction."""
    out = work / "callgrind.out"
    child = _CHILD.format(here=str(HERE), variant=variant, seconds=seconds)
    env = dict(os.environ, **_host_cpu())
    r = subprocess.run(["valgrind", "--tool=callgrind", "--dump-instr=yes",
                        f"--callgrind-out-file={out}", sys.executable, "-c", child],
                       capture_output=True, text=True, env=env)
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("MAP ")), None)
    if r.returncode != 0 or line is None:
        sys.exit(f"count_instructions: the counted run failed:\n{r.stderr[-2000:]}")
    info = json.loads(line[4:])
    _, funcs, load = kernel_object(info, work)
    per: collections.Counter = collections.Counter()
    execs: collections.Counter = collections.Counter()  # executions -> instructions
    for a, c in _costs(out).items():
        off = a - load
        for s, n, name in funcs:
            if s <= off < s + n:
                per[name] += c
                execs[c] += 1
                break
    return {"per": per, "execs": execs, "info": info}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variant", default="pd const", help="a variant of bench_case1")
    ap.add_argument("--seconds", type=float, default=1.0,
                    help="simulated seconds per run, > 0 (default 1)")
    args = ap.parse_args()
    if not args.seconds > 0.0:
        ap.error(f"--seconds must be > 0, got {args.seconds}")
    for tool in ("valgrind", "objdump"):
        if shutil.which(tool) is None:
            sys.exit(f"count_instructions: needs {tool!r} on PATH")
    with tempfile.TemporaryDirectory() as tmp:
        d = count(args.variant, args.seconds, Path(tmp))
    info, per = d["info"], d["per"]
    runs, steps, ticks = 2, info["steps"], info["ticks"]
    total = sum(per.values())
    print(f"{args.variant}, {args.seconds:g} s ({info['status']}), two runs: "
          f"{total / 1e6:.1f} million kernel instructions, {total / runs / steps:.0f} a step")
    for name, c in per.most_common(8):
        print(f"  {c / 1e6:8.2f} M  {c / runs / steps:6.0f} a step  {_short(name)}")
    for label, n in (("once a step", runs * steps), ("once a tick", runs * ticks)):
        k = sum(v for e, v in d["execs"].items() if e == n)
        print(f"distinct instructions that ran {label}: {k}")


if __name__ == "__main__":
    main()
