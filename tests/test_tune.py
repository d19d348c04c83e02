"""maglev tune: specification files, requirements, CMA-ES over the batch engine, resume,
held-out verification, outputs."""

import json
import math
import tomllib

import numpy as np
import pytest

from maglev_control import _toml, metrics
from maglev_control.engine import simulate_batch
from maglev_control.scenario import load_scenario
from maglev_control.tune import (
    HELD_OUT_START,
    Requirements,
    TunedParameter,
    TuneError,
    TuneSpec,
    evaluate,
    load_spec,
    pareto_front,
    tune,
)


def _spec(**over):
    d = {"name": "t", "controller": "pd", "seed": 3, "generations": 3, "population": 6,
         "draws": 2, "held_out_runs": 6, "bench_s": 0.0,
         "parameters": {"kp_N_per_m": {"low": 3e4, "high": 3e5, "scale": "log"},
                        "kd_N_s_per_m": {"low": 1e3, "high": 2e4, "scale": "log"}},
         "requirements": {"settling_s": 0.5, "overshoot_percent": 5.0},
         "cases": [{"scenario": "case1", "duration_s": 1.0,
                    "params": {"delay_s": {"dist": "uniform", "low": 0.0, "high": 2e-3},
                               "mass_offset_kg": {"dist": "uniform", "low": -10.0,
                                                  "high": 10.0}}}]}
    d.update(over)
    return d


# ---- the file ------------------------------------------------------------------------------
@pytest.mark.parametrize("change, match", [
    ({"colour": 1}, "unknown keys"),
    ({"controller": "nope"}, "not a registered controller"),
    ({"parameters": {}}, "at least one"),
    ({"parameters": {"kp_N_per_m": {"low": 2.0, "high": 1.0}}}, "low"),
    ({"parameters": {"kp_N_per_m": {"low": 0.0, "high": 1.0, "scale": "log"}}}, "log scale"),
    ({"parameters": {"kp_N_per_m": {"low": 1.0, "high": math.inf}}}, "finite"),
    ({"parameters": {"kp": {"low": 1.0, "high": 2.0}}}, "controller 'pd'"),
    ({"generations": 0}, "generations"),
    ({"population": True}, "population"),
    ({"objective": "fastest"}, "objective"),
    ({"requirements": {"settling_s": -1.0}}, "settling_s"),
    ({"requirements": {"overshoot": 1.0}}, "unknown keys"),
    ({"requirements": {"settling_about": "peak"}}, "settling_about"),
    ({"cases": []}, "non-empty"),
    ({"cases": [{"duration_s": 1.0}]}, "needs a 'scenario'"),
    ({"cases": [{"scenario": "case1", "params": {"controller.kp_N_per_m": {
        "dist": "constant", "value": 1.0}}}]}, "the tuner sets those"),
    ({"cases": [{"scenario": "case1", "params": {"bus_load": {
        "dist": "uniform", "low": 0.3, "high": 1.5}}}]}, "bus_load"),
    ({"cases": [{"scenario": "nope"}]}, "scenario"),
    ({"cases": [{"scenario": "case1"}, {"scenario": "case1"}]}, "names repeat"),
])
def test_a_bad_specification_is_refused_naming_the_key(change, match):
    with pytest.raises(TuneError, match=match):
        TuneSpec.from_dict(_spec(**change), "spec.toml")


def test_a_specification_file_loads_and_names_its_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(_toml.dumps(_spec()))
    spec = load_spec(f)
    assert spec.controller == "pd" and [p.name for p in spec.parameters] == [
        "kp_N_per_m", "kd_N_s_per_m"]
    assert spec.cases[0].requirements.settling_s == 0.5
    f.write_bytes(b"\xff\xfe")
    with pytest.raises(TuneError, match="s.toml"):
        load_spec(f)


def test_parameters_map_the_unit_interval_onto_their_scale():
    lin = TunedParameter("a", 2.0, 6.0)
    log = TunedParameter("b", 1e2, 1e4, "log")
    assert lin.value(0.25) == 3.0 and log.value(0.5) == pytest.approx(1e3, rel=1e-12)
    for p in (lin, log):
        for u in (0.0, 0.3, 1.0):
            assert p.unit(p.value(u)) == pytest.approx(u, abs=1e-12)
        assert p.value(-1.0) == p.low and p.value(2.0) == p.high  # clipped to the range


