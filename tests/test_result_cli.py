"""Result export and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from maglev_control import simulate
from maglev_control.cli import main, parse_quantity


@pytest.fixture(scope="module")
def result():
    return simulate("pd", duration_s=0.2, delay=1e-3)


def test_exports_round_trip(result, tmp_path):
    df = result.to_pandas()
    assert list(df.columns[:4]) == ["time_s", "gap_m", "velocity_m_s", "current_A"]
    np.testing.assert_array_equal(df["gap_m"].to_numpy(), result.gap)
    csv = result.to_csv(tmp_path / "r.csv")
    back = np.genfromtxt(csv, delimiter=",", names=True)
    np.testing.assert_allclose(back["gap_m"], result.gap, rtol=1e-9)
    import pandas as pd

    pq = result.to_parquet(tmp_path / "r.parquet")
    np.testing.assert_array_equal(pd.read_parquet(pq)["current_A"].to_numpy(), result.current)
    png = tmp_path / "r.png"
    result.plot(png)
    assert png.stat().st_size > 10_000
    assert np.all(result.force >= 0.0)


def test_cli_simulate_writes_outputs(tmp_path, capsys):
    out = tmp_path / "pd"
    rc = main(["simulate", "--controller", "pd", "--delay", "1ms", "--duration", "0.3",
               "--dt", "1e-5", "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed"
    assert 0.0 < summary["settling_time_s"] < 0.3
    assert (out / "trajectory.csv").stat().st_size > 0
    assert (out / "trajectory.png").stat().st_size > 0
    assert "wrote" in capsys.readouterr().out


def test_cli_reports_bad_input(capsys):
    assert main(["simulate", "--controller", "nope", "--duration", "0.01"]) == 2
    assert "unknown controller" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["simulate", "--delay", "3 parsecs"])


def test_quantities_with_units():
    units = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
    assert parse_quantity("1ms", units, "s") == pytest.approx(1e-3)
    assert parse_quantity("250 us", units, "s") == pytest.approx(2.5e-4)
    assert parse_quantity("2e-3", units, "s") == pytest.approx(2e-3)


def test_cli_margin_and_design(tmp_path, capsys):
    assert main(["margin", "--controller", "pd", "--linear-only", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "linear delay margin (exact): 14.88" in out
    assert (tmp_path / "roots_pd.png").stat().st_size > 0
    assert (tmp_path / "stability_pd.png").stat().st_size > 0
    before = (tmp_path / "roots_pd.png").read_bytes()
    # the delayed-state study writes its own figures beside, not over, these
    assert main(["margin", "--controller", "pd", "--linear-only", "--delay-location", "state",
                 "--a2", "-30", "-5", "--out", str(tmp_path)]) == 0  # a finite margin
    assert (tmp_path / "roots_pd_state_delay.png").stat().st_size > 0
    assert (tmp_path / "stability_pd_state_delay.png").stat().st_size > 0
    assert (tmp_path / "roots_pd.png").read_bytes() == before
    assert main(["design"]) == 0
    assert "-76.577" in capsys.readouterr().out
    assert main(["design", "--units", "si", "--a2", "0.3", "0.02"]) == 1


def test_cli_sweep(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('name = "cli"\nscenario = "case1"\ncontroller = "pd"\nruns = 4\n'
                 'duration_s = 0.2\n[params.delay_s]\ndist = "uniform"\nlow = 0.0\n'
                 'high = 0.002\n')
    out = tmp_path / "o"
    assert main(["sweep", str(f), "--out", str(out)]) == 0
    assert "failures: 0" in capsys.readouterr().out
    for n in ("results.sqlite", "runs.csv", "summary.json", "histograms.png", "failures.png"):
        assert (out / n).stat().st_size > 0
    assert main(["sweep", str(f), "--out", str(out)]) == 2  # exists without --resume
    assert "--resume" in capsys.readouterr().err
    assert main(["sweep", str(f), "--out", str(out), "--resume"]) == 0


def test_cli_sweep_refuses_a_run_count_out_of_range(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('name = "cli"\nscenario = "case1"\ncontroller = "pd"\nruns = 4\n'
                 'duration_s = 0.2\n')
    for n in ("0", "-5"):
        assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--runs", n]) == 2
        assert f"--runs must be an integer in [1, 10000000], got {n}" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused before anything was written


def test_cli_first_hour_rough_edges(tmp_path, capsys):
    """issue 17: --version; a bare '--delay 1' (1 s) refused with the unit to write; a
    negative value after a flag explained; CAN options without --delay can refused."""
    import maglev_control as mc

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and f"maglev-control {mc.__version__}" in capsys.readouterr().out
    for argv, says in ((["simulate", "--delay", "1"], "write the unit: 1ms or 1s"),
                       (["simulate", "--delay", "-1ms"], "written --delay=-1ms"),
                       (["simulate", "--delay=-1ms"], "cannot be negative")):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2
        assert says in capsys.readouterr().err, argv
    assert main(["simulate", "--bus-load", "0.6", "--priority", "highest", "--duration",
                 "0.01", "--out", str(tmp_path / "a")]) == 2
    assert "--bus-load, --priority only apply with --delay can" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()
    # a small bare number is seconds, as before; a unit is always fine
    assert main(["simulate", "--delay", "0.001", "--duration", "0.01", "--out",
                 str(tmp_path / "b")]) == 0
    assert main(["simulate", "--delay", "can", "--bus-load", "0.5", "--duration", "0.01",
                 "--out", str(tmp_path / "c")]) == 0


@pytest.mark.parametrize("command", [["simulate", "--controller", "pd", "--duration", "0.01"],
                                     ["reproduce", "--quick", "--no-bench"],
                                     ["tune", "table2-pid", "--no-bench"]])
def test_an_output_path_that_cannot_be_a_directory_is_one_line_and_exit_2(tmp_path, capsys,
                                                                          command):
    f = tmp_path / "a-file"
    f.write_text("keep me")
    for out, what in ((f, "a file of that name exists"), (f / "sub", "is a file")):
        assert main(command + ["--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert what in err and "Traceback" not in err and err.count("\n") == 1
    assert f.read_text() == "keep me"  # nothing written over it


def test_a_reversed_range_is_refused(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["bench", "--extra-delay", "3ms..1ms", "--duration", "1"])
    assert ei.value.code == 2
    assert "low..high" in capsys.readouterr().err


def test_ctrl_c_in_a_sweep_says_what_is_kept_and_exits_130(tmp_path, monkeypatch, capsys):
    import maglev_control.sweep as sw

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sw, "run_sweep", interrupted)
    f = tmp_path / "s.toml"
    f.write_text('name = "x"\nscenario = "nominal"\ncontroller = "pd"\nruns = 4\n')
    assert main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 130
    err = capsys.readouterr().err
    assert "--resume" in err and "Traceback" not in err


def test_design_writes_the_figure_and_the_numbers_it_prints(tmp_path, capsys):
    assert main(["design", "--baselines", "--out", str(tmp_path)]) == 0
    d = json.loads((tmp_path / "design.json").read_text())
    assert (tmp_path / "poles.png").stat().st_size > 5000
    from maglev_control.design import design_arc

    ref = design_arc()
    assert np.allclose(d["K2"], ref.K2, rtol=1e-12)
    assert len(d["poles"]["ARC: A1 - B K2"]["re"]) == len(ref.closed_loop_poles)
    assert any(k.startswith("PID ") for k in d["poles"])


def test_compare_overlays_saved_runs_and_tabulates_their_step_metrics(tmp_path, capsys):
    import maglev_control as mc
    from maglev_control.metrics import step_info

    a, b = tmp_path / "pd", tmp_path / "pid"
    assert main(["simulate", "--controller", "pd", "--duration", "0.5", "--out", str(a)]) == 0
    assert main(["simulate", "--controller", "pid", "--duration", "0.5", "--format", "parquet",
                 "--out", str(b)]) == 0
    assert main(["compare", str(a), str(b), "--out", str(tmp_path / "c")]) == 0
    d = json.loads((tmp_path / "c" / "compare.json").read_text())
    assert [r["run"] for r in d["runs"]] == ["pd", "pid"]
    for row, f in zip(d["runs"], (a / "trajectory.csv", b / "trajectory.parquet"), strict=True):
        r = (mc.SimulationResult.from_csv(f) if f.suffix == ".csv"
             else mc.SimulationResult.from_parquet(f))
        si = mc.engine.result.json_safe(step_info(r))  # NaN (pid has not risen) -> null
        assert row["rise_time_s"] == si["rise_time_s"]
        assert row["overshoot_percent"] == si["overshoot_percent"]
        assert row["status"] == "completed"
    assert (tmp_path / "c" / "compare.png").stat().st_size > 10_000
    assert main(["compare", str(a), "--out", str(tmp_path / "c")]) == 2
    assert main(["compare", str(a), str(tmp_path / "nothing"), "--out", str(tmp_path / "c")]) == 2
    assert "no saved run" in capsys.readouterr().err


def test_a_missing_can_device_is_one_message_and_leaves_nothing(tmp_path, capsys):
    out = tmp_path / "bench-run"
    rc = main(["bench", "--interface", "socketcan", "--channel", "maglevtest0",
               "--duration", "1", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot open CAN interface 'socketcan'" in err
    assert "Traceback" not in err and err.count("error:") == 1
    assert not out.exists()  # no raw/ logs, no empty directory


def test_a_cold_kernel_cache_is_announced(tmp_path, capsys, monkeypatch):
    """The first compiled run of a version takes minutes: the CLI says so before it
    starts (and not for work that compiles nothing, such as a linear-only margin)."""
    from maglev_control.engine import _cache

    monkeypatch.setattr(_cache, "is_cold", lambda: True)
    assert main(["simulate", "--duration", "0.01", "--out", str(tmp_path / "s")]) == 0
    assert "compiling the simulation kernels" in capsys.readouterr().err
    assert main(["margin", "--controller", "pd", "--linear-only", "--out",
                 str(tmp_path / "m")]) == 0
    assert "compiling" not in capsys.readouterr().err
    monkeypatch.setattr(_cache, "is_cold", lambda: False)
    assert main(["simulate", "--duration", "0.01", "--out", str(tmp_path / "w")]) == 0
    assert "compiling" not in capsys.readouterr().err
