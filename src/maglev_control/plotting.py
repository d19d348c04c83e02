"""Figures in the layout of the paper's Figures 4-9 (matplotlib, imported lazily)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .engine.result import SimulationResult

__all__ = ["plot_result", "draw_all"]


class _Figures:
    """Figures without pyplot: ``matplotlib.figure.Figure`` objects, drawn by the Agg
    canvas when saved. The user's backend is never touched (``plt.show()`` in a
    notebook keeps working), no display is needed, and figures made here are not
    registered with pyplot (nothing to close, no memory kept)."""

    @staticmethod
    def subplots(nrows: int = 1, ncols: int = 1, *, figsize=None, dpi=None, **kw):
        from matplotlib.figure import Figure

        fig = Figure(**{k: v for k, v in (("figsize", figsize), ("dpi", dpi)) if v})
        return fig, fig.subplots(nrows, ncols, **kw)

    @staticmethod
    def close(fig) -> None:
        """Nothing to do: the figure is not pyplot's."""


def _plt() -> _Figures:
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:  # pragma: no cover
        raise ImportError("plotting needs matplotlib: pip install matplotlib") from exc
    return _Figures()


#: buckets of a thinned time series: a figure 7.5 in wide at 120 dpi is 900 pixels, so
#: 2000 buckets keep several per pixel column
THIN_BUCKETS = 2000


def _thin(t, y, buckets: int = THIN_BUCKETS):
    """A long time series reduced to each bucket's minimum and maximum, in time order
    (what Agg draws inside a pixel column anyway: peaks, chattering and the envelope
    stay; measured, a 5 s SMC run's figure takes about 8 % less time to draw).

    Parameters
    ----------
    t, y : array_like
        Times [s] and values (same length); returned as they are when shorter than
        four points per bucket.
    buckets : int
        Number of buckets (default :data:`THIN_BUCKETS`).

    Returns
    -------
    t, y : numpy.ndarray
        The kept points: the first and last, and per bucket its extremes.
    """
    t = np.asarray(t)
    y = np.asarray(y)
    n = min(t.shape[0], y.shape[0])
    if n <= 4 * buckets:
        return t[:n], y[:n]
    m = n // buckets
    body = y[:buckets * m].reshape(buckets, m)
    base = np.arange(buckets) * m
    with np.errstate(invalid="ignore"):
        a = base + np.argmin(body, axis=1)
        b = base + np.argmax(body, axis=1)
    idx = np.concatenate(([0], np.column_stack((np.minimum(a, b), np.maximum(a, b))).ravel(),
                          np.arange(buckets * m, n), [n - 1]))
    idx = idx[np.concatenate(([True], np.diff(idx) > 0))]
    return t[idx], y[idx]


