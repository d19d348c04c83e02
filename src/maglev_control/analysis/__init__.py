"""Analysis of controllers and trajectories: Lyapunov-Krasovskii function, linear delay
margins (scalar loops and state-space delay systems), the loop in the frequency domain
with the exact delay (margins, Ms, the python-control bridge), the nonlinear critical
delay."""

from .critical import CriticalDelay, classify, compare_with_linear, nonlinear_critical_delay
from .delay_ss import (
    Crossing,
    StateDelayMargin,
    delay_margin_ss,
    rightmost_roots_ss,
    spectral_abscissa,
)
from .frequency import ControlLoop, LoopMargins, loop_margins, open_loop, to_control
from .linear import (
    DelayMargin,
    LoopModel,
    delay_margin,
    loop_model,
    quasi_polynomial_root,
    rightmost_roots,
    stability_chart,
    state_delay_loop,
)
from .lyapunov import lyapunov_krasovskii

__all__ = ["lyapunov_krasovskii", "DelayMargin", "LoopModel", "delay_margin", "loop_model",
           "quasi_polynomial_root", "rightmost_roots", "stability_chart", "state_delay_loop",
           "CriticalDelay", "classify", "compare_with_linear", "nonlinear_critical_delay",
           "Crossing", "StateDelayMargin", "delay_margin_ss", "rightmost_roots_ss",
           "spectral_abscissa", "LoopMargins", "loop_margins", "open_loop", "to_control",
           "ControlLoop"]
