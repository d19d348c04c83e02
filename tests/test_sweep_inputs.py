"""Sweep and scenario files under bad input, the store under faults (issue 18 §2).

Every malformed file ends in the loader's own error naming the file and the key —
never a raw TypeError, OverflowError, IsADirectoryError, RecursionError or
UnicodeDecodeError; every value a sweep can draw is checked against the scenario
schema's ranges before any run; the store refuses what it cannot trust.
"""

from __future__ import annotations

import json
import math
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from maglev_control.scenario import Scenario, ScenarioError, load_scenario
from maglev_control.sweep import Sweep, SweepError, SweepStore, load_sweep, run_sweep

BASE = {"name": "t", "scenario": "case1", "controller": "pd", "runs": 4, "duration_s": 0.05,
        "params": {"delay_s": {"dist": "uniform", "low": 0.0, "high": 0.002}}}


def _with(**over):
    d = json.loads(json.dumps(BASE))
    for k, v in over.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    return d


@pytest.mark.parametrize("data, match", [
    (_with(params={"delay_s": {"dist": {"a": 1}}}), "dist' must be one of"),
    (_with(params={"delay_s": {"dist": "uniform", "low": "0", "high": 1e-3}}),
     "must be a number"),
    (_with(params={"delay_s": {"dist": "uniform", "low": -math.inf, "high": 1e-3}}),
     "out of range"),
    (_with(params={"delay_s": {"dist": "uniform", "low": 0.0, "high": math.inf}}),
     "out of range"),
    (_with(params={"delay_s": {"dist": "uniform", "low": 0.0, "high": 1e300}}),
     "outside the allowed"),
    (_with(scenario=""), "non-empty string"),
    (_with(failure_sse_m=math.nan), "failure_sse_m"),
    (_with(failure_sse_m=-1e-3), "failure_sse_m"),
    (_with(failure_sse_m=0.0), "failure_sse_m"),
    (_with(failure_sse_m="12"), "failure_sse_m' must be a number"),
    (_with(seed=True), "'seed' must be an integer"),
    (_with(duration_s=True), "'duration_s' must be a number"),
    (_with(record_every=True), "'record_every' must be an integer"),
    (_with(duration_s=1e300), "'duration_s' = 1e\\+300 is out of range"),
    (_with(duration_s=0.0), "out of range"),
    (_with(params={"gap_noise_m": {"dist": "normal", "mean": 1e300, "std": 1.0}}), "allowed"),
    (_with(params={"mass_offset_kg": {"dist": "uniform", "low": 0.0, "high": 1e300}}), "allowed"),
    (_with(params={"mass_offset_kg": {"dist": "constant", "value": -500.0}}), "mass"),
    (_with(params={"controller.kp_N_per_m": {"dist": "constant", "value": 1e300}}), "allowed"),
    (_with(params={"gap_noise_m": {"dist": "normal", "mean": 1e-5, "std": 2e-3, "min": 0.0}}),
     "give min and max"),
    (_with(params={"gap_noise_m": {"dist": "normal", "mean": 1e-5, "std": 1e-6, "min": 2e-5,
                                   "max": 1e-5}}), "min \\(2e-05\\) must be <= max"),
])
def test_what_the_fuzzing_pass_found_is_refused_with_the_key(data, match):
    with pytest.raises(SweepError, match=match):
        Sweep.from_dict(data, "f.toml")


def test_an_unknown_controller_in_a_scenario_is_the_files_fault():
    """Found by the fuzzing below: ``[controller] name = ""`` raised UnknownNameError."""
    d = json.loads(json.dumps(load_scenario("case1").data))
    d["controller"] = {"name": ""}
    with pytest.raises(ScenarioError, match="s.toml: unknown controller ''"):
        Scenario.from_dict(d, "s.toml")