def _save(fig, path: str | Path, dpi: int = 110) -> None:
    """Lay out, write and close a figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    _plt().close(fig)


def plot_result(result: SimulationResult, path: str | Path | None = None,
                title: str | None = None, *, axes=None):
    """Air gap (reference dashed), gap velocity and coil current, stacked.

    A run with several levitation points draws one line per point (``p0``, ``p1``, ...).
    The gap is drawn in mm, the velocity in mm/s, the current in A. The figure is not
    registered with pyplot and the matplotlib backend is not changed.

    Parameters
    ----------
    result : SimulationResult
        The run to draw.
    path : str or pathlib.Path, optional
        Where to save the figure (120 dpi); default: not saved.
    title : str, optional
        Title (of the figure, or of the top axes when ``axes`` is given); default: the
        controller's name and the result's :attr:`~SimulationResult.message`.
    axes : sequence of three matplotlib.axes.Axes, optional
        Axes to draw into, gap, velocity, current (e.g. from ``plt.subplots(3, 1)`` in a
        notebook, to overlay runs); by default a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn into (the one holding ``axes`` when given).

    Raises
    ------
    ValueError
        When ``axes`` does not hold three axes.
    """
    plt = _plt()
    own = axes is None
    if own:
        fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    else:
        if len(axes) != 3:
            raise ValueError(f"axes: three axes (gap, velocity, current), got {len(axes)}")
        fig = axes[0].figure
    t = result.time
    P = result.n_points
    for j in range(P):
        r = result.point(j)
        lab = "" if P == 1 else f" p{j}"
        color = None if P > 1 else "tab:blue"
        line, = axes[0].plot(*_thin(t, r.gap * 1e3), lw=1.2, color=color,
                             label=f"air gap{lab}")
        axes[0].axhline(r.reference * 1e3, ls="--", lw=1.0,
                        color="k" if P == 1 else line.get_color(),
                        label="reference" if j == 0 else None)
        axes[1].plot(*_thin(t, r.velocity * 1e3), lw=1.0, color="tab:green" if P == 1 else
                     line.get_color(), label=f"p{j}" if P > 1 else None)
        axes[2].plot(*_thin(t, r.current), lw=1.0,
                     color="tab:red" if P == 1 else line.get_color(),
                     label=f"p{j}" if P > 1 else None)
    axes[0].set_ylabel("air gap [mm]")
    axes[0].legend(loc="best", fontsize=8, ncol=1 if P == 1 else min(P + 1, 4))
    axes[1].set_ylabel("gap velocity [mm/s]")
    axes[2].set_ylabel("coil current [A]")
    axes[2].set_xlabel("time [s]")
    for a in axes:
        a.grid(True, alpha=0.3)
    ctrl = result.meta.get("controller", {})
    ctrl = (ctrl[0] if isinstance(ctrl, list) and ctrl else ctrl)
    ctrl = ctrl.get("controller", "") if isinstance(ctrl, dict) else ""
    head = title or f"{ctrl}: {result.message}"
    if own:  # fixed margins, not tight_layout: its text measuring pass took 0.2 of a
        # figure's 0.5 s (profiled in reproduce: 16 of these); they fit a 7.5 in figure
        fig.suptitle(head, fontsize=10)
        fig.subplots_adjust(left=0.12, right=0.97, top=0.915, bottom=0.07, hspace=0.1)
    else:  # the caller's figure: its title and layout stay theirs
        axes[0].set_title(head, fontsize=9)
    if path is not None:
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig


def plot_signals(result: SimulationResult, path: str | Path, title: str | None = None,
                 true_mass_kg=None):
    """The controller's recorded signals, one panel each (an adaptive law's estimates
    show their convergence here); ``true_mass_kg`` (times, values) draws the plant's
    mass beside a ``m_hat_kg`` signal."""
    plt = _plt()
    names = [n for n in result.signals if n]
    if not names:
        return None
    fig, axes = plt.subplots(len(names), 1, figsize=(7.5, 1.9 * len(names) + 0.8),
                             sharex=True, squeeze=False)
    t = result.time
    for ax, n in zip(axes[:, 0], names, strict=True):
        v = np.asarray(result.signals[n])
        ax.plot(*_thin(t[:v.shape[0]], v), lw=1.0, label=n)
        if n == "m_hat_kg" and true_mass_kg is not None:
            tt, mm = true_mass_kg
            ax.step(tt, mm, where="post", ls="--", color="k", lw=1.0, label="plant mass")
        ax.set_ylabel(n, fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title or f"controller signals: {result.message}", fontsize=10)
    _save(fig, path)
    return path


def plot_overlay(results: dict, path: str | Path, title: str = ""):
    """Air gap and coil current of several controllers on one case."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    ref = None
    for name, r in results.items():
        lab = name if r.ok else f"{name} ({r.status} at {r.t_end:.2f} s)"
        axes[0].plot(*_thin(r.time, r.gap * 1e3), lw=1.1, label=lab)
        axes[1].plot(*_thin(r.time, r.current), lw=0.8, label=name)
        ref = r.reference
    if ref is not None:
        axes[0].axhline(ref * 1e3, ls="--", color="k", lw=1.0, label="reference")
    axes[0].set_ylabel("air gap [mm]")
    axes[1].set_ylabel("coil current [A]")
    axes[1].set_xlabel("time [s]")
    axes[0].legend(fontsize=8, loc="best")
    for a in axes:
        a.grid(True, alpha=0.3)
    fig.suptitle(title, fontsize=10)
    _save(fig, path)


def _curves(ax, data: dict, key: str, scale: float, xscale: float):
    import math

    for c, rows in data.items():
        xs = [p.x * xscale for p in rows]
        ys = [getattr(p, key) * scale if math.isfinite(getattr(p, key)) else float("nan")
              for p in rows]
        line, = ax.plot(xs, ys, marker="o", ms=3, label=c)
        lost = [p.x * xscale for p in rows if p.lost]
        if lost:
            ax.plot(lost, [0] * len(lost), "x", color=line.get_color(), ms=8)


def _plot_sweep(data: dict, path: str | Path, xlabel: str, xscale: float, title: str,
                log_x: bool = False):
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    _curves(a, data, "settling_time_s", 1.0, xscale)
    _curves(b, data, "steady_state_error_m", 1e3, xscale)
    a.set_ylabel("settling time [s]")
    b.set_ylabel("steady-state error [mm]")
    for ax in (a, b):
        ax.set_xlabel(xlabel)
        if log_x:
            ax.set_xscale("symlog", linthresh=1.0)
        ax.grid(True, alpha=0.3)
    a.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    _save(fig, path)


def plot_sweep_load(sw, path: str | Path):
    """Settling time and steady-state error against CAN bus load."""
    _plot_sweep(sw.load, path, "CAN bus load (500 kbit/s, sensor frame lowest priority)", 1.0,
                "Delay sweep over the CAN bus load (x at 0: levitation lost)")


def plot_sweep_delay(sw, path: str | Path):
    """Settling time and steady-state error against a constant measurement delay."""
    _plot_sweep(sw.delay, path, "constant measurement delay [ms]", 1e3,
                "Constant-delay sweep until levitation is lost (x at 0: lost; a missing point: "
                "not settled)", log_x=True)


