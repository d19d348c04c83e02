"""Linear delay margins against closed forms, roots, and the nonlinear critical delay."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import root

import maglev_control as mc
from maglev_control import ConfigurationError, ParameterError, PlantModel
from maglev_control.analysis import (
    LoopModel,
    delay_margin,
    loop_model,
    nonlinear_critical_delay,
    quasi_polynomial_root,
    rightmost_roots,
    stability_chart,
)


@pytest.mark.parametrize("k", [0.5, 2.0, 40.0])
def test_integrator_with_delay(k):
    """k e^(-s tau)/s: crossing at w = k, margin pi / (2 k)."""
    dm = delay_margin(LoopModel(P=np.array([1.0, 0.0]), Q=np.array([k])))
    assert dm.tau_s == pytest.approx(math.pi / (2 * k), rel=1e-12)
    assert dm.omega_rad_s == pytest.approx(k, rel=1e-12)


@pytest.mark.parametrize("K,T", [(2.0, 1.0), (10.0, 0.05), (1.5, 3.0)])
def test_first_order_plus_delay(K, T):
    """K e^(-s tau)/(T s + 1): w = sqrt(K^2 - 1)/T, tau = (pi - atan(w T))/w."""
    dm = delay_margin(LoopModel(P=np.array([T, 1.0]), Q=np.array([K])))
    w = math.sqrt(K**2 - 1) / T
    assert dm.omega_rad_s == pytest.approx(w, rel=1e-10)
    assert dm.tau_s == pytest.approx((math.pi - math.atan(w * T)) / w, rel=1e-10)
    # K < 1: stable for every delay
    assert delay_margin(LoopModel(P=np.array([T, 1.0]), Q=np.array([0.5]))).tau_s == math.inf


def test_pd_loop_model_by_hand():
    """PD through Eq. 12: m s^2 - k_s + (k_s + kp + kd s) e^(-s tau), k_s = 2 m g / x0."""
    kp, kd = 9.0e4, 5.4e3
    loop = loop_model(mc.get_controller("pd", kp_N_per_m=kp, kd_N_s_per_m=kd))
    ep = mc.ElectromagnetParams()
    m, g, x0 = ep.mass_kg, ep.gravity_m_per_s2, ep.target_gap_m
    ks = 2 * m * g / x0
    scale = loop.P[0] / m
    np.testing.assert_allclose(loop.P / scale, [m, 0.0, -ks], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(loop.Q / scale, [kd, ks + kp], rtol=1e-12)


def test_pd_margin_against_an_independent_root_solve():
    loop = loop_model(mc.get_controller("pd"))
    dm = delay_margin(loop)
    assert 0.005 < dm.tau_s < 0.05

    def F(z, tau):
        s = complex(z[0], z[1])
        with np.errstate(all="ignore"):  # the solver may probe far out in the plane
            d = loop.delta(s, tau)
        return [d.real, d.imag]

    # scipy's hybrid solver, started off the axis near the predicted crossing
    sol = root(F, [0.3, 1.05 * dm.omega_rad_s], args=(dm.tau_s,), tol=1e-14)
    assert sol.success
    assert abs(sol.x[0]) < 1e-8
    assert sol.x[1] == pytest.approx(dm.omega_rad_s, rel=1e-9)
    # just below the margin the root is stable, just above it is not
    below = root(F, sol.x, args=(0.98 * dm.tau_s,), tol=1e-14).x[0]
    above = root(F, sol.x, args=(1.02 * dm.tau_s,), tol=1e-14).x[0]
    assert below < 0 < above
    s = quasi_polynomial_root(loop, dm.tau_s, complex(0.3, 1.05 * dm.omega_rad_s))
    assert abs(s.real) < 1e-8 and s.imag == pytest.approx(dm.omega_rad_s, rel=1e-9)


def test_rightmost_roots_start_at_the_poles_and_cross_at_the_margin():
    loop = loop_model(mc.get_controller("smc"))
    dm = delay_margin(loop)
    taus = np.linspace(0.0, 1.5 * dm.tau_s, 31)
    r = rightmost_roots(loop, taus, n=2)
    np.testing.assert_allclose(np.sort(r[0].real), np.sort(loop.roots_without_delay().real),
                               rtol=1e-9)
    lead = r.real.max(axis=1)
    assert np.all(lead[taus < 0.99 * dm.tau_s] < 0) and np.all(lead[taus > 1.01 * dm.tau_s] > 0)


def test_stability_chart_matches_the_margin():
    loop = loop_model(mc.get_controller("arc"))
    dm = delay_margin(loop)
    taus = np.array([0.5, 0.99, 1.01]) * dm.tau_s
    chart = stability_chart(loop, np.array([1.0]), taus)
    assert chart[0].tolist() == [True, True, False]


@pytest.mark.parametrize("name", ["pd", "lqr"])
def test_nonlinear_critical_delay_brackets_the_linear_margin(name):
    c = mc.get_controller(name)
    dm = delay_margin(loop_model(c))
    ref = dm.tau_s - 0.5e-4  # the sampled controller adds half a period
    cd = nonlinear_critical_delay(c, tau_hi_s=1.2 * dm.tau_s, tol_s=2e-5)
    assert cd.lower_s < cd.tau_s and cd.tau_s - cd.lower_s <= 2e-5
    # stated tolerance: within 1 % of the linear margin (the oscillation test calls an
    # oscillation sustained when it decays by less than 10 % a second)
    assert abs(cd.tau_s - ref) <= 0.01 * dm.tau_s
    assert cd.mode == "oscillating"
    assert cd.frequency_Hz == pytest.approx(dm.frequency_Hz, rel=0.2)


def test_linearisation_errors():
    with pytest.raises(ConfigurationError, match="no linearisation"):
        loop_model(mc.get_controller("arc-paper"))
    with pytest.raises(ParameterError, match="plant inputs"):
        loop_model(mc.get_controller("pd"), PlantModel(input="voltage"))
    dm = delay_margin(loop_model(mc.get_controller("constant")))
    assert not dm.stable_without_delay and dm.tau_s == 0.0


def test_state_delay_term_closed_form_and_paper_case():
    from maglev_control.analysis import state_delay_loop

    # decoupled (s - l1 - a1 z)(s - l2 - a2 z): the first factor crosses at
    # w = sqrt(a1^2 - l1^2), tau = arccos(l1 / |a1|) / w (a1 < l1 < 0)
    l1, l2, a1, a2 = -2.0, -3.0, -5.0, -0.5
    P = np.polymul([1, -l1], [1, -l2])
    Q = -np.polyadd(a1 * np.array([1, -l2]), a2 * np.array([1, -l1]))
    dm = delay_margin(LoopModel(P=P, Q=Q, R=a1 * a2))
    w = math.sqrt(a1**2 - l1**2)
    assert dm.omega_rad_s == pytest.approx(w, rel=1e-9)
    assert dm.tau_s == pytest.approx(math.acos(l1 / abs(a1)) / w, rel=1e-9)
    # the paper's largest A2 cannot destabilise the ARC's loop at any delay
    loop = state_delay_loop(mc.get_controller("arc"), A2=np.diag([0.3, 0.02]))
    assert delay_margin(loop).tau_s == math.inf
    # a large (negative) A2 does, and the root found there sits on the imaginary axis
    big = state_delay_loop(mc.get_controller("arc"), A2=np.diag([-100.0, -100.0]))
    dmb = delay_margin(big)
    assert 0 < dmb.tau_s < 1
    s = quasi_polynomial_root(big, dmb.tau_s, complex(0.1, 1.01 * dmb.omega_rad_s))
    assert abs(s.real) < 1e-7 and s.imag == pytest.approx(dmb.omega_rad_s, rel=1e-8)
    with pytest.raises(ParameterError, match="static law"):
        state_delay_loop(mc.get_controller("pid"), A2=np.eye(2))


def test_the_quadratic_roots_on_the_grid_are_numpys_and_so_are_the_crossings():
    """The margin's grid takes both roots' moduli of ``R z^2 + Q z + P`` at every
    frequency at once: they agree with ``numpy.roots`` to rounding on the delayed-state
    loops of PD and ARC, and on the loops whose roots cross ``|z| = 1`` (a destabilising
    A2) the signs of ``|z| - 1`` (the brackets the bisection refines) are numpy's at
    every grid point (the closed-form test above checks the margins themselves). Also a
    double root at 0 and a vanishing root."""
    from maglev_control.analysis import state_delay_loop
    from maglev_control.analysis.linear import _quadratic_moduli

    ws = np.logspace(-4, 6, 20001)
    for c in ("pd", "arc"):
        for a2, crosses in ((np.diag([0.3, 0.02]), False), (np.diag([-30.0, -5.0]), True),
                            (np.diag([-100.0, -100.0]), True)):
            loop = state_delay_loop(mc.get_controller(c), A2=a2)
            w = ws if crosses else ws[::50]
            b, cc = np.polyval(loop.Q, 1j * w), np.polyval(loop.P, 1j * w)
            got = _quadratic_moduli(loop.R, b, cc)
            want = np.array([np.sort(np.abs(np.roots([loop.R, bk, ck])))
                             for bk, ck in zip(b, cc, strict=True)]).T
            # 1e-15 relative where the roots are apart; near a double root (a large A2
            # at 1e5-1e6 rad/s, |z| ~ 1e4) both ways lose digits: 3.5e-11 there
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=0)
            assert np.array_equal(np.sign(got - 1.0), np.sign(want - 1.0))
            assert (delay_margin(loop).tau_s < 1.0) == crosses
    got = _quadratic_moduli(2.0, np.array([0j, 3.0 + 0j]), np.array([0j, 0j]))
    np.testing.assert_array_equal(got, [[0.0, 0.0], [0.0, 1.5]])


def test_a_limit_cycle_after_a_larger_transient_is_unstable():
    """PD with 35.4 N/mm, 8.12 N s/mm (issue 18): at 20.5 ms the loop grows into a
    3 mm limit cycle with the current hitting 0 A; its amplitude shrinks a little from
    one window to the next, but it is far larger than the 0.1 mm start: unstable. The
    critical delay then brackets the sampled linear margin, and the bracket is sound."""
    from maglev_control.analysis import classify
    from maglev_control.analysis.critical import _run

    c = mc.get_controller("pd", kp_N_per_m=35400, kd_N_s_per_m=8120)
    dm = delay_margin(loop_model(c))
    assert dm.tau_s == pytest.approx(19.512e-3, abs=1e-5)
    plant = PlantModel()
    r = _run(c, plant, 20.5e-3, 1e-4, 3.0, dict(record_every=10))
    o = classify(r, current_limit_A=plant.current_limit_A)
    assert r.ok and o.kind == "oscillating" and o.amplitude_m > 1e-3 and o.current_zero
    cd = nonlinear_critical_delay(c, tau_hi_s=1.2 * dm.tau_s)
    assert cd.monotone, cd.violations
    assert cd.mode == "oscillating"
    assert abs(cd.tau_s - (dm.tau_s - 0.5e-4)) <= 0.01 * dm.tau_s


def test_the_margin_comparison_says_what_the_linear_model_leaves_out():
    from maglev_control.analysis import compare_with_linear
    from maglev_control.analysis.critical import CriticalDelay, Outcome

    o = Outcome(10e-3, "oscillating", "completed", 1e-5, 5.0, False, False)
    cd = CriticalDelay(10e-3, 9.9e-3, "oscillating", 1e-5, 5.0, (o,))
    notes = loop_model(mc.get_controller("arc")).notes
    _, why = compare_with_linear(cd, 10.05e-3, 5.0, 1e-4, tuple(notes))
    assert why.startswith("agrees") and "not like for like" in why and "eta_hat" in why
    _, plain = compare_with_linear(cd, 10.05e-3, 5.0, 1e-4)
    assert "not like for like" not in plain
