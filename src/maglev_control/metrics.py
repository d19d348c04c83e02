"""Performance metrics: pure functions over a :class:`SimulationResult`.

Thresholds are keywords. A metric that does not exist for a run (a settling
time of a run that never settles) is ``math.inf``; JSON output writes it as null.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .result import SimulationResult

__all__ = [
    "settling_time",
    "overshoot_percent",
    "steady_state_error",
    "peak_current",
    "step_metrics",
]


def _step(result: SimulationResult) -> float:
    return float(result.gap[0] - result.reference)


def settling_time(result: SimulationResult, *, band: float = 0.02) -> float:
    """Time [s] after which the gap stays within ``band`` x |step| of the target.

    The step is ``x(0) - x_ref``. Returns ``inf`` when the run ended early (contact,
    divergence) or the gap is outside the band at the end.
    """
    if not result.ok:
        return math.inf
    step = abs(_step(result))
    if step == 0.0:
        return 0.0
    err = np.abs(result.gap - result.reference)
    outside = np.nonzero(err > band * step)[0]
    if outside.size == 0:
        return float(result.time[0])
    last = outside[-1]
    if last == len(err) - 1:
        return math.inf
    return float(result.time[last + 1])


def overshoot_percent(result: SimulationResult) -> float:
    """Largest excursion past the target, in % of the step size (0 if none)."""
    step = _step(result)
    if step == 0.0:
        return 0.0
    # moving towards the target from above (step > 0) overshoots below it, and vice versa
    past = -np.sign(step) * (result.gap - result.reference)
    return float(max(0.0, past.max()) / abs(step) * 100.0)


def steady_state_error(result: SimulationResult, *, final_window_s: float = 0.5) -> float:
    """Mean |x - x_ref| [m] over the last ``final_window_s`` of the run (inf if it ended early)."""
    if not result.ok:
        return math.inf
    t = result.time
    sel = t >= t[-1] - final_window_s
    return float(np.mean(np.abs(result.gap[sel] - result.reference)))


def peak_current(result: SimulationResult) -> float:
    """Largest coil current [A]."""
    return float(np.max(result.current))


def step_metrics(result: SimulationResult, *, band: float = 0.02,
                 final_window_s: float = 0.5) -> dict[str, Any]:
    """The basic step metrics in one dict (SI units in the keys)."""
    return {
        "settling_time_s": settling_time(result, band=band),
        "overshoot_percent": overshoot_percent(result),
        "steady_state_error_m": steady_state_error(result, final_window_s=final_window_s),
        "peak_current_A": peak_current(result),
        "settling_band": band,
        "final_window_s": final_window_s,
    }