def test_requirements_hold_or_measure_their_relative_excess():
    req = Requirements(settling_s=0.8, overshoot_percent=1.0, steady_state_error_m=1e-5,
                       no_chattering=True)
    m = {"status": "completed", "settling_time_s": 1.2, "settling_time_final_value_s": 0.5,
         "overshoot_percent": 0.5, "steady_state_error_m": 2e-5, "peak_current_A": 40.0,
         "chattering": False}
    ch = req.checks(m)
    assert ch["settling_s"] == (False, pytest.approx(0.5))
    assert ch["overshoot_percent"] == (True, 0.0)
    assert ch["steady_state_error_m"] == (False, pytest.approx(1.0))
    assert "peak_current_A" not in ch  # not required
    assert ch["no_chattering"] == (True, 0.0) and ch["levitation"] == (True, 0.0)
    final = Requirements(settling_s=0.8, settling_about="final").checks(m)
    assert final["settling_s"] == (True, 0.0)
    lost = req.checks({**m, "status": "rail_contact", "settling_time_s": math.inf})
    assert not any(h for h, _ in lost.values())
    assert lost["settling_s"][1] == 10.0 and lost["levitation"][1] == 10.0


def test_the_pareto_front_is_the_set_of_non_dominated_points():
    pts = [(1, 5), (2, 2), (5, 1), (3, 3), (2, 2.5), (6, 6)]
    assert pareto_front(pts) == [0, 1, 2]
    rng = np.random.default_rng(0)
    p = rng.random((40, 3))
    front = set(pareto_front([tuple(r) for r in p]))
    for i in range(40):  # brute force: i is on the front iff nothing dominates it
        dom = any(np.all(p[j] <= p[i]) and np.any(p[j] < p[i]) for j in range(40) if j != i)
        assert (i in front) == (not dom)


def test_toml_written_by_the_tools_reads_back_equal():
    data = {"name": "x", "seed": 3, "f": 1.5e-7, "big": 1e300, "neg": -0.0, "flag": True,
            "s": 'a "quoted"\\ line\n', "arr": [1, 2.5, "z"], "nested": [[1, 2], [3]],
            "plant": {"mass_kg": 100.0, "state_delay": {"a2": [[0.1, 0.0], [0.0, 0.2]]}},
            "controller": {"name": "pd", "params": {"kp_N_per_m": 1e5}},
            "odd key": {"x.y": 1}}
    assert tomllib.loads(_toml.dumps(data)) == data


# ---- tuning ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune")
    spec = TuneSpec.from_dict(_spec(), "spec")
    return spec, tune(spec, out, progress=False), out


def test_tuning_improves_on_its_start_and_is_reproducible(tuned, tmp_path):
    spec, res, _ = tuned
    start = evaluate(spec, [spec.values(spec.start())], range(spec.draws))[0]
    assert res.best.cost < start.cost
    assert [h["best_cost"] for h in res.history] == sorted(
        (h["best_cost"] for h in res.history), reverse=True)
    again = tune(spec, None, progress=False, verify=False)  # the same seed: the same search
    assert again.best.values == res.best.values and again.best.cost == res.best.cost
    # the best's cost is what the batch engine gives for those gains, recomputed
    assert evaluate(spec, [res.best.values], range(spec.draws))[0].cost == res.best.cost


def test_the_held_out_check_uses_fresh_draws_and_counts_them_right(tuned):
    spec, res, _ = tuned
    ho = res.held_out
    case = spec.cases[0]
    assert ho["runs"] == 6 and ho["draws_from"] == HELD_OUT_START >= spec.draws
    # recount independently: simulate the held-out draws one by one
    sw, base = case.sweep, case.sweep._base()
    fails = 0
    for k in range(HELD_OUT_START, HELD_OUT_START + 6):
        p = {**sw.draw(k), **{f"controller.{n}": v for n, v in res.best.values.items()}}
        r = simulate_batch([sw.build_from(p, base, seed=sw.seed + k)], sw.grid())[0]
        ch = case.requirements.checks(metrics.performance_metrics(r))
        fails += not all(h for h, _ in ch.values())
    assert ho["failures"] == fails
    lo, hi = ho["interval95"]
    assert lo <= ho["failure_rate"] <= hi


