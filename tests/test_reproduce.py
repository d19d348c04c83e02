"""Scenarios, the full metric set, verdicts and `maglev reproduce` end to end."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import maglev_control as mc
from conftest import make_result
from maglev_control import metrics
from maglev_control.reproduce import reproduce, verdict
from maglev_control.scenario import Scenario, ScenarioError, load_scenario, shipped_scenarios


def test_integral_metrics_on_an_exponential():
    tau, step, T = 0.1, 0.0075, 2.0
    t = np.linspace(0, T, 400001)
    r = make_result(t, 0.0085 + step * np.exp(-t / tau), 0.0085, current=np.full_like(t, 10.0))
    assert metrics.iae(r) == pytest.approx(step * tau * (1 - math.exp(-T / tau)), rel=1e-8)
    assert metrics.ise(r) == pytest.approx(step**2 * tau / 2 * (1 - math.exp(-2 * T / tau)),
                                           rel=1e-8)
    assert metrics.rms_current(r) == pytest.approx(10.0)
    assert metrics.control_effort(r, 0.42) == pytest.approx(0.42 * 100.0 * T)
    # the second half of the run: the largest error there is at t = 1 s
    assert metrics.max_error_after_settling(r) == pytest.approx(step * math.exp(-1.0 / tau),
                                                                rel=1e-6)
    assert metrics.gap_fluctuation_percent(r) == pytest.approx(
        step * math.exp(-10.0) / 0.0085 * 100, rel=1e-6)
    lost = make_result(t, np.full_like(t, 0.0085), 0.0085, status="skid_contact")
    assert metrics.levitation_lost(lost) == {"lost": True, "status": "skid_contact",
                                             "time_s": T}
    assert metrics.gap_fluctuation_percent(lost) == math.inf


def test_control_effort_takes_the_runs_coil_resistance():
    """The default R is the run's plant's (its description in ``meta``), else Table 1's;
    an explicit R wins, a bad one is refused."""
    params = mc.ElectromagnetParams(coil_resistance_ohm=0.84)
    run = mc.simulate("pd", mc.PlantModel(params=params), duration_s=0.02, delay=1e-3)
    assert run.meta["plant"]["params"]["coil_resistance_ohm"] == 0.84
    i2 = float(np.trapezoid(run.current**2, run.time))
    assert metrics.control_effort(run) == pytest.approx(0.84 * i2, rel=1e-12)
    assert metrics.control_effort(run, 0.42) == pytest.approx(0.42 * i2, rel=1e-12)
    t = np.linspace(0.0, 1.0, 101)
    bare = make_result(t, np.full_like(t, 0.0085), 0.0085, current=np.full_like(t, 2.0))
    assert metrics.control_effort(bare) == pytest.approx(metrics.TABLE1_RESISTANCE_OHM * 4.0)
    with pytest.raises(mc.ParameterError, match="resistance_ohm"):
        metrics.control_effort(bare, -1.0)


def test_verdict_rules():
    assert verdict(2.10, 2.3) == "yes" and verdict(2.10, 3.0) == "partly"
    assert verdict(2.10, 4.0) == "no" and verdict(2.10, math.inf) == "no"
    assert verdict(0.0, 0.5) == "yes" and verdict(0.0, 3.0) == "partly"
    assert verdict(("<", 0.01), 0.005) == "yes" and verdict(("<", 0.01), 0.015) == "partly"
    assert verdict((">", 3.5), 4.0) == "yes" and verdict((">", 3.5), 1.0) == "no"
    assert verdict("unstable", 0.2, lost=True) == "yes"
    assert verdict("unstable", 0.2, lost=False) == "no"
    assert verdict(True, True) == "yes" and verdict(False, True) == "no"
    assert verdict(None, 1.0) == "n/a"


def _write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_scenario_validation_names_file_key_and_range(tmp_path):
    with pytest.raises(ScenarioError, match=r"s\.toml: unknown key 'plant\.masss'"):
        load_scenario(_write(tmp_path, 'name = "x"\n[plant]\nmasss = 3\n'))
    with pytest.raises(ScenarioError, match=r"'simulation\.dt_s' must be a number"):
        load_scenario(_write(tmp_path, 'name = "x"\n[simulation]\ndt_s = "fast"\n'))
    with pytest.raises(ScenarioError, match=r"'delay\.load' = 1\.5 is out of range \[0, 0\.999\]"):
        load_scenario(_write(tmp_path, 'name = "x"\n[delay]\nmodel = "can"\nload = 1.5\n'))
    with pytest.raises(ScenarioError, match=r"'plant\.input' must be one of"):
        load_scenario(_write(tmp_path, 'name = "x"\n[plant]\ninput = "steam"\n'))
    with pytest.raises(ScenarioError, match="missing required key 'name'"):
        load_scenario(_write(tmp_path, "seed = 1\n"))
    with pytest.raises(ScenarioError, match="does not take"):
        load_scenario(_write(tmp_path, 'name = "x"\n[delay]\nmodel = "constant"\nload = 0.5\n'))
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(_write(tmp_path, "name = \n"))
    with pytest.raises(ScenarioError, match="dt_s"):  # engine-level check surfaces too
        load_scenario(_write(tmp_path, 'name = "x"\n[simulation]\ndt_s = 3e-5\n'))
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ValueError):  # a builtin subclass
        Scenario.from_dict({"name": "x", "seed": -1})


def test_paper_a2_draw_is_recorded_and_seeded():
    a = load_scenario("case1")
    b = Scenario.from_dict(dict(a.data, seed=a.seed))
    assert a.a2_draw == b.a2_draw
    ra, rb = a.a2_draw
    assert a.plant.state_delay.matrix[0, 0] == pytest.approx(0.03 * ra)
    assert a.plant.state_delay.matrix[1, 1] == pytest.approx(0.001 * rb)
    assert 1 <= ra <= 10 and 1 <= rb <= 20
    other = Scenario.from_dict(dict(a.data, seed=a.seed + 1))
    assert other.describe()["a2_draw"]["randi10"] >= 1


@pytest.mark.parametrize("name", shipped_scenarios())
def test_each_shipped_scenario_runs_a_smoke_version(name):
    sc = load_scenario(name)
    r = mc.simulate_batch([sc.run_spec()], sc.grid(duration_s=0.05))[0]
    assert r.status == "completed"
    assert len(r.time) > 100 and np.all(np.isfinite(r.gap))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The quick study without the real-time bench: these tests run beside other
    workers' tests, and the bench's nodes are held to deadlines (seen: a fresh-clone CI
    run whose ARC bench run started 72 ms late and was landed by the watchdog); the
    bench's section has a real-time test of its own below."""
    out = tmp_path_factory.mktemp("repro")
    return reproduce(out, quick=True, quiet=True, bench=False)


