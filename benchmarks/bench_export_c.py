"""The cost of one controller tick: the exported C against the numba law.

``.venv/bin/python benchmarks/bench_export_c.py [--ticks 2000000] [--reps 5]``

For every built-in law (and the switching forms of smc and arc), prints

* the operation count of the C step function and the helpers it calls (a static
  count over all branches: ``+ - * /``, comparisons and min/max, ``sqrt``/``fabs``
  and libm calls);
* nanoseconds per tick of the C code (``-O2 -ffp-contract=off``, a timing loop in C
  that feeds a new measurement every tick) and of the numba law (a numba loop that
  calls it on a lane of one with the same inputs): medians of ``--reps`` rounds, both
  measured in this one process, alternately. The numba figure includes the law's array
  interface (2-D lane arrays of one lane); in the engine the law runs across many lanes.

The loops hold both laws to the same work (a fresh measurement per tick, the command
summed so that nothing is optimised away). The machines here are shared and noisy:
compare the ratio C / numba, not the absolute figures across sessions.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit

from maglev_control.controllers import get_controller
from maglev_control.export import CFLAGS, c_sources, compiler

LAWS = [("constant", {"current_A": 7.5}), ("pd", {}), ("pid", {}), ("smc", {}),
        ("smc", {"switching": "sat", "units": "mm"}), ("smc", {"switching": "tanh"}),
        ("lqr", {}), ("arc", {}), ("arc", {"switching": "tanh"}), ("arc-paper", {}),
        ("arc-yt", {}),
        ("current-pd", {}), ("current-observer", {})]

_TIMER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "NAME.h"
int main(int argc, char **argv) {
    long n = atol(argv[1]), k;
    (void)argc;
    NAME_params_t prm; NAME_state_t st; NAME_signals_t sig;
    double g[1024], acc = 0.0;
    struct timespec a, b;
    for (k = 0; k < 1024; ++k) g[k] = 0.0085 + 1e-4 * ((k * 7919) % 1024) / 1024.0;
    NAME_default_params(&prm);
    NAME_init(&st, &prm);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (k = 0; k < n; ++k)
        acc += NAME_step(&st, &prm, k * 1e-4, g[k & 1023], 1e-3, 10.0, 0.0085, &sig);
    clock_gettime(CLOCK_MONOTONIC, &b);
    printf("%.6f %g\n", ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / n, acc);
    return 0;
}
"""


@njit
def _drive(law, p, s, sig, y, ref, cmd, g, n):
    acc = 0.0
    for k in range(n):
        y[0, 0] = g[k & 1023]
        law(p, s, sig, k * 1e-4, y, ref, cmd)
        acc += cmd[0]
    return acc


def op_count(src) -> dict[str, int]:
    """Static operation count of the step function and its helpers (all branches)."""
    text = re.sub(r"/\*.*?\*/", "", src.source, flags=re.S)
    text = re.sub(r"^(?:typedef|#include).*$", "", text, flags=re.M)
    step = text[text.index(f"{src.name}_step("):]
    helpers = text[:text.index(f"void {src.name}_default_params")]
    body = step + helpers
    arith = len(re.findall(r" [+\-*/] ", body)) + len(re.findall(r"\(-[\w(]", body))
    comp = len(re.findall(r" (?:<|<=|>|>=|==|!=) ", body)) + len(re.findall(r"mc_m(?:in|ax)i?\(",
                                                                           step))
    calls = len(re.findall(r"\b(?:sqrt|fabs|tanh|exp|log)f?\(", body))
    return {"arith": arith, "compare": comp, "math": calls}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=2_000_000)
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    cc = compiler()
    print(f"C: {cc} {' '.join(CFLAGS)}; numba: the law on a lane of one; {args.ticks} ticks "
          f"per round, medians of {args.reps}")
    print(f"{'law':34s} {'ops (+-*/, cmp, math)':>22s} {'C ns/tick':>10s} "
          f"{'numba ns/tick':>14s} {'C/numba':>8s}")
    g = 0.0085 + 1e-4 * ((np.arange(1024) * 7919) % 1024) / 1024.0
    with tempfile.TemporaryDirectory() as tmp:
        for name, prm in LAWS:
            ctrl = get_controller(name, **prm)
            src = c_sources(ctrl)
            d = Path(tmp) / f"{src.name}_{len(prm)}"
            d.mkdir()
            for fname, text in src.files.items():
                (d / fname).write_text(text)
            (d / "timer.c").write_text(_TIMER.replace("NAME", src.name))
            exe = d / "timer"
            subprocess.run([cc, *CFLAGS, "-o", str(exe), str(d / "timer.c"),
                            str(d / f"{src.name}.c"), "-lm"], check=True)
            st = ctrl.init()
            p = st.params.reshape(-1, 1).copy()
            s = (st.values if ctrl.n_state else np.zeros(1)).reshape(-1, 1).copy()
            sig = np.zeros((max(1, len(ctrl.signal_names)), 1))
            y = np.array([[0.0085], [1e-3], [10.0]])
            ref, cmd = np.full(1, 0.0085), np.zeros(1)
            law = type(ctrl).kernel
            _drive(law, p, s, sig, y, ref, cmd, g, 10)  # compile
            tc, tn = [], []
            for _ in range(args.reps):
                out = subprocess.run([str(exe), str(args.ticks)], check=True,
                                     capture_output=True, text=True).stdout.split()
                tc.append(float(out[0]))
                s[:, 0] = st.values if ctrl.n_state else 0.0
                t0 = time.perf_counter()
                _drive(law, p, s, sig, y, ref, cmd, g, args.ticks)
                tn.append((time.perf_counter() - t0) / args.ticks * 1e9)
            ops = op_count(src)
            label = name + ("" if not prm else " " + ",".join(f"{k}={v}" for k, v in prm.items()))
            mc, mn = statistics.median(tc), statistics.median(tn)
            print(f"{label:34s} {ops['arith']:>10d} {ops['compare']:>5d} {ops['math']:>5d} "
                  f"{mc:>10.2f} {mn:>14.2f} {mc / mn:>8.2f}")


if __name__ == "__main__":
    main()
