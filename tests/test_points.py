"""Plants with several levitation points, and one set of plant semantics for the
kernel and the bench emulator.

A ``PlantModel(points=P)`` is P independent magnets in one run, each with its own
controller instance, delay, sensor and target: the test plant of the plug contract.
Independence makes the check exact: every point of a P-point run must equal the
single-point run of the same settings, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

import maglev_control as mc
from maglev_control import (
    ConfigurationError,
    ParameterError,
    PlantModel,
    RunSpec,
    TimeGrid,
    TraceDelay,
    simulate,
    simulate_batch,
)
from maglev_control.bench import PlantEmulator
from maglev_control.plants import StateDelayTerm
from maglev_control.plotting import plot_result

GRID = TimeGrid(duration_s=0.15, record_every=3)
SERIES = ("gap", "velocity", "current", "command", "delay")


def _trace() -> TraceDelay:
    rng = np.random.default_rng(7)  # a deterministic per-sample trace, 0.3..1.6 ms
    return TraceDelay(rng.uniform(3e-4, 1.6e-3, GRID.n_ticks + 10))


def _points():
    """Two points with different gains, delays (constant vs a trace), targets and starts."""
    pd = [mc.get_controller("pd", kp_N_per_m=9e4), mc.get_controller("pd", kp_N_per_m=1.1e5)]
    delays = [1.2e-3, _trace()]
    targets = [8.5e-3, 9.0e-3]
    x0 = [PlantModel().initial_state("skids"), np.array([12e-3, 0.0, 0.0])]
    return pd, delays, targets, x0


def _assert_same(multi, j, single):
    r = multi.point(j)
    for name in SERIES:
        np.testing.assert_array_equal(getattr(r, name), getattr(single, name), err_msg=name)
    for k in single.measured:
        np.testing.assert_array_equal(r.measured[k], single.measured[k], err_msg=k)
    for k in single.signals:
        np.testing.assert_array_equal(r.signals[k], single.signals[k], err_msg=k)


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_a_two_point_run_equals_two_single_runs_bit_for_bit(engine):
    pd, delays, targets, x0 = _points()
    two = simulate_batch([RunSpec(controller=pd, plant=PlantModel(points=2), delay=delays,
                                  target_gap_m=targets, initial_state=np.concatenate(x0))],
                         GRID, engine=engine)[0]
    assert two.n_points == 2 and two.gap.shape == (len(two.time), 2)
    assert two.status == "completed"
    for j in range(2):
        one = simulate_batch([RunSpec(controller=pd[j], delay=delays[j], target_gap_m=targets[j],
                                      initial_state=x0[j])], GRID, engine=engine)[0]
        assert one.status == "completed"
        np.testing.assert_array_equal(two.time, one.time)
        _assert_same(two, j, one)
    # the model's own states: per point (gap, velocity, current), in the result
    assert two.state_names[:2] == ("gap_m[0]", "velocity_m_s[0]")
    np.testing.assert_array_equal(two.states[:, 3], two.gap[:, 1])


def test_the_first_point_to_touch_ends_the_run_and_is_named():
    """Point 1 with a delay beyond its PD's margin (14.9 ms) ends the run; point 0 until
    then is its own single run's prefix."""
    pd = mc.get_controller("pd")
    delays = [1e-3, 25e-3]
    two = simulate_batch([RunSpec(controller=pd, plant=PlantModel(points=2), delay=delays)],
                         TimeGrid(duration_s=1.0))[0]
    lone = [simulate_batch([RunSpec(controller=pd, delay=d)], TimeGrid(duration_s=1.0))[0]
            for d in delays]
    assert lone[0].ok and not lone[1].ok
    assert two.status == lone[1].status and two.t_end == lone[1].t_end
    assert two.event_point == 1 and "(point 1)" in two.message
    n = len(two.time)
    np.testing.assert_array_equal(two.point(1).gap, lone[1].gap)
    np.testing.assert_array_equal(two.point(0).gap[:n - 1], lone[0].gap[:n - 1])


def test_multi_point_results_are_tidy_and_per_point(tmp_path):
    pd, delays, targets, x0 = _points()
    r = simulate_batch([RunSpec(controller=pd, plant=PlantModel(points=2), delay=delays,
                                target_gap_m=targets, initial_state=np.concatenate(x0))],
                       TimeGrid(duration_s=0.02, record_every=10))[0]
    cols = r.columns()
    assert {"gap_m[0]", "gap_m[1]", "delay_s[1]", "signal_force_cmd_N[1]"} <= set(cols)
    np.testing.assert_array_equal(cols["gap_m[1]"], r.gap[:, 1])
    df = r.to_pandas()
    assert len(df) == 2 * len(r.time) and list(df.columns[:3]) == ["time_s", "point", "gap_m"]
    back = df.pivot(index="time_s", columns="point", values="gap_m").to_numpy()
    np.testing.assert_array_equal(back, r.gap)
    assert r.point(1).reference == targets[1]
    with pytest.raises(IndexError, match="point 2"):
        r.point(2)
    r.to_csv(tmp_path / "two.csv")
    head = (tmp_path / "two.csv").read_text().splitlines()[0].split(",")
    assert head[:2] == ["time_s", "gap_m[0]"] and "gap_m[1]" in head
    fig = plot_result(r)
    assert len(fig.axes[0].get_lines()) == 4  # a gap and a reference line per point


