"""The two-point unit on a girder in the compiled engine (GirderPlant): against
its numpy model, the linear analysis and RK4's order."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_control import ConfigurationError, ParameterError
from maglev_control.analysis import rightmost_roots_ss
from maglev_control.engine.api import RunSpec, TimeGrid, simulate_batch
from maglev_control.guideway import (
    CASES,
    LI2015_TWO_POINT,
    GirderModel,
    GirderPlant,
    current_pd_for,
    delay_margins,
    envelope_fit,
)

CASE = LI2015_TWO_POINT


def _run(plant, x0=None, duration=0.1, dt=1e-5, rate=1e5, delay=None, controller=None):
    spec = RunSpec(controller=controller or current_pd_for(plant.case), plant=plant,
                   initial_state=x0, delay=delay)
    return simulate_batch([spec], TimeGrid(duration_s=duration, dt_s=dt,
                                           controller_rate_Hz=rate))[0]


def _dominant_start(plant, scale=1e-6):
    """The equilibrium plus a small push along the dominant eigenvector (flexible)."""
    m = plant.model()
    ev, V = np.linalg.eig(m.jacobian())
    k = np.argmax(ev.real)
    x = plant.initial_state()
    x[: m.n_state] += scale * np.real(V[:, k]) / np.max(np.abs(V[:6, k]))
    return plant.check_initial_state(x)  # the gap rows follow from the geometry


def _numpy_loop(plant, x0, duration, dt, every):
    """The sampled-data loop on the numpy model: classic RK4, the current-pd law every
    ``every`` steps from the state at the tick, held in between (ZOH)."""
    m = plant.model()
    case = plant.case
    c = case.controller
    D, P, J = m.n_dof, m.n_points, case.girder.n_modes
    i0 = m.equilibrium_state()[-P:]
    phi = case.girder.shapes(case.unit.positions_m)
    x = x0.copy()
    out = [x.copy()]
    for n in range(int(round(duration / dt))):
        if n % every == 0:
            gap = case.unit.nominal_gap_m + x[0:P] - phi @ x[2 * D:2 * D + J]
            u = i0 + c.k_p_A_m * (gap - case.unit.nominal_gap_m) + c.k_d_As_m * x[D:D + P]
        k1 = m.rhs(x, i_ref=u)
        k2 = m.rhs(x + 0.5 * dt * k1, i_ref=u)
        k3 = m.rhs(x + 0.5 * dt * k2, i_ref=u)
        k4 = m.rhs(x + dt * k3, i_ref=u)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        if (n + 1) % every == 0:
            out.append(x.copy())
    return np.array(out)


def test_the_loaded_equilibrium_is_an_exact_fixed_point_of_the_engine():
    for flexible in (True, False):
        plant = GirderPlant(CASE, flexible=flexible)
        r = _run(plant, duration=0.05)
        assert r.status == "completed"
        assert np.array_equal(r.states, np.broadcast_to(plant.initial_state(), r.states.shape))
        assert np.all(r.gap == CASE.unit.nominal_gap_m)


@pytest.mark.parametrize("name", ["li2015-two-point", "seed-one-point", "four-point-bogie"])
def test_engine_against_the_numpy_model_in_the_sampled_loop(name):
    """The compiled plug and the numpy model (the same equations written twice), both
    with classic RK4 at dt = 20 us and the current law at 10 kHz under ZOH, agree to
    rounding over 0.1 s from a push on one magnet and the second mode — for each vehicle
    level (V2 the two-point unit, V1 one magnet under a body, V3 the four-point bogie)."""
    case = CASES[name]
    plant = GirderPlant(case)
    m = plant.model()
    D, P, J = m.n_dof, m.n_points, case.girder.n_modes
    x0 = plant.initial_state()
    x0[0] += 2e-4  # 0.2 mm on the rear magnet
    x0[2 * D + 1] -= 1e-4  # and the second mode
    x0 = plant.check_initial_state(x0)
    r = _run(plant, x0, duration=0.1, dt=2e-5, rate=1e4)
    n = m.n_state
    ref = _numpy_loop(plant, x0[:n], 0.1, 2e-5, 5)
    assert r.states[:, :n].shape == ref.shape
    scale = np.max(np.abs(ref - plant.initial_state()[:n]), axis=0) + 1e-30
    err = np.max(np.abs(r.states[:, :n] - ref), axis=0) / scale
    assert np.max(err) < 1e-12, err  # measured: 1.5e-15 (V2)
    # the plug's integrated gaps are the geometric ones of those states (a linear
    # invariant of RK4 for a vehicle at rest: to rounding)
    phi = case.girder.shapes(case.unit.positions_m)
    geo = case.unit.nominal_gap_m + ref[:, 0:P] - ref[:, 2 * D:2 * D + J] @ phi.T
    gap = np.asarray(r.gap).reshape(len(r.time), -1)
    assert gap.shape[1] == P and r.n_points == P
    assert np.max(np.abs(gap - geo)) < 1e-16


def test_the_unrolled_two_point_step_is_the_generic_one():
    """The two-point unit's right-hand side is unrolled (UNIT2); the generic loops that
    every other vehicle runs give the same run to rounding (a moving unit on a rough
    track over two spans, both delays and the joints)."""
    from dataclasses import dataclass

    from maglev_control.guideway.irregularity import synthesize
    from maglev_control.plants import _girder as G

    @dataclass(frozen=True)
    class Generic(GirderPlant):
        def pack(self):
            p = super().pack()
            assert p[G.UNIT2] == 1.0
            p[G.UNIT2] = 0.0
            return p

    prof = synthesize(0.1, 3.0, 0.05, seed=1)
    kw = dict(speed_m_s=60.0, spans=2, profile=prof, max_duration_s=1.0)
    case = CASE.with_(k_I_V_A=100.0)
    runs = [_run(cls(case, **kw), duration=0.5, dt=2e-5, rate=1e4, delay=3e-4)
            for cls in (GirderPlant, Generic)]
    a, b = (r.states for r in runs)
    assert runs[0].status == runs[1].status == "completed"
    scale = np.max(np.abs(a), axis=0) + 1e-30
    assert np.max(np.abs(a - b) / scale) < 1e-11


def _generic(plant):
    """``plant`` with the kernel's fast step switched off (the generic step instead)."""
    from dataclasses import dataclass

    from maglev_control.plants import _girder as G

    @dataclass(frozen=True)
    class Generic(type(plant)):
        def pack(self):
            p = super().pack()
            p[G.FAST] = 0.0
            return p

    return Generic(**{f: getattr(plant, f) for f in plant.__dataclass_fields__})


