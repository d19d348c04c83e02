"""Controllers and the ARC design: Riccati (Eq. 21), closed-loop behaviour, checks."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

import maglev_control as mc
from maglev_control import ParameterError, PlantModel, RiccatiError, StateDelayTerm, metrics
from maglev_control.analysis import lyapunov_krasovskii
from maglev_control.design import design_arc, reference_model_gains, solve_delay_riccati

ALL = list(mc.controller_names())  # from the registry: a new built-in is tested here too


def test_riccati_on_every_paper_a2():
    for a in range(1, 11):
        for b in range(1, 21):
            d = design_arc(A2=np.diag([0.03 * a, 0.001 * b]))
            assert d.residual <= 1e-9
            assert np.linalg.eigvalsh(d.P).min() > 0.0
            R = d.A2 @ np.linalg.solve(d.J, d.A2.T)
            A = d.A1 - np.outer(d.B, d.K2)
            lhs = A.T @ d.P + d.P @ A + d.P @ R @ d.P + d.Q + d.J
            assert np.abs(lhs).max() <= 1e-9 * np.abs(d.P).max()
            assert np.all(np.linalg.eigvals(A + R @ d.P).real < 0)  # stabilising


def test_riccati_in_si_units_fails_for_the_paper_a2():
    """In SI units A1 - B K2 has poles -0.04 +- 0.59j: too little margin for A2."""
    d = design_arc(units="si")  # A2 = 0 is only a Lyapunov equation: solvable
    np.testing.assert_allclose(np.sort_complex(d.closed_loop_poles),
                               np.sort_complex(np.roots([1.0, 0.0812, 0.354])), rtol=1e-12)
    with pytest.raises(RiccatiError, match="imaginary axis"):
        design_arc(units="si", A2=np.diag([0.3, 0.02]))
    with pytest.raises(ArithmeticError):  # a builtin subclass
        design_arc(units="si", A2=np.diag([0.15, 0.001]))


def test_riccati_closed_forms():
    # decoupled: 2 a p + r p^2 + c = 0, stabilising root p = (-a - sqrt(a^2 - r c)) / r
    a = np.array([-2.0, -3.0])
    a2 = np.array([0.5, 1.0])
    P, res = solve_delay_riccati(np.diag(a), np.diag(a2), np.eye(2), np.eye(2))
    r, c = a2**2, 2.0
    expected = (-a - np.sqrt(a**2 - r * c)) / r
    np.testing.assert_allclose(np.diag(P), expected, rtol=1e-12)
    assert abs(P[0, 1]) < 1e-14 and res <= 1e-12
    # A2 = 0: the Lyapunov equation A^T P + P A = -(Q + J)
    A = np.array([[0.0, 1.0], [-354.0, -81.2]])
    Q = np.diag([2.0, 0.5])
    P0, _ = solve_delay_riccati(A, np.zeros((2, 2)), Q, np.eye(2))
    np.testing.assert_allclose(P0, sla.solve_continuous_lyapunov(A.T, -(Q + np.eye(2))),
                               rtol=1e-10)
    with pytest.raises(RiccatiError, match="Hurwitz"):
        solve_delay_riccati(np.array([[0.0, 1.0], [1.0, 0.0]]), np.zeros((2, 2)), np.eye(2),
                            np.eye(2))
    with pytest.raises(ParameterError, match="positive definite"):
        solve_delay_riccati(A, np.zeros((2, 2)), -np.eye(2), np.eye(2))


def test_riccati_solutions_are_kept_and_handed_out_as_copies(monkeypatch):
    from maglev_control import design

    solves = []

    def counted(*args):
        solves.append(1)
        return solve(*args)

    solve = design._solve
    monkeypatch.setattr(design, "_SOLVED", {})
    monkeypatch.setattr(design, "_solve", counted)
    A = np.array([[0.0, 1.0], [-354.0, -81.2]])
    A2 = np.array([[0.09, 0.0], [0.0, 0.007]])
    fresh = design._solve(A, A2, np.eye(2), np.eye(2))
    P1, r1 = solve_delay_riccati(A, A2, np.eye(2), np.eye(2))
    P1[0, 0] = -1.0  # the caller's copy: the kept solution is not touched
    P2, r2 = solve_delay_riccati(A.tolist(), A2, np.eye(2), np.eye(2))
    np.testing.assert_array_equal(P2, fresh[0])
    assert r2 == r1 == fresh[1]
    # another A2 is another solution, not the kept one
    P3, _ = solve_delay_riccati(A, 2 * A2, np.eye(2), np.eye(2))
    assert not np.array_equal(P3, P2)
    np.testing.assert_array_equal(P3, solve(A, 2 * A2, np.eye(2), np.eye(2))[0])
    assert len(solves) == 3  # fresh, the first call, the other A2: the second call is kept
    # a failure is not kept: asked again, it is solved (and fails) again
    for _ in range(2):
        with pytest.raises(RiccatiError, match="Hurwitz"):
            solve_delay_riccati(-A, A2, np.eye(2), np.eye(2))
    assert len(solves) == 5 and len(design._SOLVED) == 2


def test_reference_model_gains_recover_k1_k3():
    A1 = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([0.0, 10.0])
    K2 = np.array([35.4, 8.12])
    K1, K3 = np.array([1.5, -0.2]), np.array([0.065, 0.0971])
    phi = A1 + np.outer(B, K1 - K2)
    varphi = np.outer(B, K3)
    k1, k3 = reference_model_gains(A1, B, K2, phi, varphi)
    np.testing.assert_allclose(k1, K1, rtol=1e-12)
    np.testing.assert_allclose(k3, K3, rtol=1e-12)
    d = design_arc(phi_m=phi, varphi_m=varphi)
    np.testing.assert_allclose(d.K1, K1, rtol=1e-12)


def test_arc_linear_part_poles_in_mm_units():
    d = mc.get_controller("arc").design()
    np.testing.assert_allclose(np.sort(d.closed_loop_poles.real), [-76.58, -4.62], atol=5e-3)
    assert np.all(d.closed_loop_poles.imag == 0)


def test_default_arc_settles_without_overshoot():
    r = mc.simulate("arc", duration_s=5.0)
    s = r.summary()
    assert r.status == "completed"
    assert s["overshoot_percent"] == 0.0
    assert s["steady_state_error_m"] < 1e-5  # 0.01 mm
    assert 0.5 < s["settling_time_s"] < 2.0


def test_arc_paper_needs_its_adaptive_gain_to_lift():
    """Eq. 24 leaves 680 N of the weight to eta_hat sgn(s): from eta_hat(0) = 0 the
    magnet stays on its skids until eta_hat has grown."""
    r = mc.simulate("arc-paper", duration_s=5.0, record_every=10)
    assert r.status == "completed"
    assert np.all(r.gap == 0.016)
    eta = r.signals["eta_hat_N"]
    assert np.all(np.diff(eta) >= 0.0) and eta[-1] > 0.0
    # the force demand at rest is K2 X + eta: it lifts once that exceeds m g
    assert r.signals["force_cmd_N"][-1] < 981.0


def test_smc_with_sgn_chatters_and_arc_does_not():
    smc = metrics.chattering(mc.simulate("smc", duration_s=2.0))
    arc = metrics.chattering(mc.simulate("arc", duration_s=2.0))
    smc_sat = metrics.chattering(mc.simulate("smc", controller_params={"switching": "sat"},
                                             duration_s=2.0))
    assert smc["chattering"] and smc["hf_rms_A"] > 10 * metrics.CHATTER_THRESHOLD_A
    assert not arc["chattering"] and arc["hf_rms_A"] < 0.1 * metrics.CHATTER_THRESHOLD_A
    assert not smc_sat["chattering"]


def test_chattering_measure_on_known_signals():
    from conftest import make_result

    t = np.arange(0, 1.0, 1e-4)
    sq = 10 + 0.5 * np.sign(np.sin(2 * np.pi * 1000 * t + 0.1))  # 1 kHz, amplitude 0.5 A
    c = metrics.chattering(make_result(t, np.full_like(t, 0.0085), 0.0085, current=sq))
    assert c["chattering"] and c["hf_rms_A"] == pytest.approx(0.5, rel=0.02)
    slow = 10 + 0.5 * np.sin(2 * np.pi * 5 * t)  # 5 Hz: below the cut-off
    c2 = metrics.chattering(make_result(t, np.full_like(t, 0.0085), 0.0085, current=slow))
    assert not c2["chattering"] and c2["hf_rms_A"] < 1e-3


def test_smc_settles_like_the_paper_reports():
    r = mc.simulate("smc", controller_params={"switching": "sat"}, duration_s=3.0)
    assert r.status == "completed"
    # on s = c1 e + c2 e' = 0 the error decays at c1/c2 = 4 1/s: 2 % after ln(50)/4 s
    assert r.summary()["settling_time_s"] == pytest.approx(np.log(50) / 4, rel=0.15)


def test_lyapunov_krasovskii_decreases_along_arc_in_design_conditions():
    """A2 term in the plant and in the design, no disturbance, the paper's
    (leak-free) adaptive law, started 0.5 mm off target."""
    tau = 2e-3
    plant = PlantModel(state_delay=StateDelayTerm(((0.3, 0.0), (0.0, 0.02)), tau_s=tau))
    ctrl = mc.get_controller("arc", leakage_per_s=0.0)
    r = mc.simulate(ctrl, plant, start=0.009, duration_s=2.0)
    L = lyapunov_krasovskii(r, ctrl.design(plant), tau, ctrl.params["xi"])
    V = L["V"]
    assert r.status == "completed"
    assert np.all(np.diff(V) <= 1e-9 * V[0])  # stated tolerance: 1e-9 of V(0)
    assert V[-1] < 1e-6 * V[0]


@pytest.mark.parametrize("name", ALL)
def test_compiled_and_reference_agree_for_every_controller(name):
    kw = dict(duration_s=0.05, delay=5e-4, start="target")
    a = mc.simulate(name, engine="compiled", **kw)
    b = mc.simulate(name, engine="python", **kw)
    np.testing.assert_allclose(a.gap, b.gap, rtol=1e-12)
    np.testing.assert_allclose(a.command, b.command, rtol=1e-12, atol=1e-12)
    for k in a.signals:
        np.testing.assert_allclose(a.signals[k], b.signals[k], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ALL)
def test_python_update_matches_the_engine_first_tick(name):
    r = mc.simulate(name, duration_s=0.01, start="target")
    c = mc.get_controller(name)
    st = c.init(PlantModel(), 1e-4)
    cmd, st2, sig = c.update(st, 0.0, (r.measured["gap"][0], r.measured["velocity"][0],
                                       r.measured["current"][0]), 0.0085)
    assert cmd == pytest.approx(r.command[0], rel=1e-12, abs=1e-12)
    assert set(sig) == set(c.signal_names)


def test_every_controller_levitates_from_the_skids_or_is_documented_not_to():
    outcomes = {}
    for name in ["pd", "pid", "smc", "lqr", "arc"]:
        r = mc.simulate(name, duration_s=3.0, record_every=10)
        outcomes[name] = (r.status, abs(r.gap[-1] - 0.0085))
    for name, (status, err) in outcomes.items():
        assert status == "completed", name
        assert err < 5e-4, (name, err)  # PID's slow integral pole still leaves ~0.3 mm
    # the interpretation with error in mm driving current directly saturates to the rail
    r = mc.simulate("pid", controller_params={"structure": "current-mm"}, duration_s=5.0)
    assert r.status == "rail_contact"


@pytest.mark.parametrize("name,params,field", [
    ("pd", {"kp_N_per_m": 0.0}, "kp_N_per_m"),
    ("pd", {"kd_N_s_per_m": -1.0}, "kd_N_s_per_m"),
    ("pid", {"kp": -1.0}, "kp"),
    ("pid", {"ki": -1.0}, "ki"),
    ("pid", {"structure": "torque"}, "structure"),
    ("pid", {"derivative_filter_s": 0.0}, "derivative_filter_s"),
    ("smc", {"c1": 0.0}, "c1"),
    ("smc", {"k_smc": -15.0}, "k_smc"),
    ("smc", {"boundary_layer": 0.0}, "boundary_layer"),
    ("smc", {"surface": "spiral"}, "surface"),
    ("lqr", {"r_per_A2": 0.0}, "r_per_A2"),
    ("arc", {"boundary_layer": 0.0}, "boundary_layer"),
    ("arc", {"boundary_layer": -1.0}, "boundary_layer"),
    ("arc", {"xi": -66.72}, "xi"),
    ("arc", {"K2": (-35.4, 8.12)}, "K2"),
    ("arc", {"leakage_per_s": -0.1}, "leakage_per_s"),
    ("arc", {"switching": "relay"}, "switching"),
    ("arc-paper", {"units": "inch"}, "units"),
    ("arc-paper", {"eta0_N": -1.0}, "eta0_N"),
])
def test_bad_controller_parameters(name, params, field):
    with pytest.raises(ParameterError, match=field):
        mc.get_controller(name, **params)


def test_arc_in_si_units_reports_the_riccati_failure():
    plant = PlantModel(state_delay=StateDelayTerm.paper_draw(1, tau_s=1e-3))
    with pytest.raises(RiccatiError):
        mc.simulate("arc", plant, controller_params={"units": "si"}, duration_s=0.01)


def test_row_indices_take_the_layout_from_the_table_and_refuse_what_it_lacks():
    from maglev_control.controllers._base import row_indices

    rows = (("a", "", ""), ("b", "", ""), ("c", "", ""))
    assert row_indices(rows, "c", "a", "b") == (2, 0, 1)
    assert row_indices(rows, "b", partial=True) == (1,)
    for bad, match in ((("a", "b"), "not asked for"), (("a", "b", "d"), "no such rows"),
                       (("a", "a", "b"), "twice")):
        with pytest.raises(ValueError, match=match):
            row_indices(rows, *bad)
    with pytest.raises(ValueError, match="repeat"):
        row_indices(rows + (("a", "", ""),), "a", "b", "c", partial=True)


def test_the_laws_constants_name_the_rows_of_their_tables():
    from maglev_control.controllers import _arc, arc_yt, current_observer, pid, smc

    for mod, const, row in ((_arc, "_KF", "force_constant"), (_arc, "_ABS", "absolute_state"),
                            (arc_yt, "_T", "period_s"), (pid, "_AW", "anti_windup"),
                            (smc, "_PIDSURF", "pid_surface"),
                            (current_observer, "CH0", "change0_t_s")):
        names = [r[0] for r in mod.PACKED_ROWS]
        assert getattr(mod, const) == names.index(row), (mod.__name__, const)


def _is_quantity(v) -> bool:
    """A number, a vector of numbers or a default left to the design (None), not an
    option (a string or a bool)."""
    if isinstance(v, (bool, str)):
        return False
    return v is None or isinstance(v, (int, float, tuple, list))


@pytest.mark.parametrize("name", mc.controller_names())
def test_every_quantity_parameter_has_a_unit(name):
    """``maglev controllers`` prints a unit beside every quantity: each built-in law
    gives one for each of its numeric parameters (options have none)."""
    cls = mc.controllers.controller_class(name)
    units = cls().parameter_units()
    quantities = {k for k, v in cls.params_spec.items() if _is_quantity(v)}
    assert quantities <= set(units), sorted(quantities - set(units))
    assert set(units) <= set(cls.params_spec)
    assert all(isinstance(u, str) and u for u in units.values())


def test_units_follow_the_options_that_set_them():
    """The paper's symbols keep their names; their units follow ``structure``/``units``."""
    assert mc.get_controller("pid").parameter_units()["kp"] == "N/m"
    assert mc.get_controller("pid", structure="current-mm").parameter_units() == {
        "kp": "A/mm", "ki": "A/(mm s)", "kd": "A s/mm", "derivative_filter_s": "s"}
    assert mc.get_controller("smc", units="mm").parameter_units()["k_smc"] == "mm/s^2"
    assert mc.get_controller("smc", surface="pid").parameter_units()["c2"] == "1/s^2"
    assert mc.get_controller("arc", units="si").parameter_units()["K2"] == "N/m, N s/m"
    assert mc.get_controller("arc").parameter_units()["K2"] == "N/mm, N s/mm"


def test_the_controller_listing_prints_units(capsys):
    from maglev_control.cli import main

    assert main(["controllers"]) == 0
    out = capsys.readouterr().out
    assert "kp=1800.0 [N/m]" in out and "k_smc=15.0 [m/s^2]" in out
    assert "K2=(35.4, 8.12) [N/mm, N s/mm]" in out and "structure=force-si," in out
