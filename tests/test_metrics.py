"""Metrics on signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import make_result
from maglev_control import metrics


def test_first_order_settling_time():
    tau = 0.05
    t = np.linspace(0.0, 1.0, 200001)
    x = 0.0085 + 0.0075 * np.exp(-t / tau)
    r = make_result(t, x, 0.0085)
    assert metrics.settling_time(r, band=0.02) == pytest.approx(tau * math.log(50), abs=1e-5)
    assert metrics.settling_time(r, band=0.05) == pytest.approx(tau * math.log(20), abs=1e-5)
    assert metrics.overshoot_percent(r) == 0.0


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_overshoot(zeta):
    wn = 30.0
    t = np.linspace(0.0, 2.0, 400001)
    wd = wn * math.sqrt(1 - zeta**2)
    e = np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    r = make_result(t, 0.0085 + 0.0075 * e, 0.0085)
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert metrics.overshoot_percent(r) == pytest.approx(expected, rel=1e-6)


def test_steady_state_error_and_failed_runs():
    t = np.linspace(0, 2, 2001)
    r = make_result(t, np.full_like(t, 0.0086), 0.0085)
    assert metrics.steady_state_error(r, final_window_s=0.5) == pytest.approx(1e-4)
    bad = make_result(t, np.full_like(t, 0.0086), 0.0085, status="rail_contact")
    assert metrics.settling_time(bad) == math.inf
    assert metrics.steady_state_error(bad) == math.inf
    r2 = make_result(t, 0.0085 + 0.0075 * np.exp(-t), 0.0085, current=5 + np.sin(t))
    assert metrics.peak_current(r2) == pytest.approx(6.0, abs=1e-6)


def test_settling_about_the_final_value_settles_despite_an_offset():
    """python-control's step_info convention: a first-order approach to a final value
    0.5 mm off the target settles at tau ln 50 about that final value, and never about
    the target (its 2 % band is 0.15 mm)."""
    tau = 0.05
    t = np.linspace(0.0, 2.0, 400001)
    xf = 0.0085 + 5e-4
    x = xf + (0.016 - xf) * np.exp(-t / tau)
    r = make_result(t, x, 0.0085)
    assert metrics.settling_time(r) == math.inf
    assert metrics.settling_time(r, about="final") == pytest.approx(tau * math.log(50), abs=1e-5)
    assert metrics.final_value(r) == pytest.approx(xf, abs=1e-15)
    # without an offset the two conventions agree
    r0 = make_result(t, 0.0085 + 0.0075 * np.exp(-t / tau), 0.0085)
    assert metrics.settling_time(r0, about="final") == pytest.approx(
        metrics.settling_time(r0), abs=1e-5)
    m = metrics.performance_metrics(r)
    assert m["settling_time_s"] == math.inf
    assert m["settling_time_final_value_s"] == pytest.approx(tau * math.log(50), abs=1e-5)
    with pytest.raises(ValueError, match="about must be one of"):
        metrics.settling_time(r, about="peak")


@pytest.mark.parametrize("name, kw", [("pd", {}), ("pid", {}), ("smc", {"switching": "sat"})])
@pytest.mark.parametrize("about", ["target", "final"])
def test_step_info_agrees_with_python_controls_on_the_same_trajectory(name, kw, about):
    import control as ct

    import maglev_control as mc

    r = mc.simulate(mc.get_controller(name, **kw), duration_s=3.0)
    ours = metrics.step_info(r, about=about)
    x0 = float(r.gap[0])
    yf = (float(r.reference) if about == "target" else metrics.final_value(r)) - x0
    ref = ct.step_info(r.gap - x0, timepts=r.time, final_output=yf)
    assert ours["rise_time_s"] == pytest.approx(ref["RiseTime"], abs=1e-12)
    if math.isfinite(ours["settling_time_s"]):
        assert ours["settling_time_s"] == pytest.approx(ref["SettlingTime"], abs=1e-12)
    else:
        assert math.isnan(ref["SettlingTime"]) or ref["SettlingTime"] == r.time[-1]
    assert ours["overshoot_percent"] == pytest.approx(ref["Overshoot"], rel=1e-12, abs=1e-12)
    assert ours["undershoot_percent"] == pytest.approx(ref["Undershoot"], rel=1e-12, abs=1e-12)
    assert ours["peak_m"] == pytest.approx(ref["Peak"], rel=1e-12)
    assert ours["peak_time_s"] == ref["PeakTime"]
    assert ours["settling_min_m"] == pytest.approx(x0 + ref["SettlingMin"], abs=1e-15)
    assert ours["settling_max_m"] == pytest.approx(x0 + ref["SettlingMax"], abs=1e-15)
