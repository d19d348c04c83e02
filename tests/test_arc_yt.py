"""``arc-yt``: the adaptive robust controller after Yao & Tomizuka (our design, issue 15).

Checked against its own analysis (the linearised poles, the exact delay margin, the
Lyapunov function along a trajectory) and against the specification of issue 15 on the
shipped cases, which are simulated here with the paper's CAN bus and A2 term.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from maglev_control import metrics, simulate
from maglev_control.analysis import delay_margin, loop_model
from maglev_control.controllers import get_controller
from maglev_control.engine import simulate_batch
from maglev_control.plants import PlantModel
from maglev_control.scenario import load_scenario


def test_linearised_loop_has_the_designed_poles_and_the_specified_delay_margin():
    """Without delay the loop is (s + k1)(m s^2 + k_s s + K_I) (module docs): -8, -8.2,
    -46.8 1/s with the defaults; the exact delay margin is >= 15 ms (the issue's
    requirement), and more integral gain costs margin, as the docs say."""
    plant = PlantModel()
    c = get_controller("arc-yt")
    k = c.gains(plant)
    m = plant.params.mass_kg
    want = np.sort_complex(np.concatenate([[-k["k1"]], np.roots([m, k["ks"], k["K_I"]])]))
    got = np.sort_complex(loop_model(c, plant).roots_without_delay())
    np.testing.assert_allclose(got, want, rtol=1e-9)
    np.testing.assert_allclose(np.sort(want.real), [-46.77, -8.23, -8.0], atol=0.01)
    dm = delay_margin(loop_model(c, plant))
    assert dm.stable_without_delay and 0.015 <= dm.tau_s < 0.02
    hot = get_controller("arc-yt", k1_per_s=12.0, ks_N_s_per_m=6000.0, gamma_m=935.2)
    assert delay_margin(loop_model(hot, plant)).tau_s < 0.015


def test_lyapunov_function_does_not_increase_and_the_mass_is_learned():
    """On the ideal loop (no delay, exact velocity) with 30 kg more than the controller's
    nominal mass, from rest at the target: V = m p^2 / 2 + (m - m_hat)^2 / (2 gamma_m)
    does not increase, and m_hat -> 130 kg. The proof is for continuous time; the
    sampled-data loop (command held over 0.1 ms, the estimate one tick behind the force)
    lets V rise in the first millisecond, while p grows from zero: measured 2.2e-5 of
    V(0) over 11 ticks. From 2 ms on it never increases."""
    plant = PlantModel(mass_offset_kg=30.0)
    c = get_controller("arc-yt")
    r = simulate(c, plant, duration_s=2.0, start="target")
    assert r.status == "completed"
    gm = c.gains(plant)["gamma_m"]
    p, mh = r.signals["p_m_s"][:-1], r.signals["m_hat_kg"][:-1]
    V = 0.5 * 130.0 * p ** 2 + 0.5 * (130.0 - mh) ** 2 / gm
    assert V[0] > 1.0  # the mass error at the start: (30 kg)^2 / (2 gamma_m)
    assert V.max() <= V[0] * (1.0 + 1e-4)
    t = r.time[1:-1]
    assert np.all(np.diff(V)[t >= 2e-3] <= 1e-12 * V[0])
    assert V[-1] < 1e-6 * V[0]
    assert mh[-1] == pytest.approx(130.0, abs=0.05)
    # the mass estimate stays inside its projection bounds throughout
    assert mh.min() >= 50.0 and mh.max() <= 200.0


def _pre(r, t_end):
    k = int(np.searchsorted(r.time, t_end))
    return dataclasses.replace(r, time=r.time[:k], gap=r.gap[:k], velocity=r.velocity[:k],
                               current=r.current[:k], command=r.command[:k])


def test_the_shipped_cases_against_the_specification():
    """Issue 15's requirements on the shipped cases (CAN bus at 60 %, the A2 term):
    case 1 and case 2 settle within 0.85 s without overshoot (< 0.1 %: 7.5 um), with
    an error under 0.01 mm and no chattering; the boarding case lifts the same way, its
    30 kg step is back within 0.1 mm in under 1 s and the mass estimate reaches 130 kg.
    case2-scaled (98 N of disturbance from the start) is where the delay margin costs:
    it settles only after about 3 s with 2.7 % overshoot — measured here as a bound so
    that a change is seen, and said in the closing note as not meeting the spec."""
    for case in ("case1", "case2", "case2-boarding", "case2-scaled"):
        sc = load_scenario(case)
        r = simulate_batch([sc.run_spec(get_controller("arc-yt"))], sc.grid())[0]
        assert r.status == "completed", case
        lift = _pre(r, 2.5) if case == "case2-boarding" else r
        m = metrics.performance_metrics(lift)
        if case == "case2-scaled":
            assert m["overshoot_percent"] < 5.0 and m["settling_time_s"] < 4.0
            continue
        assert m["settling_time_s"] <= 0.85, (case, m["settling_time_s"])
        assert m["overshoot_percent"] < 0.1, (case, m["overshoot_percent"])
        assert m["steady_state_error_m"] < 1e-5, case
        assert not m["chattering"], case
        if case == "case2-boarding":
            off = r.time[(r.time >= 2.5) & (np.abs(r.gap - r.reference) > 1e-4)]
            assert off.size and off.max() - 2.5 < 1.0
            assert r.signals["m_hat_kg"][-2] == pytest.approx(130.0, abs=0.5)
