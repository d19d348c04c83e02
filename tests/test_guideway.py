"""Vehicles on a flexible girder (issue 13): closed forms, independent computations,
the published rigid/flexible eigenvalues of the two-point unit, the other vehicle levels
(V1 one magnet, V3 four-point bogie), exact delay margins."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import maglev_control as mc
from maglev_control import ParameterError
from maglev_control.analysis import (
    delay_margin,
    delay_margin_ss,
    loop_model,
    rightmost_roots_ss,
    spectral_abscissa,
)
from maglev_control.guideway import (
    FOUR_POINT_BOGIE,
    LI2015_TWO_POINT,
    SEED_ONE_POINT,
    FourPointBogie,
    Girder,
    GirderModel,
    GuidewayCase,
    SingleMagnetCarrier,
    TwoPointUnit,
    static_deflection_exact,
)
from maglev_control.guideway.study import critical_gain, delay_margins, rigid_and_flexible

CASE = LI2015_TWO_POINT


# ---- equilibrium and closed forms -----------------------------------------------------


def test_loaded_equilibrium_of_the_published_set():
    m = GirderModel(CASE)
    eq = m.equilibrium()
    # F* = (m_j + M/2) g; i0 = delta0 sqrt(F*/C_e), C_e = mu0 N^2 A / 4
    assert eq.load_N == pytest.approx([16517.5875] * 2, abs=1e-9)
    assert eq.current_A == pytest.approx([25.04296] * 2, abs=5e-6)
    assert m.case.girder.frequencies_Hz[0] == pytest.approx(5.589, abs=5e-4)
    # two modes: 5.048289 mm under each magnet; mode 2 unloaded by the symmetric pair
    assert eq.deflection_m * 1e3 == pytest.approx([5.048289] * 2, abs=5e-7)
    assert abs(eq.modal_m[1]) < 1e-15
    # the zero-increment state is an exact fixed point (no step disturbance)
    assert np.all(m.rhs(m.equilibrium_state()) == 0.0)
    assert np.all(m.rigid().rhs(m.rigid().equilibrium_state()) == 0.0)


def test_exact_static_beam_against_the_modal_series():
    g, u = CASE.girder, CASE.unit
    loads = u.static_loads_N
    exact = static_deflection_exact(g.span_m, g.bending_stiffness_Nm2, loads, u.positions_m,
                                    u.positions_m)
    assert exact * 1e3 == pytest.approx([5.074203] * 2, abs=5e-7)
    # the modal series converges to the closed form (odd modes only, ~1/n^4)
    many = GirderModel(CASE.with_(n_modes=31)).equilibrium().deflection_m
    assert many == pytest.approx(exact, rel=3e-6)  # measured -2.4e-6 at 31 modes
    # truncation to two modes costs 25.914 um under each magnet
    two = GirderModel(CASE).equilibrium().deflection_m
    assert (two - exact) * 1e6 == pytest.approx([-25.914] * 2, abs=1e-3)
    # a single central load: the textbook P L^3 / (48 EI)
    mid = static_deflection_exact(24.0, 1.68e9, [1e4], [12.0], [12.0])
    assert mid[0] == pytest.approx(1e4 * 24.0 ** 3 / (48 * 1.68e9), rel=1e-14)


def test_one_mode_free_decay_is_the_analytic_damped_oscillation():
    """The girder's modal equation alone (the one the model's girder rows use):
    q(t) = q0 e^{-zeta w t} (cos wd t + zeta w / wd sin wd t)."""
    g = CASE.girder
    w, z = g.omegas[0], g.damping_ratio
    wd = w * math.sqrt(1 - z * z)
    t = np.linspace(0.0, 2.0, 401)
    sol = solve_ivp(lambda _t, y: [y[1], g.modal_acceleration(y[:1], y[1:], 0.0)[0]],
                    (0, 2.0), [1e-3, 0.0], t_eval=t, rtol=1e-12, atol=1e-16, method="DOP853")
    q = 1e-3 * np.exp(-z * w * t) * (np.cos(wd * t) + z * w / wd * np.sin(wd * t))
    assert np.max(np.abs(sol.y[0] - q)) < 1e-11
    # and the model's girder rows are that equation plus the magnets' force increments
    m = GirderModel(CASE)
    rng = np.random.default_rng(5)
    x = m.equilibrium_state() + rng.normal(0, 1e-4, m.n_state)
    J = g.n_modes
    q, p = x[6:6 + J], x[6 + J:6 + 2 * J]
    dF = m.force_increments(x)
    want = g.modal_acceleration(q, p, m.point_shapes.T @ dF)
    assert np.array_equal(m.rhs(x)[6 + J:6 + 2 * J], want)


# ---- linearisation ----------------------------------------------------------------------


def test_complex_step_jacobian_against_finite_differences_and_the_closed_form():
    m = GirderModel(CASE)
    A = m.jacobian()
    B = m.jacobian(method="central")
    assert np.max(np.abs(A - B)) < 1e-7 * np.max(np.abs(A))
    # linearised force and current-loop entries (F_i = 2F*/i0, F_delta = 2F*/delta0)
    u, c = CASE.unit, CASE.controller
    F, i0, d0 = u.static_loads_N[0], u.equilibrium_currents_A[0], u.nominal_gap_m
    L0 = u.nominal_inductance_H
    n = m.n_state
    v1, z1, i1, q1, p1 = 3, 0, n - 2, 6, 8
    phi1 = math.sin(math.pi * 9.6 / 24.0)
    k1 = u.link_stiffness_N_m[0]
    assert A[v1, i1] == pytest.approx(-2 * F / i0 / u.magnet_masses_kg[0], rel=1e-13)
    assert A[v1, z1] == pytest.approx((2 * F / d0 - k1) / u.magnet_masses_kg[0], rel=1e-13)
    assert A[i1, z1] == pytest.approx(c.k_I_V_A / L0 * c.k_p_A_m, rel=1e-13)
    assert A[i1, i1] == pytest.approx(-c.k_I_V_A / L0, rel=1e-13)
    assert A[i1, v1] == pytest.approx(c.k_I_V_A / L0 * c.k_d_As_m + i0 / d0, rel=1e-13)
    assert A[i1, p1] == pytest.approx(-i0 / d0 * phi1, rel=1e-13)
    assert A[i1, q1] == pytest.approx(-c.k_I_V_A / L0 * c.k_p_A_m * phi1, rel=1e-13)
    # the delayed part is only the i_ref feedback: A0 + A1 = A, A1 has rank 2
    A0, A1 = m.delay_split()
    assert np.array_equal(A0 + A1, A)
    assert np.linalg.matrix_rank(A1) == 2
    assert np.count_nonzero(A1[:-2]) == 0


def test_vehicle_levels_statics_balance_forces_and_moments():
    """Each level's magnet loads come from its own static balance (all magnets at the
    nominal gap): V1 carries magnet and body; V3's loads balance the total weight and
    its moment about the frame's centre, also for an asymmetric point layout (where
    they are unequal), and the zero increments are exact fixed points."""
    u1 = SingleMagnetCarrier()
    assert u1.static_loads_N == pytest.approx([(20.0 + 80.0) * 9.81], rel=1e-15)
    assert u1.equilibrium_currents_A[0] == pytest.approx(mc.ElectromagnetParams()
                                                         .equilibrium_current(), rel=1e-12)
    for offsets in ((-1.875, -0.625, 0.625, 1.875), (-2.0, -0.5, 0.7, 1.9)):
        u = FourPointBogie(point_offsets_m=offsets, secondary_offset_m=1.1)
        F = u.static_loads_N
        W = (4 * u.magnet_mass_kg + u.frame_mass_kg + u.body_mass_kg) * u.gravity_m_s2
        assert F.sum() == pytest.approx(W, rel=1e-13)
        # the magnets' own weights act at the points, frame and body at the centre
        assert float(F @ np.array(offsets)) == pytest.approx(
            u.magnet_mass_kg * u.gravity_m_s2 * sum(offsets), abs=1e-9 * W)
    assert np.ptp(F) > 10.0  # the asymmetric layout loads the points unequally
    for case in (SEED_ONE_POINT, FOUR_POINT_BOGIE):
        m = GirderModel(case)
        assert np.all(m.rhs(m.equilibrium_state()) == 0.0)
        assert np.all(m.rigid().rhs(m.rigid().equilibrium_state()) == 0.0)
        assert m.n_state == 2 * m.n_dof + 2 * case.girder.n_modes + m.n_points
        # the modal equilibrium is the girder's static response to the loads
        eq = m.equilibrium()
        exact = static_deflection_exact(case.girder.span_m, case.girder.bending_stiffness_Nm2,
                                        eq.load_N, case.unit.positions_m,
                                        case.unit.positions_m)
        assert eq.deflection_m == pytest.approx(exact, rel=0.02)


def test_vehicle_levels_jacobians_against_differences_and_closed_forms():
    """V1 and V3: the complex-step Jacobian against central differences, and its
    mechanical entries against the assembled suspension (V1 by hand: magnet, body)."""
    for case in (SEED_ONE_POINT, FOUR_POINT_BOGIE):
        m = GirderModel(case)
        A, Ac = m.jacobian(), m.jacobian(method="central")
        assert np.max(np.abs(A - Ac)) < 1e-5 * np.max(np.abs(A))
    u = SEED_ONE_POINT.unit
    A = GirderModel(SEED_ONE_POINT).rigid().jacobian()
    F, d0 = u.static_loads_N[0], u.nominal_gap_m
    ks, cs = u.suspension_stiffness_N_m, u.suspension_damping_Ns_m
    z1, zb, v1, vb = 0, 1, 2, 3
    assert A[v1, z1] == pytest.approx((2 * F / d0 - ks) / u.magnet_mass_kg, rel=1e-13)
    assert A[v1, zb] == pytest.approx(ks / u.magnet_mass_kg, rel=1e-13)
    assert A[vb, z1] == pytest.approx(ks / u.body_mass_kg, rel=1e-13)
    assert A[vb, vb] == pytest.approx(-cs / u.body_mass_kg, rel=1e-13)
    # V3: a heave of the whole carrier stretches no link; the frame's pitch moment
    # of a frame heave is sum_j k a_j (zero for the symmetric layout)
    b = FOUR_POINT_BOGIE.unit
    mech = b.mechanics()
    heave = np.ones(mech.n_dof)
    heave[[5, 7]] = 0.0
    assert np.max(np.abs(mech.K @ heave)) < 1e-6
    u3 = FourPointBogie(point_offsets_m=(-2.0, -0.5, 0.7, 1.9))
    K3 = u3.mechanics().K
    assert K3[5, 4] == pytest.approx(u3.primary_stiffness_N_m * sum(u3.point_offsets_m))


def test_vehicle_levels_rigid_and_flexible():
    """V1 on its demonstration girder: the girder's mode is the least damped (flexible
    only) and the loop stays stable; V3 on the section-2 girder at k_I = 65 V/A: stable
    on both, the girder's modes in the spectrum. Each rigid spectrum is a subset of
    the flexible model's with the girder decoupled (mass per length x 1e6)."""
    for case in (SEED_ONE_POINT, FOUR_POINT_BOGIE):
        flex = GirderModel(case).eigenvalues()
        rigid = GirderModel(case).rigid().eigenvalues()
        assert np.max(flex.real) < 0.0 and np.max(rigid.real) < 0.0
        heavy = case.with_(mass_per_length_kg_m=case.girder.mass_per_length_kg_m * 1e6)
        far = GirderModel(heavy).eigenvalues()
        for ev in rigid:
            assert np.min(np.abs(far - ev)) < 1e-3 * max(abs(ev), 1.0)
    f = GirderModel(SEED_ONE_POINT).eigenvalues()[0]
    assert abs(f.imag) / (2 * np.pi) == pytest.approx(12.0, rel=0.15)
    assert GirderModel(SEED_ONE_POINT).rigid().eigenvalues()[0].real < f.real  # -4.66 vs -2.62