def test_reproduce_writes_every_promised_file(study):
    out = study.out
    names = ["table2.md", "table2.csv", "table2.json", "report.md", "report.html",
             "sweep_bus_load.png", "sweep_delay.png", "noise_chattering.png",
             "overlay_case1.png", "overlay_case2.png"]
    names += [f"fig_{c}_{k}.png" for c in ("case1", "case2") for k in
              ("pid", "smc", "arc", "arc-paper")]
    for n in names:
        assert (out / n).stat().st_size > 0, n
    html = (out / "report.html").read_text()
    pngs = sorted(out.glob("*.png"))
    assert html.count("data:image/png;base64,") == len(pngs)
    assert "<img" in html and "src=\"fig_" not in html  # embedded, not linked
    md = (out / "report.md").read_text()
    for word in ("Interpretations", "Units of the ARC gains", "PID structure", "SMC surface",
                 "Initial gap", "Disturbance", "CAN settings", "Q and J", "K3"):
        assert word in md
    assert "NOT reproduced" in md or "not reproduced" in md


@pytest.mark.realtime
def test_report_has_the_bench_section(tmp_path):
    """The study with the bench (one case, one controller, so that the bench's two runs
    are most of it), in the real-time part of the suite. A bench run that measured no
    loop must carry the bench's own diagnosis of a stall (its summary's warnings), and
    the report must then say that the outcome may be the machine's."""
    study = reproduce(tmp_path, quick=True, quiet=True, cases=(("case1", "case1", "paper"),),
                      controllers=(("pid", "pid"),), tuned=False)
    md = (study.out / "report.md").read_text()
    assert "## Bench: the hardware test, in software" in md
    for ctrl in ("pid", "arc"):
        assert (study.out / f"fig_bench_{ctrl}.png").stat().st_size > 0
        assert (study.out / "bench" / ctrl / "bench_trajectory.csv").exists()
        run = study.bench.runs[ctrl]
        assert run.timing["loop_latency"]["n"] > 0 or run.summary["warnings"], run.summary
        assert f"| {ctrl} | {run.summary['status']}" in md
    stalled = any(r.summary["warnings"] for r in study.bench.runs.values())
    assert ("may be this machine's load" in md) == stalled
    data = json.loads((study.out / "bench" / "bench_study.json").read_text())
    assert set(data["runs"]) == {"pid", "arc"} and data["settings"]["bus_load"] == 0.6


