"""Engine: accuracy, delays, events, agreement of the two implementations, errors."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import maglev_control as mc
from maglev_control import (
    ConfigurationError,
    Controller,
    Disturbance,
    ParameterError,
    PlantModel,
    RunSpec,
    SensorModel,
    StateDelayTerm,
    TimeGrid,
    TraceDelay,
    UniformDelay,
    UnknownNameError,
    simulate,
    simulate_batch,
)
from maglev_control.controllers import current_from_force

G = 9.81


@pytest.mark.filterwarnings("ignore::maglev_control.NumericsWarning")  # coarse on purpose
def test_rk4_is_fourth_order_on_a_smooth_open_loop_case():
    """Lagged current loop, constant command above i0: smooth, no events."""
    plant = PlantModel(input="current_lag", current_lag_s=1e-3)
    ep = plant.params
    i0 = ep.equilibrium_current()
    icmd = 1.05 * i0
    T = 0.04

    def f(t, z):
        x, v, i = z
        return [v, G - ep.force_constant * (i / x) ** 2 / ep.mass_kg, (icmd - i) / 1e-3]

    ref = solve_ivp(f, (0, T), [0.0085, 0.0, i0], method="DOP853", rtol=1e-13, atol=1e-16)
    exact = ref.y[:, -1]
    dts = np.array([4e-4, 2e-4, 1e-4, 5e-5])
    errs = []
    for dt in dts:
        r = simulate("constant", plant, controller_params={"current_A": icmd}, duration_s=T,
                     dt_s=dt, controller_rate_Hz=2500.0, initial_state=[0.0085, 0.0, i0])
        assert r.status == "completed"
        errs.append(abs(r.current[-1] - exact[2]) / exact[2] + abs(r.gap[-1] - exact[0]) / 0.0085)
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 3.7 <= slope <= 4.3, (slope, errs)


def test_pd_near_equilibrium_matches_closed_form_linear_response():
    """With Eq. 12 feedback linearisation the PD loop is m e'' + kd e' + kp e = 0."""
    kp, kd, m = 9.0e4, 5.4e3, 100.0
    e0 = 1e-4
    p = mc.ElectromagnetParams()
    x0 = 0.0085 + e0
    r = simulate("pd", controller_params={"kp_N_per_m": kp, "kd_N_s_per_m": kd},
                 initial_state=[x0, 0.0, p.current_for_force(m * G, x0)], duration_s=0.3)
    wn = math.sqrt(kp / m)
    zeta = kd / (2 * math.sqrt(kp * m))
    wd = wn * math.sqrt(1 - zeta**2)
    t = r.time
    e = e0 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2)
                                       * np.sin(wd * t))
    assert np.max(np.abs((r.gap - 0.0085) - e)) <= 0.01 * e0


def test_free_fall_onto_the_skids_at_the_analytic_time():
    r = simulate("constant", controller_params={"current_A": 0.0}, start="target",
                 duration_s=0.2)
    assert r.status == "skid_contact"
    t_fall = math.sqrt(2 * (0.016 - 0.0085) / G)
    assert abs(r.t_end - t_fall) <= 1e-5  # one step
    assert r.gap[-1] == 0.016 and np.all(np.isfinite(r.gap))
    assert "skids" in r.message


def test_too_little_current_leaves_the_magnet_on_its_skids():
    i_lift = mc.ElectromagnetParams().equilibrium_current(0.016)
    r = simulate("constant", controller_params={"current_A": 0.95 * i_lift}, duration_s=0.2)
    assert r.status == "completed"
    assert np.all(r.gap == 0.016) and np.all(r.velocity == 0.0)
    assert "never lifted" in r.message


def test_large_current_pulls_the_magnet_onto_the_rail():
    r = simulate("constant", controller_params={"current_A": 30.0}, duration_s=0.5)
    assert r.status == "rail_contact"
    assert 0.0 < r.t_end < 0.5
    assert r.gap[-1] == 0.0
    for arr in (r.gap, r.velocity, r.current, r.command, r.force):
        assert np.all(np.isfinite(arr))


def test_constant_delay_of_whole_ticks_is_the_shifted_history():
    r = simulate("pd", delay=3e-4, duration_s=0.2)  # three controller periods
    k = 3
    np.testing.assert_array_equal(r.measured["gap"][k:-1], r.gap[:-1 - k])
    np.testing.assert_array_equal(r.measured["velocity"][k:-1], r.velocity[:-1 - k])
    # before the first delayed sample exists the controller sees the initial state
    assert np.all(r.measured["gap"][:k] == r.gap[0])


