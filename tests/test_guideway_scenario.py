"""Guideway scenario files (issue 13): validated like the other scenarios, the shipped
files build what the API builds, and the CLI runs them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from maglev_control.guideway import LI2015_TWO_POINT, GirderPlant, current_pd_for
from maglev_control.guideway.scenario import (
    GuidewayScenario,
    load_guideway_scenario,
    shipped_guideway_scenarios,
)
from maglev_control.scenario import ScenarioError


def test_shipped_guideway_scenarios_load_and_build_what_the_api_builds():
    assert shipped_guideway_scenarios() == ["four-point-bogie", "li2015-ride",
                                            "li2015-two-point"]
    sc = load_guideway_scenario("li2015-two-point")
    api = GirderPlant(LI2015_TWO_POINT)
    assert np.array_equal(sc.plant.pack(), api.pack())
    spec = sc.run_spec()
    want = current_pd_for(LI2015_TWO_POINT)
    assert all(c.params == want.params for c in spec.controllers)
    x = api.initial_state()
    x[0] += 1e-5
    assert np.array_equal(spec.initial_state, api.check_initial_state(x))
    ride = load_guideway_scenario("li2015-ride")
    assert ride.plant.second_channel == "acceleration" and ride.plant.speed_m_s == 100.0
    assert ride.run_spec().delays[0].shared_bus
    assert ride.case.controller.k_I_V_A == 100.0
    bogie = load_guideway_scenario("four-point-bogie")
    assert bogie.plant.n_points == 4 and bogie.run_spec().delays[0].constant_value == 5e-4


@pytest.mark.parametrize("patch,match", [
    ({"bogus": 1}, "unknown key 'bogus'"),
    ({"case": "maglev-one"}, "'case'"),
    ({"girder": {"f1_Hz": 5.0, "bending_stiffness_Nm2": 1e9}}, "not both"),
    ({"girder": {"n_modes": 0}}, "girder.n_modes"),
    ({"vehicle": {"wheels": 4}}, "has no \\['wheels'\\]"),
    ({"controller": {"k_p_A_m": [5500.0, 5500.0, 1.0]}}, "one per point"),
    ({"controller": {"law": "pd", "k_p_A_m": 5500.0}}, "controller.params"),
    ({"controller": {"law": "nonesuch"}}, "nonesuch"),
    ({"delay": {"model": "constant", "delay_s": [1e-3, -1e-3]}}, ">= 0"),
    ({"delay": {"model": "uniform", "load": 0.5}}, "does not take"),
    ({"irregularity": {"scale": 2.0}}, "level 'none' takes no other keys"),
    ({"delay": {"model": "can", "jitter_fraction": 0.6}}, "delay.jitter_fraction"),
    ({"delay": {"model": "can", "drift_ppm": -1.0}}, "delay.drift_ppm"),
    ({"delay": {"model": "can", "traffic_seed": 2**63}}, "delay.traffic_seed"),
    ({"delay": {"model": "constant", "drift_ppm": 5.0}}, "does not take"),
    ({"run": {"speed_m_s": 500.0}}, "run.speed_m_s"),
    ({"run": {"spans": 2}, "controller": {"velocity": "gap"}}, "velocity='gap'"),
])
def test_bad_guideway_scenarios_name_the_key(patch, match):
    data = {"name": "t", "case": "li2015-two-point"}
    data.update(patch)
    with pytest.raises(ScenarioError, match=match):
        GuidewayScenario.from_dict(data, "t.toml")


def test_a_guideway_scenarios_can_bus_takes_the_traffic_settings():
    base = {"name": "t", "case": "li2015-two-point", "seed": 5}
    d = GuidewayScenario.from_dict({**base, "delay": {
        "model": "can", "load": 0.5, "jitter_fraction": 0.1, "drift_ppm": 20.0,
        "traffic_seed": 7, "shared_bus": True}}, "t.toml").delay()
    assert (d.jitter_fraction, d.drift_ppm, d.traffic_seed, d.shared_bus) == (0.1, 20.0, 7, True)
    d = GuidewayScenario.from_dict({**base, "delay": {"model": "can"}}, "t.toml").delay()
    assert d.traffic_seed == 5  # the scenario's seed
    from maglev_control.canbus import DEFAULT_DRIFT_PPM, DEFAULT_JITTER_FRACTION

    assert (d.drift_ppm, d.jitter_fraction) == (DEFAULT_DRIFT_PPM, DEFAULT_JITTER_FRACTION)


def test_per_point_gains_and_delays_from_a_file(tmp_path):
    f = tmp_path / "g.toml"
    f.write_text('name = "g"\ncase = "li2015-two-point"\n[controller]\nk_p_A_m = [5500, 6000]\n'
                 '[delay]\nmodel = "constant"\ndelay_s = [0.0, 2e-4]\n')
    spec = load_guideway_scenario(f).run_spec()
    assert [c.params["k_p_A_per_m"] for c in spec.controllers] == [5500.0, 6000.0]
    assert [d.constant_value for d in spec.delays] == [0.0, 2e-4]
    with pytest.raises(ScenarioError, match="nonesuch"):
        load_guideway_scenario("nonesuch")


def test_cli_runs_a_guideway_scenario(tmp_path, capsys):
    from maglev_control.cli import main

    assert main(["guideway", "scenario", "--scenario", "four-point-bogie", "--out",
                 str(tmp_path)]) == 0
    assert "four-point bogie (V3) on a girder (four-point-bogie)" in capsys.readouterr().out
    rep = json.loads((tmp_path / "guideway.json").read_text())["scenario"]
    assert rep["status"] == "completed" and rep["t_end_s"] == pytest.approx(3.0)
    assert [d["delay_s"] for d in rep["delay"]] == [5e-4] * 4
    cols = np.loadtxt(tmp_path / "scenario.csv", delimiter=",", skiprows=1)
    assert cols.shape[1] == 1 + 4 + 1 + 4 + 1
    assert abs(cols[-1, 1] - 0.010) < 1e-6  # the pushed rear gap back at 10 mm
    html = (tmp_path / "report.html").read_text()
    assert "Guideway scenario four-point-bogie" in html
    assert main(["guideway", "run", "--scenario", "li2015-ride", "--out", str(tmp_path)]) == 2
    assert "goes with the action 'scenario'" in capsys.readouterr().err