def test_stable_on_the_rig_self_excited_on_the_girder():
    """Issue 13 section 4: at k_I = 65 V/A the unit is stable on a rigid guideway and
    self-excites on the girder near 10 Hz (not at the girder's 5.6 Hz); at 80 V/A both
    are stable. The figures agree with a public implementation's table to 1e-8
    (Sailero/MaglevCoupledDynamics docs/dynamic_model.md: rigid -7.32041002,
    -9.13093452; flexible +0.22582985, -1.61463685 1/s)."""
    d65 = rigid_and_flexible(CASE)
    d80 = rigid_and_flexible(CASE.with_(k_I_V_A=80.0))
    assert d65["rigid"].alpha_1_s == pytest.approx(-7.32041002, abs=1e-8)
    assert d65["flexible"].alpha_1_s == pytest.approx(0.22582985, abs=1e-8)
    assert d80["rigid"].alpha_1_s == pytest.approx(-9.13093452, abs=1e-8)
    assert d80["flexible"].alpha_1_s == pytest.approx(-1.61463685, abs=1e-8)
    assert d65["flexible"].kind == "oscillatory (Hopf)"
    assert 9.5 < d65["flexible"].frequency_Hz < 10.5
    assert abs(d65["flexible"].frequency_Hz - CASE.girder.frequencies_Hz[0]) > 3.0
    # one mode gives the same dominant root here: the symmetric pair does not load mode 2
    one = rigid_and_flexible(CASE.with_(n_modes=1))["flexible"]
    assert one.alpha_1_s == pytest.approx(d65["flexible"].alpha_1_s, abs=1e-9)
    # the critical gain lies between them
    kc = critical_gain(CASE)
    assert 65.0 < kc < 80.0
    at = rigid_and_flexible(CASE.with_(k_I_V_A=kc))["flexible"].alpha_1_s
    assert abs(at) < 1e-7


