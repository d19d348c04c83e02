"""The loop in the frequency domain with the exact delay, and the python-control bridge."""

import math

import numpy as np
import pytest

from maglev_control import get_controller
from maglev_control.analysis import delay_margin, loop_model
from maglev_control.analysis.frequency import (
    frequency_grid,
    loop_margins,
    open_loop,
    to_control,
)
from maglev_control.cli import main

LOOPS = [("pd", {}), ("lqr", {}), ("arc", {}), ("smc", {"switching": "sat"}),
         ("pid", {"structure": "force-si"})]


@pytest.mark.parametrize("name, kw", LOOPS)
def test_the_bode_delay_margin_is_the_exact_one_and_falls_with_the_delay(name, kw):
    loop = loop_model(get_controller(name, **kw))
    exact = delay_margin(loop)
    m0 = loop_margins(loop)
    assert m0.stable
    assert m0.delay_margin_s == pytest.approx(exact.tau_s, rel=1e-9)
    assert m0.delay_margin_frequency_rad_s == pytest.approx(exact.omega_rad_s, rel=1e-9)
    tau = 0.3 * exact.tau_s
    m = loop_margins(loop, tau)
    # a delay leaves |L| alone and turns the phase by w tau at every crossover
    assert m.crossovers_rad_s == pytest.approx(m0.crossovers_rad_s, rel=1e-12)
    for pm0, pm, wc in zip(m0.phase_margins_deg, m.phase_margins_deg, m0.crossovers_rad_s,
                           strict=True):
        assert pm == pytest.approx(pm0 - math.degrees(wc * tau), abs=1e-9)
    assert m.delay_margin_s == pytest.approx(exact.tau_s - tau, rel=1e-9)
    assert not loop_margins(loop, 1.01 * exact.tau_s).stable


def test_the_gain_factors_put_a_root_on_the_imaginary_axis():
    loop = loop_model(get_controller("pd"))
    tau = 2e-3
    m = loop_margins(loop, tau)
    # the static end: the gain that cancels the magnetic stiffness, from P(0) and Q(0)
    assert m.gain_margin_low == pytest.approx(abs(np.polyval(loop.P, 0) / np.polyval(loop.Q, 0)),
                                              rel=1e-12)
    assert 0 < m.gain_margin_low < 1 < m.gain_margin_high < math.inf
    for w, k in m.gain_crossings:  # each: P + k Q e^(-s tau) vanishes at s = j w
        s = 1j * w
        d = np.polyval(loop.P, s) + k * np.polyval(loop.Q, s) * np.exp(-s * tau)
        assert abs(d) <= 1e-8 * abs(np.polyval(loop.P, s))
    # and the loop with those gains sits on the boundary: just inside it is stable
    from maglev_control.analysis.linear import LoopModel

    for f, stable in ((0.99, True), (1.01, False)):
        scaled = LoopModel(P=loop.P, Q=loop.Q * m.gain_margin_high * f)
        assert loop_margins(scaled, tau).stable is stable


def test_ms_is_the_inverse_distance_to_minus_one_and_lqr_keeps_kalmans_bound():
    loop = loop_model(get_controller("pd"))
    m = loop_margins(loop, 1e-3)
    w = np.logspace(-2, 5, 400_000)  # an independent, denser grid
    dist = np.min(np.abs(1 + open_loop(loop, w, 1e-3)))
    assert 1 / m.ms == pytest.approx(dist, rel=1e-3)
    # LQR state feedback: |1 + L(jw)| >= 1 at every frequency (Kalman 1964), so Ms <= 1
    # (reached as w -> inf, where L -> 0)
    lq = loop_model(get_controller("lqr"))
    ret = np.abs(1 + open_loop(lq, frequency_grid(lq)))
    assert ret.min() >= 1 - 1e-9
    assert 0.999 < loop_margins(lq).ms <= 1 + 1e-9
    assert loop_margins(loop).ms > 1.5  # PD has no such bound: its peak is real