def test_per_point_settings_are_checked():
    with pytest.raises(ParameterError, match="points"):
        PlantModel(points=0)
    plant = PlantModel(points=3)
    with pytest.raises(ParameterError, match="3"):
        RunSpec(controller="pd", plant=plant, delay=[1e-3, 2e-3])
    with pytest.raises(ConfigurationError, match="same controller class"):
        RunSpec(controller=[mc.get_controller("pd"), mc.get_controller("smc"),
                            mc.get_controller("pd")], plant=plant)
    with pytest.raises(ParameterError):
        RunSpec(controller="pd", plant=plant, initial_state=np.zeros(4))


# ---- the kernel and the bench emulator share the plant's semantics ---------------------


def _emulate(plant, x0, command_A, t_end, seed=0):
    em = PlantEmulator(plant, 1e-5, initial_state=x0)
    em.command_A = command_A
    rng = np.random.default_rng(seed)
    while em.status == "completed" and em.t < t_end - 1e-12:
        em.advance_to(min(t_end, em.t + rng.uniform(1e-5, 5e-4)) + 1e-12)
    return em


@pytest.mark.parametrize("plant_input", ["current", "current_lag"])
@pytest.mark.parametrize("case", ["landing", "skid_contact", "rail_contact"])
def test_the_emulator_and_the_kernel_agree_on_contact_and_landing(case, plant_input):
    plant = PlantModel(input=plant_input, current_lag_s=2e-4)
    i_eq = plant.params.equilibrium_current()
    x0, i_cmd, expect = {
        # released just below the lift-off threshold: it drops back and lands (rests)
        "landing": (np.array([plant.skid_gap_m - 5e-5, 0.0, 0.0]), 0.0, "completed"),
        # levitating at the target, too little current: falls onto the skids, run ends
        "skid_contact": (plant.initial_state("target", current_A=i_eq), 0.9 * i_eq,
                         "skid_contact"),
        # on the skids, the current limit: pulled onto the rail
        "rail_contact": (plant.initial_state("skids"), 40.0, "rail_contact"),
    }[case]
    off = simulate("constant", plant, controller_params={"current_A": i_cmd}, duration_s=0.3,
                   controller_rate_Hz=1e3, initial_state=x0)
    em = _emulate(plant, x0, i_cmd, 0.3)
    assert off.status == em.status == expect
    assert em.t == pytest.approx(off.t_end, abs=1e-12)
    assert em.state[0] == pytest.approx(off.gap[-1], rel=1e-9, abs=1e-12)
    if case == "landing":
        assert off.gap[-1] == em.state[0] == plant.skid_gap_m and not em.lifted
        assert off.gap.min() == x0[0]  # it never rose
    elif case == "skid_contact":
        assert em.state[0] == plant.skid_gap_m
    else:
        assert em.state[0] == plant.rail_gap_m


def test_a_two_point_run_with_the_delayed_state_term_equals_two_single_runs():
    """The A2 term per point: one point starts on its skids (its term off until it
    lifts), the other free at 12 mm (on from the first step). Alone (the single-run
    hook's loop over points) and in a batch with a second run (the lanes path), every
    point equals its single-point run bit for bit."""
    sd = StateDelayTerm.paper_draw(3, tau_s=1e-3)
    pd, _, targets, x0 = _points()
    delays = [1.2e-3, 1e-3]
    two = RunSpec(controller=pd, plant=PlantModel(points=2, state_delay=sd), delay=delays,
                  target_gap_m=targets, initial_state=np.concatenate(x0))
    other = RunSpec(controller=pd, plant=PlantModel(points=2, state_delay=sd),
                    delay=[1e-3, 1e-3], target_gap_m=targets,
                    initial_state=np.concatenate(x0[::-1]))
    alone = simulate_batch([two], GRID)[0]
    batch = simulate_batch([other, two], GRID, chunk=2)[1]  # one chunk: the lanes path
    assert alone.status == batch.status == "completed"
    for j in range(2):
        one = simulate_batch([RunSpec(controller=pd[j], plant=PlantModel(state_delay=sd),
                                      delay=delays[j], target_gap_m=targets[j],
                                      initial_state=x0[j])], GRID)[0]
        _assert_same(alone, j, one)
        _assert_same(batch, j, one)
        off = simulate_batch([RunSpec(controller=pd[j], delay=delays[j],
                                      target_gap_m=targets[j], initial_state=x0[j])], GRID)[0]
        assert np.max(np.abs(one.gap - off.gap)) > 1e-9  # the term acts on both points