def test_the_fast_step_is_the_generic_one_bit_for_bit():
    """The two-point unit at rest on one span of two modes (flexible and rigid) runs the
    kernel's fast step on scalars; the generic step gives the same runs to the bit: one
    run and a batch of three, with delays, gains that hold and gains that lose the
    unit (its contact at the same time), girder coordinates about the loaded
    equilibrium or absolute."""
    from maglev_control.plants import _girder as G

    grid = TimeGrid(duration_s=0.3, dt_s=1e-5, controller_rate_Hz=1e4)
    for flexible, flag, ref in ((True, G.FAST_FLEX, "loaded"), (False, G.FAST_RIGID, "loaded"),
                                (True, G.FAST_FLEX, "unloaded")):
        for weak in (False, True):  # k_p = 100 A/m: too weak to hold the unit
            case = CASE.with_(k_I_V_A=80.0, **({"k_p_A_m": 100.0} if weak else {}))
            fast = GirderPlant(case, flexible=flexible, girder_reference=ref)
            assert fast.pack()[G.FAST] == flag
            slow = _generic(fast)
            assert slow.pack()[G.FAST] == 0.0
            specs = {}
            for name, plant in (("fast", fast), ("slow", slow)):
                specs[name] = []
                for k, push in enumerate((2e-4, -3e-4, 1e-4)):
                    x0 = plant.initial_state()
                    x0[0] += push
                    x0[7] += 1e-5 * k
                    specs[name].append(RunSpec(controller=current_pd_for(case), plant=plant,
                                               initial_state=plant.check_initial_state(x0),
                                               delay=1e-4 * (k + 1)))
            for chunk in (specs["fast"][:1], specs["fast"]):
                a = simulate_batch(chunk, grid)
                b = simulate_batch(specs["slow"][:len(chunk)], grid)
                for ra, rb in zip(a, b, strict=True):
                    assert ra.status == rb.status and ra.t_end == rb.t_end
                    assert np.array_equal(ra.states, rb.states, equal_nan=True)
                    assert np.array_equal(ra.command, rb.command)
            if weak:  # each run ends on its skids or the rail, within 0.3 s
                assert all(r.status in ("skid_contact", "rail_contact") for r in a)


