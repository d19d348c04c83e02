"""Ride comfort indices: ISO 2631-1 W_k, Sperling W_z, the FRA criterion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from maglev_control import ParameterError
from maglev_control.guideway.comfort import (
    G,
    fra_1994,
    sperling_factor,
    sperling_wz,
    weighted_rms,
    wk_weighting,
)

# ISO 2631-1:1997 Table 3, W_k (x 1000) at one-third-octave centres
ISO_WK = {0.5: 418, 1.0: 482, 2.0: 531, 4.0: 967, 8.0: 1036, 16.0: 768, 31.5: 405, 80.0: 132}


def test_wk_weighting_reproduces_the_standards_table():
    for f, w in ISO_WK.items():
        assert wk_weighting(f) == pytest.approx(w / 1000.0, rel=4e-3), f


def _sine(amp, f, n_periods=40, fs=2000.0, phase=0.3):
    t = np.arange(int(n_periods / f * fs)) / fs
    return t, amp * np.sin(2 * math.pi * f * t + phase)


def test_weighted_rms_of_sines_is_the_weighted_amplitude():
    t, a = _sine(0.5, 4.0)
    assert weighted_rms(t, a) == pytest.approx(wk_weighting(4.0) * 0.5 / math.sqrt(2),
                                               rel=1e-9)
    t, b = _sine(0.2, 10.0, n_periods=100)
    t2, a2 = _sine(0.5, 4.0, n_periods=40)  # 10 s each
    assert t.size == t2.size
    both = weighted_rms(t, a2 + b)
    want = math.hypot(wk_weighting(4.0) * 0.5, wk_weighting(10.0) * 0.2) / math.sqrt(2)
    assert both == pytest.approx(want, rel=1e-9)


def test_sperling_index_of_a_sine_and_of_two():
    # one line: W_z = 0.896 (A^3 F(f) / f)^0.1, A in cm/s^2
    t, a = _sine(0.1, 2.0)  # 10 cm/s^2 at 2 Hz: F = 1.3
    assert sperling_factor(2.0) == pytest.approx(1.3)
    assert sperling_wz(t, a) == pytest.approx(0.896 * (1000.0 * 1.3 / 2.0) ** 0.1, rel=1e-9)
    # two lines combine by the tenth-power sum
    t, b = _sine(0.3, 10.0, n_periods=200)
    t2, a2 = _sine(0.1, 2.0, n_periods=40)
    w1 = 0.896 * (1000.0 * 1.3 / 2.0) ** 0.1
    w2 = 0.896 * (30.0 ** 3 * 4.0 / 10.0) ** 0.1
    assert sperling_wz(t, a2 + b) == pytest.approx((w1 ** 10 + w2 ** 10) ** 0.1, rel=1e-9)
    assert sperling_factor([1.0, 10.0, 25.0]).tolist() == pytest.approx([0.325, 4.0, 1.0])


def test_fra_criterion_limits_and_signs():
    v = fra_1994(np.array([0.0, 0.29 * G, -0.19 * G]))
    assert v.holds and v.peak_up_g == pytest.approx(0.29) and v.peak_down_g == pytest.approx(0.19)
    assert not fra_1994(np.array([0.31 * G])).holds
    assert not fra_1994(np.array([-0.21 * G])).holds


def test_comfort_input_errors():
    with pytest.raises(ParameterError, match="uniformly"):
        weighted_rms(np.array([0, 1, 3, 4, 5, 6, 7, 8.0]), np.zeros(8))
    with pytest.raises(ParameterError, match="finite"):
        sperling_wz(np.arange(10.0), np.r_[np.zeros(9), np.nan])
    with pytest.raises(ParameterError, match="band"):
        sperling_wz(np.arange(10.0), np.zeros(10), band_Hz=(5.0, 1.0))
