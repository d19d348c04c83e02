"""Each controller on the no-delay, no-disturbance case from the skids (16 mm).

Prints settling time (2 % band), overshoot, steady-state error (last 0.5 s),
peak current and the chattering figure (RMS of the current above 200 Hz over the
second half of the run). ``.venv/bin/python benchmarks/controller_table.py``
"""

from __future__ import annotations

import math

import numpy as np

import maglev_control as mc
from maglev_control import metrics

CASES = [
    ("pd", {}),
    ("pid", {}),
    ("pid", {"structure": "current-si"}),
    ("pid", {"structure": "force-mm"}),
    ("pid", {"structure": "current-mm"}),
    ("smc", {}),
    ("smc", {"switching": "sat"}),
    ("smc", {"surface": "pid"}),
    ("lqr", {}),
    ("arc", {}),
    ("arc-paper", {}),
]


def fmt(v: float, scale: float = 1.0, nd: int = 3) -> str:
    return "—" if not math.isfinite(v) else f"{v * scale:.{nd}g}"


def main(duration_s: float = 5.0) -> None:
    print(f"no delay, no disturbance, start on the skids, {duration_s:g} s, dt 10 us, 10 kHz")
    print("| controller | options | status | settling [s] | overshoot [%] | ss error [mm] "
          "| peak current [A] | HF current RMS [A] | chattering |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, kw in CASES:
        r = mc.simulate(name, controller_params=kw, duration_s=duration_s)
        s = r.summary()
        c = metrics.chattering(r)
        opts = ", ".join(f"{k}={v}" for k, v in kw.items()) or "default"
        print(f"| {name} | {opts} | {r.status} at {r.t_end:.3g} s | {fmt(s['settling_time_s'])} "
              f"| {fmt(s['overshoot_percent'])} | {fmt(s['steady_state_error_m'], 1e3)} "
              f"| {fmt(s['peak_current_A'])} | {fmt(c['hf_rms_A'])} "
              f"| {'yes' if c['chattering'] else 'no'} |")
    r = mc.simulate("arc-paper", duration_s=60.0, record_every=10)
    lifted = np.nonzero(r.gap < 0.016 - 1e-4)[0]
    t_lift = r.time[lifted[0]] if lifted.size else math.inf
    eta = r.signals["eta_hat_N"]
    print(f"arc-paper over 60 s: {r.status} at {r.t_end:.3g} s; lifts off at "
          f"{fmt(t_lift)} s (eta_hat then {fmt(eta[lifted[0]] if lifted.size else math.nan)} N); "
          f"final gap {r.gap[-1] * 1e3:.3f} mm, eta_hat {eta[-1]:.1f} N, "
          f"settling {fmt(r.summary()['settling_time_s'])} s")


if __name__ == "__main__":
    main()