def test_a_batch_steps_the_fast_runs_across_runs_bit_for_bit():
    """A batch runs the fast step vectorised across its runs; every run of a batch (one
    chunk, so the vector loop and its remainder both run) equals the same run alone
    (the scalar step) to the bit: a chunk of flexible runs only and one of rigid runs
    only (the unmasked loops), and a mixed chunk (the masked loops): flexible, rigid
    and generic-step runs, some too weak to hold the unit, so that they end inside the
    batch while the others go on."""
    from maglev_control.plants import _girder as G

    grid = TimeGrid(duration_s=0.3, dt_s=1e-5, controller_rate_Hz=1e4)
    hold = CASE.with_(k_I_V_A=80.0)
    weak = CASE.with_(k_I_V_A=80.0, k_p_A_m=100.0)

    def spec(case, k, **kw):
        plant = GirderPlant(case, **kw)
        x0 = plant.initial_state()
        x0[0] += 1e-4 * (1 + k % 3) * (-1) ** k
        x0[7] += 1e-6 * k
        return RunSpec(controller=current_pd_for(case), plant=plant,
                       initial_state=plant.check_initial_state(x0),
                       delay=5e-5 * (k % 4))

    flex_only = [spec(hold, k) for k in range(9)]
    rigid_only = [spec(hold, k, flexible=False) for k in range(6)]
    mixed = [spec(hold, 0), spec(weak, 1), spec(hold, 2, flexible=False),
             RunSpec(controller=current_pd_for(hold), plant=_generic(GirderPlant(hold)),
                     delay=1e-4),
             spec(weak, 4, flexible=False), spec(hold, 5), spec(hold, 6, flexible=False),
             spec(weak, 7), spec(hold, 8), spec(hold, 9, flexible=False), spec(hold, 10)]
    flags = [s.plant.pack()[G.FAST] for s in mixed]
    assert flags.count(G.FAST_FLEX) == 6 and flags.count(G.FAST_RIGID) == 4
    assert flags.count(0.0) == 1
    for specs in (flex_only, rigid_only, mixed):
        batch = simulate_batch(specs, grid, chunk=len(specs))
        for s, rb in zip(specs, batch, strict=True):
            ra = simulate_batch([s], grid)[0]
            assert ra.status == rb.status and ra.t_end == rb.t_end
            assert np.array_equal(ra.states, rb.states, equal_nan=True)
            assert np.array_equal(ra.command, rb.command)
        ended = [r.status for r in batch if r.status != "completed"]
        assert len(ended) == (3 if specs is mixed else 0), ended