def test_a_bench_run_with_nothing_to_compare_is_reported_not_a_crash():
    """The progress line of a bench run that a stall ended before its first loop: no
    loop latency, no overlap with its replay (None in the comparison, NaN in the
    timing); before, formatting None ended the whole study."""
    from maglev_control.reproduce import _bench_line

    line = _bench_line("arc", "watchdog_landing", 0.07096, None, None)
    assert line == ("bench: arc watchdog_landing at 0.07 s; loop latency median n/a ms; "
                    "offline replay gap RMS diff n/a um")
    assert "median n/a ms" in _bench_line("arc", "completed", 2.0, math.nan, 1.0)
    assert _bench_line("pid", "completed", 2.0, 2.5e-4, 3.14159).endswith(
        "median 0.25 ms; offline replay gap RMS diff 3.14 um")


def test_table_numbers_are_the_metrics_of_the_runs(study):
    rows = json.loads((study.out / "table2.json").read_text())["rows"]
    assert len(rows) == len([k for k in study.runs if not k[1].endswith("-tuned")])
    for row in rows:
        r = study.runs[(row["case"], row["controller"])]
        m = metrics.performance_metrics(r)  # recomputed here, not read back
        ts = m["settling_time_s"]
        assert (row["time_s"] is None and not math.isfinite(ts)) or row["time_s"] == ts
        if row["case"] == "case1":
            assert row["error_mm"] == pytest.approx(m["steady_state_error_m"] * 1e3)
            assert row["overshoot_percent"] == pytest.approx(m["overshoot_percent"])
        else:
            fl = m["gap_fluctuation_percent"]
            assert (row["fluctuation_percent"] is None and not math.isfinite(fl)) or \
                row["fluctuation_percent"] == pytest.approx(fl)
        assert row["chattering"] == m["chattering"]


def test_reproduce_is_deterministic(study, tmp_path, capsys):
    again = reproduce(tmp_path, quick=True, quiet=False,
                      cases=(("case1", "case1", "paper"),), controllers=(("smc", "smc"),),
                      bench=False)
    a = study.runs[("case1", "smc")]
    b = again.runs[("case1", "smc")]
    np.testing.assert_array_equal(a.gap, b.gap)
    # its progress: one bar over the steps (the run, the tuned runs, figures, sweeps,
    # report), ending full, with the log lines on stderr beside it, none on stdout
    cap = capsys.readouterr()
    assert "reproduce: 100%" in cap.err and "5/5" in cap.err
    assert "[ 1/1] case1" in cap.err and "sweeps: bus load" in cap.err
    assert "case1" not in cap.out


def test_study_results_are_typed_and_written_as_they_are(study):
    """The study's parts are frozen dataclasses; the JSON files hold exactly their fields."""
    import dataclasses

    from maglev_control.reproduce import SweepPoint, Sweeps, Table2Row

    sw = study.sweeps
    assert isinstance(sw, Sweeps) and all(isinstance(r, Table2Row) for r in study.table)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sw.duration_s = 1.0
    for c, pts in sw.delay.items():
        assert all(isinstance(p, SweepPoint) for p in pts)
        assert [p.x for p in pts] == list(sw.delays_s)
        assert sw.critical_delay_s[c] == next((p.x for p in pts if p.lost), None)
    data = json.loads((study.out / "sweeps.json").read_text())
    assert set(data) == {f.name for f in dataclasses.fields(Sweeps)}
    assert data["delay"]["arc"][0]["x"] == sw.delay["arc"][0].x
    rows = json.loads((study.out / "table2.json").read_text())["rows"]
    from maglev_control.engine.result import json_safe

    assert rows == [json_safe(r.as_dict()) for r in study.table]