def plot_noise(sw, path: str | Path):
    """Chattering figure against gap-sensor noise."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for c, rows in sw.noise.items():
        ax.plot([p.x * 1e6 for p in rows], [max(p.hf_rms_A, 1e-9) for p in rows],
                marker="o", ms=3, label=c)
    ax.axhline(0.05, ls="--", color="k", lw=0.8, label="chattering threshold")
    ax.set_yscale("log")
    ax.set_xlabel("gap-sensor noise std [µm] (velocity noise 200/s times it)")
    ax.set_ylabel("coil-current RMS above 200 Hz [A]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_roots(taus, roots, dm, path: str | Path, title: str = ""):
    """Real parts of the rightmost characteristic roots against the delay."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for k in range(roots.shape[1]):
        ax.plot(taus * 1e3, roots[:, k].real, lw=1.2, label=f"root {k + 1}")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axvline(dm.tau_s * 1e3, color="tab:red", ls="--",
               label=f"margin {dm.tau_s * 1e3:.3f} ms ({dm.frequency_Hz:.3g} Hz)")
    ax.set_xlabel("delay [ms]")
    ax.set_ylabel("Re(s) [1/s]")
    ax.set_ylim(max(ax.get_ylim()[0], -200.0), None)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    _save(fig, path)


def plot_stability_chart(gains, taus, chart, path: str | Path, title: str = ""):
    """Stable and unstable regions over loop-gain factor and delay (two colours that
    colour-blind readers tell apart: Okabe–Ito blue and orange, with a colour bar)."""
    from matplotlib.colors import ListedColormap

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.6, 4.5))
    cmap = ListedColormap(["#E69F00", "#0072B2"])  # unstable, stable
    m = ax.pcolormesh(taus * 1e3, gains, chart.astype(float), cmap=cmap, vmin=0, vmax=1,
                      shading="auto")
    cb = fig.colorbar(m, ax=ax, ticks=[0.25, 0.75])
    cb.ax.set_yticklabels(["unstable", "stable"])
    ax.axhline(1.0, color="k", ls="--", lw=0.8, label="design gain")
    ax.set_xlabel("delay [ms]")
    ax.set_ylabel("loop-gain factor [1]")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(title + " (blue: stable)", fontsize=10)
    _save(fig, path)


def plot_sweep_histograms(rows, path: str | Path, title: str = "", ranges=None):
    """Histograms of a Monte Carlo sweep's metrics (completed runs). ``rows`` is read
    once; with ``ranges`` (metric -> (min, max), e.g. from the sweep's summary) the
    counts are accumulated as the rows stream past, so no metric is held in memory."""
    import numpy as np

    plt = _plt()
    keys = [("settling_time_s", "settling time [s]", 1.0),
            ("steady_state_error_m", "steady-state error [mm]", 1e3),
            ("peak_current_A", "peak current [A]", 1.0),
            ("overshoot_percent", "overshoot [%]", 1.0)]
    bins = 30
    edges = {}
    for k, _, sc in keys:
        lo, hi = (ranges or {}).get(k, (None, None))
        if lo is not None:
            a, b = lo * sc, hi * sc
            if not b > a:  # every run the same value: a narrow bin around it
                w = max(abs(a) * 1e-6, 1e-12)
                a, b = a - w, a + w
            edges[k] = np.linspace(a, b, bins + 1)
    counts = {k: np.zeros(bins) for k in edges}
    held: dict[str, list[float]] = {k: [] for k, _, _ in keys if k not in edges}
    buf: dict[str, list[float]] = {k: [] for k in edges}

    def flush(k):
        counts[k] += np.histogram(np.asarray(buf[k]), edges[k])[0]
        buf[k].clear()

    for _, _, m in rows:
        for k, _, sc in keys:
            x = m.get(k)
            if x is None or not np.isfinite(x):
                continue
            (buf if k in edges else held)[k].append(x * sc)
            if k in edges and len(buf[k]) >= 65536:
                flush(k)
    fig, axes = plt.subplots(2, 2, figsize=(9, 6))
    for ax, (k, lab, _) in zip(axes.ravel(), keys, strict=True):
        if k in edges:
            flush(k)
            if counts[k].sum():
                ax.stairs(counts[k], edges[k], fill=True, color="tab:blue")
        elif held[k]:
            ax.hist(np.asarray(held[k]), bins=bins, color="tab:blue")
        ax.set_xlabel(lab)
        ax.grid(True, alpha=0.3)
    fig.suptitle(title, fontsize=10)
    _save(fig, path)


#: the most runs a failure plot marks (a larger sweep shows every n-th run, and its
#: failures up to this many)
FAILURE_PLOT_MAX = 20000


