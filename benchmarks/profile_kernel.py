"""Where the compiled kernel spends its time, instruction by instruction (Linux ``perf``).

``.venv/bin/python benchmarks/profile_kernel.py [--variant "pd +A2"] [--runs 100]
[--top 12] [--compare "pd const"]``

numba's machine code has no symbols that ``perf`` can read, so this script maps the
samples itself: a child process runs one of :mod:`bench_case1`'s variants (a 5 s run
each, ``simulate_batch([spec])``) ``--runs`` times under ``perf record`` and prints the
address at which the kernel's entry point ``run_chunk`` was loaded; the kernel's object
code is the ELF file inside numba's cache entry of ``run_chunk``, whose symbol table
(``objdump -t``) gives each compiled function's offset and size. Every sample is then
an offset into that object: the script prints the share of samples per function and,
for the hottest function, its hottest 64-byte windows with the disassembly
(``objdump -d``) and the samples of each instruction. ``--compare`` profiles a second
variant the same way and prints both side by side per function (samples per run), so
that what one part of a scenario costs shows as where its extra samples fall.

Needs ``perf`` (with permission to sample this process: ``perf_event_paranoid`` <= 2)
and ``objdump`` (binutils). Sampling skids: a stalled instruction's samples often land
on the one after it, and a jump target collects the samples of a front-end stall.
Measured with it (this machine, 101 runs each of ``pd +A2`` and ``pd const``): the tick
loop took 160 against 101 samples per run. Of the 59 more, about 15 fell on the magnet's
products of the delayed-state term (``_sd_one``: its row offsets and strides reloaded
from the stack in every step; the tick loop, with every law and plant hook inlined,
spills), about 12 on the midpoints of the delayed nodes (each index a multiply by a
stride), 2.5 on the magnet's per-step ``sd_tau`` scan, and about 5 on the step itself
(the non-plain step: 62 against 57). Since the term is taken a controller period at a
time (the plug's ``sd_block``), the same comparison gives about 25 more samples per run
(140 against 115, and 165 against 139, on a slower day: 19-22 %).
"""

from __future__ import annotations

import argparse
import collections
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

_CHILD = """
import json, sys
sys.path.insert(0, {here!r})
from bench_case1 import variants
from maglev_control import simulate_batch
from maglev_control.engine._dispatch import sealed_kernel
specs, grid = variants()
spec = specs[{variant!r}]
simulate_batch([spec], grid)
for _ in range({runs}):
    simulate_batch([spec], grid)
kern = sealed_kernel().run_chunk
(cres,) = kern.overloads.values()
print("MAP " + json.dumps({{
    "base": cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name),
    "name": cres.fndesc.llvm_func_name, "cache": kern._cache.cache_path}}))
"""


def _need(tool: str) -> None:
    if shutil.which(tool) is None:
        sys.exit(f"profile_kernel: needs {tool!r} on PATH")


def _short(name: str) -> str:
    """A mangled numba name (``_ZN`` and length-prefixed parts) as module.function."""
    if not name.startswith("_ZN"):
        return name[:60]
    parts, s = [], name[3:]
    while s[:1].isdigit():
        n = re.match(r"\d+", s).group()
        parts.append(s[len(n):len(n) + int(n)])
        s = s[len(n) + int(n):]
    return ".".join(parts[-3:]) or name[:60]


def kernel_object(info: dict, work: Path) -> tuple[Path, list[tuple[int, int, str]], int]:
    """The kernel's object code from numba's cache entry of ``run_chunk`` (``info``: the
    child's ``MAP`` line: entry address and name, cache directory), written to ``work``;
    its functions ``(start, size, name)`` from the symbol table; and the offset at which
    its code section was loaded in the child (an address less it is an offset into the
    object)."""
    entries = sorted(glob.glob(os.path.join(info["cache"], "*run_chunk-*.nbc")),
                     key=os.path.getmtime)
    if not entries:
        sys.exit(f"no cache entry of run_chunk under {info['cache']}")
    blob = Path(entries[-1]).read_bytes()
    obj = work / "kernel.o"
    obj.write_bytes(blob[blob.index(b"\x7fELF"):])
    funcs = []
    for ln in subprocess.run(["objdump", "-t", str(obj)], capture_output=True,
                             text=True).stdout.splitlines():
        f = ln.split()
        if len(f) >= 6 and f[-3] == ".ltext" and f[-4] == "F":
            funcs.append((int(f[0], 16), int(f[-2], 16), f[-1]))
    entry = next(s for s, _, n in funcs if n == info["name"])
    return obj, funcs, info["base"] - entry