def test_table2_compares_the_settling_convention_the_papers_pair_needs():
    """The paper prints PID in Case 1 as 2.1 s with 0.248 mm of steady-state error:
    about the target (band 0.15 mm for the 7.5 mm lift) that run could never settle, so
    the row is compared about the final value — decided from the paper's numbers alone.
    The other rows keep the target convention; both figures appear in the table."""
    from maglev_control.report import table2_markdown
    from maglev_control.reproduce import PAPER_TABLE2, _table_rows, settling_convention

    step = 0.0075
    assert settling_convention(PAPER_TABLE2["case1"]["pid"], step) == "final"
    assert settling_convention(PAPER_TABLE2["case1"]["smc"], step) == "target"
    assert settling_convention(PAPER_TABLE2["case1"]["proposed"], step) == "target"
    assert all(settling_convention(v, step) == "target" for v in PAPER_TABLE2["case2"].values())
    # an offset run: never settled about the target, 2.0 s about its final value
    t = np.linspace(0.0, 5.0, 50001)
    xf = 0.0085 + 2.5e-4
    r = make_result(t, xf + (0.016 - xf) * np.exp(-t * math.log(50) / 2.0), 0.0085)
    m = metrics.performance_metrics(r)
    row = _table_rows("case1", "case1", "paper", "pid", "pid", m, step)
    assert row.time_convention == "final" and row.time_s == math.inf
    assert row.time_final_s == pytest.approx(2.0, abs=5e-3)  # the final window holds 1 um of tail
    assert row.v_time == verdict(2.10, row.time_final_s) == "yes"
    smc = _table_rows("case1", "case1", "paper", "smc", "smc", m, step)
    assert smc.time_convention == "target" and smc.v_time == "no"
    md = table2_markdown([row, smc])
    assert "2 s *(final value)* [about target: not settled]" in md
    assert "[final value: 2 s]" in md


def test_the_tuned_column_is_the_shipped_gains_run_on_each_case(study):
    """The third column: the gains `maglev tune table2-<controller>` produced (shipped),
    run on the paper's cases, its verdict from the specification's own requirements."""
    from maglev_control.reproduce import TUNED_CONTROLLERS, shipped_tuning
    from maglev_control.tune import load_spec

    tuning = shipped_tuning()
    assert set(tuning) == {c for c, _ in TUNED_CONTROLLERS}
    for ctrl, t in tuning.items():
        assert "our design" in t["label"] and t["name"] == f"table2-{ctrl}"
        reqs = {c.name: c.requirements for c in load_spec(f"table2-{ctrl}").cases}
        for case in ("case1", "case2", "case2-scaled", "case2-boarding"):
            run = study.runs[(case, f"{ctrl}-tuned")]
            used = run.meta["controller"]["params"]
            for k, v in t["controller_params"].items():
                assert list(np.atleast_1d(used[k])) == list(np.atleast_1d(v))  # exact
            m = metrics.performance_metrics(run)
            got = study.tuned[(case, ctrl)]
            assert (got.time_s == m["settling_time_s"]) or not (
                math.isfinite(got.time_s) or math.isfinite(m["settling_time_s"]))
            held = all(h for h, _ in reqs[case].checks(m).values())
            assert got.held == held
    beside = dict(TUNED_CONTROLLERS)
    for row in study.table:
        mine = [c for c, r in beside.items() if r == row.controller]
        if mine:
            assert row.tuned == study.tuned[(row.case, mine[0])].as_dict()
        else:
            assert row.tuned is None
    md = (study.out / "report.md").read_text()
    assert "## Tuned to the paper's specification (our design, not a reproduction)" in md
    assert "ours / tuned / paper" in md and "**What tuning achieves**" in md


def _chromium() -> str:
    import shutil

    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    assert exe, "chromium is missing: `make test` installs Debian's chromium package"
    return exe


def test_the_report_renders_in_a_real_browser(study):
    """report.html in headless Chromium: every image decodes, the tables and the table of
    contents are there, the quick run says it is one; a screenshot goes beside it."""
    import subprocess

    exe = _chromium()
    page = (study.out / "report.html").read_text()
    probe = study.out / "report_probe.html"  # the same page, plus a script that reports
    probe.write_text(page.replace("</body>", """<script>
window.addEventListener('load', () => {
  const imgs = [...document.images];
  const r = {images: imgs.length,
             loaded: imgs.filter(i => i.complete && i.naturalWidth > 0).length,
             tables: document.querySelectorAll('table').length,
             toc: document.querySelectorAll('nav a').length,
             broken_links: [...document.querySelectorAll('nav a')].filter(
                 a => !document.getElementById(a.getAttribute('href').slice(1))).length,
             captions: [...document.querySelectorAll('figcaption')].map(c => c.textContent),
             lang: document.documentElement.lang,
             viewport: !!document.querySelector('meta[name=viewport]'),
             quick_note: !!document.querySelector('.note')};
  const pre = document.createElement('pre'); pre.id = 'probe';
  pre.textContent = JSON.stringify(r); document.body.appendChild(pre);
});
</script></body>"""))
    flags = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
             "--virtual-time-budget=20000"]
    dom = subprocess.run([exe, *flags, "--dump-dom", probe.as_uri()], capture_output=True,
                         text=True, timeout=300)
    assert dom.returncode == 0, dom.stderr[-2000:]
    start = dom.stdout.index('<pre id="probe">') + len('<pre id="probe">')
    import html as htmllib

    r = json.loads(htmllib.unescape(dom.stdout[start:dom.stdout.index("</pre>", start)]))
    n_png = len(list(study.out.glob("*.png")))
    assert r["images"] == n_png and r["loaded"] == n_png
    assert r["tables"] >= 6 and r["toc"] >= 5 and r["broken_links"] == 0
    assert r["lang"] == "en" and r["viewport"] and r["quick_note"]
    assert all(not c.startswith(("fig_", "overlay_")) for c in r["captions"])  # real words
    shot = study.out / "report_screenshot.png"
    subprocess.run([exe, *flags, f"--screenshot={shot}", "--window-size=1280,4000",
                    (study.out / "report.html").as_uri()], capture_output=True, timeout=300,
                   check=True)
    assert shot.stat().st_size > 50_000


