"""Results as a notebook and pandas see them: short reprs, HTML, tables, files read back,
figures that leave the user's matplotlib backend alone."""

import math
import subprocess
import sys

import numpy as np
import pytest

import maglev_control as mc
from maglev_control.engine.result import SimulationResult


@pytest.fixture(scope="module")
def run():
    return mc.simulate("pd", duration_s=0.4)


def test_a_result_shows_as_a_short_line_and_a_small_table(run):
    text = repr(run)
    assert len(text) < 300 and "status=completed" in text and "settling=" in text
    h = run._repr_html_()
    assert h.startswith("<table>") and "pd" in h and len(h) < 2000


def test_a_batch_is_one_row_per_run_with_what_differs(run):
    specs = [mc.RunSpec(controller=mc.get_controller("pd", kp_N_per_m=k)) for k in (8e4, 9e4,
                                                                                    1e5)]
    br = mc.simulate_batch(specs, mc.TimeGrid(duration_s=0.4))
    assert repr(br).startswith("BatchResult(3 runs: 3 completed")
    df = br.to_pandas()
    assert len(df) == 3
    assert list(df["controller.params.kp_N_per_m"]) == [8e4, 9e4, 1e5]
    assert "seed" not in df.columns  # the same in every run: not a column
    for k in range(3):  # the metrics are the run's own
        assert df["settling_time_s"][k] == mc.metrics.settling_time(br[k])
    assert "<table" in br._repr_html_()


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_files_read_back_as_results_whose_metrics_agree(run, tmp_path, fmt):
    path = tmp_path / f"r.{fmt}"
    getattr(run, f"to_{fmt}")(path)
    back = getattr(SimulationResult, f"from_{fmt}")(path)
    if fmt == "csv":  # a CSV has no status: unknown, not ok, unless it is given
        assert back.status == "unknown" and not back.ok
        assert mc.metrics.settling_time(back) == math.inf
        back = SimulationResult.from_csv(path, status="completed")
    tol = 0.0 if fmt == "parquet" else 1e-9  # the CSV keeps 10 significant digits
    for name in ("time", "gap", "velocity", "current", "command", "delay"):
        np.testing.assert_allclose(getattr(back, name), getattr(run, name), rtol=tol, atol=0)
    assert back.reference == run.reference and back.status == run.status
    assert back.force_constant == pytest.approx(run.force_constant, rel=1e-8)
    assert mc.metrics.settling_time(back) == pytest.approx(mc.metrics.settling_time(run),
                                                           abs=1e-12)
    assert sorted(back.signals) == sorted(run.signals)
    if fmt == "parquet":
        assert back.meta == mc.engine.result.json_safe(run.meta)


def test_a_file_that_is_not_a_run_is_refused(tmp_path):
    f = tmp_path / "x.csv"
    f.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a maglev-control run"):
        SimulationResult.from_csv(f)


def test_plotting_leaves_the_backend_alone_and_draws_into_given_axes(tmp_path):
    code = f"""
import matplotlib
matplotlib.use("svg")  # the user's choice (a notebook's inline backend, say)
import matplotlib.pyplot as plt
import maglev_control as mc
r = mc.simulate("pd", duration_s=0.05)
fig = r.plot({str(tmp_path / 'a.png')!r})
assert matplotlib.get_backend().lower() == "svg", matplotlib.get_backend()
assert plt.get_fignums() == [], plt.get_fignums()  # nothing registered with pyplot
f2, axes = plt.subplots(3, 1)
assert r.plot(axes=axes) is f2 and len(axes[0].lines) >= 1
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "a.png").stat().st_size > 10_000


def test_a_thinned_series_keeps_every_extreme_in_time_order():
    """Figures draw a long record as each bucket's minimum and maximum: the peaks and
    the envelope of a chattering current survive, the time order too."""
    from maglev_control.plotting import _thin

    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 5.0, 50_001)
    y = np.sin(7 * t) + 0.3 * rng.standard_normal(t.size)
    tt, yy = _thin(t, y, buckets=500)
    assert 1000 <= tt.size <= 1000 + 2 + 50_001 % 500
    assert np.all(np.diff(tt) > 0) and tt[0] == t[0] and tt[-1] == t[-1]
    assert yy.max() == y.max() and yy.min() == y.min()
    # every kept point is a sample, and each bucket's extremes are among them
    k = np.searchsorted(t, tt)
    np.testing.assert_array_equal(y[k], yy)
    m = t.size // 500
    for b in (0, 123, 499):
        seg = y[b * m:(b + 1) * m]
        assert seg.max() in yy and seg.min() in yy
    short_t, short_y = _thin(t[:100], y[:100], buckets=500)
    np.testing.assert_array_equal(short_y, y[:100])  # short: drawn as it is


def test_figures_drawn_on_two_cores_are_the_files_drawn_on_one(run, tmp_path, monkeypatch):
    """plotting.draw_all hands half of the figures to a helper interpreter: the files are
    byte for byte those drawn one by one; a helper that fails costs no figure."""
    from maglev_control import plotting

    def jobs(d):
        d.mkdir()
        return [("plot_result", (run, d / f"f{k}.png"), {"title": f"run {k}"})
                for k in range(6)] + [("plot_overlay", ({"a": run}, d / "o.png"), {})]

    plotting.draw_all(jobs(tmp_path / "one"), workers=1)
    plotting.draw_all(jobs(tmp_path / "two"), workers=2)
    names = sorted(p.name for p in (tmp_path / "one").iterdir())
    assert len(names) == 7 and names == sorted(p.name for p in (tmp_path / "two").iterdir())
    for n in names:
        assert (tmp_path / "one" / n).read_bytes() == (tmp_path / "two" / n).read_bytes(), n
    monkeypatch.setattr(sys, "executable", "/bin/false")  # the helper cannot start
    with pytest.warns(UserWarning, match="figure helper process failed"):
        plotting.draw_all(jobs(tmp_path / "fallback"), workers=2)
    assert sorted(p.name for p in (tmp_path / "fallback").iterdir()) == names
