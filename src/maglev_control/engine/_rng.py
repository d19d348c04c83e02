"""Counter-based Gaussian noise: a pure function of (seed, counter).

Sensor noise must be identical whether a run is simulated alone, inside a batch,
on another process or on another machine, and in the plain-Python reference. A
stateful generator would make the numbers depend on the order of the draws, so
each draw is instead ``normal(seed, counter)``: splitmix64 hashing of the counter
(Steele, Lea & Flood 2014) and a Box–Muller transform. The compiled and the
Python version below compute the same bits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64

_MASK = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB
_TWO_PI = 2.0 * math.pi
_INV_2_53 = 1.0 / 9007199254740992.0


@njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> uint64(30))) * uint64(_M1)
    z = (z ^ (z >> uint64(27))) * uint64(_M2)
    return z ^ (z >> uint64(31))


@njit(cache=True, inline="always")
def normal(seed, counter):
    """Standard normal draw number ``counter`` of stream ``seed`` (both uint64)."""
    base = seed + (counter * uint64(2) + uint64(1)) * uint64(_GOLDEN)
    h1 = _mix(base)
    h2 = _mix(base + uint64(_GOLDEN))
    u1 = (float(h1 >> uint64(11)) + 1.0) * _INV_2_53  # (0, 1]
    u2 = float(h2 >> uint64(11)) * _INV_2_53  # [0, 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)


def _mix_py(z: int) -> int:
    z = ((z ^ (z >> 30)) * _M1) & _MASK
    z = ((z ^ (z >> 27)) * _M2) & _MASK
    return z ^ (z >> 31)


def normal_py(seed: int, counter: int) -> float:
    """Plain-Python twin of :func:`normal` (same bits)."""
    base = (seed + ((counter * 2 + 1) * _GOLDEN)) & _MASK
    h1 = _mix_py(base)
    h2 = _mix_py((base + _GOLDEN) & _MASK)
    u1 = (float(h1 >> 11) + 1.0) * _INV_2_53
    u2 = float(h2 >> 11) * _INV_2_53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)


def run_seeds(seed: int | None, n_runs: int) -> np.ndarray:
    """Independent uint64 noise streams for runs ``0..n_runs-1`` of ``seed``."""
    ss = np.random.SeedSequence(0 if seed is None else int(seed))
    return np.array([c.generate_state(1, dtype=np.uint64)[0] for c in ss.spawn(n_runs)],
                    dtype=np.uint64)
