"""The industrial law with its signal chain (current-observer, issue 13): the observer
against the continuous filter it discretises, the gap filter's closed form, gains
changed during a run, and the girder plant's acceleration channel."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import maglev_control as mc
from maglev_control import ConfigurationError, ParameterError
from maglev_control.engine.api import RunSpec, TimeGrid, simulate_batch
from maglev_control.guideway import LI2015_TWO_POINT, GirderPlant

T = 1e-4  # controller period


def _feed(ctrl, gaps, accs, period=T):
    """Run the law (its Python half) over the measurements; commands, states, signals."""
    st = ctrl.init(mc.PlantModel(), period)
    cmds, states, sigs = [], [], []
    for k, (g, a) in enumerate(zip(gaps, accs, strict=True)):
        c, st, sig = ctrl.update(st, k * period, (g, a, 10.0), 0.0085)
        cmds.append(c)
        states.append(st.values.copy())
        sigs.append(sig)
    return np.array(cmds), np.array(states), sigs


def test_observer_is_the_exact_discretisation_of_the_continuous_filter():
    """Inputs held over each period (gap and acceleration random): the law's observer
    states equal the continuous observer z' = v + 2 zeta w0 (g - z), v' = a + w0^2
    (g - z), integrated independently (DOP853) — to 1e-10 of the signals' scale."""
    rng = np.random.default_rng(5)
    n = 60
    gaps = 0.0085 + 2e-4 * rng.standard_normal(n)
    accs = 3.0 * rng.standard_normal(n)
    w0, zeta = 400 * math.pi, 0.707
    ctrl = mc.get_controller("current-observer", velocity_source="acceleration",
                             gap_filter_s=0.0)
    _, states, _ = _feed(ctrl, gaps, accs)
    x = np.array([gaps[0], 0.0])  # the first tick starts the observer at the gap
    ref = []
    for k in range(n):
        def f(t, z, a=accs[k], g=gaps[k]):
            return [z[1] + 2 * zeta * w0 * (g - z[0]), a + w0 ** 2 * (g - z[0])]
        x = solve_ivp(f, (0.0, T), x, method="DOP853", rtol=1e-13, atol=1e-16).y[:, -1]
        ref.append(x)
    ref = np.array(ref)
    assert np.max(np.abs(states[:, 1] - ref[:, 0])) < 1e-10 * 2e-4
    assert np.max(np.abs(states[:, 2] - ref[:, 1])) < 1e-10 * np.max(np.abs(ref[:, 1]))


def test_consistent_measurements_give_the_true_velocity():
    """A magnet oscillating at 10 Hz, gap and acceleration consistent: past the
    observer's transient the estimate is the true velocity within the half-period
    lag that held inputs cost (omega T / 2 of the amplitude, and then some)."""
    f, A = 10.0, 1e-4
    w = 2 * math.pi * f
    t = np.arange(2000) * T
    gaps = 0.0085 + A * np.sin(w * t)
    accs = -A * w * w * np.sin(w * t)
    ctrl = mc.get_controller("current-observer", velocity_source="acceleration",
                             gap_filter_s=0.0)
    _, _, sigs = _feed(ctrl, gaps, accs)
    vh = np.array([s["velocity_estimate_m_s"] for s in sigs])
    late = t > 0.05
    err = np.max(np.abs(vh[late] - A * w * np.cos(w * t[late])))
    assert err < 0.6 * w * T * A * w  # measured: ~0.5 w T (the held inputs' lag)
    # from the gap alone (a second-order filtered gap rate) the estimate lags more
    g_only = mc.get_controller("current-observer", velocity_source="gap", gap_filter_s=0.0)
    _, _, sg = _feed(g_only, gaps, accs)
    vg = np.array([s["velocity_estimate_m_s"] for s in sg])
    H = (w0 := 400 * math.pi) ** 2 / complex(w0 ** 2 - w * w, 2 * 0.707 * w0 * w)
    want = A * w * abs(H) * np.cos(w * t + np.angle(H))
    assert np.max(np.abs(vg[late] - want[late])) < 0.05 * A * w


def test_gap_filter_step_response_is_the_closed_form():
    """A step of the gap: the filtered gap is 1 - alpha^k of the step after k ticks,
    alpha = exp(-T / tau_f)."""
    tau = 80e-6
    gaps = np.r_[0.0085, np.full(8, 0.0090)]
    ctrl = mc.get_controller("current-observer", gap_filter_s=tau)
    _, _, sigs = _feed(ctrl, gaps, np.zeros_like(gaps))
    gf = np.array([s["gap_filtered_m"] for s in sigs])
    alpha = math.exp(-T / tau)
    k = np.arange(1, 9)
    np.testing.assert_allclose(gf[1:], 0.0090 - 5e-4 * alpha ** k, rtol=0, atol=1e-17)