def test_the_outputs_name_the_design_as_ours_and_the_scenario_runs(tuned):
    spec, res, out = tuned
    summary = json.loads((out / "tune.json").read_text())
    assert "our design" in summary["label"]
    assert summary["tuned"] == pytest.approx(res.best.values, rel=1e-15)
    assert (out / "tune.png").stat().st_size > 10_000
    hist = summary["held_out"]["iae_histogram"]
    assert sum(hist["counts"]) == summary["held_out"]["runs"]
    md = (out / "report.md").read_text()
    assert "**Our design**" in md and "Pareto" in md
    for name, val in res.best.values.items():
        assert f"| {name} |" in md and f"{val:.6g}" in md
    assert f"{res.held_out['failures']} of {res.held_out['runs']} runs miss" in md
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 1 and "<nav>" in html
    sc = load_scenario(out / "tuned.toml")
    assert sc.data["controller"]["params"] == pytest.approx(res.best.values, rel=1e-15)
    ctrl = sc.controller()
    assert ctrl.name == "pd"


def test_an_interrupted_tuning_resumes_where_it_stopped(tuned, tmp_path):
    spec, res, _ = tuned
    from dataclasses import replace

    first = tune(replace(spec, generations=1), tmp_path, progress=False, verify=False)
    assert first.history[0]["computed"] == spec.population
    with pytest.raises(TuneError, match="exists"):
        tune(spec, tmp_path, progress=False, verify=False)
    # the stored generation is replayed, the rest computed: the same as one whole run
    resumed = tune(spec, tmp_path, resume=True, progress=False, verify=False)
    assert resumed.history[0]["computed"] == 0
    assert [h["computed"] for h in resumed.history[1:]] == [spec.population] * 2
    assert resumed.best.values == res.best.values and resumed.best.cost == res.best.cost
    other = TuneSpec.from_dict(_spec(seed=4), "spec")
    with pytest.raises(TuneError, match="another specification"):
        tune(other, tmp_path, resume=True, progress=False, verify=False)
    (tmp_path / "tune.sqlite").write_bytes(b"junk" * 100)
    with pytest.raises(TuneError, match="not a readable"):
        tune(spec, tmp_path, resume=True, progress=False, verify=False)


def test_an_element_of_a_vector_parameter_can_be_tuned():
    from maglev_control.controllers import controller_class

    k2 = [float(x) for x in controller_class("arc").params_spec["K2"]]
    spec = TuneSpec.from_dict(_spec(controller="arc", parameters={
        "K2[1]": {"low": 1.0, "high": 20.0}, "xi": {"low": 1.0, "high": 100.0}}), "spec")
    got = spec.params_of({"K2[1]": 7.5, "xi": 3.0})
    assert got == {"K2": [k2[0], 7.5], "xi": 3.0}
    assert spec.controller_of({"K2[1]": 7.5, "xi": 3.0}).params["K2"][1] == 7.5
    for bad, match in (("K2[2]", "has 2 elements"), ("xi[0]", "no vector parameter")):
        with pytest.raises(TuneError, match=match):
            TuneSpec.from_dict(_spec(controller="arc", parameters={
                bad: {"low": 1.0, "high": 2.0}}), "spec")


def test_the_store_key_covers_what_shapes_the_search_and_overrides_are_validated(capsys,
                                                                                 tmp_path):
    from dataclasses import replace

    from maglev_control.cli import main

    spec = TuneSpec.from_dict(_spec(), "spec")
    assert replace(spec, generations=50).search_digest == spec.search_digest  # extend a run
    assert replace(spec, held_out_runs=5, bench_s=1.0).search_digest == spec.search_digest
    for change in ({"penalty": 5.0}, {"draws": 7}, {"population": 8}, {"seed": 9}):
        assert replace(spec, **change).search_digest != spec.search_digest, change
    assert spec.with_overrides(draws=7).draws == 7
    with pytest.raises(TuneError, match="draws"):  # held-out draws start at 1e6
        spec.with_overrides(draws=2_000_000)
    assert main(["tune", "table2-pid", "--draws", "2000000", "--no-bench",
                 "--out", str(tmp_path / "t")]) == 2
    assert not (tmp_path / "t").exists()
    assert "'draws' must be an integer in [1, 10000]" in capsys.readouterr().err