def test_the_fast_steps_batch_loop_is_compiled_vectorised():
    """The fast step's batch loops are compiled with noalias data pointers and LLVM
    vectorises them (a ``vector.body``); the same function compiled by numba's own
    pipeline has no noalias on them and stays scalar (too many run-time overlap checks).
    Fresh compiles, not the cached ones, whose IR cannot be inspected. No reference
    counting in them: the views' shared meminfo pointers are noalias too, which is
    sound only while nothing goes through them."""
    import re

    from numba import jit

    from maglev_control.plants import _girder as G

    plant = GirderPlant(CASE)
    S = np.zeros((plant.n_srows, 8))
    Q = np.zeros((plant.n_q, 8))
    Q[0] = 1.0  # live
    Q[1 + G.FAST] = G.FAST_RIGID
    rows = tuple(S[a] for a in range(28))

    def compiled(fn, noalias):
        opts = {**G.LANES, "cache": False}
        if not noalias:
            del opts["pipeline_class"]
        f = jit(**opts)(fn.py_func)
        assert f(1e-5, rows, Q) == 16  # zero gaps: both points of all 8 runs flag
        ir = next(iter(f.inspect_llvm().values()))
        name = fn.py_func.__name__
        line = re.search(r"define [^\n]*" + name + r"[^\n]*", ir).group(0)
        data = re.findall(r"([^,]*) %arg\.X\.\d+\.4\b", line)  # each view's data pointer
        assert len(data) == 28, line[:400]
        return ir, data

    for fn in (G._lanes_flex, G._lanes_rigid_masked):
        ir, data = compiled(fn, True)
        assert all("noalias" in d for d in data), data
        assert "vector.body" in ir, fn
        assert "NRT_" not in ir
    ir, data = compiled(G._lanes_flex, False)
    assert not any("noalias" in d for d in data), data
    assert "vector.body" not in ir


def test_the_fast_step_is_taken_only_where_it_holds():
    from maglev_control.guideway.irregularity import synthesize
    from maglev_control.plants import _girder as G

    assert GirderPlant(CASE).pack()[G.FAST] == G.FAST_FLEX
    prof = synthesize(0.1, 3.0, 0.05, seed=1)
    for plant in (GirderPlant(CASE, speed_m_s=10.0), GirderPlant(CASE, spans=2),
                  GirderPlant(CASE, spans=2, flexible=False),
                  GirderPlant(CASE, profile=prof), GirderPlant(CASES["four-point-bogie"]),
                  GirderPlant(CASES["seed-one-point"]),
                  GirderPlant(CASE.with_(n_modes=3)),
                  GirderPlant(CASE, girder_alone_forces_N=(1e4, 1e4))):
        assert plant.pack()[G.FAST] == 0.0, plant


def test_rk4_is_fourth_order_on_the_unit():
    plant = GirderPlant(CASE)
    x0 = plant.initial_state()
    x0[0] += 3e-4
    ends = {dt: _run(plant, x0, duration=0.02, dt=dt, rate=1e4).states[-1]
            for dt in (5e-5, 2.5e-5, 1.25e-5, 3.125e-6)}
    best = ends[3.125e-6]
    e = [np.max(np.abs(ends[dt] - best)[:6]) for dt in (5e-5, 2.5e-5, 1.25e-5)]
    assert 12.0 < e[0] / e[1] < 20.0 and 12.0 < e[1] / e[2] < 20.0, e


def test_self_excitation_in_the_engine_matches_the_delay_systems_root():
    """At k_I = 65 V/A the nonlinear unit in the engine grows at the rate and frequency
    of the linear loop's rightmost root: the sampled controller (100 kHz, every step)
    holds each command one period, read as a delay of half a period (within 5 %, 1 %)."""
    plant = GirderPlant(CASE)
    r = _run(plant, _dominant_start(plant), duration=8.0, dt=1e-5, rate=1e5)
    assert r.status == "completed"
    growth, freq = envelope_fit(r.time, r.states[:, 6], after_s=1.0)
    A0, A1 = plant.model().delay_split()
    root = rightmost_roots_ss(A0, A1, 0.5e-5, k=1)[0]
    assert growth == pytest.approx(root.real, rel=0.05)
    assert freq == pytest.approx(abs(root.imag) / (2 * np.pi), rel=0.01)
    # and on a rigid guideway the same start decays
    rigid = GirderPlant(CASE, flexible=False)
    rr = _run(rigid, rigid.initial_state() + np.r_[1e-5, np.zeros(rigid.n_state - 1)],
              duration=1.0)
    assert np.max(np.abs(rr.gap[-1000:] - 0.01)) < 1e-3 * 1e-5


