"""Analysis of controllers and trajectories: Lyapunov-Krasovskii function, linear delay
margins, the nonlinear critical delay."""

from .critical import CriticalDelay, classify, compare_with_linear, nonlinear_critical_delay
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
           "CriticalDelay", "classify", "compare_with_linear", "nonlinear_critical_delay"]