def test_the_delay_margin_is_a_constraint_every_feasible_candidate_ranks_first():
    from maglev_control.tune import MARGIN_INFEASIBLE

    vals = {"kp_N_per_m": 9e4, "kd_N_s_per_m": 5.4e3}
    free = evaluate(TuneSpec.from_dict(_spec(draws=1), "spec"), [vals], [0])[0]
    dm = free.delay_margin_s
    assert 0 < dm < math.inf
    ok = evaluate(TuneSpec.from_dict(_spec(draws=1, min_delay_margin_s=0.9 * dm), "s"),
                  [vals], [0])[0]
    short = evaluate(TuneSpec.from_dict(_spec(draws=1, min_delay_margin_s=1.1 * dm), "s"),
                     [vals], [0])[0]
    assert ok.cost == free.cost < MARGIN_INFEASIBLE
    shortfall = (1.1 * dm - dm) / (1.1 * dm)
    assert short.cost == pytest.approx(free.cost + 100.0 * shortfall
                                       + MARGIN_INFEASIBLE * (1 + shortfall), rel=1e-12)
    assert short.held_by["delay_margin"] == 0.0 and ok.held_by["delay_margin"] == 1.0


def test_a_candidate_whose_design_has_no_solution_is_ranked_last_not_a_crash():
    """ARC's Riccati design fails for some K2 (the Hamiltonian has imaginary-axis
    eigenvalues): the candidate costs INVALID_COST, says why, and the others still run."""
    from maglev_control.tune import INVALID_COST

    spec = TuneSpec.from_dict(_spec(controller="arc", parameters={
        "K2[0]": {"low": 5.0, "high": 1e4, "scale": "log"},
        "K2[1]": {"low": 0.5, "high": 1e3, "scale": "log"}}, draws=1), "spec")
    good, bad = evaluate(spec, [{"K2[0]": 35.4, "K2[1]": 8.12},
                                {"K2[0]": 1e4, "K2[1]": 0.5}], [0])
    assert not good.invalid and good.cost < INVALID_COST and good.runs == 1
    assert bad.cost == INVALID_COST and bad.runs == 0 and "Hamiltonian" in bad.invalid


def test_a_held_out_draw_whose_design_fails_counts_as_a_failed_run(monkeypatch):
    """The held-out check must not skip what it cannot simulate."""
    import maglev_control.tune as T

    spec = TuneSpec.from_dict(_spec(held_out_runs=4), "spec")
    real = T.evaluate

    def flaky(sp, cands, draws, rows=None):  # the design fails on one held-out draw
        draws = list(draws)
        if T.HELD_OUT_START + 2 in draws:
            if len(draws) == 1:
                return [T.Evaluation(values=cands[0], cost=T.INVALID_COST, objective=math.nan,
                                     violation=math.nan, delay_margin_s=math.nan, runs=0,
                                     held=0, held_by={}, p95_settling_s=math.nan,
                                     p95_peak_current_A=math.nan, p95_iae_mm_s=math.nan,
                                     per_case={}, invalid="no design")]
            return [T.Evaluation(**{**real(sp, cands, draws[:1])[0].__dict__,
                                    "invalid": "no design"})]
        return real(sp, cands, draws, rows=rows)

    monkeypatch.setattr(T, "evaluate", flaky)
    ho = T._held_out(spec, {"kp_N_per_m": 9e4, "kd_N_s_per_m": 5.4e3}, None)
    case = ho["cases"]["case1"]
    assert case["runs"] == 4 and case["not_held_by_requirement"]["design"] == 1
    assert case["failures"] >= 1 and sum(ho["iae_histogram"]["counts"]) == 4