def test_the_exact_delay_margin_holds_in_the_nonlinear_engine():
    """k_I = 80 V/A on the girder: margin 0.645 ms. With a constant measurement delay
    of 0.8 of it the engine's run decays, with 1.2 of it grows, at the rates of the
    delay system's rightmost roots (within 10 %)."""
    case = CASE.with_(k_I_V_A=80.0)
    plant = GirderPlant(case)
    tau_m = delay_margins(case, [80.0])[0].flexible.tau_s
    assert tau_m == pytest.approx(0.6453e-3, rel=1e-3)
    A0, A1 = plant.model().delay_split()
    for f in (0.8, 1.2):
        tau = f * tau_m
        r = _run(plant, _dominant_start(plant), duration=6.0, delay=tau)
        growth, _ = envelope_fit(r.time, r.states[:, 6], after_s=1.5)
        root = rightmost_roots_ss(A0, A1, tau + 0.5e-5, k=1)[0]
        assert np.sign(growth) == np.sign(f - 1.0)
        assert growth == pytest.approx(root.real, rel=0.1)


def test_a_run_that_reaches_the_rail_ends_there_at_a_located_time():
    """A constant 60 A pulls both magnets up to the rail: the run ends rail_contact with
    the touching gap at 0, at a time that does not depend on the step (located on
    the step's cubic interpolant)."""
    import maglev_control as mc

    plant = GirderPlant(CASE)
    ends = []
    for dt in (2e-5, 1e-5, 5e-6):
        r = _run(plant, duration=0.2, dt=dt, rate=1e4,
                 controller=mc.get_controller("constant", current_A=60.0))
        assert r.status == "rail_contact"
        assert abs(np.min(r.gap[-1])) < 1e-17  # the touching gap at 0 (to rounding)
        ends.append(r.t_end)
    # measured: 3.2e-8 s at 20 us and 3.7e-12 s at 10 us from the 5 us time (of 17.6 ms)
    assert abs(ends[0] - ends[2]) < 1e-7 and abs(ends[1] - ends[2]) < 1e-10, ends


def test_batch_runs_equal_the_same_runs_alone():
    plant = GirderPlant(CASE)
    specs = []
    for k in range(3):
        x0 = plant.initial_state()
        x0[k] += 1e-4
        specs.append(RunSpec(controller=current_pd_for(CASE), plant=plant, initial_state=x0,
                             delay=1e-4 * k))
    grid = TimeGrid(duration_s=0.05, dt_s=1e-5, controller_rate_Hz=1e4)
    batch = simulate_batch(specs, grid)
    for k, s in enumerate(specs):
        alone = simulate_batch([s], grid)[0]
        assert np.array_equal(batch[k].states, alone.states)


def test_plug_input_errors():
    plant = GirderPlant(CASE)
    with pytest.raises(ConfigurationError, match="equilibrium"):
        plant.initial_state("skids")
    with pytest.raises(ParameterError, match="shape"):
        RunSpec(controller=current_pd_for(CASE), plant=plant, initial_state=np.zeros(3))
    x = plant.initial_state()
    x[0] = 0.02
    with pytest.raises(ParameterError, match="initial gaps"):
        plant.check_initial_state(x)
    with pytest.raises(ParameterError, match="below the equilibrium currents"):
        GirderPlant(CASE, current_limit_A=10.0)
    with pytest.raises(ParameterError, match="must exceed the nominal gap"):
        GirderPlant(CASE, skid_gap_m=0.005)
    # the plug's state is the numpy model's and the two gaps
    assert plant.state_names == (*GirderModel(CASE).state_names, "gap1_m", "gap2_m")
    with pytest.raises(ParameterError, match="loaded"):
        GirderPlant(CASE, speed_m_s=10.0, girder_reference="loaded")
    with pytest.raises(ParameterError, match="velocity='gap'"):
        GirderPlant(CASE.with_(velocity="gap"), speed_m_s=10.0)
    with pytest.raises(ParameterError, match="spans"):
        GirderPlant(CASE, spans=0)
    with pytest.raises(ParameterError, match="speed_m_s"):
        GirderPlant(CASE, speed_m_s=-1.0)


