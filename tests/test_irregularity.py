"""Track irregularity: the German vertical spectrum and its seeded synthesis."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from maglev_control import ParameterError
from maglev_control.guideway.irregularity import (
    A_V,
    OMEGA_C,
    OMEGA_R,
    for_speed,
    german_band_power,
    german_psd,
    synthesize,
)


def test_spectrum_corners_and_classes_are_not_swapped():
    # the plateau S(0) = A_v / Omega_r^2 is set by the small corner, 0.0206 rad/m
    assert german_psd(0.0, "low") == pytest.approx(4.032e-7 / 0.0206 ** 2, rel=1e-14)
    assert (OMEGA_R, OMEGA_C) == (0.0206, 0.8246)
    # far above both corners S ~ A_v Omega_c^2 / Omega^4
    w = 200.0
    assert german_psd(w, "low") == pytest.approx(4.032e-7 * OMEGA_C ** 2 / w ** 4, rel=1e-4)
    # the high-interference class is the rougher one, by the ratio of the coefficients
    assert A_V["high"] > A_V["low"]
    assert german_psd(1.0, "high") / german_psd(1.0, "low") == pytest.approx(1.080 / 0.4032)
    with pytest.raises(ParameterError, match="'low', 'high'"):
        german_psd(1.0, "medium")


def test_band_power_in_closed_form_against_quadrature():
    for lo, hi in ((0.01, 0.1), (0.05, 3.6), (1.0, 30.0)):
        ref = quad(german_psd, lo, hi, args=("high",), epsabs=0, epsrel=1e-12, limit=200)[0]
        assert german_band_power(lo, hi, "high") == pytest.approx(ref, rel=1e-11)


def test_a_realised_profile_has_the_spectrums_power_in_every_octave():
    """Sampled along a record on which every component is periodic, the profile's
    power in each octave band (from its FFT, not from the synthesis) is the spectrum's
    integral over that band within 5 % (measured: to 1e-10, the bins tile the band)."""
    d = 2 * np.pi / 2000.0  # the components of a 2000 m record
    prof = synthesize(d * 10, d * 1280, d, level="low", seed=4)
    n = 2 ** 13
    x = np.arange(n) * (2000.0 / n)
    X = np.fft.rfft(prof.at(x)) / n
    w = 2 * np.pi * np.fft.rfftfreq(n, 2000.0 / n)
    pw = 2 * np.abs(X) ** 2  # one-sided mean square per bin
    lo = d * 10
    while lo * 2 <= d * 1280:
        band = (w >= lo - d / 2) & (w < 2 * lo - d / 2)
        want = german_band_power(lo, 2 * lo, "low")
        assert np.sum(pw[band]) == pytest.approx(want, rel=1e-9)  # the issue asks 5 %
        lo *= 2
    assert np.sqrt(np.mean(prof.at(x) ** 2)) == pytest.approx(prof.rms_m, rel=1e-10)


def test_the_public_500_kmh_figure_and_the_difference_from_the_spectrum():
    """20 s at 500 km/h, 1-80 Hz, 0.62 of the low spectrum's amplitude: a public
    implementation reports 1.73286 mm r.m.s. Its rule (the spectrum's value at each of
    the record's harmonics, 1..80 Hz inclusive) gives that figure; the spectrum's own
    integral over the band is 1.71205 mm (the point rule overweights the low end)."""
    v = 500 / 3.6
    point = for_speed(v, 20.0, (1.0, 80.0), level="low", scale=0.62, amplitudes="point")
    assert point.wavenumbers_rad_m.size == 1581
    assert point.rms_m * 1e3 == pytest.approx(1.73286, abs=5e-6)
    exact = for_speed(v, 20.0, (1.0, 80.0), level="low", scale=0.62)
    to_w = 2 * np.pi / v
    band = 0.62 * np.sqrt(german_band_power(to_w, 80.05 * to_w, "low"))
    assert exact.rms_m == pytest.approx(band, rel=1e-12)
    assert exact.rms_m * 1e3 == pytest.approx(1.71205, abs=1e-4)
    # the realised record (N = 2^15 samples over the 20 s) has that r.m.s.
    t = np.arange(2 ** 15) * (20.0 / 2 ** 15)
    r = point.at(v * t)
    assert np.sqrt(np.mean(r ** 2)) * 1e3 == pytest.approx(1.73286, abs=5e-6)


def test_the_profile_is_seeded_and_its_slope_is_its_derivative():
    a = synthesize(0.05, 3.0, 0.01, seed=1)
    b = synthesize(0.05, 3.0, 0.01, seed=1)
    c = synthesize(0.05, 3.0, 0.01, seed=2)
    x = np.linspace(0.0, 300.0, 2001)
    assert np.array_equal(a.at(x), b.at(x))
    assert not np.allclose(a.at(x), c.at(x))
    h = 1e-4
    fd = (a.at(x + h) - a.at(x - h)) / (2 * h)
    assert np.max(np.abs(a.slope(x) - fd)) < 1e-8 * np.max(np.abs(fd))
    with pytest.raises(ParameterError, match="must exceed"):
        synthesize(3.0, 1.0, 0.01)
    with pytest.raises(ParameterError, match="bin-integral"):
        synthesize(0.1, 1.0, 0.01, amplitudes="trapezoid")