def plot_sweep_failures(rows, path: str | Path, title: str = "", total: int | None = None):
    """Each drawn parameter against the run index, failures marked. ``rows`` is read
    once; with ``total`` runs above :data:`FAILURE_PLOT_MAX` every n-th run is drawn
    (and failures up to that many), and the title says so."""
    plt = _plt()
    stride = 1 if not total or total <= FAILURE_PLOT_MAX else -(-total // FAILURE_PLOT_MAX)
    ok_pts: list[tuple[int, dict]] = []
    bad_pts: list[tuple[int, dict]] = []
    for i, (k, p, m) in enumerate(rows):
        if m["failed"] and len(bad_pts) < FAILURE_PLOT_MAX:
            bad_pts.append((k, p))
        elif not m["failed"] and i % stride == 0:
            ok_pts.append((k, p))
    names = sorted({n for _, p in ok_pts + bad_pts for n, v in p.items()
                    if isinstance(v, (int, float)) and not isinstance(v, bool)})
    n = max(len(names), 1)
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.6), squeeze=False)
    for ax, name in zip(axes[0], names, strict=False):
        ok = [(k, p[name]) for k, p in ok_pts if name in p]
        bad = [(k, p[name]) for k, p in bad_pts if name in p]
        if ok:
            ax.plot(*zip(*ok, strict=True), ".", ms=3, color="tab:green", label="ok")
        if bad:
            ax.plot(*zip(*bad, strict=True), "x", ms=6, color="tab:red", label="failed")
        ax.set_xlabel("run")
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
        if ok or bad:
            ax.legend(fontsize=7)
    note = f" (every {stride}th run of {total} shown)" if stride > 1 else ""
    fig.suptitle(title + note, fontsize=10)
    _save(fig, path)


def plot_bench(bench, path: str | Path, offline=None, title: str | None = None):
    """The paper's hardware figures (11-16): air gap, coil current and electromagnet
    acceleration of a bench run; the offline replay dashed when given."""
    import numpy as np

    plt = _plt()
    r = bench.run
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    acc = np.zeros_like(r.time)
    ok = np.concatenate([[True], np.diff(r.time) > 0])  # the final record may repeat a time
    if ok.sum() > 2:
        acc[ok] = np.gradient(r.velocity[ok], r.time[ok])
    axes[0].plot(*_thin(r.time, r.gap * 1e3), lw=1.1, label="bench")
    axes[0].axhline(r.reference * 1e3, ls="--", color="k", lw=0.9, label="reference")
    axes[1].plot(*_thin(r.time, r.current), lw=0.9, color="tab:red", label="bench")
    axes[2].plot(*_thin(r.time, acc), lw=0.7, color="tab:purple", label="bench")
    if offline is not None:
        axes[0].plot(*_thin(offline.time, offline.gap * 1e3), ls=":", lw=1.2, color="tab:orange",
                     label="offline replay")
        axes[1].plot(*_thin(offline.time, offline.current), ls=":", lw=1.0, color="tab:orange",
                     label="offline replay")
    axes[0].set_ylabel("air gap [mm]")
    axes[1].set_ylabel("coil current [A]")
    axes[2].set_ylabel("acceleration [m/s$^2$]")
    axes[2].set_xlabel("time [s]")
    for a in axes:
        a.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    cfg = bench.config
    fig.suptitle(title or f"bench, {cfg.controller} at {cfg.rate_Hz:g} Hz over "
                 f"{cfg.interface}: {r.message}", fontsize=9)
    _save(fig, path)
    return Path(path)


def plot_bench_timing(bench, path: str | Path):
    """Histograms of the bench's timing: tick jitter, control period, measurement age
    and the sensor-to-actuation loop latency."""
    import numpy as np

    plt = _plt()
    tk, cm = bench.ticks, bench.commands
    T = bench.config.period_s
    panels = []
    if tk and tk["tick"].size > 1:
        panels.append(("tick jitter [us]", 1e6 * (tk["t_start"] - tk["t_sched"])))
        per = np.diff(tk["t_start"])[np.diff(tk["tick"]) == 1]
        panels.append((f"control period [ms] (nominal {T * 1e3:g})", 1e3 * per))
    if cm and cm["latency"].size:
        panels.append(("sensor-to-actuation latency [ms]", 1e3 * cm["latency"]))
    if bench.run.delay.size:
        panels.append(("loop latency acting, per sample [ms]", 1e3 * bench.run.delay))
    fig, axes = plt.subplots(1, max(len(panels), 1), figsize=(3.2 * max(len(panels), 1), 3.0))
    axes = np.atleast_1d(axes)
    for ax, (lab, x) in zip(axes, panels, strict=False):
        x = x[np.isfinite(x)]
        ax.hist(x, bins=60, color="tab:blue", alpha=0.8)
        ax.set_yscale("log")
        ax.set_xlabel(lab, fontsize=8)
        ax.grid(True, alpha=0.3)
        if x.size:
            ax.set_title(f"median {np.median(x):.3g}, p99 {np.percentile(x, 99):.3g}",
                         fontsize=8)
    fig.suptitle(f"bench timing: {bench.config.controller}, {bench.config.interface}",
                 fontsize=9)
    _save(fig, path)
    return Path(path)


def plot_can_delays(delays_s, bound_s: float, path: str | Path, title: str = ""):
    """Histogram and empirical distribution of a CAN frame's delays [s] that arrived,
    with the analytic worst case (dashed) where it is finite."""
    import numpy as np

    plt = _plt()
    d = np.asarray(delays_s, dtype=float)
    d = d[np.isfinite(d)]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    if d.size:
        a.hist(d * 1e3, bins=60, color="tab:blue")
        x = np.sort(d) * 1e3
        b.plot(x, np.arange(1, x.size + 1) / x.size, color="tab:blue")
    for ax in (a, b):
        if np.isfinite(bound_s):
            ax.axvline(bound_s * 1e3, color="tab:red", ls="--", label="analytic bound")
        ax.set_xlabel("delay [ms]")
        ax.grid(True, alpha=0.3)
    a.set_ylabel("samples")
    b.set_ylabel("cumulative share")
    if np.isfinite(bound_s):
        b.legend(loc="lower right")
    fig.suptitle(title)
    _save(fig, path)