def test_python_control_margins_of_the_pade_model_converge_to_the_exact_ones():
    import control as ct

    ctrl = get_controller("smc", switching="sat")  # crossover at 1.5 krad/s: w tau = 1.5
    tau = 1e-3
    exact = loop_margins(loop_model(ctrl), tau)
    none = to_control(ctrl, delay_s=0.0)
    _, pm, _, _, wgc, _ = ct.stability_margins(none.loop)
    assert pm == pytest.approx(loop_margins(loop_model(ctrl)).phase_margin_deg, abs=1e-6)
    errs = []
    for n in (1, 2, 3, 4, 6, 8):
        cl = to_control(ctrl, delay_s=tau, pade_order=n)
        assert f"order {n}" in cl.note
        _, pm, _, _, wgc, _ = ct.stability_margins(cl.loop)
        errs.append(abs(pm - exact.phase_margin_deg))
    assert errs[0] > 0.1 and errs[-1] < 1e-6
    assert all(b <= a * 1.0001 for a, b in zip(errs[1:], errs[2:], strict=False))
    assert "not in these objects" in to_control(ctrl, delay_s=tau).note
    with pytest.raises(ValueError, match="pade_order"):
        to_control(ctrl, delay_s=tau, pade_order=0)


def test_maglev_loop_prints_and_writes_the_margins(tmp_path, capsys):
    import json

    assert main(["loop", "--controller", "pd", "--delay", "0,2ms", "--out", str(tmp_path)]) == 0
    d = json.loads((tmp_path / "loop.json").read_text())
    exact = delay_margin(loop_model(get_controller("pd"))).tau_s
    assert [r["delay_s"] for r in d["delays"]] == [0.0, 2e-3]
    assert d["delays"][1]["delay_margin_s"] == pytest.approx(exact - 2e-3, rel=1e-9)
    for f in ("bode.png", "nyquist.png"):
        assert (tmp_path / f).stat().st_size > 10_000
    assert "delay margin" in capsys.readouterr().out


def test_a_crossover_whose_wrapped_phase_margin_is_negative_still_gives_the_exact_margin():
    """A stable loop with two crossovers, one at a phase above 0 deg (PM wraps to < 0):
    the delay it takes there is (180 + arg L) mod 360 of lag, not zero."""
    from maglev_control.analysis.linear import LoopModel

    loop = LoopModel(P=np.poly([-100.0] * 3), Q=1e3 * np.poly([-1.0, -1.0]))
    exact = delay_margin(loop)
    m = loop_margins(loop)
    assert exact.stable_without_delay and m.stable
    assert min(m.phase_margins_deg) < 0  # the wrapped reading
    assert m.delay_margin_s == pytest.approx(exact.tau_s, rel=1e-9)


def test_the_margins_of_every_run_of_a_sweep(tmp_path, capsys):
    """maglev loop --sweep: one row per run with the margins of its own loop (its drawn
    gain and constant delay), equal to loop_margins on that loop; the summary agrees."""
    import csv
    import json

    from maglev_control.analysis import loop_model
    from maglev_control.analysis.frequency import loop_margins
    from maglev_control.cli import main
    from maglev_control.plants import PlantModel
    from maglev_control.sweep import load_sweep

    f = tmp_path / "s.toml"
    f.write_text('name = "m"\nscenario = "nominal"\ncontroller = "pd"\nruns = 6\nseed = 3\n'
                 '[params."controller.kp_N_per_m"]\ndist = "uniform"\nlow = 6e4\nhigh = 1.2e5\n'
                 '[params.delay_s]\ndist = "uniform"\nlow = 0.0\nhigh = 0.004\n')
    out = tmp_path / "o"
    assert main(["loop", "--sweep", str(f), "--out", str(out)]) == 0
    with (out / "loop_sweep.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    sw = load_sweep(str(f))
    for k in (0, 5):
        spec = sw.build(k)
        m = loop_margins(loop_model(spec.controller, PlantModel(), 1e-4),
                         spec.delay.constant_value)
        assert float(rows[k]["delay_margin_s"]) == pytest.approx(m.delay_margin_s, rel=1e-12)
        assert float(rows[k]["ms"]) == pytest.approx(m.ms, rel=1e-12)
        assert float(rows[k]["delay_s"]) == spec.delay.constant_value
    dms = sorted(float(r["delay_margin_s"]) for r in rows)
    assert len(set(dms)) == 6  # each run its own loop
    s = json.loads((out / "loop_sweep.json").read_text())
    assert s["delay_margin_s"]["min"] == pytest.approx(dms[0]) and s["linearised"] == 6
    assert s["stable"] == sum(r["status"] == "stable" for r in rows)
    assert (out / "loop_sweep.png").stat().st_size > 5_000
    assert main(["loop", "--sweep", str(f), "--param", "kp_N_per_m=1", "--out",
                 str(tmp_path / "x")]) == 2
    assert "--sweep takes the controller" in capsys.readouterr().err