def test_delay_of_whole_steps_and_interpolated_delays():
    """Controller at 1/dt so every step is recorded: 3 dt is exact, 2.5 dt in between."""
    kw = dict(duration_s=0.05, dt_s=1e-5, controller_rate_Hz=1e5)
    r3 = simulate("pd", delay=3e-5, **kw)
    np.testing.assert_array_equal(r3.measured["gap"][3:-1], r3.gap[:-4])
    r25 = simulate("pd", delay=2.5e-5, **kw)
    y = r25.measured["gap"][3:-1]
    lo = np.minimum(r25.gap[:-4], r25.gap[1:-3])
    hi = np.maximum(r25.gap[:-4], r25.gap[1:-3])
    moving = np.abs(r25.velocity[:-4]) > 1e-3  # where the gap is strictly monotone
    assert moving.sum() > 1000
    assert np.all((y[moving] >= lo[moving]) & (y[moving] <= hi[moving]))
    assert np.all((y[moving] > lo[moving]) | (y[moving] < hi[moving]))  # not a copy


def _case_params():
    return {
        "current": dict(),
        "current_lag": dict(plant=PlantModel(input="current_lag")),
        "voltage": dict(plant=PlantModel(input="voltage")),
        "noise+uniform": dict(sensor=SensorModel(gap_noise_m=2e-5, velocity_noise_m_s=1e-3,
                                                 current_noise_A=0.05, gap_step_m=1e-6),
                              delay=UniformDelay(2e-4, 1.7e-3), seed=11),
        "a2+disturbance": dict(plant=PlantModel(
            state_delay=StateDelayTerm.paper_draw(3, tau_s=2.05e-3),
            disturbance=Disturbance(amplitude_N=50, decay_per_s=0.5, angular_frequency_rad_s=8,
                                    mass_step_kg=20, mass_step_time_s=0.06))),
        # tau a whole number of steps (nodes read directly) and between steps (interpolated)
        "a2-on-grid": dict(plant=PlantModel(state_delay=StateDelayTerm.paper_draw(
            1, tau_s=1e-3))),
        "a2-off-grid": dict(plant=PlantModel(state_delay=StateDelayTerm.paper_draw(
            1, tau_s=1.0337e-3))),
        "actuation": dict(delay=1.23e-3, actuation_delay_s=3e-4),
        "rail": dict(start="target", controller_params={"kp_N_per_m": 9e4,
                                                          "feedforward": True}),
    }


@pytest.mark.parametrize("case", list(_case_params()))
def test_compiled_and_reference_paths_agree(case):
    kw = _case_params()[case]
    a = simulate("pd", duration_s=0.1, engine="compiled", **kw)
    b = simulate("pd", duration_s=0.1, engine="python", **kw)
    assert a.status == b.status
    assert len(a.time) == len(b.time)
    for name in ("gap", "velocity", "current", "command", "delay"):
        x, y = getattr(a, name), getattr(b, name)
        scale = max(np.max(np.abs(y)), 1e-30)
        assert np.max(np.abs(x - y)) <= 1e-12 * scale, name
    np.testing.assert_allclose(a.signals["force_cmd_N"], b.signals["force_cmd_N"], rtol=1e-12)


def test_equal_seeds_give_identical_results_and_different_seeds_differ():
    kw = dict(sensor=SensorModel(gap_noise_m=1e-5), delay=UniformDelay(0.5e-3, 1.5e-3),
              duration_s=0.1)
    a = simulate("pd", seed=4, **kw)
    b = simulate("pd", seed=4, **kw)
    c = simulate("pd", seed=5, **kw)
    np.testing.assert_array_equal(a.gap, b.gap)
    np.testing.assert_array_equal(a.measured["gap"], b.measured["gap"])
    assert not np.array_equal(a.measured["gap"], c.measured["gap"])
    noise = a.measured["gap"] - np.interp(a.time - a.delay, a.time, a.gap)
    assert np.std(noise[100:]) == pytest.approx(1e-5, rel=0.1)