def test_a_node_that_starts_late_shows_a_stall_from_the_start():
    """The stall record counts the run's start (t = 0) as a node's first record: the
    controller of the CI run above ran its first tick at 72 ms (ticks 0, 72, 73, 74),
    the plant logged one sample at 71 ms; neither showed a stall before, so the run's
    watchdog landing carried no warning. A node on time from the start shows none."""
    from maglev_control.bench.result import STALL_WARN_S, _stalls

    T = 1e-3
    late = _stalls(np.array([0.072266736, 0.072730335, 0.073502974, 0.074501908, 0.0767]), T)
    assert late["max_s"] == pytest.approx(0.072266736 - T) and late["at_s"] == 0.0
    assert late["n_over_warn"] == 1
    one = _stalls(np.array([0.07096]), T)  # a single record: the pause before it
    assert one["max_s"] == pytest.approx(0.07096 - T) and one["at_s"] == 0.0
    on_time = _stalls((np.arange(200) + 0.5) * T, T)
    assert on_time["max_s"] < 1e-12 and on_time["n_over_warn"] == 0
    mid = (np.arange(200) + 0.5) * T
    mid[100:] += 0.03  # a 30 ms pause after tick 99
    st = _stalls(mid, T)
    assert st["max_s"] == pytest.approx(0.03) and st["at_s"] == pytest.approx(99.5 * T)
    assert st["max_s"] > STALL_WARN_S
    assert _stalls(np.array([]), T) == {"max_s": 0.0, "at_s": None, "n_over_warn": 0}


def test_the_bench_verdict_says_when_a_run_may_have_failed_for_the_machine():
    """The report's bench section: a run whose own records name a stall before it ended
    makes the hardware verdict say that its outcome may be the machine's load, and the
    stall is listed; the values it could not measure show as dashes, not a crash."""
    from maglev_control.report import _bench_text
    from maglev_control.reproduce import BENCH_SETTINGS, BenchRun, BenchStudy

    def run(status, t_end, warnings):
        return BenchRun(summary={"status": status, "t_end_s": t_end, "warnings": warnings,
                                 "jitter_p99_us": None, "missed_deadlines": 1},
                        compare={"gap_rms_diff_um": None}, metrics={},
                        timing={"loop_latency": {"n": 0}})

    w = ("the controller node was held off the CPU for 71 ms from t = 0 s, 50 ms before "
         "the run began landing (watchdog_landing): the outcome may be this machine's "
         "load, not the controller's")
    calm = BenchStudy(settings=dict(BENCH_SETTINGS), duration_s=2.0, figures=(),
                      runs={"pid": run("completed", 2.0, []), "arc": run("completed", 2.0, [])})
    md = "\n".join(_bench_text(calm))
    assert "**not reproduced** on this bench: both held the gap," in md
    assert "may be this machine's load" not in md and "Node stalls" not in md
    stalled = BenchStudy(settings=dict(BENCH_SETTINGS), duration_s=2.0, figures=(),
                         runs={"pid": run("completed", 2.0, []),
                               "arc": run("watchdog_landing", 0.07096, [w])})
    md = "\n".join(_bench_text(stalled))
    assert "PID held, ARC did not (but the bench's own records say that a run's outcome " \
           "may be this machine's load" in md
    assert f"- arc: {w}" in md
    assert "| arc | watchdog_landing (0.07 s) | — | — | — / — / — ms |" in md
