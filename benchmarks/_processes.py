"""The ``--processes K`` option of the benchmark scripts, written once.

A single run's time moves by up to 20 % from one process to the next on the same build
(measured here: the bare loop of ``bench_floor.py`` took 10.8-10.9 ms in five processes
in which the engine took 25.5-29.8; a process keeps its level for 40 s; moving the
heap's blocks, turning address randomisation off (``setarch -R``), fixing the hash
seed, running in a thread or recording less left the spread as it was: so it is not
this program's memory layout; a shared core's other load hurting the engine's
many-instruction loop more than the bare loop's short chain would fit, but that is not
proven). So one process's ratio can mislead: a script measures in K fresh processes,
one after the other, each printing its figures as one JSON line.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections.abc import Iterator


def add_options(ap: argparse.ArgumentParser) -> None:
    """``--processes K`` and the children's hidden ``--json``."""
    ap.add_argument("--processes", type=int, default=1,
                    help="repeat the measurement in this many fresh processes (default 1)")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # (a child's)


def check_counts(ap: argparse.ArgumentParser, args: argparse.Namespace,
                 names: tuple[str, ...]) -> None:
    """Every named count option at least 1, else the parser's error naming them all."""
    if any(getattr(args, n) < 1 for n in names):
        flags = ", ".join(f"--{n}" for n in names)
        got = ", ".join(str(getattr(args, n)) for n in names)
        ap.error(f"{flags} must be >= 1, got {got}")


def in_processes(script: str, argv: list[str], k: int) -> Iterator[dict]:
    """Run ``script argv --json`` in ``k`` fresh processes of this interpreter, one after
    the other; yield each one's figures (the JSON of its last line of output)."""
    for _ in range(k):
        out = subprocess.run([sys.executable, script, *argv, "--json"], check=True,
                             capture_output=True, text=True).stdout
        yield json.loads(out.strip().splitlines()[-1])