def test_nonlinear_growth_matches_the_eigenvalue():
    """The nonlinear equations from a small start near the eigenvector: the envelope's
    growth rate within 5 % and the frequency within 1 % of the dominant eigenvalue
    (an independent integrator, scipy's DOP853, on the model's own right-hand side)."""
    m = GirderModel(CASE)
    ev, V = np.linalg.eig(m.jacobian())
    k = np.argmax(ev.real)
    lam = ev[k]
    x0 = m.equilibrium_state() + 1e-6 * np.real(V[:, k]) / np.max(np.abs(V[:6, k]))
    t = np.linspace(0.0, 8.0, 8001)
    sol = solve_ivp(lambda _t, x: m.rhs(x), (0, 8.0), x0, t_eval=t, rtol=1e-10, atol=1e-14,
                    method="DOP853")
    q1 = sol.y[6]
    late = t > 2.0
    peaks = np.nonzero((q1[1:-1] > q1[:-2]) & (q1[1:-1] > q1[2:]) & late[1:-1])[0] + 1
    growth = np.polyfit(t[peaks], np.log(q1[peaks]), 1)[0]
    freq = 1.0 / np.mean(np.diff(t[peaks]))
    assert growth == pytest.approx(lam.real, rel=0.05)
    assert freq == pytest.approx(abs(lam.imag) / (2 * np.pi), rel=0.01)