def profile(variant: str, runs: int, work: Path) -> dict:
    """Run the variant under perf; return the samples' offsets per function."""
    data = work / f"perf-{abs(hash(variant))}.data"
    child = _CHILD.format(here=str(HERE), variant=variant, runs=runs)
    r = subprocess.run(["perf", "record", "-q", "-o", str(data), sys.executable, "-c", child],
                       capture_output=True, text=True)
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("MAP ")), None)
    if r.returncode != 0 or line is None:
        sys.exit(f"profile_kernel: the profiled run failed:\n{r.stderr[-2000:]}")
    info = json.loads(line[4:])
    obj, funcs, load = kernel_object(info, work)
    ips = subprocess.run(["perf", "script", "-i", str(data), "-F", "ip"], capture_output=True,
                         text=True).stdout.split()
    per = collections.defaultdict(list)
    other = 0
    for ip in ips:
        off = int(ip, 16) - load
        for s, n, name in funcs:
            if s <= off < s + n:
                per[name].append(off)
                break
        else:
            other += 1
    return {"funcs": funcs, "per": per, "other": other, "total": len(ips), "obj": obj,
            "runs": runs + 1}


def annotate(obj: Path, func: tuple[int, int, str], offsets: list[int], top: int) -> None:
    """The hottest 64-byte windows of one function, instruction by instruction."""
    start, size, _ = func
    out = subprocess.run(["objdump", "-d", "--no-show-raw-insn", "-M", "intel",
                          f"--start-address={start:#x}", f"--stop-address={start + size:#x}",
                          str(obj)], capture_output=True, text=True).stdout
    code = []  # (address, instruction), disassembled from the function's start
    for ln in out.splitlines():
        m = re.match(r"\s+([0-9a-f]+):\s+(.*)", ln)
        if m:
            code.append((int(m.group(1), 16), re.sub(r"<_ZN[^>]*>", "<..>", m.group(2))))
    count = collections.Counter(offsets)
    windows = collections.Counter(o // 64 * 64 for o in offsets)
    total = len(offsets)
    for w, n in windows.most_common(top):
        print(f"\n  window {w:#x}: {n} samples ({n / total:.1%} of the function)")
        for a, ins in code:
            if w <= a < w + 64:
                print(f"    {count.get(a, 0):6d}  {a:#8x}  {ins}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variant", default="pd +A2", help="a variant of bench_case1")
    ap.add_argument("--runs", type=int, default=100, help="5 s runs profiled (>= 1)")
    ap.add_argument("--top", type=int, default=12, help="hottest windows annotated")
    ap.add_argument("--compare", default=None, help="a second variant, side by side")
    args = ap.parse_args()
    if args.runs < 1:
        ap.error(f"--runs must be >= 1, got {args.runs}")
    for tool in ("perf", "objdump"):
        _need(tool)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        a = profile(args.variant, args.runs, work)
        b = profile(args.compare, args.runs, work) if args.compare else None
        names = sorted(a["per"], key=lambda k: -len(a["per"][k]))
        print(f"{args.variant}: {a['total']} samples over {a['runs']} runs, "
              f"{a['other']} outside the kernel (Python, numpy, the interpreter)")
        head = f"  {'samples/run':>11}" + (f"  {args.compare + ' /run':>16}" if b else "")
        print(head + "  function")
        for k in names[:15]:
            row = f"  {len(a['per'][k]) / a['runs']:11.1f}"
            if b:
                row += f"  {len(b['per'].get(k, [])) / b['runs']:16.1f}"
            print(row + f"  {_short(k)}")
        hot = names[0]
        print(f"\nthe hottest function, {_short(hot)}:")
        func = next(f for f in a["funcs"] if f[2] == hot)
        annotate(a["obj"], func, a["per"][hot], args.top)


if __name__ == "__main__":
    main()