def test_body_acceleration_from_the_dynamics_against_the_recorded_velocity():
    """The car-body share's acceleration from the link forces equals the derivative of
    its recorded velocity (central differences of a 100 kHz record, to O(dt^2))."""
    plant = GirderPlant(CASE)
    x0 = plant.initial_state()
    x0[0] += 2e-4
    r = _run(plant, x0, duration=0.05, dt=1e-5, rate=1e5)
    a = plant.model().body_acceleration(r.states)
    vc = r.states[:, 5]
    fd = (vc[2:] - vc[:-2]) / (2e-5)
    assert np.max(np.abs(a[1:-1] - fd)) < 1e-4 * np.max(np.abs(a))


def test_cli_guideway_run_writes_the_run_and_the_report(tmp_path, capsys):
    from maglev_control.cli import main

    assert main(["guideway", "run", "--duration", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Girder: completed" in out and "Rigid guideway: completed" in out
    import json

    rep = json.loads((tmp_path / "guideway.json").read_text())
    run = rep["run"]
    # self-excited on the girder: the fitted growth is the linear root's (3 s: within 10 %)
    assert run["growth_1_s"] == pytest.approx(run["linear_root"][0], rel=0.1)
    assert run["mean_input_W"] > run["mean_damping_W"]
    html = (tmp_path / "report.html").read_text()
    assert "Stable on the rig, unstable on the girder" in html
    assert html.count("data:image/png;base64,") == 2  # run.png and energy.png embedded
    cols = np.loadtxt(tmp_path / "run.csv", delimiter=",", skiprows=1)
    assert cols.shape[1] == 7 and cols[-1, 0] == pytest.approx(3.0)


def test_cli_guideway_run_other_vehicles_the_observer_and_a_shared_bus(tmp_path, capsys):
    """The observer law on the magnets' accelerometers with both points' frames on one
    CAN bus holds the unit at 80 V/A; the four-point bogie runs with a column per point;
    the one-magnet carrier rides (V1)."""
    import json

    from maglev_control.cli import main

    assert main(["guideway", "run", "--law", "current-observer", "--bus-load", "0.6",
                 "--k-I", "80", "--duration", "0.5", "--out", str(tmp_path)]) == 0
    run = json.loads((tmp_path / "guideway.json").read_text())["run"]
    assert run["status"] == "completed" and run["rigid_status"] == "completed"
    assert run["law"] == "current-observer" and "CAN bus at 0.6" in run["delay"]
    assert "no linear root to compare" in run["text"]
    assert main(["guideway", "run", "--case", "four-point-bogie", "--duration", "0.5",
                 "--out", str(tmp_path)]) == 0
    head = (tmp_path / "run.csv").read_text().splitlines()[0].split(",")
    assert head[1:5] == ["gap1_m", "gap2_m", "gap3_m", "gap4_m"] and len(head) == 11
    assert main(["guideway", "ride", "--case", "seed-one-point", "--ride-k-I", "40",
                 "--spans", "1", "--speed", "20", "--out", str(tmp_path)]) == 0
    ride = json.loads((tmp_path / "guideway.json").read_text())["ride"]
    assert ride["girder"]["status"] == "completed" and ride["rigid"]["status"] == "completed"
    capsys.readouterr()
    assert main(["guideway", "run", "--bus-load", "0.6", "--delay", "1e-3", "--out",
                 str(tmp_path)]) == 2
    assert "give one" in capsys.readouterr().err


# ---- moving over spans ------------------------------------------------------------------


def _fryba(t, n, F, V, g):
    """Modal coordinate n of a simply supported span under a constant force F entering
    at t = 0 with speed V (damped, zero initial state): the closed form of
    q'' + 2 zeta w q' + w^2 q = (2 F / (mu L)) sin(n pi V t / L)."""
    w = g.omegas[n - 1]
    z = g.damping_ratio
    Om = n * np.pi * V / g.span_m
    f0 = 2 * F / (g.mass_per_length_kg_m * g.span_m)
    M = np.array([[w * w - Om * Om, -2 * z * w * Om], [2 * z * w * Om, w * w - Om * Om]])
    A, B = np.linalg.solve(M, [f0, 0.0])
    wd = w * np.sqrt(1 - z * z)
    C = -B
    D = (z * w * C - A * Om) / wd
    return A * np.sin(Om * t) + B * np.cos(Om * t) + np.exp(-z * w * t) * (
        C * np.cos(wd * t) + D * np.sin(wd * t))


def test_a_constant_force_crossing_a_span_is_frybas_closed_form():
    """The girder alone (magnets' force off) under a constant 20 kN force entering the
    span at 50 m/s: both modal coordinates follow the closed-form modal solution while
    the force is on the span (error < 1 %; measured 1e-9 of the peak)."""
    F, V = 2.0e4, 50.0
    sep = CASE.unit.positions_m[1] - CASE.unit.positions_m[0]
    plant = GirderPlant(CASE, speed_m_s=V, start_m=sep, girder_alone_forces_N=(F, 0.0))
    T = CASE.girder.span_m / V
    r = _run(plant, duration=round(T, 4), dt=1e-5, rate=1e4)
    assert r.status == "completed"
    t = r.time
    for n in (1, 2):
        want = _fryba(t, n, F, V, CASE.girder)
        err = np.max(np.abs(r.states[:, 5 + n] - want)) / np.max(np.abs(want))
        assert err < 1e-6, (n, err)
    # the dynamic deflection's peak exceeds the static one of a force at mid-span
    mid = r.states[:, 6]  # mode 2 is zero at mid-span
    static = F * CASE.girder.span_m ** 3 / (48 * CASE.girder.bending_stiffness_Nm2)
    assert 1.0 < np.max(mid) / static < 1.4


def test_a_moving_unit_over_spans_keeps_its_gap_state_equal_to_the_geometry():
    """The unit at 100 m/s over three spans on a rough track (the low spectrum): it
    levitates throughout, and its integrated gaps equal delta0 + z - w(x(t)) - r(x(t))
    from the recorded states, the mode shapes at the points' positions and the
    profile, to the integration's accuracy."""
    from maglev_control.guideway.irregularity import synthesize

    prof = synthesize(2 * np.pi / 60.0, 2 * np.pi / 2.0, 0.02, level="low", scale=0.5, seed=3)
    V = 100.0
    plant = GirderPlant(CASE.with_(k_I_V_A=100.0), speed_m_s=V, spans=3,
                                profile=prof, max_duration_s=1.0)
    r = _run(plant, duration=0.8, dt=1e-5, rate=1e4)
    assert r.status == "completed"
    g = CASE.girder
    J, K = g.n_modes, 3
    pos = plant.start_positions_m()[None, :] + V * r.time[:, None]
    want = np.empty_like(r.gap)
    for j in (0, 1):
        k = np.floor(pos[:, j] / g.span_m).astype(int)
        on = (k >= 0) & (k < K) & (pos[:, j] > 0)
        w = np.zeros(r.time.size)
        for n in range(1, J + 1):
            ph = np.sin(n * np.pi * (pos[:, j] - k * g.span_m) / g.span_m)
            col = 6 + np.clip(k, 0, K - 1) * J + (n - 1)
            w += np.where(on, ph * r.states[np.arange(r.time.size), col], 0.0)
        want[:, j] = CASE.unit.nominal_gap_m + r.states[:, j] - w - plant.track(pos[:, j])[0]
    assert np.max(np.abs(r.gap - want)) < 1e-8
    assert np.all(np.abs(r.gap - 0.01) < 8e-3)  # the gap follows the rough track
    # the track fades in over the first 10 m from the front point's start, then is the
    # profile itself
    x = np.linspace(-20.0, 60.0, 801)
    tr, dtr = plant.track(x)
    x_front = plant.start_positions_m()[1]
    assert np.all(tr[x <= x_front] == 0.0)
    assert np.array_equal(tr[x >= x_front + 10.0], prof.at(x[x >= x_front + 10.0]))
    h = 1e-5
    fd = (plant.track(x + h)[0] - plant.track(x - h)[0]) / (2 * h)
    assert np.max(np.abs(dtr - fd)) < 1e-5 * np.max(np.abs(dtr))
    assert r.gap[0].tolist() == [0.01, 0.01]  # starts at its equilibrium on a smooth track
    # each span was loaded in turn: deflected downwards (+) under the unit
    for k in range(K):
        on = (pos[:, 0] > k * g.span_m) & (pos[:, 1] < (k + 1) * g.span_m)
        assert np.mean(r.states[on, 6 + k * J]) > 1e-3


def test_cli_guideway_fryba_and_ride(tmp_path, capsys):
    """The dynamic amplification under a moving force from the engine equals the closed
    form (1 %); a ride over a rough span reports comfort for both guideways."""
    import json

    from maglev_control.cli import main

    assert main(["guideway", "fryba", "--out", str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "guideway.json").read_text())["fryba"]
    assert np.allclose(rep["daf_engine"], rep["daf_closed_form"], rtol=1e-2)
    assert max(rep["daf_engine"]) > 1.05  # amplification grows with speed here
    assert main(["guideway", "ride", "--spans", "1", "--speed", "80", "--out",
                 str(tmp_path)]) == 0
    ride = json.loads((tmp_path / "guideway.json").read_text())["ride"]
    for name in ("girder", "rigid"):
        assert ride[name]["status"] == "completed"
        assert ride[name]["sperling_wz"] > 0.0 and ride[name]["iso2631_aw_m_s2"] > 0.0
    assert (tmp_path / "ride.png").stat().st_size > 10_000
    assert "## Ride at 80 m/s over 1 span(s)" in (tmp_path / "report.md").read_text()


def test_a_slow_crossing_deflects_the_girder_as_the_static_load_does():
    """At 2 m/s (alpha = 0.007) the unit, levitating, deflects the girder under each
    magnet as its static weight does (5.048 mm with two modes) when it passes the
    published positions: the moving load's sign and size, with the magnets on."""
    case = CASE.with_(k_I_V_A=100.0)
    V = 2.0
    x1, x2 = case.unit.positions_m
    plant = GirderPlant(case, speed_m_s=V)  # from 1 m before the span
    T = (x2 + 1.0) / V  # the front point reaches x2 (the rear x1) at T
    r = _run(plant, duration=T, dt=2e-5, rate=5e3)
    assert r.status == "completed"
    phi = case.girder.shapes([x1, x2])
    w = r.states[-1, 6:8] @ phi.T
    static = GirderModel(case).equilibrium().deflection_m
    assert w == pytest.approx(static, rel=0.02)


def test_rk4_keeps_its_order_across_span_joints():
    """A run whose points pass two supports: splitting the step there keeps the end
    state's error falling ~16x per halving of dt (before the split, the gap's error
    at a joint only halved: first order)."""
    V = 60.0
    plant = GirderPlant(CASE.with_(k_I_V_A=100.0), speed_m_s=V, spans=2,
                                start_m=23.0)
    ends = {dt: _run(plant, duration=0.2, dt=dt, rate=2.5e3).states[-1]
            for dt in (2e-4, 1e-4, 5e-5, 1.25e-5)}
    best = ends[1.25e-5]
    e = [np.max(np.abs(ends[dt] - best)[0:6]) for dt in (2e-4, 1e-4, 5e-5)]  # measured 16.3
    assert 10.0 < e[0] / e[1] < 22.0 and 10.0 < e[1] / e[2] < 22.0, e


def test_a_single_girder_run_equals_itself_in_a_chunk_bit_for_bit():
    """The girder plug gives no ``steps_one``: a single run's quiet steps go through the
    engine's generated loop of its ``step_one``; in a chunk of two, step by step through
    its lanes. The same bits either way."""
    plant = GirderPlant(CASE)
    x0 = plant.initial_state()
    x0[0] += 2e-4  # 0.2 mm on the rear magnet
    x0 = plant.check_initial_state(x0)
    spec = RunSpec(controller=current_pd_for(CASE), plant=plant, initial_state=x0,
                   delay=1e-3)
    grid = TimeGrid(duration_s=0.05, dt_s=1e-5, controller_rate_Hz=1e4)
    alone = simulate_batch([spec], grid)[0]
    pair = simulate_batch([spec, spec], grid, chunk=2)[0]
    assert alone.status == pair.status == "completed"
    assert np.array_equal(alone.states, pair.states)
    assert not np.array_equal(alone.states[-1], alone.states[0])  # it moved