def test_batch_runs_equal_single_runs():
    grid = TimeGrid(duration_s=0.1, record_every=5)
    specs = [RunSpec(controller=mc.get_controller("pd", kp_N_per_m=kp), delay=d, seed=s,
                     sensor=SensorModel(gap_noise_m=1e-6 * s))
             for kp, d, s in [(8e4, 1e-3, 0), (9e4, 5e-4, 1), (1e5, UniformDelay(1e-4, 9e-4), 2),
                              (7e4, 0.0, 3), (9.5e4, 2e-3, 4)]]
    batch = simulate_batch(specs, grid, chunk=2)
    for spec, rb in zip(specs, batch, strict=True):
        rs = simulate_batch([spec], grid)[0]
        np.testing.assert_array_equal(rb.gap, rs.gap)
        np.testing.assert_array_equal(rb.current, rs.current)
        assert rb.status == rs.status


def test_batch_progress_callback_reports_every_run():
    calls = []
    grid = TimeGrid(duration_s=0.02)
    specs = [RunSpec(controller=mc.get_controller("pd")) for _ in range(5)]
    simulate_batch(specs, grid, progress=lambda d, n: calls.append((d, n)), chunk=1)
    assert calls[-1] == (5, 5)


class PythonPD(Controller):
    """A user's controller that exists only in Python (same law as the built-in PD)."""

    name = "python-pd"
    signal_names = ("force_cmd_N",)
    params_spec = {"kp_N_per_m": 9.0e4, "kd_N_s_per_m": 5.4e3}

    def _pack(self, plant, period_s):
        ep = plant.params
        return np.array([self.params["kp_N_per_m"], self.params["kd_N_s_per_m"], ep.weight_N,
                         ep.force_constant])

    def _update_impl(self, p, s, t, y, ref, sig):
        force = p[2] + p[0] * (y.gap_m - ref) + p[1] * y.velocity_m_s
        sig[0] = force
        return current_from_force(force, y.gap_m, p[3])


def test_a_python_controller_runs_on_the_reference_engine_and_matches():
    a = simulate(PythonPD, duration_s=0.1, delay=1e-3)
    b = simulate("pd", duration_s=0.1, delay=1e-3)
    assert a.meta["engine"] == "python" and b.meta["engine"] == "compiled"
    np.testing.assert_allclose(a.gap, b.gap, rtol=1e-12)
    with pytest.raises(ConfigurationError, match="no compiled kernel"):
        simulate(PythonPD, duration_s=0.01, engine="compiled")


def test_controller_state_is_explicit():
    c = mc.get_controller("pd")
    st = c.init()
    cmd1, st1, sig1 = c.update(st, 0.0, (0.009, 0.0, 10.0), 0.0085)
    cmd2, st2, _ = c.update(st, 0.0, (0.009, 0.0, 10.0), 0.0085)
    assert cmd1 == cmd2 and st1 is not st
    assert sig1["force_cmd_N"] == pytest.approx(981.0 + 9.0e4 * 0.0005)


def test_bad_input_gets_clear_errors():
    with pytest.raises(ParameterError, match="mass_kg"):
        mc.ElectromagnetParams(mass_kg=-100.0)
    with pytest.raises(ParameterError, match="finite"):
        simulate("pd", initial_state=[float("nan"), 0.0, 0.0], duration_s=0.01)
    with pytest.raises(ConfigurationError, match="divide the controller period"):
        simulate("pd", dt_s=3e-5, duration_s=0.01)
    with pytest.raises(ConfigurationError, match="whole number"):
        simulate("pd", duration_s=0.01234567)
    with pytest.raises(UnknownNameError, match="unknown controller 'nope'"):
        simulate("nope")
    with pytest.raises(KeyError):
        simulate("nope")
    with pytest.raises(TypeError):
        simulate("pd", bogus=1)  # unknown keyword
    with pytest.raises(ParameterError, match="unknown parameter"):
        simulate("pd", controller_params={"kq": 1.0})
    with pytest.raises(ParameterError, match="kp_N_per_m"):
        mc.get_controller("pd", kp_N_per_m=-5.0)
    with pytest.raises(ConfigurationError, match="actuation_delay_s"):
        simulate("pd", actuation_delay_s=1.5e-5, duration_s=0.01)
    with pytest.raises(ConfigurationError, match="tau_s"):
        simulate("pd", plant=PlantModel(state_delay=StateDelayTerm(((0.1, 0), (0, 0.1)), 1e-6)),
                 duration_s=0.01)
    with pytest.raises(ParameterError, match="delay_s"):
        simulate("pd", delay=-1e-3, duration_s=0.01)
    with pytest.raises(ParameterError, match="seed"):
        simulate("pd", seed=-1, duration_s=0.01)


