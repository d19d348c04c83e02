"""Ride comfort from a vertical car-body acceleration record.

* **ISO 2631-1** (1997): the ``W_k`` frequency weighting (band limits 0.4 / 100 Hz,
  acceleration–velocity transition 12.5 Hz, upward step 2.37 / 3.35 Hz) and the
  weighted r.m.s. ``a_w`` [m/s^2];
* **Sperling's ride index** ``W_z`` (vertical): ``W_z = 0.896 (sum_i a_i^3 F(f_i) /
  f_i)^(1/10)`` over the record's spectral lines ``i`` in the band (``a_i`` amplitude in
  cm/s^2; ``F = 0.325 f^2`` for 0.5-5.9 Hz, ``400 / f^2`` for 5.9-20 Hz, 1 above);
* the **FRA (1994)** maglev criterion: vertical acceleration within +0.30 g
  (upward) and -0.20 g (downward).

The weightings are applied to the record's spectrum (the magnitude of ``W_k`` on each
FFT line), which gives the steady-state r.m.s. of the filtered signal; a record should
hold whole periods of its slowest content (or be long against it).

Signs: the guideway models are down-positive; these functions take an acceleration
with **up positive** (pass ``-a_down``), the FRA criterion's own sign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ["wk_weighting", "weighted_rms", "sperling_wz", "sperling_factor", "fra_1994",
           "FRAVerdict", "G"]

G = 9.80665  # standard gravity for the g-based criterion [m/s^2]


def wk_weighting(f_Hz) -> np.ndarray:
    """``|W_k(f)|`` of ISO 2631-1 (band-limited), at frequencies ``f_Hz``.

    Parameters
    ----------
    f_Hz : float or array_like
        Frequencies [Hz], >= 0.

    Returns
    -------
    ndarray
        The weighting's magnitude [-], shaped as ``f_Hz``.

    Examples
    --------
    >>> wk_weighting([1.0, 6.3]).round(3).tolist()
    [0.482, 1.054]
    """
    s = 2j * math.pi * np.asarray(f_Hz, float)
    w1, w2, w3, w4, w5, w6 = (2 * math.pi * f for f in (0.4, 100.0, 12.5, 12.5, 2.37, 3.35))
    q1, q2, q3, q4 = 1 / math.sqrt(2), 0.63, 0.91, 0.91
    hh = s * s / (s * s + w1 * s / q1 + w1 * w1)
    hl = w2 * w2 / (s * s + w2 * s / q1 + w2 * w2)
    ht = (1 + s / w3) / (1 + s / (q2 * w4) + (s / w4) ** 2)
    hs = (1 + s / (q3 * w5) + (s / w5) ** 2) / (1 + s / (q4 * w6) + (s / w6) ** 2) \
        * (w5 / w6) ** 2
    return np.abs(hh * hl * ht * hs)


def _spectrum(t, a):
    t = np.asarray(t, float)
    a = np.asarray(a, float)
    if t.ndim != 1 or t.shape != a.shape or t.size < 8:
        raise ParameterError(f"t and a must be 1-D of one length >= 8, got {t.shape} and "
                             f"{a.shape}")
    dt = np.diff(t)
    if not (np.all(dt > 0) and np.ptp(dt) <= 1e-6 * dt.mean()):
        raise ParameterError("t must be uniformly spaced and increasing")
    if not np.all(np.isfinite(a)):
        raise ParameterError("the acceleration record must be finite")
    n = a.size
    X = np.fft.rfft(a - a.mean()) / n
    f = np.fft.rfftfreq(n, dt.mean())
    amp = 2.0 * np.abs(X)  # one-sided amplitude per line
    if n % 2 == 0:
        amp[-1] *= 0.5
    return f, amp


def weighted_rms(t, a_up) -> float:
    """ISO 2631-1 ``a_w`` [m/s^2]: the ``W_k``-weighted r.m.s. of the record (its mean
    removed).

    Parameters
    ----------
    t : array_like
        Sample times [s], 1-D, increasing and uniformly spaced, at least 8 samples.
    a_up : array_like
        Vertical acceleration [m/s^2], up positive, finite, of the shape of ``t``.

    Returns
    -------
    float
        The weighted r.m.s. acceleration ``a_w`` [m/s^2].

    Raises
    ------
    ParameterError
        For a record that breaks these rules.
    """
    f, amp = _spectrum(t, a_up)
    return float(math.sqrt(0.5 * np.sum((amp * wk_weighting(f)) ** 2)))


def sperling_factor(f_Hz) -> np.ndarray:
    """Sperling's frequency correction ``F(f)`` for vertical vibration.

    Parameters
    ----------
    f_Hz : float or array_like
        Frequencies [Hz].

    Returns
    -------
    ndarray
        ``F`` [-], shaped as ``f_Hz``: ``0.325 f^2`` below 5.9 Hz, ``400 / f^2`` from 5.9
        to 20 Hz, 1 from 20 Hz.
    """
    f = np.asarray(f_Hz, float)
    return np.where(f < 5.9, 0.325 * f * f, np.where(f < 20.0, 400.0 / (f * f), 1.0))


def sperling_wz(t, a_up, band_Hz=(0.5, 30.0)) -> float:
    """Sperling's ride index ``W_z`` (vertical) over the record's lines in ``band_Hz``.

    Parameters
    ----------
    t : array_like
        Sample times [s], 1-D, increasing and uniformly spaced, at least 8 samples.
    a_up : array_like
        Vertical acceleration [m/s^2], up positive, finite, of the shape of ``t``.
    band_Hz : tuple of float
        The band ``(lo, hi)`` [Hz], ``0 < lo < hi`` (default ``(0.5, 30.0)``).

    Returns
    -------
    float
        The ride index ``W_z`` [-].

    Raises
    ------
    ParameterError
        For a bad band or a record that breaks the rules above.
    """
    lo, hi = band_Hz
    if not 0.0 < lo < hi:
        raise ParameterError(f"band_Hz = {band_Hz!r} must be 0 < lo < hi")
    f, amp = _spectrum(t, a_up)
    m = (f >= lo) & (f <= hi)
    a_cm = amp[m] * 100.0
    return float(0.896 * np.sum(a_cm ** 3 * sperling_factor(f[m]) / f[m]) ** 0.1)


@dataclass(frozen=True)
class FRAVerdict:
    """Peak upward and downward acceleration in g and whether they hold the FRA (1994)
    limits +0.30 g / -0.20 g.

    Attributes
    ----------
    peak_up_g : float
        Peak upward acceleration [g], >= 0.
    peak_down_g : float
        Peak downward acceleration, as a magnitude [g], >= 0.
    """

    peak_up_g: float
    peak_down_g: float

    @property
    def holds(self) -> bool:
        """Whether ``peak_up_g <= 0.30`` and ``peak_down_g <= 0.20``."""
        return self.peak_up_g <= 0.30 and self.peak_down_g <= 0.20


def fra_1994(a_up) -> FRAVerdict:
    """The FRA (1994) maglev criterion on a vertical acceleration record.

    Parameters
    ----------
    a_up : array_like
        Vertical acceleration [m/s^2], up positive, non-empty and finite.

    Returns
    -------
    FRAVerdict
        The peaks in units of standard gravity :data:`G` (0 for a direction the record
        never takes) and whether they hold the limits.

    Raises
    ------
    ParameterError
        For an empty or non-finite record.
    """
    a = np.asarray(a_up, float)
    if a.size == 0 or not np.all(np.isfinite(a)):
        raise ParameterError("the acceleration record must be non-empty and finite")
    return FRAVerdict(float(max(a.max(), 0.0) / G), float(max(-a.min(), 0.0) / G))