def test_the_shipped_example_and_a_bounded_normal_still_load():
    ok = _with(params={"gap_noise_m": {"dist": "normal", "mean": 1e-5, "std": 5e-6,
                                       "min": 0.0}})
    assert Sweep.from_dict(ok).params["gap_noise_m"]["dist"] == "normal"
    root = Path(__file__).resolve().parent.parent
    assert load_sweep(root / "examples" / "sweep_arc.toml").runs == 200


def test_files_that_cannot_be_read_as_toml_name_the_file(tmp_path):
    for loader, err in ((load_sweep, SweepError), (load_scenario, ScenarioError)):
        with pytest.raises(err, match="is a directory"):
            loader(tmp_path)
        bad = tmp_path / "latin1.toml"
        bad.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
        with pytest.raises(err, match="not UTF-8"):
            loader(bad)
        deep = tmp_path / "deep.toml"
        deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
        with pytest.raises(err, match="nested too deeply|not valid TOML"):
            loader(deep)
    bom = tmp_path / "bom.toml"  # a byte-order mark is accepted
    bom.write_bytes(b"\xef\xbb\xbf" + b'name = "t"\nscenario = "case1"\ncontroller = "pd"\n'
                    b'runs = 2\n')
    assert load_sweep(bom).runs == 2


_values = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
                    st.lists(st.integers(-5, 5), max_size=3),
                    st.dictionaries(st.sampled_from(["dist", "low", "a"]), st.integers(),
                                    max_size=2))


# derandomized: the same examples every run (a fuzz test must not be flaky; widen the
# search by raising max_examples locally)
@settings(max_examples=120, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(["name", "scenario", "controller", "runs", "seed", "duration_s",
                            "failure_sse_m", "record_every", "params", "description",
                            "p.dist", "p.low", "p.high", "p.mean", "p.std", "p.values",
                            "p.value"]),
       value=_values)
def test_any_mutated_sweep_file_loads_or_raises_a_sweep_error(key, value):
    d = _with()
    if key.startswith("p."):
        d["params"] = {"delay_s": {"dist": "uniform", "low": 0.0, "high": 0.002,
                                   key[2:]: value}}
    else:
        d[key] = value
    try:
        Sweep.from_dict(d, "f.toml")
    except SweepError:
        pass