def plot_guideway_eigenvalues(results: dict, path: str | Path, title: str = ""):
    """Eigenvalues of the two-point unit, rigid (hollow) and flexible (filled), one colour
    per current-loop gain: ``results`` maps ``k_I`` to ``{"rigid": ev, "flexible": ev}``."""
    import numpy as np

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for n, (kI, ev) in enumerate(sorted(results.items())):
        col = f"C{n}"
        r, f = np.asarray(ev["rigid"]), np.asarray(ev["flexible"])
        ax.plot(r.real, r.imag / (2 * np.pi), "o", mfc="none", color=col, ms=6,
                label=f"k_I = {kI:g} V/A, rigid")
        ax.plot(f.real, f.imag / (2 * np.pi), ".", color=col, ms=8,
                label=f"k_I = {kI:g} V/A, flexible")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlim(-40, 5)
    ax.set_ylim(0, 60)
    ax.set_xlabel("growth rate Re(s) [1/s]")
    ax.set_ylabel("frequency Im(s)/2pi [Hz]")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(title or "eigenvalues: rigid guideway vs girder", fontsize=10)
    _save(fig, path)


def plot_guideway_margins(kI, rigid_s, flexible_s, path: str | Path, title: str = ""):
    """Exact delay margin over the current-loop gain: what a rigid rig promises and what
    the girder leaves (0 where the loop is unstable without delay)."""
    import numpy as np

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(kI, np.asarray(rigid_s) * 1e3, "-", label="rigid guideway (test rig)")
    ax.plot(kI, np.asarray(flexible_s) * 1e3, "-", label="flexible girder")
    ax.set_xlabel("current-loop gain k_I [V/A]")
    ax.set_ylabel("delay margin [ms]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "delay margin: rigid vs flexible", fontsize=10)
    _save(fig, path)


def plot_guideway_map(smap: dict, critical, path: str | Path, title: str = ""):
    """Dominant growth rate over ``k_I`` × girder first frequency, with the stability
    boundary and the critical gain at each frequency."""
    import numpy as np

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    a = smap["alpha_1_s"]
    lim = np.nanmax(np.abs(a))
    m = ax.pcolormesh(smap["f1_Hz"], smap["k_I_V_A"], a, cmap="RdBu_r", vmin=-lim, vmax=lim,
                      shading="auto")
    ax.contour(smap["f1_Hz"], smap["k_I_V_A"], a, levels=[0.0], colors="k", linewidths=1.2)
    ax.plot(critical[0], critical[1], "k.", ms=4, label="critical k_I (growth rate 0)")
    fig.colorbar(m, ax=ax, label="dominant growth rate [1/s] (red: unstable)")
    ax.set_xlabel("girder first frequency f1 [Hz]")
    ax.set_ylabel("current-loop gain k_I [V/A]")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(title or "stability over k_I and girder frequency", fontsize=10)
    _save(fig, path)


_AXIS_LABELS = {"k_I_V_A": "current-loop gain k_I [V/A]", "k_p_A_m": "gap gain k_p [A/m]",
                "k_d_As_m": "velocity gain k_d [A s/m]",
                "f1_Hz": "girder first frequency f1 [Hz]", "delay_s": "delay [ms]"}


def plot_guideway_param_maps(maps: list, path: str | Path, margins=None, title: str = ""):
    """Panels of :func:`maglev_control.guideway.study.parameter_map` results: the
    dominant growth rate (red: unstable), the stability boundary, divergent losses
    hatched (the rest of the unstable region is a Hopf crossing: self-excited
    oscillation). ``margins``: ``(k_I, rigid_s, flexible_s)`` exact delay margins drawn
    on a (delay, k_I) panel."""
    import numpy as np

    plt = _plt()
    n = len(maps)
    fig, axs = plt.subplots(1, n, figsize=(4.6 * n, 4.4), squeeze=False)
    for ax, mp in zip(axs[0], maps, strict=True):
        sx = 1e3 if mp["x_name"] == "delay_s" else 1.0
        sy = 1e3 if mp["y_name"] == "delay_s" else 1.0
        x, y, a = mp["x"] * sx, mp["y"] * sy, mp["alpha_1_s"]
        lim = np.nanmax(np.abs(a))
        m = ax.pcolormesh(x, y, a, cmap="RdBu_r", vmin=-lim, vmax=lim, shading="auto")
        ax.contour(x, y, a, levels=[0.0], colors="k", linewidths=1.2)
        div = (mp["kind"] == 2).astype(float)
        if div.any():
            ax.contourf(x, y, div, levels=[0.5, 1.5], hatches=["///"], colors="none")
        if margins is not None and mp["x_name"] == "delay_s" and mp["y_name"] == "k_I_V_A":
            kI, rig, flx = margins
            ax.plot(np.asarray(rig) * 1e3, kI, "g--", lw=1.2, label="exact margin, rigid")
            ax.plot(np.asarray(flx) * 1e3, kI, "k:", lw=1.4, label="exact margin, girder")
            ax.set_xlim(x.min(), x.max())
            ax.legend(fontsize=7, loc="lower right")
        fig.colorbar(m, ax=ax, label="growth rate [1/s]")
        ax.set_xlabel(_AXIS_LABELS[mp["x_name"]])
        ax.set_ylabel(_AXIS_LABELS[mp["y_name"]])
    fig.suptitle(title or "stability maps (hatched: divergent; other red: Hopf)", fontsize=10)
    _save(fig, path)


def plot_guideway_run(t, gaps, midspan, currents, path: str | Path, rigid_gaps=None,
                      title: str = "", nominal_gap_m: float = 0.010):
    """Gaps of every point (and on a rigid guideway, dashed), the girder's mid-span
    deflection increment and the coil currents over time."""
    import numpy as np

    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(7.5, 7.2), sharex=True)
    gaps = np.asarray(gaps).reshape(len(t), -1)
    currents = np.asarray(currents).reshape(len(t), -1)
    for j in range(gaps.shape[1]):
        ax[0].plot(t, (gaps[:, j] - nominal_gap_m) * 1e3, lw=0.8,
                   label=f"point {j + 1}, girder")
    if rigid_gaps is not None:
        rg = np.asarray(rigid_gaps).reshape(len(t), -1)
        ax[0].plot(t, (rg[:, 0] - nominal_gap_m) * 1e3, "k--", lw=0.8,
                   label="point 1, rigid guideway")
    ax[0].set_ylabel(f"gap - {nominal_gap_m * 1e3:g} mm [mm]")
    ax[0].legend(fontsize=7, loc="upper left")
    ax[1].plot(t, np.asarray(midspan) * 1e3, lw=0.8, color="C2")
    ax[1].set_ylabel("girder mid-span [mm]\n(increment, down +)")
    for j in range(currents.shape[1]):
        ax[2].plot(t, currents[:, j], lw=0.8)
    ax[2].set_ylabel("current [A]")
    ax[2].set_xlabel("time [s]")
    ax[0].set_title(title, fontsize=10)
    _save(fig, path)