def test_energy_audit_balances_and_its_sign_is_the_eigenvalues():
    """dE_b/dt = P_em + P_ext - D along a trajectory (the girder rows of the right-hand
    side), and over one period of the dominant linear eigenmode the mean of
    dE_b/dt e^{-2 alpha t} is 2 alpha times the mean of E_b e^{-2 alpha t}: input
    power exceeds damping exactly when the mode grows."""
    for kI in (65.0, 80.0):
        m = GirderModel(CASE.with_(k_I_V_A=kI))
        # exact balance at random states, with external forces
        rng = np.random.default_rng(11)
        x = m.equilibrium_state() + rng.normal(0, 1e-4, m.n_state)
        P = np.array([300.0, -150.0])
        e = m.energy_flow(x, P)
        J = CASE.girder.n_modes
        g = m.case.girder
        q, p = x[6:6 + J], x[6 + J:6 + 2 * J]
        dp = m.rhs(x, P)[6 + J:6 + 2 * J]
        dE = np.sum(g.modal_mass_kg * (p * dp + g.omegas ** 2 * q * p))
        assert e.rate_W[0] == pytest.approx(dE, rel=1e-9)
        # the dominant mode x = e^{alpha t} y(t), y = Re(v e^{j w t}) periodic: the audit's
        # terms are quadratic in x, so rate_W(y) = 2 alpha E_b(y) + dE_b(y)/dt, whose
        # cycle mean is 2 alpha mean E_b(y)
        ev, V = np.linalg.eig(m.jacobian())
        k = np.argmax(ev.real)
        lam, v = ev[k], V[:, k]
        t = np.linspace(0.0, 2 * np.pi / abs(lam.imag), 2001)[:-1]
        Y = np.real(np.outer(np.exp(1j * lam.imag * t), v)) + m.equilibrium_state()
        ef = m.energy_flow(Y, linear=True)
        assert np.mean(ef.rate_W) == pytest.approx(2 * lam.real * np.mean(ef.girder_J),
                                                   rel=1e-6)
        assert np.sign(np.mean(ef.input_W - ef.damping_W)) == np.sign(lam.real)