def test_shared_random_age_trace_chunk_equals_single_runs_and_reference():
    """Runs that share one random trace of ages share one ages row: the chunk
    stores only the nodes its interpolated measurements read (after-jump values
    included: an actuation delay puts command switches between ticks)."""
    grid = TimeGrid(duration_s=0.08, record_every=2, actuation_delay_s=3.7e-4)
    rng = np.random.default_rng(3)
    delay = TraceDelay(rng.uniform(2.3e-4, 1.9e-3, grid.n_ticks), of="tick")
    specs = [RunSpec(controller=mc.get_controller("pd", kp_N_per_m=kp), delay=delay, seed=7)
             for kp in (7.5e4, 9e4, 1.05e5)]
    batch = simulate_batch(specs, grid, chunk=3)
    ref = simulate_batch(specs, grid, engine="python")
    ages = batch[0].delay
    assert np.ptp(ages[1:]) > 1e-3 and np.any(np.abs(ages / 1e-5 - np.round(ages / 1e-5)) > 0.1)
    for spec, rb, rr in zip(specs, batch, ref, strict=True):
        np.testing.assert_array_equal(rb.delay, ages)  # one shared trace
        rs = simulate_batch([spec], grid)[0]
        for name in ("gap", "velocity", "current"):
            np.testing.assert_array_equal(getattr(rb, name), getattr(rs, name))
            np.testing.assert_array_equal(rb.measured[name], rs.measured[name])
        np.testing.assert_allclose(rb.measured["gap"], rr.measured["gap"], rtol=1e-12, atol=0)
        np.testing.assert_allclose(rb.gap, rr.gap, rtol=1e-12, atol=0)
    assert not np.array_equal(batch[0].gap, batch[2].gap)


@pytest.mark.parametrize("delay", [1.23e-3, 1.255e-3, 0.0])
def test_shared_constant_delay_chunks_equal_the_reference(delay):
    """A chunk sharing one constant delay stores only the history nodes its
    measurements read; runs that hit the rail, land back on the skids or levitate
    must still match the reference engine and single runs bit for bit."""
    grid = TimeGrid(duration_s=0.12, record_every=3)
    plant = PlantModel()
    starts = [(plant.initial_state("skids"), 9e4),  # lifts and levitates
              (plant.initial_state(0.003, velocity_m_s=-0.6, current_A=12.0), 9e4),  # rail
              (plant.initial_state(0.012, velocity_m_s=1.5, current_A=5.0), 3e4),  # skids
              (plant.initial_state(0.010), 1.1e5)]
    specs = [RunSpec(controller=mc.get_controller("pd", kp_N_per_m=kp), plant=plant,
                     delay=delay, initial_state=x0) for x0, kp in starts]
    batch = simulate_batch(specs, grid, chunk=4)
    ref = simulate_batch(specs, grid, engine="python")
    statuses = {r.status for r in batch}
    assert {"rail_contact", "skid_contact", "completed"} <= statuses, statuses
    for spec, rb, rr in zip(specs, batch, ref, strict=True):
        rs = simulate_batch([spec], grid)[0]
        assert rs.status == rb.status and rs.t_end == rb.t_end
        for name in ("gap", "current", "velocity"):
            np.testing.assert_array_equal(getattr(rb, name), getattr(rs, name))
        np.testing.assert_array_equal(rb.measured["gap"], rs.measured["gap"])
        # the reference: same status and event time, values to 1e-12 relative
        assert rr.status == rb.status and rr.t_end == pytest.approx(rb.t_end, rel=1e-12)
        np.testing.assert_allclose(rb.gap, rr.gap, rtol=1e-12, atol=0)
        np.testing.assert_allclose(rb.measured["gap"], rr.measured["gap"], rtol=1e-12, atol=0)


# ---- the contact step and the chopper (issue 18 section 1) ------------------------------
def _falling_pd(plant, dt, **kw):
    """PD at 30 ms delay: unstable, it lifts and slams onto the rail within 0.06 s."""
    return simulate("pd", plant, delay=30e-3, duration_s=0.5, dt_s=dt, controller_rate_Hz=1e4,
                    **kw)