def plot_guideway_energy(t, flow, path: str | Path, title: str = ""):
    """The girder's energy audit over time: electromagnetic input power against the
    girder's damping, and the girder's energy."""
    import numpy as np

    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(7.5, 5.6), sharex=True)
    ax[0].plot(t, flow.input_W, lw=0.6, label="electromagnetic input power sum dF_j dw_j")
    ax[0].plot(t, -flow.damping_W, lw=0.6, label="girder damping (negative)")
    ax[0].set_ylabel("power [W]")
    ax[0].legend(fontsize=7, loc="upper left")
    ax[1].semilogy(t, np.maximum(flow.girder_J, 1e-30), lw=0.8, color="C3")
    ax[1].set_ylabel("girder energy [J]")
    ax[1].set_xlabel("time [s]")
    ax[0].set_title(title or "energy flow into the girder", fontsize=10)
    _save(fig, path)


def plot_guideway_ride(t, accs: dict, gaps_girder, gaps_rigid, path: str | Path,
                       title: str = ""):
    """Car-body acceleration (up +) on the girder and on a rigid guideway, and the
    front point's gap on both."""
    import numpy as np

    gaps_girder = np.asarray(gaps_girder).reshape(len(t), -1)
    gaps_rigid = np.asarray(gaps_rigid).reshape(len(t), -1)

    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(7.5, 5.6), sharex=True)
    for name, a in accs.items():
        ax[0].plot(t, a, lw=0.6, label=name)
    ax[0].axhline(0.30 * 9.80665, color="r", ls=":", lw=0.8, label="FRA 1994 +0.30 g / -0.20 g")
    ax[0].axhline(-0.20 * 9.80665, color="r", ls=":", lw=0.8)
    ax[0].set_ylabel("car body acceleration\n[m/s^2, up +]")
    ax[0].legend(fontsize=7, loc="upper right")
    ax[1].plot(t, gaps_girder[:, -1] * 1e3, lw=0.6, label="front gap, girder")
    ax[1].plot(t, gaps_rigid[:, -1] * 1e3, lw=0.6, label="front gap, rigid")
    ax[1].set_ylabel("gap [mm]")
    ax[1].set_xlabel("time [s]")
    ax[1].legend(fontsize=7, loc="upper right")
    ax[0].set_title(title, fontsize=10)
    _save(fig, path)