@settings(max_examples=80, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(section=st.sampled_from(["plant", "initial", "delay", "sensor", "simulation",
                                "controller", "target", "disturbance"]),
       key=st.sampled_from(["gap_m", "mass_offset_kg", "model", "delay_s", "duration_s",
                            "name", "params", "gap_noise_m", "record_every", "kind"]),
       value=_values)
def test_any_mutated_scenario_loads_or_raises_a_scenario_error(section, key, value):
    d = json.loads(json.dumps(load_scenario("case1").data))
    d.setdefault(section, {})
    if isinstance(d[section], dict):
        d[section][key] = value
    try:
        Scenario.from_dict(d, "s.toml")
    except ScenarioError:
        pass


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(raw=st.binary(max_size=200))
def test_any_bytes_as_a_sweep_file_load_or_raise_a_sweep_error(raw, tmp_path_factory):
    f = tmp_path_factory.mktemp("fz") / "s.toml"
    f.write_bytes(raw)
    try:
        load_sweep(f)
    except SweepError:
        pass


# ---- the store ----------------------------------------------------------------------


def test_a_damaged_or_empty_store_is_refused_with_what_is_wrong(tmp_path):
    sw = Sweep.from_dict(_with())
    empty = tmp_path / "empty.sqlite"
    empty.write_bytes(b"")
    with pytest.raises(SweepError, match="is empty"):
        SweepStore(empty, sw, resume=True)
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not a database at all" * 100)
    with pytest.raises(SweepError, match="not a readable sweep store"):
        SweepStore(junk, sw, resume=True)
    good = run_sweep(sw, tmp_path / "ok", progress=False)
    data = good.read_bytes()
    cut = tmp_path / "cut" / "results.sqlite"
    cut.parent.mkdir()
    cut.write_bytes(data[:len(data) // 2])  # a truncated copy
    with pytest.raises(SweepError, match="sweep store|rows"):
        s = SweepStore(cut, sw, resume=True)
        s.done()


def test_one_process_per_store(tmp_path):
    sw = Sweep.from_dict(_with())
    first = SweepStore(tmp_path / "r.sqlite", sw, resume=False)
    with pytest.raises(SweepError, match="in use by another sweep process"):
        SweepStore(tmp_path / "r.sqlite", sw, resume=True)
    first.close()
    SweepStore(tmp_path / "r.sqlite", sw, resume=True).close()  # free again


def test_a_resume_refuses_an_edited_base_scenario(tmp_path):
    sc = tmp_path / "mine.toml"
    text = Path(load_scenario("case1").path).read_text()
    sc.write_text(text)
    sw = Sweep.from_dict(_with(scenario=str(sc)))
    run_sweep(sw, tmp_path / "o", progress=False, stop_after_blocks=1, block_size=2)
    sc.write_text(text.replace("seed = ", "seed = 1", 1) if "seed = " in text else
                  text + "\n# edited\n[target]\ngap_m = 0.009\n")
    sw2 = Sweep.from_dict(_with(scenario=str(sc)))
    with pytest.raises(SweepError, match="base scenario"):
        run_sweep(sw2, tmp_path / "o", resume=True, progress=False)


def test_the_store_key_covers_the_resolved_delay_model(monkeypatch):
    """Two sweeps whose files and scenario are the same but whose delay model resolves
    differently (a library default changed between a run and --resume) get different
    store digests; the same resolution gives the same digest."""
    from maglev_control.canbus import CanBusDelay

    data = {"name": "k", "scenario": "case1", "runs": 4,
            "params": {"bus_load": {"dist": "uniform", "low": 0.3, "high": 0.9}}}
    first = Sweep.from_dict(data).digest
    assert Sweep.from_dict(data).digest == first
    described = CanBusDelay.describe
    monkeypatch.setattr(CanBusDelay, "describe",
                        lambda self: {**described(self), "drift_ppm": 0.0})
    assert Sweep.from_dict(data).digest != first


def test_a_killed_sweep_resumes_to_the_same_results(tmp_path):
    """SIGKILL a sweep process once a block is stored; ``resume`` completes it, and every
    stored value equals an uninterrupted run's."""
    f = tmp_path / "s.toml"
    f.write_text('name = "k"\nscenario = "case1"\ncontroller = "pd"\nruns = 12\n'
                 'duration_s = 0.05\n[params.delay_s]\ndist = "uniform"\nlow = 0.0\n'
                 'high = 0.002\n')
    out = tmp_path / "killed"
    code = ("import sys, time; from maglev_control.sweep import load_sweep, run_sweep\n"
            "import maglev_control.sweep as S\n"
            "orig = S.SweepStore.write\n"
            "def slow(self, rows):\n    orig(self, rows); time.sleep(0.5)\n"
            "S.SweepStore.write = slow\n"
            f"run_sweep(load_sweep({str(f)!r}), {str(out)!r}, block_size=2, progress=False)\n")
    proc = subprocess.Popen([sys.executable, "-c", code])
    store = out / "results.sqlite"
    deadline = time.monotonic() + 120
    n = 0
    while time.monotonic() < deadline and proc.poll() is None:
        if store.exists():
            try:
                with sqlite3.connect(f"file:{store}?mode=ro", uri=True) as db:
                    n = db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
            except sqlite3.DatabaseError:
                n = 0
            if n >= 2:
                break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 2 <= n < 12, n  # killed part-way
    sw = load_sweep(f)
    run_sweep(sw, out, resume=True, progress=False)
    ref = run_sweep(sw, tmp_path / "whole", progress=False)
    rows = {}
    for path in (store, ref):
        with sqlite3.connect(path) as db:
            rows[path] = db.execute("SELECT idx, params, metrics FROM runs ORDER BY idx").fetchall()
    assert len(rows[store]) == 12 and rows[store] == rows[ref]


# ---- the summary in streaming form (a 10-million-run store never sits in memory) ----------
def _synthetic_rows(n, seed=5):
    import numpy as np

    rng = np.random.default_rng(seed)
    for k in range(n):
        failed = bool(rng.random() < 0.1)
        m = {"failed": failed, "settling_time_s": None if failed else float(rng.gamma(3.0)),
             "overshoot_percent": float(rng.normal(5, 2)),
             "steady_state_error_m": math.inf if k % 97 == 0 else float(rng.random() * 1e-4),
             "peak_current_A": float(rng.integers(10, 20)),  # ties: percentiles on equal values
             "chattering_hf_rms_A": None}
        yield k, {"delay_s": float(rng.random())}, m


def test_the_streamed_summary_equals_numpy_on_the_same_rows():
    import numpy as np

    from maglev_control.sweep import SUMMARY_METRICS, summarize

    rows = list(_synthetic_rows(3001))
    s = summarize(iter(rows))
    assert s["runs"] == 3001 and s["failures"] == sum(m["failed"] for _, _, m in rows)
    for key in SUMMARY_METRICS:
        v = np.array([m[key] for _, _, m in rows if m[key] is not None], float)
        v = v[np.isfinite(v)]
        st = s["metrics"][key]
        if not v.size:
            assert st == {"n": 0}
            continue
        assert st["n"] == v.size
        for name, want in (("mean", v.mean()), ("std", v.std()), ("min", v.min()),
                           ("max", v.max()), ("p05", np.percentile(v, 5)),
                           ("p50", np.median(v)), ("p95", np.percentile(v, 95))):
            assert st[name] == pytest.approx(want, rel=1e-12, abs=1e-300), (key, name)


def test_the_summary_reads_rows_once_without_holding_them():
    import tracemalloc

    from maglev_control.sweep import summarize

    tracemalloc.start()
    s = summarize(_synthetic_rows(150_000))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert s["runs"] == 150_000
    # the rows as a list of dicts alone take about 150 MB; the summary's buffers ~10 MB
    assert peak < 40e6, peak


def test_a_store_streams_its_rows_in_order(tmp_path):
    from maglev_control.sweep import write_runs_csv

    sw = Sweep.from_dict(_with(runs=50))
    store = SweepStore(tmp_path / "s.sqlite", sw, resume=False)
    rows = list(_synthetic_rows(50))
    store.write(rows[::-1])
    it = store.iter_rows(batch=7)
    assert next(it)[0] == 0  # a generator: nothing is read before it is asked for
    assert [k for k, _, _ in store.iter_rows(batch=7)] == list(range(50))
    assert store.count() == 50
    path = write_runs_csv(store.iter_rows, tmp_path / "runs.csv")  # read twice
    lines = path.read_text().splitlines()
    assert len(lines) == 51 and lines[0].startswith("run,delay_s,")
    store.close()


def test_a_long_sweep_states_its_estimate_after_the_first_block():
    from maglev_control.sweep import _first_estimate

    line = _first_estimate(1000, 2.0, 9_999_000)  # 500 runs/s
    assert "about 5.6 h" in line and "--resume" in line
    assert "--resume" not in _first_estimate(1000, 2.0, 5_000)  # 10 s: no advice


def test_the_streamed_histograms_draw_a_metric_every_run_shares(tmp_path):
    from maglev_control.plotting import plot_sweep_histograms

    rows = [(k, {}, {"failed": False, "settling_time_s": 1e6, "overshoot_percent": 0.0,
                     "steady_state_error_m": 1e-5 * k, "peak_current_A": 12.0})
            for k in range(5)]
    plot_sweep_histograms(iter(rows), tmp_path / "h.png", ranges={
        "settling_time_s": (1e6, 1e6), "overshoot_percent": (0.0, 0.0),
        "steady_state_error_m": (0.0, 4e-5), "peak_current_A": (12.0, 12.0)})
    assert (tmp_path / "h.png").stat().st_size > 1000