def test_the_state_at_a_rail_contact_does_not_depend_on_dt_and_conserves_energy():
    """Before the contact step was integrated again finely the impact speed was -24 /
    -19 / -652 m/s at dt 10 / 50 / 100 us (the last RK4 stages deep inside the 1/x^2
    force). Energy check over the last controller period (current held, no
    disturbance): 1/2 v^2 - g x + km i^2 U(x) is constant, with U = 1/x above the force
    law's floor x_min and its linear continuation below it."""
    plant = PlantModel()
    km = plant.params.force_constant / plant.params.mass_kg
    xmin = float(plant.pack()[26])  # the floor of the gap inside the force law
    speeds = []
    for dt in (1e-5, 5e-5, 1e-4):
        r = _falling_pd(plant, dt)
        assert r.status == "rail_contact" and r.gap[-1] == 0.0
        speeds.append(r.velocity[-1])
        i = r.current[-1]  # held over the last period (the ideal source)
        x0, v0 = r.gap[-2], r.velocity[-2]
        assert r.t_end - r.time[-2] < 1e-4
        v_energy = -math.sqrt(v0**2 - 2 * G * x0 + 2 * km * i**2 * (2 / xmin - 1 / x0))
        assert r.velocity[-1] == pytest.approx(v_energy, rel=1e-4)
    assert -30.0 < speeds[0] < -20.0
    np.testing.assert_allclose(speeds, speeds[0], rtol=1e-4)


def test_the_voltage_model_keeps_its_current_in_range_and_its_contact_physical_at_coarse_dt():
    """Before: +6e7 m/s and 4e7 A in the last record at dt 100 us, currents below 0
    mid-run. The chopper cannot reverse the current (the zero crossing is located and
    the current held at 0); the contact step is integrated again finely."""
    plant = PlantModel(input="voltage")
    ends = []
    for dt in (1e-5, 1e-4):
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            r = _falling_pd(plant, dt)
        assert [x.category for x in w] == ([mc.NumericsWarning] if dt > 5.2e-5 else [])
        assert w == [] or w[0].filename == __file__  # pointed at the caller's line
        assert r.status == "rail_contact"
        assert np.all(r.current >= 0.0) and np.all(r.current <= plant.current_limit_A)
        ends.append((r.t_end, r.velocity[-1], r.current[-1]))
    assert abs(ends[0][0] - ends[1][0]) < 2e-6
    assert ends[0][1] == pytest.approx(ends[1][1], rel=1e-3)
    assert abs(ends[0][1]) < 5.0


def test_the_chopper_clip_is_located_inside_the_step_so_rk4_keeps_its_order():
    """A 12 mm start makes the chopper's drive saturate and leave its clip mid-step.
    Without the split the current's error shrank 1.5x per halving of dt (4.1e-7, 2.6e-7
    A at 20, 10 us; order below 1); with it 16x (order 4)."""
    plant = PlantModel(input="voltage")
    x0 = (0.012, 0.0, plant.params.equilibrium_current(0.012))
    kw = dict(delay=1e-3, duration_s=0.3, controller_rate_Hz=1e4, initial_state=x0)
    ref = simulate("pd", plant, dt_s=1.25e-6, **kw).current
    errs = [np.abs(simulate("pd", plant, dt_s=dt, **kw).current - ref).max()
            for dt in (2e-5, 1e-5)]
    assert errs[0] / errs[1] > 10.0, errs