def plot_guideway_fryba(alphas, daf, a_line, line, path: str | Path):
    """Dynamic amplification of mid-span deflection under a constant moving force over
    the speed parameter alpha: engine runs against the closed form."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(a_line, line, "-", label="closed-form modal solution (Fryba)")
    ax.plot(alphas, daf, "o", mfc="none", label="compiled engine (girder alone)")
    ax.set_xlabel("speed parameter alpha = V / (2 f1 L)")
    ax.set_ylabel("dynamic amplification")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("a constant force crossing the span", fontsize=10)
    _save(fig, path)


def plot_tuning(res, path: str | Path):
    """A tuning run: best cost per generation; the final population's settling time
    against its delay margin (colour: peak current, the Pareto front ringed); the
    held-out runs' failure rate per case with its 95 % interval."""
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.2))
    h = res.history
    ax = axes[0]
    ax.semilogy([r["generation"] for r in h], [max(r["best_cost"], 1e-12) for r in h],
                "-o", ms=3, label="best so far")
    ax.semilogy([r["generation"] for r in h],
                [max(r["generation_best_cost"], 1e-12) for r in h], ".", color="0.5",
                label="generation's best")
    ax.set_xlabel("generation")
    ax.set_ylabel(f"cost ({res.spec.objective} + penalty x violation)")
    ax.set_title("convergence")
    ax.legend(fontsize=8)
    ax = axes[1]
    pop = res.population
    x = np.array([e.delay_margin_s * 1e3 for e in pop])
    y = np.array([e.p95_settling_s for e in pop])
    c = np.array([e.p95_peak_current_A for e in pop])
    fin = np.isfinite(y)
    sc = ax.scatter(x[fin], y[fin], c=c[fin], cmap="viridis", s=28)
    fig.colorbar(sc, ax=ax, label="p95 peak current [A]")
    front = [i for i in res.pareto if fin[i]]
    ax.scatter(x[front], y[front], s=90, facecolors="none", edgecolors="k",
               label="Pareto front")
    ax.set_xlabel("exact linear delay margin [ms]")
    ax.set_ylabel("p95 settling time [s]")
    ax.set_title(f"final population ({len(pop)}), {int((~fin).sum())} unsettled not drawn")
    ax.legend(fontsize=8)
    ax = axes[2]
    ho = res.held_out
    if ho:
        names = list(ho["cases"])
        rate = [ho["cases"][n]["failure_rate"] * 100 for n in names]
        lo = [max(r - ho["cases"][n]["interval95"][0] * 100, 0.0)
              for r, n in zip(rate, names, strict=True)]
        hi = [max(ho["cases"][n]["interval95"][1] * 100 - r, 0.0)
              for r, n in zip(rate, names, strict=True)]
        ax.bar(range(len(names)), rate, yerr=[lo, hi], capsize=4, color="tab:red")
        ax.set_xticks(range(len(names)), names, rotation=20, fontsize=8)
        ax.set_ylabel("runs not holding every requirement [%]")
        ax.set_title(f"held-out check: {ho['runs']} fresh draws (95 % interval)")
    else:
        ax.text(0.5, 0.5, "no held-out check", ha="center", va="center")
        ax.set_axis_off()
    ax = axes[3]
    hist = (ho or {}).get("iae_histogram")
    if hist:
        e = np.asarray(hist["edges_mm_s"])
        ax.stairs(hist["counts"], e, fill=True, color="tab:blue", alpha=0.7)
        ax.set_xscale("log")
        for q, ls in (("p50", "-"), ("p95", "--")):
            ax.axvline(ho["iae_mm_s"][q], color="k", ls=ls, lw=0.9, label=q)
        ax.set_xlabel("IAE per run [mm s]")
        ax.set_ylabel("held-out runs")
        ax.set_title("cost distribution on the held-out draws")
        ax.legend(fontsize=8)
    else:
        ax.set_axis_off()
    fig.suptitle(f"{res.spec.controller} tuned to {res.spec.name} (our design)")
    _save(fig, path)


