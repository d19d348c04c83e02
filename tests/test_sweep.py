"""Monte Carlo sweeps: files, determinism, resume, executors."""

from __future__ import annotations

import sqlite3

import pytest

from maglev_control.sweep import (
    Sweep,
    SweepError,
    SweepStore,
    load_sweep,
    run_sweep,
    summarize,
    wilson_interval,
)

BASE = {
    "name": "t", "scenario": "case1", "controller": "pd", "runs": 12, "seed": 3,
    "duration_s": 0.3,
    "params": {
        "mass_offset_kg": {"dist": "uniform", "low": -10.0, "high": 10.0},
        "delay_s": {"dist": "uniform", "low": 0.0, "high": 0.02},
        "gap_noise_m": {"dist": "normal", "mean": 5e-6, "std": 2e-6, "min": 0.0},
        "a2": {"dist": "paper"},
        "controller.kp_N_per_m": {"dist": "loguniform", "low": 5e4, "high": 2e5},
    },
}


def _rows(path):
    db = sqlite3.connect(path)
    out = list(db.execute("SELECT idx, params, metrics FROM runs ORDER BY idx"))
    db.close()
    return out


@pytest.fixture(scope="module")
def sweep():
    return Sweep.from_dict(BASE)


@pytest.fixture(scope="module")
def reference(sweep, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    return _rows(run_sweep(sweep, out, block_size=4, progress=False))


def test_draws_are_a_function_of_the_index(sweep):
    assert sweep.draw(5) == sweep.draw(5)
    assert sweep.draw(5) != sweep.draw(6)
    d = sweep.draw(2)
    assert -10 <= d["mass_offset_kg"] <= 10 and 0 <= d["delay_s"] <= 0.02
    assert 5e4 <= d["controller.kp_N_per_m"] <= 2e5 and d["gap_noise_m"] >= 0
    assert 1 <= d["a2"][0] <= 10 and 1 <= d["a2"][1] <= 20
    spec = sweep.build(2)
    assert spec.plant.mass_offset_kg == d["mass_offset_kg"]
    assert spec.controller.params["kp_N_per_m"] == d["controller.kp_N_per_m"]
    assert spec.delay.constant_value == d["delay_s"]


def test_every_run_is_stored_with_params_and_metrics(reference):
    assert [r[0] for r in reference] == list(range(12))
    assert all('"status"' in r[2] for r in reference)


def test_interrupted_sweep_resumes_to_the_same_results(sweep, reference, tmp_path):
    run_sweep(sweep, tmp_path, block_size=4, progress=False, stop_after_blocks=1)
    assert len(_rows(tmp_path / "results.sqlite")) == 4
    seen = []
    run_sweep(sweep, tmp_path, block_size=4, resume=True,
              progress=lambda d, n: seen.append(d))
    assert seen[0] == 4 and seen[-1] == 12  # the resumed part only computes the rest
    assert _rows(tmp_path / "results.sqlite") == reference
    with pytest.raises(SweepError, match="--resume"):
        run_sweep(sweep, tmp_path, progress=False)
    other = Sweep.from_dict(dict(BASE, seed=4))
    with pytest.raises(SweepError, match="another sweep"):
        run_sweep(other, tmp_path, resume=True, progress=False)


def test_local_processes_give_identical_results(sweep, reference, tmp_path):
    path = run_sweep(sweep, tmp_path, block_size=4, executor="processes", workers=2,
                     progress=False)
    assert _rows(path) == reference


def test_dask_cluster_gives_identical_results(sweep, reference, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  # None still serves the dashboard on port 8787
                                  # (taken when two suites run at once): a free one
                                  dashboard_address="127.0.0.1:0", protocol="tcp://",
                                  host="127.0.0.1") as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        path = run_sweep(sweep, tmp_path, block_size=4, executor="dask",
                         scheduler=cluster.scheduler_address, progress=False)
    assert _rows(path) == reference


def test_summary_and_interval(sweep, reference, tmp_path):
    store = SweepStore(tmp_path / "x.sqlite", sweep, resume=False)
    import json

    store.write([(k, json.loads(p), json.loads(m)) for k, p, m in reference])
    s = summarize(store.rows())
    store.close()
    assert s["runs"] == 12
    assert 0 <= s["failure_ci95"][0] <= s["failure_probability"] <= s["failure_ci95"][1] <= 1
    lo, hi = wilson_interval(0, 100)
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.03699, abs=1e-4)
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)


@pytest.mark.parametrize("change,match", [
    ({"runs": 0}, "'runs' must be an integer"),
    ({"params": {"masss": {"dist": "uniform", "low": 0, "high": 1}}}, "unknown parameter"),
    ({"params": {"bus_load": {"dist": "gamma"}}}, "dist' must be one of"),
    ({"params": {"bus_load": {"dist": "uniform", "low": 0.9, "high": 0.3}}}, "low"),
    ({"params": {"bus_load": {"dist": "uniform", "low": 0.3}}}, "needs"),
    ({"params": {"a2": {"dist": "uniform", "low": 0, "high": 1}}}, "paper"),
    ({"params": {"delay_min_s": {"dist": "constant", "value": 0.001}}}, "both"),
    ({"colour": "red"}, "unknown key 'colour'"),
    ({"scenario": "case9"}, "case9"),
    ({"params": {"controller.kq": {"dist": "constant", "value": 1.0}}}, "kq"),
    ({"params": {"traffic_seed": {"dist": "uniform", "low": 0, "high": 9}}},
     "takes an integer distribution"),
    ({"params": {"traffic_seed": {"dist": "integers", "low": 0.5, "high": 9}}},
     "traffic_seed.low' must be an integer"),
    ({"params": {"traffic_seed": {"dist": "choice", "values": [1, 2.5]}}},
     "traffic_seed.values' must be an integer"),
    ({"params": {"traffic_seed": {"dist": "integers", "low": -1, "high": 9}}},
     "outside the allowed \\[0,"),
    ({"params": {"traffic_seed": {"dist": "integers", "low": 0, "high": 9},
                 "delay_s": {"dist": "constant", "value": 0.001}}}, "does not go with delay_s"),
    ({"scenario": "nominal",
      "params": {"traffic_seed": {"dist": "constant", "value": 1}}}, "needs a CAN delay"),
])
def test_bad_sweep_files(change, match):
    with pytest.raises(SweepError, match=match):
        Sweep.from_dict(dict(BASE, **change))


