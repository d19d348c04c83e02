"""The domain work the CLI used to hold, now in its modules: PID pole algebra (pid),
the nonlinear-vs-linear margin comparison (analysis), CAN delay statistics (canbus)
and their figure (plotting), the sweep's CSV (sweep); and the CLI's own parsing."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from maglev_control import ElectromagnetParams, PlantModel
from maglev_control.analysis import compare_with_linear
from maglev_control.analysis.critical import CriticalDelay, Outcome
from maglev_control.canbus import CanBus, background_messages, loop_messages
from maglev_control.cli import main
from maglev_control.controllers.pid import structure_poles
from maglev_control.plotting import plot_can_delays
from maglev_control.sweep import write_runs_csv


def _slopes(ep):
    """d(acceleration)/d(gap) and d(acceleration)/d(current) at the target, by central
    differences of the force law itself (independent of the closed forms)."""
    x0, i0 = ep.target_gap_m, ep.equilibrium_current()

    def acc(x, i):
        return ep.gravity_m_per_s2 - ep.force_constant * (i / x) ** 2 / ep.mass_kg

    hx, hi = 1e-8, 1e-6
    return ((acc(x0 + hx, i0) - acc(x0 - hx, i0)) / (2 * hx),
            (acc(x0, i0 + hi) - acc(x0, i0 - hi)) / (2 * hi))


def test_pid_structure_poles_solve_the_linearised_loops():
    ep = ElectromagnetParams()
    a, b = _slopes(ep)  # e'' = a e + b di
    kp, ki, kd = 1800.0, 150.0, 1150.0
    poles = structure_poles(kp, ki, kd, ep)
    assert set(poles) == {"force-si", "force-mm", "current-si", "current-mm"}
    for name, sc in (("force-si", 1.0), ("force-mm", 1e3)):  # m s^3 + kd s^2 + kp s + ki
        for s in poles[name]:
            char = ep.mass_kg * s**3 + sc * (kd * s**2 + kp * s + ki)
            assert abs(char) <= 1e-9 * max(abs(ep.mass_kg * s**3), 1.0)
    for name, sc in (("current-si", 1.0), ("current-mm", 1e3)):
        for s in poles[name]:  # s^2 e = a e + b (kp + ki/s + kd s) e, with b < 0
            terms = (s**3, -a * s, -b * sc * (kd * s**2 + kp * s + ki))
            assert abs(sum(terms)) <= 1e-6 * max(abs(t) for t in terms)
    # the default structure's poles are all in the left half-plane (the module's table)
    assert np.all(poles["force-si"].real < 0)
    # in mm the current loop needs a pole far beyond what a 10 kHz controller can follow
    assert np.max(np.abs(poles["current-mm"])) > np.pi * 1e4


def _outcome(kind="oscillating", f=5.0, sat=False, zero=False):
    return Outcome(delay_s=1e-2, kind=kind, status="completed", amplitude_m=1e-5,
                   frequency_Hz=f, current_saturated=sat, current_zero=zero)


@pytest.mark.parametrize("tau, f, sat, expect", [
    (9.95e-3, 5.0, False, "agrees"),
    (5e-3, 50.0, False, "limit cycle"),
    (5e-3, 5.0, True, "saturation"),
    (5e-3, 5.0, False, "nonlinearity"),
])
def test_the_nonlinear_margin_is_compared_with_the_linear_one(tau, f, sat, expect):
    cd = CriticalDelay(tau_s=tau, lower_s=0.9 * tau, mode="oscillating", amplitude_m=1e-5,
                       frequency_Hz=f, outcomes=(_outcome(f=f, sat=sat),))
    ratio, why = compare_with_linear(cd, linear_tau_s=1.005e-2, linear_frequency_Hz=5.0,
                                     period_s=1e-4)
    assert ratio == pytest.approx(tau / (1.005e-2 - 0.5e-4))
    assert expect in why


def test_can_delay_statistics_and_figure(tmp_path):
    loop = loop_messages(1e-3, "lowest")
    bus = CanBus(loop + background_messages(500_000, 0.5, reserved=loop, seed=1), 500_000,
                 seed=2)
    res = bus.run(0.5)
    name = loop[0].name
    st = res.delay_statistics(name)
    d = res.delays(name)[~res.logs[name].lost]
    assert st["samples"] == res.logs[name].lost.size and st["lost"] == st["samples"] - d.size
    assert st["max"] == d.max() and st["p50"] == pytest.approx(np.median(d))
    assert st["mean"] <= st["p99"] <= st["max"]
    png = tmp_path / "d.png"
    plot_can_delays(d, 1.0e-3, png, "test")
    assert png.stat().st_size > 5_000


def test_sweep_rows_round_trip_through_csv(tmp_path):
    rows = [(0, {"delay_s": 1e-3, "a2": [0.3, 0.02]}, {"iae": 1.5, "settling_s": None}),
            (1, {"delay_s": 2e-3}, {"iae": 2.5, "settling_s": 0.4})]
    path = write_runs_csv(rows, tmp_path / "runs.csv")
    with path.open() as fh:
        back = list(csv.DictReader(fh))
    assert list(back[0]) == ["run", "a2", "delay_s", "iae", "settling_s"]
    assert json.loads(back[0]["a2"]) == [0.3, 0.02]  # a list stays one cell
    assert back[1]["a2"] == "null" and back[0]["settling_s"] == ""
    assert float(back[1]["iae"]) == 2.5
    # a generator (read once) gives the same file: its rows are not used up by the
    # scan for the columns
    again = write_runs_csv((r for r in rows), tmp_path / "gen.csv")
    assert again.read_text() == path.read_text()


def test_cli_options_abbreviated_or_not_override_the_scenario(tmp_path, capsys):
    """argparse accepts unique prefixes: ``--dur`` overrides the scenario's duration
    as ``--duration`` does (the given options come from argparse, not a scan of argv)."""
    out = tmp_path / "o"
    assert main(["simulate", "--scenario", "case1", "--dur", "0.05", "--contr", "pd",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["grid"]["duration_s"] == 0.05
    assert summary["settings"]["controller"]["controller"] == "pd"
    assert "controller 'pd', 0.05 s" in capsys.readouterr().err
    assert PlantModel().n_points == 1


def test_cli_runs_the_exported_c_controller_and_keeps_controller_abbreviations(tmp_path):
    """``--controller-impl c`` (or ``--impl``) runs the law exported to C in the loop;
    ``--contr`` still abbreviates ``--controller`` (the long name is not declared to
    argparse, so it makes no prefix ambiguous)."""
    for flag in (["--controller-impl", "c"], ["--controller-impl=c"], ["--impl", "c"]):
        out = tmp_path / "-".join(flag)
        assert main(["simulate", "--contr", "pd", "--duration", "0.02", *flag,
                     "--out", str(out)]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["settings"]["controller_impl"] == "c"
        assert summary["settings"]["engine"] == "python"
        assert summary["settings"]["controller"]["controller"] == "pd"