# ---- exact delay margins ----------------------------------------------------------------


def test_state_space_margin_equals_the_scalar_quasi_polynomial_method():
    """The single magnet's PD loop written as x' = A0 x + A1 x(t - tau) in companion
    form gives the margin of the scalar method (analysis.linear), an independent
    computation."""
    loop = loop_model(mc.get_controller("pd"))
    P = np.asarray(loop.P, float) / loop.P[0]
    Q = np.asarray(loop.Q, float) / loop.P[0]
    n = P.size - 1
    A0 = np.eye(n, k=1)
    A0[-1] = -P[1:][::-1]
    A1 = np.zeros((n, n))
    A1[-1, : Q.size] = -Q[::-1]
    ss = delay_margin_ss(A0, A1)
    sc = delay_margin(loop)
    assert ss.tau_s == pytest.approx(sc.tau_s, rel=1e-10)
    assert ss.frequency_Hz == pytest.approx(sc.omega_rad_s / (2 * np.pi), rel=1e-10)


def test_multi_point_margins_against_the_spectral_method():
    """Rigid and flexible margins from the frequency sweep; the spectral
    discretisation's rightmost root crosses the axis there (negative 1 % below,
    positive 1 % above) at the sweep's frequency."""
    pairs = delay_margins(CASE, [65.0, 80.0])
    assert not pairs[0].flexible.stable_without_delay and pairs[0].flexible.tau_s == 0.0
    for pr in pairs:
        m = GirderModel(CASE.with_(k_I_V_A=pr.k_I_V_A))
        models = [(m.rigid(), pr.rigid)]
        if pr.flexible.stable_without_delay:
            models.append((m, pr.flexible))
        for mod, dm in models:
            A0, A1 = mod.delay_split()
            assert spectral_abscissa(A0, A1, 0.99 * dm.tau_s) < 0.0
            assert spectral_abscissa(A0, A1, 1.01 * dm.tau_s) > 0.0
            root = rightmost_roots_ss(A0, A1, dm.tau_s, k=1)[0]
            assert abs(root.real) < 1e-6 * abs(root.imag)
            assert abs(root.imag) / (2 * np.pi) == pytest.approx(dm.frequency_Hz, rel=1e-6)
    # the girder takes most of what the rig promises at 80 V/A
    assert pairs[1].flexible.tau_s < 0.6 * pairs[1].rigid.tau_s


def test_spectral_roots_converge_in_the_number_of_nodes():
    m = GirderModel(CASE.with_(k_I_V_A=80.0))
    A0, A1 = m.delay_split()
    a, b = (r[r.imag > 0][0] for r in (rightmost_roots_ss(A0, A1, 5e-4, n_nodes=n, k=2)
                                       for n in (30, 60)))
    assert abs(a - b) < 1e-8 * abs(b)


# ---- bad input ------------------------------------------------------------------------


def test_bad_parameters_are_refused_with_the_allowed_range():
    with pytest.raises(ParameterError, match="n_modes"):
        Girder(n_modes=0)
    with pytest.raises(ParameterError, match="damping_ratio"):
        Girder(damping_ratio=1.5)
    with pytest.raises(ParameterError, match="rear point"):
        TwoPointUnit(positions_m=(14.4, 9.6))
    with pytest.raises(ParameterError, match="off the"):
        GuidewayCase(unit=TwoPointUnit(positions_m=(9.6, 30.0)))
    with pytest.raises(ParameterError, match="unknown case field"):
        CASE.with_(k_i=3)
    with pytest.raises(ParameterError, match="velocity"):
        CASE.with_(velocity="sideways")
    with pytest.raises(ParameterError, match="shape"):
        GirderModel(CASE).rhs(np.zeros(3))
    with pytest.raises(ParameterError, match="square"):
        delay_margin_ss(np.eye(2), np.eye(3))
    assert Girder.with_first_frequency(8.0).frequencies_Hz[0] == pytest.approx(8.0, rel=1e-14)


# ---- command line ---------------------------------------------------------------------