def test_gains_change_mid_run_without_resetting_the_state():
    """A gain change at 20 ms: the run is bit-identical to the unchanged one before it;
    from the change on the new k_p acts; the engine's commands are the law's Python
    half fed the same measurements (the observer and filter carry on, no reset); the
    compiled and the plain-Python engines agree."""
    kw = dict(duration_s=0.05, start=0.0088, delay=2e-4)
    base = mc.get_controller("current-observer", k_p_A_per_m=2500.0, k_d_A_s_per_m=35.0)
    changed = mc.get_controller("current-observer", k_p_A_per_m=2500.0, k_d_A_s_per_m=35.0,
                                gain_changes=[(0.02, 3000.0, 45.0, 0.0)])
    plant = mc.PlantModel(input="current_lag")
    a = mc.simulate(base, plant, **kw)
    b = mc.simulate(changed, plant, **kw)
    before = a.time < 0.02
    assert np.array_equal(a.command[before], b.command[before])
    assert not np.array_equal(a.command[~before], b.command[~before])
    kp = b.signals["k_p_A_per_m"]
    assert np.all(kp[before] == 2500.0) and np.all(kp[~before] == 3000.0)
    # the ticks (the last record is the run's end, not a tick)
    cmds, _, _ = _feed(changed, b.measured["gap"][:-1], b.measured["velocity"][:-1])
    np.testing.assert_allclose(b.command[:-1], cmds, rtol=1e-14, atol=0)
    c = mc.simulate(changed, plant, engine="python", **kw)
    np.testing.assert_allclose(b.command, c.command, rtol=1e-12, atol=1e-12)


def test_bad_parameters_and_a_plant_without_the_acceleration_channel():
    for kw, field in [({"observer_omega_rad_s": 0.0}, "observer_omega_rad_s"),
                      ({"observer_zeta": -1.0}, "observer_zeta"),
                      ({"gap_filter_s": -1e-6}, "gap_filter_s"),
                      ({"velocity_source": "laser"}, "velocity_source"),
                      ({"gain_changes": [(0.1, 1.0, 2.0)]}, "gain_changes"),
                      ({"gain_changes": [(0.2, 1, 1, 0), (0.1, 1, 1, 0)]}, "gain_changes"),
                      ({"gain_changes": [(k * 0.1, 1, 1, 0) for k in range(5)]},
                       "gain_changes")]:
        with pytest.raises(ParameterError, match=field):
            mc.get_controller("current-observer", **kw)
    acc = mc.get_controller("current-observer", velocity_source="acceleration")
    with pytest.raises(ConfigurationError, match="acceleration"):
        RunSpec(controller=acc, plant=mc.PlantModel())
    with pytest.raises(ConfigurationError, match="acceleration"):
        RunSpec(controller=acc, plant=GirderPlant(LI2015_TWO_POINT))
    with pytest.raises(ParameterError, match="second_channel"):
        GirderPlant(LI2015_TWO_POINT, second_channel="jerk")


def test_the_girder_plants_acceleration_channel_and_the_observer_on_the_unit():
    """The two-point unit with accelerometers: the measured second channel is each
    magnet's acceleration from the numpy model's equations at the measured state (no
    delay: the state at the tick), and the observer law holds the unit at k_I = 80 V/A
    after a push, its velocity estimate close to the magnets' velocities."""
    case = LI2015_TWO_POINT.with_(k_I_V_A=80.0)
    plant = GirderPlant(case, second_channel="acceleration")
    x0 = plant.initial_state()
    x0[0] += 1e-4
    x0 = plant.check_initial_state(x0)
    c = case.controller
    law = mc.get_controller("current-observer", k_p_A_per_m=c.k_p_A_m,
                            k_d_A_s_per_m=c.k_d_As_m, velocity_source="acceleration")
    spec = RunSpec(controller=law, plant=plant, initial_state=x0)
    r = simulate_batch([spec], TimeGrid(duration_s=1.0, dt_s=1e-5,
                                        controller_rate_Hz=1e4))[0]
    assert r.status == "completed"
    m = plant.model()
    n, D, P = m.n_state, m.n_dof, m.n_points
    want = np.array([m.rhs(x[:n], i_ref=np.zeros(P))[D:D + P] for x in r.states[:200]])
    got = r.measured["velocity"][:200]
    assert np.max(np.abs(got - want)) < 1e-9 * np.max(np.abs(want))
    assert np.max(np.abs(r.gap[-100:] - 0.010)) < 1e-6
    v = r.velocity[:2000]
    vh = r.signals["velocity_estimate_m_s"][:2000]
    assert np.max(np.abs(vh - v)) < 0.2 * np.max(np.abs(v))
