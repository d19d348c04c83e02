"""Plant: parameters, derived quantities, linearisation, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from maglev_control import (
    ConfigurationError,
    Disturbance,
    ElectromagnetParams,
    ParameterError,
    PlantModel,
    StateDelayTerm,
)

MU0 = 4e-7 * math.pi


def test_derived_quantities_against_hand_computation():
    p = ElectromagnetParams()
    area = 0.028 * 0.700
    kf = MU0 * area * 340**2 / 4.0
    assert p.pole_area_m2 == pytest.approx(0.0196, rel=1e-15)
    assert p.force_constant == pytest.approx(kf, rel=1e-15)
    assert p.force_constant == pytest.approx(7.11809e-4, rel=1e-5)
    assert p.kappa == pytest.approx(kf / 100.0, rel=1e-15)
    # i0 = x0 sqrt(m g / k_F) = 9.9786 A at 8.5 mm
    assert p.equilibrium_current() == pytest.approx(0.0085 * math.sqrt(981.0 / kf), rel=1e-14)
    assert p.equilibrium_current() == pytest.approx(9.98, abs=5e-3)
    # Eq. 6 at the target gap, against the printed Table 1 value
    assert p.inductance() == pytest.approx(MU0 * 340**2 * area / (2 * 0.0085), rel=1e-14)
    assert p.inductance() * 1e3 == pytest.approx(167.5, abs=0.05)
    assert p.printed_inductance_H == 0.1778
    # force law Eq. 4 at a hand-picked point
    assert float(p.force(10.0, 0.01)) == pytest.approx(kf * 1e6, rel=1e-14)


def test_equilibrium_is_exact_fixed_point(plant):
    p = plant.params
    i0 = p.equilibrium_current()
    d = plant.rhs(0.0, np.array([p.target_gap_m, 0.0, i0]), i0)
    assert d[0] == 0.0
    assert abs(d[1]) < 1e-12  # m/s^2, against g = 9.81
    assert d[2] == 0.0
    for model in ("current_lag", "voltage"):
        d = plant.replace(input=model).rhs(0.0, np.array([p.target_gap_m, 0.0, i0]), i0)
        assert abs(d[1]) < 1e-12 and abs(d[2]) < 1e-9


def test_open_loop_poles():
    A, B = ElectromagnetParams().linearise()
    poles = np.sort(np.linalg.eigvals(A).real)
    expected = math.sqrt(2 * 9.81 / 0.0085)
    assert poles == pytest.approx([-expected, expected], rel=1e-12)
    assert expected == pytest.approx(48.04, abs=0.01)


@pytest.mark.parametrize("model", ["current", "voltage"])
@pytest.mark.parametrize("gap", [0.006, 0.0085, 0.012])
def test_linearisation_matches_finite_differences(model, gap):
    p = ElectromagnetParams()
    plant = PlantModel(input="voltage" if model == "voltage" else "current",
                       chopper_gain_V_per_A=0.0, voltage_limit_V=1e6)
    i0 = p.equilibrium_current(gap)
    A, B = p.linearise(gap, input=model)
    R = p.coil_resistance_ohm
    if model == "current":
        def f(z, u):
            return plant.rhs(0.0, np.array([z[0], z[1], u]), u)[:2]
        z0, u0 = np.array([gap, 0.0]), i0
    else:
        # with K_c = 0 the chopper applies u = R i_cmd, so a command i_cmd is a voltage R i_cmd
        def f(z, u):
            return plant.rhs(0.0, z, u / R)
        z0, u0 = np.array([gap, 0.0, i0]), R * i0
    n = z0.size
    J = np.zeros((n, n))
    for k in range(n):
        h = 1e-7 * max(abs(z0[k]), 1e-3)
        e = np.zeros(n)
        e[k] = h
        J[:, k] = (f(z0 + e, u0) - f(z0 - e, u0)) / (2 * h)
    hu = 1e-6 * u0
    Bfd = (f(z0, u0 + hu) - f(z0, u0 - hu)) / (2 * hu)
    np.testing.assert_allclose(J, A, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(Bfd, B[:, 0], rtol=1e-5, atol=1e-9)


def test_force_is_attractive_only_and_current_clipped(plant):
    d = plant.rhs(0.0, np.array([0.0085, 0.0, 5.0]), -10.0)  # negative command -> zero current
    assert d[1] == pytest.approx(9.81)
    d_hi = plant.rhs(0.0, np.array([0.0085, 0.0, 0.0]), 1e6)
    d_lim = plant.rhs(0.0, np.array([0.0085, 0.0, 0.0]), plant.current_limit_A)
    assert d_hi[1] == d_lim[1]


def test_initial_states(plant):
    assert plant.initial_state()[0] == 0.016
    assert plant.initial_state("target")[0] == 0.0085
    assert plant.initial_state("paper-literal")[0] == 0.0016
    assert plant.initial_state(0.01)[0] == 0.01


@pytest.mark.parametrize("field,value", [("mass_kg", -1.0), ("turns", 0.0),
                                         ("coil_resistance_ohm", float("nan")),
                                         ("target_gap_m", float("inf"))])
def test_bad_parameters_name_the_field(field, value):
    with pytest.raises(ParameterError, match=field):
        ElectromagnetParams(**{field: value})
    with pytest.raises(ValueError):  # a builtin subclass
        ElectromagnetParams(**{field: value})


def test_bad_plant_settings():
    with pytest.raises(ParameterError, match="input"):
        PlantModel(input="hydraulic")
    with pytest.raises(ConfigurationError, match="skid_gap_m"):
        PlantModel(skid_gap_m=0.005)
    with pytest.raises(ConfigurationError, match="mass"):
        PlantModel(mass_offset_kg=-150.0)
    with pytest.raises(ParameterError, match="finite"):
        PlantModel().check_initial_state([float("nan"), 0.0, 0.0])
    with pytest.raises(ParameterError, match="initial gap"):
        PlantModel().check_initial_state([0.02, 0.0, 0.0])
    with pytest.raises(ParameterError, match=r"initial current must lie in \[0, 30.0\] A"):
        PlantModel().check_initial_state([0.0085, 0.0, 31.0])  # above current_limit_A
    with pytest.raises(ParameterError, match="initial current of point 1"):
        PlantModel(points=2, current_limit_A=20.0).check_initial_state(
            [0.0085, 0.0, 10.0, 0.0085, 0.0, 25.0])
    with pytest.raises(ParameterError, match="2x2"):
        StateDelayTerm(a2=((1.0, 2.0, 3.0), (0.0, 0.0, 0.0)))
    with pytest.raises(ParameterError, match="decay_per_s"):
        Disturbance(decay_per_s=-1.0)


def test_paper_a2_draw_is_seeded_and_in_range():
    a = StateDelayTerm.paper_draw(7, tau_s=1e-3)
    b = StateDelayTerm.paper_draw(7, tau_s=1e-3)
    assert a == b
    draws = [StateDelayTerm.paper_draw(s, tau_s=1e-3).matrix for s in range(200)]
    a11 = {round(d[0, 0] / 0.03) for d in draws}
    a22 = {round(d[1, 1] / 0.001) for d in draws}
    assert a11 <= set(range(1, 11)) and len(a11) == 10
    assert a22 <= set(range(1, 21)) and len(a22) == 20
    assert all(d[0, 1] == 0.0 and d[1, 0] == 0.0 for d in draws)


def test_the_batch_a2_hook_is_the_term_on_every_lane_noalias_and_vectorised():
    """The magnet's batch A2 loop (``_sd_rows``, the three stages of every run at once)
    gives ``A2 (X(t_k - tau) - X_off)`` where a lifted magnet's run has the term and 0
    elsewhere, bit for bit as written out in numpy; compiled fresh (the cached code's IR
    cannot be read), its 20 rows' data pointers are noalias, LLVM vectorises the loop
    and nothing in it counts references (the views share their parent's meminfo)."""
    import re

    from numba import jit

    from maglev_control.plants import _magnet as M

    rng = np.random.default_rng(3)
    R = 11
    x0, v0, xh, vh, x1, v1, a11, a12, a21, a22, xoff = rng.normal(size=(11, R))
    gmin = np.where(np.arange(R) % 3 == 0, 0.02, 0.01)  # every third still on its skids
    lift = np.full(R, 0.015)
    on = np.where(np.arange(R) % 4 == 1, 0.0, 1.0)  # some runs without the term
    out = np.full((6, R), 7.0)
    f = jit(**{**M.LANES, "cache": False})(M._sd_rows.py_func)
    f(x0, v0, xh, vh, x1, v1, gmin, lift, a11, a12, a21, a22, xoff, on, *out)
    lit = (gmin < lift) & (on > 0.0)
    for k, (x, v) in enumerate(((x0, v0), (xh, vh), (x1, v1))):
        ex = x - xoff
        np.testing.assert_array_equal(out[2 * k], np.where(lit, a11 * ex + a12 * v, 0.0))
        np.testing.assert_array_equal(out[2 * k + 1], np.where(lit, a21 * ex + a22 * v, 0.0))
    ir = next(iter(f.inspect_llvm().values()))
    line = re.search(r"define [^\n]*_sd_rows[^\n]*", ir).group(0)
    data = re.findall(r"([^,]*) %arg\.\w+\.4\b", line)  # each view's data pointer
    assert len(data) == 20 and all("noalias" in d for d in data), line[:400]
    assert "vector.body" in ir
    assert "NRT_" not in ir


def test_a_resting_magnet_and_an_ended_run_have_exactly_zero_gap_and_velocity_rates():
    """The magnet's right-hand side holds a magnet on its skids (``free`` 0) or an ended
    run (``live`` 0) by a select: its gap and velocity rates are +0.0 whatever the rest
    would give, even non-finite A2 inputs (a product with the 0/1 flags gave NaN or -0.0
    there); a free magnet in a live run gets the closed form ``v + a2x`` and
    ``(g_e + a2v) - (k_m i^2) / x^2``."""
    from maglev_control.plants import _magnet as M

    ge, km, xmin, x, v, i = 9.81, 2.5e-3, 1e-3, 0.012, -0.3, 17.0
    for a2x, a2v in ((0.0, 0.0), (np.inf, np.nan), (-1.0, -2.0)):
        for free, live in ((0.0, 1.0), (1.0, 0.0), (0.0, 0.0)):
            dx, dv, di = M.rhs(M.MODEL_CURRENT, ge, km, xmin, 0.0, 0.0, 0.0, 0.0, 0.0, x, v, i,
                               i, a2x, a2v, free, live)
            assert (dx, dv, di) == (0.0, 0.0, 0.0)
            assert math.copysign(1.0, dx) == 1.0 and math.copysign(1.0, dv) == 1.0
    dx, dv, _ = M.rhs(M.MODEL_CURRENT, ge, km, xmin, 0.0, 0.0, 0.0, 0.0, 0.0, x, v, i, i,
                      0.25, -0.5, 1.0, 1.0)
    assert dx == v + 0.25
    assert dv == (ge + -0.5) - (km * i * i) / (x * x)
    assert dv == pytest.approx((ge - 0.5) - km * (i / x) ** 2, rel=1e-14)


def test_paper_disturbance_is_tiny_against_the_weight():
    d = Disturbance.paper()
    t = np.linspace(0, 10, 100001)
    peak = float(np.max(np.abs(d.force(t))))
    t_peak = math.atan(2.0)  # d/dt e^(-t/2) sin t = 0
    assert peak == pytest.approx(math.exp(-0.5 * t_peak) * math.sin(t_peak), rel=1e-6)
    assert peak / ElectromagnetParams().weight_N < 1e-3