def test_a_drawn_traffic_seed_gives_each_run_its_own_background_and_keeps_the_bus():
    """params.traffic_seed (integers low..high, both included) sets the CAN model's
    background set per run; every other setting of the scenario's bus stays, with or
    without a drawn load."""
    from maglev_control.scenario import load_scenario

    bus = load_scenario("case1").delay_model()
    for extra in ({}, {"bus_load": {"dist": "uniform", "low": 0.3, "high": 0.9}}):
        sw = Sweep.from_dict({"name": "ts", "scenario": "case1", "runs": 400, "seed": 5,
                              "params": {"traffic_seed": {"dist": "integers", "low": 2,
                                                          "high": 4}, **extra}})
        seeds = set()
        for k in range(60):
            p = sw.draw(k)
            d = sw.build_from(p).delay
            assert isinstance(p["traffic_seed"], int) and d.traffic_seed == p["traffic_seed"]
            want = {**bus.describe(), "traffic_seed": p["traffic_seed"]}
            if extra:
                want["target_load"] = p["bus_load"]
            assert d.describe() == want
            seeds.add(p["traffic_seed"])
        assert seeds == {2, 3, 4}
        assert sw.build_from(sw.draw(0)).delay.messages(1e-3)[1] != \
            sw.build_from(sw.draw(next(k for k in range(60) if sw.draw(k)["traffic_seed"]
                                       != sw.draw(0)["traffic_seed"]))).delay.messages(1e-3)[1]
    top = 2**63 - 1  # the largest seed the schema allows (an exact bound: not a float's)
    sw = Sweep.from_dict({"name": "ts", "scenario": "case1", "runs": 3,
                          "params": {"traffic_seed": {"dist": "integers", "low": top - 1,
                                                      "high": top}}})
    assert {sw.draw(k)["traffic_seed"] for k in range(40)} == {top - 1, top}
    with pytest.raises(SweepError, match="outside the allowed"):
        Sweep.from_dict({"name": "ts", "scenario": "case1", "runs": 3,
                         "params": {"traffic_seed": {"dist": "integers", "low": 0,
                                                     "high": top + 1}}})


def test_load_sweep_from_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('name = "x"\nscenario = "case1"\ncontroller = "pd"\nruns = 3\n'
                 '[params.delay_s]\ndist = "constant"\nvalue = 0.001\n')
    assert load_sweep(f).runs == 3
    f.write_text("name = ")
    with pytest.raises(SweepError, match="not valid TOML"):
        load_sweep(f)


@pytest.mark.parametrize("block_size", [None, 1, 5])
def test_block_size_does_not_change_results(sweep, reference, tmp_path, block_size):
    """Blocks decide how runs share a batch (shared or per-run delays, chunk sizes):
    the stored results must not depend on it."""
    small = Sweep.from_dict(dict(BASE, runs=6)) if block_size == 1 else sweep
    rows = _rows(run_sweep(small, tmp_path, block_size=block_size, progress=False))
    assert rows == reference[:len(rows)]


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_bad_block_size_is_refused(sweep, tmp_path, bad):
    with pytest.raises(SweepError, match="block_size"):
        run_sweep(sweep, tmp_path, block_size=bad, progress=False)
    assert not (tmp_path / "results.sqlite").exists()


def test_pool_executors_submit_blocks_as_they_are_needed_not_the_whole_plan():
    """A 10-million-run plan must not be materialised: the window of blocks in flight
    stays bounded while the blocks are consumed lazily, and every block comes back."""
    from concurrent.futures import Future

    from maglev_control import sweep as sw

    consumed = []

    def plan():
        for k in range(1000):
            consumed.append(k)
            yield [k]

    live_max = [0]
    live = set()

    def submit(b):
        f = Future()
        f.set_result([(b[0], {}, {})])
        live.add(f)
        live_max[0] = max(live_max[0], len(live))
        return f

    def wait_some(futs):
        f = next(iter(futs))
        live.discard(f)
        # before a block finishes, the plan has been read only as far as the window
        assert len(consumed) <= 1000 and len(consumed) - out_count[0] <= 4
        return {f}

    out_count = [0]
    got = []
    for rows in sw._windowed(submit, plan(), 4, wait_some):
        got.extend(r[0] for r in rows)
        out_count[0] += 1
    assert sorted(got) == list(range(1000))
    assert live_max[0] == 4


def test_blocks_are_small_enough_for_the_bar_to_move_and_the_rate_is_real(sweep, tmp_path,
                                                                           capsys):
    from maglev_control.sweep import default_block_size

    assert default_block_size(200, cores=2) == 32  # the shipped 200-run example: 7 blocks
    assert default_block_size(100_000, cores=2) == 256  # large sweeps keep 128 per core
    assert default_block_size(10, cores=1) == 16
    run_sweep(sweep, tmp_path, block_size=4)  # progress=True: the bar on stderr
    err = capsys.readouterr().err
    assert "12/12" in err and ("run/s" in err or "s/run" in err) and "inf" not in err
    assert "first block: 4 runs" in err
