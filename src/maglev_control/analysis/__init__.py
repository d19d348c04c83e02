"""Analysis of controllers and trajectories."""

from .lyapunov import lyapunov_krasovskii

__all__ = ["lyapunov_krasovskii"]