def test_voltage_and_reference_engines_agree_through_splits_floors_and_contact():
    plant = PlantModel(input="voltage")
    kw = dict(delay=30e-3, duration_s=0.06, dt_s=5e-5, controller_rate_Hz=1e4)
    a = simulate("pd", plant, engine="compiled", **kw)
    b = simulate("pd", plant, engine="python", **kw)
    assert a.status == b.status == "rail_contact"
    assert a.t_end == pytest.approx(b.t_end, rel=1e-12)
    for name in ("gap", "velocity", "current"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.max(np.abs(x - y)) <= 1e-12 * np.max(np.abs(y)), name


def test_a_step_too_coarse_for_the_coil_is_warned_once_per_batch():
    plant = PlantModel(input="voltage")
    tau = plant.electrical_time_constant_s()
    assert tau == pytest.approx(plant.params.inductance_constant
                                / (0.016 * (plant.params.coil_resistance_ohm + 170.0)))
    with pytest.warns(mc.NumericsWarning, match=r"dt_s = 0.0001 s is coarse.*'voltage'") as w:
        simulate_batch([RunSpec(controller=mc.get_controller("pd"), plant=plant)] * 3,
                       TimeGrid(duration_s=0.01, dt_s=1e-4))
    assert len([x for x in w if issubclass(x.category, mc.NumericsWarning)]) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", mc.NumericsWarning)
        simulate("pd", plant, duration_s=0.01)  # dt 10 us: fine
        simulate("pd", duration_s=0.01, dt_s=1e-4)  # the ideal source has no coil


@pytest.mark.parametrize("tau", [1e-3, 1.0337e-3])
def test_a_single_run_with_the_term_on_from_its_first_step_equals_the_reference(tau):
    """A run that starts free (9.5 mm) has the term on from step 0: its first steps read
    the initial history (the general path), then (a whole number of steps) the nodes
    inline; either way the reference to 1e-12."""
    plant = PlantModel(state_delay=StateDelayTerm.paper_draw(3, tau_s=tau))
    kw = dict(duration_s=0.05, delay=1e-3, start=0.0095, seed=1)
    fast = simulate("pd", plant, **kw)
    ref = simulate("pd", plant, engine="python", **kw)
    np.testing.assert_allclose(fast.gap, ref.gap, rtol=1e-12, atol=0)
    np.testing.assert_allclose(fast.current, ref.current, rtol=1e-12, atol=1e-12)
    off = simulate("pd", PlantModel(), **kw)
    assert np.max(np.abs(fast.gap - off.gap)) > 1e-9  # the term acts


def test_a_batch_with_the_delayed_state_term_equals_its_runs_alone():
    """Runs that share a whole-step tau take the term's lanes path together, and so does
    a run without the term among them (their delay fixed: read from the nodes in every
    step, whether a run's term is on yet or not); a batch with an off-grid tau or two
    whole-step taus takes the run-by-run path. Runs that start free have the term on
    from step 0: their first steps read the initial history, then the nodes. Either way
    each run equals itself alone bit for bit, and the reference to 1e-12."""
    grid = TimeGrid(duration_s=0.15)

    def spec(k, tau, start=None):
        sd = StateDelayTerm() if tau is None else StateDelayTerm.paper_draw(k, tau_s=tau)
        plant = PlantModel(state_delay=sd)
        x0 = None if start is None else plant.initial_state(start)
        return RunSpec(controller=mc.get_controller("pd", kp_N_per_m=8e4 + 1e4 * k),
                       plant=plant, delay=1e-3, seed=k, initial_state=x0)

    same = [spec(k, 1e-3) for k in range(4)]
    mixed = [spec(0, 1e-3), spec(1, 1.0337e-3), spec(2, None), spec(3, 2e-3)]
    with_off = [spec(0, 1e-3), spec(2, None), spec(1, 1e-3)]  # the lanes path, one run off
    free = [spec(0, 1e-3, 0.0095), spec(1, 1e-3), spec(2, 1e-3, 0.0092)]
    for specs in (same, mixed, with_off, free):
        batch = simulate_batch(specs, grid, chunk=len(specs))  # one chunk: the lanes path
        for s, r in zip(specs, batch, strict=True):
            alone = simulate_batch([s], grid)[0]
            for name in ("gap", "velocity", "current"):
                np.testing.assert_array_equal(getattr(r, name), getattr(alone, name))
    ref = simulate_batch(same[1:2], grid, engine="python")[0]
    np.testing.assert_allclose(simulate_batch(same, grid)[1].gap, ref.gap, rtol=1e-12, atol=0)
    ref = simulate_batch(free[:1], grid, engine="python")[0]
    np.testing.assert_allclose(simulate_batch(free, grid)[0].gap, ref.gap, rtol=1e-12, atol=0)
    assert not np.array_equal(simulate_batch(mixed[2:3], grid)[0].gap,
                              simulate_batch([spec(2, 1e-3)], grid)[0].gap)  # the term acts


@pytest.mark.parametrize("tau", [5e-5, 1e-4, 1e-3])
def test_a_single_run_takes_the_term_a_period_at_a_time_with_the_same_bits(tau):
    """A single run whose term's delay is a whole number of steps no shorter than the
    controller period (10 steps here: tau 0.1 and 1 ms) takes each period's inputs at
    once once its magnet has lifted (before: step by step); a shorter one (5 steps)
    takes them step by step throughout. From the skids (the term off until lift-off) and
    free (on from the first step), the run alone equals itself in a batch (the lanes
    path, step by step) bit for bit, and the reference to 1e-12."""
    from maglev_control.engine._dispatch import sealed_kernel
    from maglev_control.plants import MAGNET_KERNEL, plant_id

    grid = TimeGrid(duration_s=0.08)
    assert grid.steps_per_tick == 10
    plant = PlantModel(state_delay=StateDelayTerm.paper_draw(2, tau_s=tau))
    # the gate's input: the run's fixed delay in whole steps (a period at a time: d >= 10)
    d = sealed_kernel()._fixed_steps(plant_id(MAGNET_KERNEL), plant.pack()[np.newaxis], 1,
                                     1.0 / grid.dt_s)
    assert d == round(tau / grid.dt_s)
    for start in (None, 0.0095):
        x0 = None if start is None else plant.initial_state(start)
        specs = [RunSpec(controller=mc.get_controller("pd", kp_N_per_m=kp), plant=plant,
                         delay=1e-3, initial_state=x0) for kp in (9e4, 8e4)]
        alone = simulate_batch(specs[:1], grid)[0]
        batch = simulate_batch(specs, grid, chunk=2)[0]
        assert alone.status == "completed"
        assert np.min(alone.gap) < plant.skid_gap_m - plant.liftoff_margin_m  # lifted
        for name in ("gap", "velocity", "current"):
            np.testing.assert_array_equal(getattr(alone, name), getattr(batch, name))
        ref = simulate_batch(specs[:1], grid, engine="python")[0]
        np.testing.assert_allclose(alone.gap, ref.gap, rtol=1e-12, atol=0)
        off = simulate_batch([dataclasses.replace(specs[0], plant=PlantModel())], grid)[0]
        assert np.max(np.abs(alone.gap - off.gap)) > 1e-9


def test_the_magnets_block_form_of_the_term_equals_its_step_form():
    """The magnet's ``sd_block`` writes, for each of K steps, what its ``sd_lanes``
    writes into the run's rows in that step (bit for bit) given the delayed states the
    engine reads from its ring step by step (nodes, and the Hermite midpoint from a
    node's after-jump rows where it jumped; across the ring's wrap here), and
    ``sd_take`` puts it there; where a magnet still rests or the run has no term it
    refuses and writes nothing."""
    from maglev_control.engine._rk4 import midpoint
    from maglev_control.plants import _magnet as M

    rng = np.random.default_rng(7)
    P, K, Ms, h8 = 2, 10, 16, 0.125e-5
    N = 3 * P
    plant = PlantModel(points=2, state_delay=StateDelayTerm.paper_draw(5, tau_s=1e-3))
    pp = plant.pack()[np.newaxis]
    x0 = plant.initial_state(0.0095)[np.newaxis]
    S = np.zeros((M.n_srows(P), 1))
    Q = np.zeros((M.n_q(P), 1))
    M.init(0, pp, x0, S, Q, P)
    H = 0.009 + 1e-3 * rng.standard_normal((Ms, 4 * N, 1))  # the ring
    jumped = rng.random(Ms) < 0.5
    s0 = Ms - 4  # the period's nodes wrap around the ring's end
    B = np.full((Q.shape[0], K), -7.0)
    assert M.sd_block(0, pp, H, s0, Ms, jumped, h8, B, S, Q, P)
    rows = [M.Q_SHARED + M.QP * p + M.QP_AX0 + i for p in range(P) for i in range(6)]
    for k in range(K):
        a, b = (s0 + k) % Ms, (s0 + k + 1) % Ms
        j = N if jumped[a] else 0
        xh = np.array([[midpoint.py_func(H[a, j + c, 0], H[a, j + 2 * N + c, 0], H[b, c, 0],
                                         H[b, 2 * N + c, 0], h8)] for c in range(N)])
        step = Q.copy()
        M.sd_lanes(0, pp, H[a, :N].copy(), xh, H[b, :N].copy(), step, S, P)
        took = Q.copy()
        M.sd_take(0, B, k, took, P)
        np.testing.assert_array_equal(took, step)  # every row: the term's, and only those
        assert np.all(step[rows] != 0.0)
    others = np.setdiff1d(np.arange(B.shape[0]), rows)
    assert np.all(B[others] == -7.0)
    rest = S.copy()
    rest[2 * N + 1, 0] = plant.skid_gap_m  # point 1 has not lifted yet
    off = Q.copy()
    off[M.Q_A2ON, 0] = 0.0
    for s_, q_ in ((rest, Q), (S, off)):
        B2 = np.full_like(B, -7.0)
        assert not M.sd_block(0, pp, H, s0, Ms, jumped, h8, B2, s_, q_, P)
        assert np.all(B2 == -7.0)


def _stretch_cases():
    """Single runs whose steps go through the plug's ``steps_one`` stretches, each with a
    reason to stop one early or split it."""
    plant = PlantModel()
    a2 = StateDelayTerm(((0.3, 0.0), (0.0, 0.02)), tau_s=1e-3)
    return {
        # lifts off the skids (stretches only once nothing rests), levitates
        "skids": dict(spec=RunSpec(controller=mc.get_controller("pd"), delay=1e-3)),
        # hits the rail inside a stretch
        "rail": dict(spec=RunSpec(controller=mc.get_controller("pd"), delay=1.23e-3,
                                  initial_state=plant.initial_state(
                                      0.003, velocity_m_s=-0.6, current_A=12.0))),
        # the command takes effect 3 steps into each period: two stretches a period
        "actuation": dict(spec=RunSpec(controller=mc.get_controller("pd"), delay=5e-4),
                          grid=dict(actuation_delay_s=3e-5)),
        # the A2 term taken a period at a time (sd_block): every node stored
        "a2": dict(spec=RunSpec(controller=mc.get_controller("pd"), delay=1e-3,
                                plant=PlantModel(state_delay=a2))),
        # the general loop: another input model, two points
        "voltage": dict(spec=RunSpec(controller=mc.get_controller("pd"), delay=1e-3,
                                     plant=PlantModel(input="voltage"))),
        "two points": dict(spec=RunSpec(controller=mc.get_controller("pd"), delay=1e-3,
                                        plant=PlantModel(points=2))),
    }


@pytest.mark.parametrize("case", list(_stretch_cases()))
def test_a_single_runs_stretches_equal_the_step_by_step_path_bit_for_bit(case):
    """A single run takes the steps of a period in which nothing but the step happens in
    the plug's ``steps_one`` loop (``engine._kernel._stretch``); in a chunk of two runs
    every step goes through the step-by-step lanes path. The run must be the same bits
    either way (status, event time, every recorded channel) and agree with the reference
    engine to 1e-12 relative."""
    c = _stretch_cases()[case]
    grid = TimeGrid(duration_s=0.08, **c.get("grid", {}))
    spec = c["spec"]
    alone = simulate_batch([spec], grid)[0]
    pair = simulate_batch([spec, spec], grid, chunk=2)[0]
    ref = simulate_batch([spec], grid, engine="python")[0]
    assert alone.status == pair.status and alone.t_end == pair.t_end
    for name in ("gap", "velocity", "current", "command"):
        np.testing.assert_array_equal(getattr(alone, name), getattr(pair, name))
    np.testing.assert_array_equal(alone.measured["gap"], pair.measured["gap"])
    assert ref.status == alone.status
    np.testing.assert_allclose(alone.gap, ref.gap, rtol=1e-12, atol=0)
    if case == "rail":
        assert alone.status == "rail_contact"
    else:
        assert alone.status == "completed"


def test_single_runs_and_batch_chunks_share_one_compiled_kernel():
    """A single run and the chunks of a batch (an uneven last one, threads) call the
    kernel's entry with the same argument types: one compiled version, and the batch's
    runs equal the single runs bit for bit (in a fresh process, so that the count is
    this call's own)."""
    import json
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent("""
        import json
        import numpy as np
        import maglev_control as mc
        from maglev_control.engine._dispatch import sealed_kernel
        grid = mc.TimeGrid(duration_s=0.05)
        specs = [mc.RunSpec(controller=mc.get_controller("pd", kp_N_per_m=8e4 + 2e3 * k),
                            delay=1e-3) for k in range(5)]
        one = [mc.simulate_batch([s], grid)[0] for s in specs]
        many = mc.simulate_batch(specs, grid, chunk=2)
        same = all(np.array_equal(a.gap, b.gap) and np.array_equal(a.current, b.current)
                   for a, b in zip(one, many, strict=True))
        print(json.dumps({"versions": len(sealed_kernel().run_chunk.signatures),
                          "same": same}))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    d = json.loads(out.stdout.strip().splitlines()[-1])
    assert d == {"versions": 1, "same": True}