def plot_poles(sets: dict, path: str | Path, title: str = ""):
    """Poles in the complex plane, one marker set per entry of ``sets`` [1/s]."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    markers = "oxs^vD*P"
    for k, (name, poles) in enumerate(sets.items()):
        z = np.asarray(poles, dtype=complex)
        ax.plot(z.real, z.imag, markers[k % len(markers)], ms=8, mfc="none", label=name)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.set_xlabel("Re s [1/s]")
    ax.set_ylabel("Im s [rad/s]")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_loop_sweep(delay_margin_s, ms, path: str | Path, title: str = "") -> Path:
    """Histograms of the runs' exact delay margins and sensitivity peaks
    (``maglev loop --sweep``).

    Parameters
    ----------
    delay_margin_s : array_like
        Each run's delay margin [s] (``inf``: stable for every delay, counted apart).
    ms : array_like
        Each run's sensitivity peak Ms [1].
    path : str or pathlib.Path
        Where to write the PNG.
    title : str
        Figure title.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    plt = _plt()
    dm = np.asarray(delay_margin_s, dtype=float)
    m = np.asarray(ms, dtype=float)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    fin = dm[np.isfinite(dm)]
    if fin.size:
        a.hist(fin * 1e3, bins=min(40, max(5, fin.size // 5)), color="tab:blue")
    a.set_xlabel("exact delay margin [ms]")
    a.set_ylabel("runs")
    a.set_title(f"delay margin ({dm.size - fin.size} runs stable for every delay)"
                if dm.size > fin.size else "delay margin", fontsize=9)
    mf = m[np.isfinite(m)]
    if mf.size:
        b.hist(mf, bins=min(40, max(5, mf.size // 5)), color="tab:orange")
    b.axvline(2.0, ls="--", color="k", lw=1.0, label="Ms = 2 (a common limit)")
    b.set_xlabel("sensitivity peak Ms [1]")
    b.set_title("sensitivity peak", fontsize=9)
    b.legend(fontsize=8)
    for ax in (a, b):
        ax.grid(True, alpha=0.3)
    fig.suptitle(title, fontsize=10)
    _save(fig, path)
    return Path(path)


def plot_bode(curves: dict, path: str | Path, title: str = "", margins: dict | None = None):
    """Bode diagram of open loops ``{label: (w [rad/s], L(jw))}`` (the delay exact);
    ``margins``: ``{label: LoopMargins}`` marks each gain crossover and its phase margin."""
    plt = _plt()
    fig, (am, ap) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    for label, (w, L) in curves.items():
        f = np.asarray(w) / (2 * np.pi)
        line, = am.semilogx(f, 20 * np.log10(np.abs(L)), label=label)
        ap.semilogx(f, np.degrees(np.unwrap(np.angle(L))), color=line.get_color())
        m = (margins or {}).get(label)
        if m is not None:
            for wc in m.crossovers_rad_s:
                am.axvline(wc / (2 * np.pi), color=line.get_color(), ls=":", lw=0.8)
    am.axhline(0.0, color="k", lw=0.8)
    ap.axhline(-180.0, color="k", lw=0.8)
    am.set_ylabel("|L| [dB]")
    ap.set_ylabel("phase of L [deg]")
    ap.set_xlabel("frequency [Hz]")
    am.set_title(title, fontsize=9)
    am.legend(fontsize=8)
    for a in (am, ap):
        a.grid(True, which="both", alpha=0.3)
    _save(fig, path)


def plot_nyquist(curves: dict, path: str | Path, title: str = "", margins: dict | None = None):
    """Nyquist curves of open loops ``{label: (w, L(jw))}`` (positive frequencies solid,
    their mirror dashed), the critical point -1 and the circle of radius 1/Ms about it."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.8, 6.0))
    for label, (_, L) in curves.items():
        L = np.asarray(L)
        keep = np.isfinite(L) & (np.abs(L) < 50)
        line, = ax.plot(L.real[keep], L.imag[keep], lw=1.2, label=label)
        ax.plot(L.real[keep], -L.imag[keep], lw=0.8, ls="--", color=line.get_color())
        m = (margins or {}).get(label)
        if m is not None and math.isfinite(m.ms) and m.ms > 0:
            th = np.linspace(0, 2 * np.pi, 200)
            ax.plot(-1 + np.cos(th) / m.ms, np.sin(th) / m.ms, ":", lw=0.8,
                    color=line.get_color())
    ax.plot([-1], [0], "kx", ms=9, label="-1")
    ax.set_xlim(-4, 2)
    ax.set_ylim(-3, 3)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.6", lw=0.5)
    ax.axvline(0, color="0.6", lw=0.5)
    ax.set_xlabel("Re L(jw)")
    ax.set_ylabel("Im L(jw)")
    ax.set_title(title + "\n(dotted: the circle of radius 1/Ms about -1)", fontsize=9)
    ax.legend(fontsize=8)
    _save(fig, path)


# ---- drawing many figures on two cores ---------------------------------------------------


def _draw(job) -> None:
    name, args, kw = job
    globals()[name](*args, **kw)


def draw_all(jobs: list, workers: int | None = None) -> None:
    """Draw many figures, a share of them in a second interpreter when there is a core
    to spare (matplotlib draws on one core; a 5 s run's three panels take about 0.3 s).

    The helper is a plain ``python -m maglev_control.plotting`` process fed a pickle, not
    ``multiprocessing``: a spawned child would re-run the caller's main script. If the
    helper fails, the parent draws its share too, so no figure is lost.

    Parameters
    ----------
    jobs : list of (str, tuple, dict)
        ``(function name in this module, args, kwargs)`` per figure, e.g.
        ``("plot_result", (result, path), {"title": "..."})``.
    workers : int, optional
        Processes in all, the caller's included (default: 2 where there are 2 cores or
        more, else 1); 1 draws everything here.
    """
    import os
    import pickle
    import subprocess
    import sys
    import tempfile

    n = workers if workers is not None else min(2, os.cpu_count() or 1)
    if n < 2 or len(jobs) < 6:
        for job in jobs:
            _draw(job)
        return
    mine, theirs = jobs[0::2], jobs[1::2]
    with tempfile.TemporaryDirectory(prefix="maglev-figures-") as tmp:
        path = Path(tmp) / "jobs.pickle"
        path.write_bytes(pickle.dumps(theirs, protocol=pickle.HIGHEST_PROTOCOL))
        helper = subprocess.Popen([sys.executable, "-m", "maglev_control.plotting", str(path)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            for job in mine:
                _draw(job)
        finally:
            _, err = helper.communicate()
        if helper.returncode != 0:  # draw its share here: nothing lost, the error kept
            import warnings

            warnings.warn(f"the figure helper process failed ({err.decode(errors='replace')[-300:]}"
                          f"); drawing its {len(theirs)} figures here", stacklevel=2)
            for job in theirs:
                _draw(job)


if __name__ == "__main__":  # the helper of draw_all
    import pickle
    import sys

    for _job in pickle.loads(Path(sys.argv[1]).read_bytes()):
        _draw(_job)