def test_parameter_maps_classify_the_loss_and_agree_with_closed_forms():
    """Stability maps over two parameters: on a rigid guideway the real root crosses 0
    exactly where the static stiffness vanishes, k_p = i0 / delta0 (divergent below,
    the current loop's DC gain being 1); along the delay axis the sign change brackets
    the exact delay margin; high k_p self-excites through a complex pair (Hopf)."""
    from maglev_control.guideway.study import parameter_map

    u = CASE.unit
    kc = float(u.equilibrium_currents_A[0] / u.nominal_gap_m)
    rig = parameter_map(CASE, ("f1_Hz", [5.0]), ("k_p_A_m", [0.98 * kc, 1.02 * kc]),
                        flexible=False)
    assert rig["kind"][:, 0].tolist() == [2, 0]
    A = GirderModel(CASE.with_(k_p_A_m=kc)).rigid().jacobian()
    ev = np.linalg.eigvals(A)
    assert np.min(np.abs(ev)) < 1e-9 * np.max(np.abs(ev))  # a zero root at k_p = i0/delta0
    hi = parameter_map(CASE, ("f1_Hz", [5.589]), ("k_p_A_m", [5500.0 * 2.4]))
    assert hi["kind"][0, 0] == 1 and hi["frequency_Hz"][0, 0] > 1.0
    k = 100.0
    tau = delay_margins(CASE, [k])[0].flexible.tau_s
    dm = parameter_map(CASE, ("delay_s", [0.97 * tau, 1.03 * tau]), ("k_I_V_A", [k]))
    assert dm["alpha_1_s"][0, 0] < 0.0 < dm["alpha_1_s"][0, 1]
    assert dm["kind"][0].tolist() == [0, 1]
    with pytest.raises(ParameterError, match="map axis"):
        parameter_map(CASE, ("mass", [1.0]), ("k_I_V_A", [80.0]))
    with pytest.raises(ParameterError, match="differ"):
        parameter_map(CASE, ("k_I_V_A", [1.0]), ("k_I_V_A", [80.0]))


def test_cli_guideway_other_vehicle_levels_and_the_case_table(tmp_path, capsys):
    """``--case`` reaches every shipped case (the CLI's list is the package's), and the
    eigenvalue study names the vehicle and its per-point equilibrium."""
    import json

    from maglev_control.cli import GUIDEWAY_CASES, main
    from maglev_control.guideway import CASES

    assert set(GUIDEWAY_CASES) == set(CASES)
    assert main(["guideway", "eig", "--case", "four-point-bogie", "--k-I", "65",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "four-point bogie (V3)" in out and "15696.0000 N" in out
    rep = json.loads((tmp_path / "guideway.json").read_text())
    assert rep["case"]["n_points"] == 4 and rep["case"]["name"] == "four-point-bogie"
    assert "not from the literature" in rep["case"]["source"]
    assert main(["guideway", "eig", "--case", "seed-one-point", "--k-I", "40",
                 "--out", str(tmp_path)]) == 0
    assert "one-magnet carrier (V1)" in capsys.readouterr().out


def test_cli_guideway_writes_its_tables_and_figures(tmp_path, capsys):
    import json

    from maglev_control.cli import main

    assert main(["guideway", "eig", "--k-I", "65", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "flexible +0.22582985 1/s" in out and "critical k_I on this girder: 66.6" in out
    rep = json.loads((tmp_path / "guideway.json").read_text())
    assert rep["equilibrium"]["truncation_um"][0] == pytest.approx(-25.914, abs=1e-3)
    assert rep["interpretation"]["velocity_feedback"] == "magnet"
    assert "Li, Li, Zhou & Wang 2015" in rep["case"]["source"]
    assert (tmp_path / "eigenvalues.png").stat().st_size > 10_000
    assert main(["guideway", "margin", "--margin-k-I", "80", "--out", str(tmp_path)]) == 0
    rows = (tmp_path / "delay_margins.csv").read_text().splitlines()
    k, rig, _, flex, _ = (float(v) for v in rows[1].split(","))
    want = delay_margins(CASE, [80.0])[0]
    assert (k, rig, flex) == (80.0, want.rigid.tau_s * 1e3, want.flexible.tau_s * 1e3)
    with pytest.raises(SystemExit):
        main(["guideway", "--k-I", "-3"])
    assert "allowed range (0, inf)" in capsys.readouterr().err
