"""Package exceptions.

Every exception raised on purpose by maglev-control derives from
:class:`MaglevError` *and* from the builtin that best describes the problem, so
callers can catch either ``maglev_control.ParameterError`` or plain
``ValueError``.
"""

from __future__ import annotations

import math
from typing import Any


class MaglevError(Exception):
    """Base class of every exception maglev-control raises on purpose."""


class ParameterError(MaglevError, ValueError):
    """A parameter has a bad value (out of range, not finite, wrong shape)."""


class ConfigurationError(MaglevError, ValueError):
    """Settings that are valid one by one but do not fit together."""


class UnknownNameError(MaglevError, KeyError):
    """A name (controller, delay model, plant model) is not registered."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class RiccatiError(MaglevError, ArithmeticError):
    """The delay-Riccati equation (paper Eq. 21) has no stabilising solution."""


class NumericsWarning(UserWarning):
    """Settings that run, but give inaccurate numbers (a step too coarse for the plant)."""


def check_finite(name: str, value: Any) -> float:
    """Return ``value`` as float, raising :class:`ParameterError` if not finite."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return v


def check_positive(name: str, value: Any, unit: str = "") -> float:
    """Return ``value`` as float if finite and > 0, else raise :class:`ParameterError`."""
    v = check_finite(name, value)
    if v <= 0.0:
        u = f" {unit}" if unit else ""
        raise ParameterError(f"{name} must be > 0{u} (allowed range (0, inf)), got {value!r}")
    return v


def check_nonnegative(name: str, value: Any, unit: str = "") -> float:
    """Return ``value`` as float if finite and >= 0, else raise :class:`ParameterError`."""
    v = check_finite(name, value)
    if v < 0.0:
        u = f" {unit}" if unit else ""
        raise ParameterError(f"{name} must be >= 0{u} (allowed range [0, inf)), got {value!r}")
    return v


def check_range(name: str, value: Any, lo: float, hi: float, unit: str = "") -> float:
    """Return ``value`` as float if ``lo <= value <= hi``, else raise :class:`ParameterError`."""
    v = check_finite(name, value)
    if not (lo <= v <= hi):
        u = f" {unit}" if unit else ""
        raise ParameterError(f"{name} must lie in [{lo:g}, {hi:g}]{u}, got {value!r}")
    return v
