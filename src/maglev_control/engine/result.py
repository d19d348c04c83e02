"""Simulation results: trajectories, status, and export."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SimulationResult", "BatchResult"]

_STATUS_TEXT = {
    "completed": "ran to the end",
    "rail_contact": "the magnet touched the rail",
    "skid_contact": "the magnet dropped onto its skids",
    "diverged": "the state became non-finite",
}


@dataclass
class SimulationResult:
    """One simulated run, sampled at controller ticks (plus the final instant).

    A run of a plant with several levitation points has one column per point in
    every per-point array (shape ``(n, P)``); with one point they are 1-D.
    :meth:`point` gives one point's view, to which every metric applies.

    Attributes
    ----------
    time : ndarray
        Record times [s]; the last entry is the end of the run (the event time
        when the run ended early).
    gap, velocity, current : ndarray
        Gap, gap velocity, coil current [m], [m/s], [A] of each point at those times
        (just before the tick's command), from the plant's states.
    command : ndarray
        Current command issued at the tick [A].
    measured : dict of ndarray
        ``gap``, ``velocity``, ``current`` as the controller received them.
    delay : ndarray
        Age of the measurement used at the tick [s].
    signals : dict of ndarray
        The controller's named internals.
    status : str
        ``completed``, ``rail_contact``, ``skid_contact`` or ``diverged``.
    t_end : float
        When the run ended [s].
    reference : float or ndarray
        Target gap [m] (one per point).
    force_constant : float
        ``k_F`` of the plant [N m^2/A^2] (to compute the force).
    meta : dict
        Every setting that produced the run (controller, plant, delay, grid, seed,
        interpretations), JSON-serialisable.
    reason : str
        What ended the run where the status alone does not say it (e.g. a
        ``diverged`` run whose controller returned a non-finite command); else "".
    states : ndarray or None
        The plant's own state vector at the record times, ``(n, N)``.
    state_names : tuple of str
        Names (with units) of the states' columns.
    event_point : int or None
        The point whose contact ended the run.
    """

    time: np.ndarray
    gap: np.ndarray
    velocity: np.ndarray
    current: np.ndarray
    command: np.ndarray
    measured: dict[str, np.ndarray]
    delay: np.ndarray
    signals: dict[str, np.ndarray]
    status: str
    t_end: float
    reference: float
    force_constant: float
    meta: dict[str, Any] = field(default_factory=dict)
    reason: str = ""
    states: np.ndarray | None = None
    state_names: tuple[str, ...] = ()
    event_point: int | None = None

    @property
    def n_points(self) -> int:
        """Levitation points of the run."""
        return 1 if np.ndim(self.gap) == 1 else int(np.shape(self.gap)[1])

    def point(self, j: int) -> SimulationResult:
        """Point ``j``'s view as a one-point result (the metrics apply to it).

        Parameters
        ----------
        j : int
            Index of the levitation point, ``0 <= j < n_points``.

        Returns
        -------
        SimulationResult
            The run as seen at point ``j`` (1-D arrays, scalar ``reference``, ``meta``
            with ``point=j``); the result itself when the run has one point. The
            plant's full ``states`` are not carried over.

        Raises
        ------
        IndexError
            When ``j`` is not a point of the run.
        """
        P = self.n_points
        if not 0 <= j < P:
            raise IndexError(f"point {j} of a run with {P} point(s)")
        if P == 1:
            return self

        def col(a):
            return np.asarray(a)[:, j]

        return SimulationResult(
            time=self.time, gap=col(self.gap), velocity=col(self.velocity),
            current=col(self.current), command=col(self.command),
            measured={k: col(v) for k, v in self.measured.items()}, delay=col(self.delay),
            signals={k: col(v) for k, v in self.signals.items()}, status=self.status,
            t_end=self.t_end, reference=float(np.asarray(self.reference)[j]),
            force_constant=self.force_constant, meta=dict(self.meta, point=j),
            reason=self.reason, event_point=self.event_point)

    @property
    def message(self) -> str:
        """Human-readable status."""
        text = self.reason or _STATUS_TEXT.get(self.status, self.status)
        g = np.asarray(self.gap)
        if self.status == "completed":
            lifted = bool(np.any(g < g[0])) or bool(np.any(g[0] < self.meta.get(
                "skid_gap_m", math.inf)))
            extra = "" if lifted else " (the magnet never lifted off its skids)"
            return f"{text} at t = {self.t_end:.6g} s{extra}"
        where = f" (point {self.event_point})" if self.event_point is not None and \
            g.ndim == 2 else ""
        return f"{text}{where} at t = {self.t_end:.6g} s"

    @property
    def ok(self) -> bool:
        """True when the run reached its end without contact or divergence."""
        return self.status == "completed"

    @property
    def force(self) -> np.ndarray:
        """Magnetic force ``k_F (i/x)^2`` [N] at the record times."""
        return self.force_constant * (self.current / np.maximum(self.gap, 1e-5)) ** 2

    @property
    def error(self) -> np.ndarray:
        """Gap error ``x - x_ref`` [m]."""
        return self.gap - self.reference

    def columns(self) -> dict[str, np.ndarray]:
        """All time series as named columns (SI units in the names).

        With several points, per-point columns ``gap_m[0]``, ``gap_m[1]``, ...

        Returns
        -------
        dict of str to numpy.ndarray
            ``time_s``, ``gap_m``, ``velocity_m_s``, ``current_A``, ``force_N``,
            ``command_A``, the ``measured_*`` columns, ``delay_s``, ``reference_m`` and
            one ``signal_<name>`` column per controller signal.
        """
        if self.n_points > 1:
            cols: dict[str, np.ndarray] = {"time_s": self.time}
            for j in range(self.n_points):
                for k, v in self.point(j).columns().items():
                    if k != "time_s":
                        cols[f"{k}[{j}]"] = v
            return cols
        cols = {
            "time_s": self.time,
            "gap_m": self.gap,
            "velocity_m_s": self.velocity,
            "current_A": self.current,
            "force_N": self.force,
            "command_A": self.command,
            "measured_gap_m": self.measured["gap"],
            "measured_velocity_m_s": self.measured["velocity"],
            "measured_current_A": self.measured["current"],
            "delay_s": self.delay,
            "reference_m": np.full(np.shape(self.time), float(self.reference)),
        }
        for k, v in self.signals.items():
            cols[f"signal_{k}"] = v
        return cols

    def to_pandas(self):
        """The time series as a :class:`pandas.DataFrame` (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("to_pandas needs pandas: pip install 'maglev-control[data]'") from exc
        if self.n_points > 1:  # tidy: one row per record and point
            parts = []
            for j in range(self.n_points):
                d = pd.DataFrame(self.point(j).columns())
                d.insert(1, "point", j)
                parts.append(d)
            df = pd.concat(parts, ignore_index=True).sort_values(
                ["time_s", "point"], kind="stable", ignore_index=True)
        else:
            df = pd.DataFrame(self.columns())
        df.attrs["status"] = self.status
        df.attrs["t_end"] = self.t_end
        return df

    def to_csv(self, path: str | Path) -> Path:
        """Write the time series as CSV (header row, SI units in the names).

        Parameters
        ----------
        path : str or pathlib.Path
            File to write (overwritten if it exists).

        Returns
        -------
        pathlib.Path
            ``path``, as a :class:`~pathlib.Path`.
        """
        path = Path(path)
        cols = self.columns()
        data = np.column_stack(list(cols.values()))
        np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")
        return path

    def to_parquet(self, path: str | Path) -> Path:
        """Write the time series as Parquet (needs pyarrow); meta in the schema.

        The status, end time and ``meta`` are stored as JSON in the schema's metadata, so
        :meth:`from_parquet` reads them back.

        Parameters
        ----------
        path : str or pathlib.Path
            File to write.

        Returns
        -------
        pathlib.Path
            ``path``, as a :class:`~pathlib.Path`.
        """
        path = Path(path)
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError as exc:  # pragma: no cover
            raise ImportError(
                "to_parquet needs pyarrow: pip install 'maglev-control[data]'") from exc
        table = pa.table(self.columns())
        md = {b"maglev_control": json.dumps(json_safe({"status": self.status, "t_end": self.t_end,
                                                         "meta": self.meta}), default=str).encode()}
        pq.write_table(table.replace_schema_metadata(md), path)
        return path

    def plot(self, path: str | Path | None = None, title: str | None = None, *, axes=None):
        """The paper's panels: air gap (reference dashed), gap velocity, coil current.

        The matplotlib backend is left as it is (a notebook's ``plt.show()`` keeps
        working; no display is needed). See :func:`maglev_control.plotting.plot_result`.

        Parameters
        ----------
        path : str or pathlib.Path, optional
            Where to save the figure (120 dpi); default: not saved.
        title : str, optional
            Title; default: the controller's name and :attr:`message`.
        axes : sequence of three matplotlib.axes.Axes, optional
            Axes of the caller's figure to draw into (gap, velocity, current); default:
            a new figure.

        Returns
        -------
        matplotlib.figure.Figure
            The figure drawn into.
        """
        from ..plotting import plot_result

        return plot_result(self, path=path, title=title, axes=axes)

    # ---- display (a terminal, a notebook) --------------------------------------------
    def _headline(self) -> dict[str, str]:
        from ..metrics import overshoot_percent, settling_time, steady_state_error

        ctrl = self.meta.get("controller", {})
        ctrl = ctrl[0] if isinstance(ctrl, list) and ctrl else ctrl
        name = ctrl.get("controller", "?") if isinstance(ctrl, dict) else "?"
        out = {"controller": name, "status": self.status, "t_end": f"{self.t_end:.4g} s",
               "points": str(self.n_points), "records": str(np.shape(self.time)[0])}
        if self.n_points == 1 and np.size(self.time) > 8:
            st = settling_time(self)
            out["settling"] = f"{st:.3g} s" if math.isfinite(st) else "not settled"
            out["overshoot"] = f"{overshoot_percent(self):.3g} %"
            out["error"] = f"{steady_state_error(self) * 1e3:.3g} mm"
        d = self.meta.get("delay")
        if isinstance(d, dict) and d.get("model"):
            out["delay"] = str(d["model"])
        return out

    def __repr__(self) -> str:
        h = self._headline()
        return "SimulationResult(" + ", ".join(f"{k}={v}" for k, v in h.items()) + ")"

    def _repr_html_(self) -> str:
        import html

        h = self._headline()
        rows = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th>"
                       f"<td>{html.escape(v)}</td></tr>" for k, v in h.items())
        return (f"<table><caption>SimulationResult: {html.escape(self.message)}</caption>"
                f"{rows}</table>")

    @classmethod
    def from_csv(cls, path: str | Path, *, status: str | None = None) -> SimulationResult:
        """Read back what :meth:`to_csv` wrote: the time series.

        A CSV holds no status or settings (:meth:`from_parquet` does): the status is
        ``status`` when given, else the one in a ``summary.json`` beside the file
        (``maglev simulate`` writes it), else ``"unknown"`` — and a run of unknown status
        is not ``ok``, so no metric takes it for a completed one. The force constant is
        recovered from the ``force_N`` column (NaN without it).

        Parameters
        ----------
        path : str or pathlib.Path
            CSV file written by :meth:`to_csv` (one levitation point).
        status : str, optional
            Status to give the run; default: read from ``summary.json`` beside the file.

        Returns
        -------
        SimulationResult
            The run read back.

        Raises
        ------
        ValueError
            When the file holds several levitation points or lacks a needed column.
        """
        path = Path(path)
        with path.open(encoding="utf-8") as fh:
            names = fh.readline().strip().split(",")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        info: dict[str, Any] = {"status": status or "unknown"}
        side = path.with_name("summary.json")
        if status is None and side.is_file():
            try:
                s = json.loads(side.read_text(encoding="utf-8"))
                info = {"status": s.get("status", "unknown"), "t_end": s.get("t_end_s"),
                        "meta": s.get("settings") or {}}
            except (OSError, ValueError):
                pass
        return cls._from_columns({n: data[:, k] for k, n in enumerate(names)}, info)

    @classmethod
    def from_parquet(cls, path: str | Path) -> SimulationResult:
        """Read back what :meth:`to_parquet` wrote.

        Restores the time series, the status, the end time and every setting (the
        Parquet schema's metadata). Needs pyarrow.

        Parameters
        ----------
        path : str or pathlib.Path
            Parquet file written by :meth:`to_parquet` (one levitation point).

        Returns
        -------
        SimulationResult
            The run read back.

        Raises
        ------
        ValueError
            When the file holds several levitation points or lacks a needed column.
        """
        import pyarrow.parquet as pq

        table = pq.read_table(path)
        md = table.schema.metadata or {}
        info = json.loads(md.get(b"maglev_control", b"{}"))
        return cls._from_columns({n: table.column(n).to_numpy() for n in table.column_names},
                                 info)

    @classmethod
    def _from_columns(cls, cols: dict[str, np.ndarray], info: dict) -> SimulationResult:
        if any("[" in n for n in cols):
            raise ValueError("reading back a run with several levitation points is not "
                             "supported; read it with pandas")
        need = ("time_s", "gap_m", "velocity_m_s", "current_A", "command_A", "delay_s")
        missing = [n for n in need if n not in cols]
        if missing:
            raise ValueError(f"not a maglev-control run: columns {missing} are missing")
        t, gap = cols["time_s"], cols["gap_m"]
        meta = info.get("meta") or {}
        cur = cols["current_A"]
        with np.errstate(divide="ignore", invalid="ignore"):  # k_F = F gap^2 / i^2
            fc = cols["force_N"] * gap**2 / cur**2 if "force_N" in cols else np.full(1, np.nan)
        ok = np.isfinite(fc) & (cur > 1e-6) if "force_N" in cols else np.zeros(1, bool)
        force_constant = float(np.median(fc[ok])) if np.any(ok) else math.nan
        ref = cols["reference_m"][0] if "reference_m" in cols and len(t) else None
        return cls(time=t, gap=gap, velocity=cols["velocity_m_s"], current=cols["current_A"],
                   command=cols["command_A"],
                   measured={"gap": cols.get("measured_gap_m", gap),
                             "velocity": cols.get("measured_velocity_m_s",
                                                  cols["velocity_m_s"]),
                             "current": cols.get("measured_current_A", cols["current_A"])},
                   delay=cols["delay_s"],
                   signals={n[len("signal_"):]: v for n, v in cols.items()
                            if n.startswith("signal_")},
                   status=info.get("status") or "unknown",
                   t_end=float(info["t_end"]) if info.get("t_end") is not None else float(t[-1]),
                   reference=float(ref) if ref is not None else math.nan,
                   force_constant=force_constant, meta=meta)

    def summary(self, **metric_options: Any) -> dict[str, Any]:
        """Status and the basic step metrics (see :mod:`maglev_control.metrics`).

        Parameters
        ----------
        **metric_options
            Keyword arguments of :func:`maglev_control.metrics.step_metrics`
            (``band``, ``final_window_s`` [s]).

        Returns
        -------
        dict
            ``status``, ``message``, ``t_end_s`` [s] and the step metrics; with several
            points, the metrics of each point as a list under ``points``.
        """
        from ..metrics import step_metrics

        out = {"status": self.status, "message": self.message, "t_end_s": self.t_end}
        if self.n_points > 1:
            out["points"] = [step_metrics(self.point(j), **metric_options)
                             for j in range(self.n_points)]
            return out
        out.update(step_metrics(self, **metric_options))
        return out


def json_safe(o: Any) -> Any:
    """``o`` with numpy values made plain and non-finite floats made None (JSON null)."""
    if isinstance(o, np.ndarray):
        return json_safe(o.tolist())
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {str(k): json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_safe(v) for v in o]
    return o


@dataclass
class BatchResult:
    """Results of :func:`maglev_control.simulate_batch`, one per run, in order.

    Indexing, iteration and ``len`` go through the runs.

    Attributes
    ----------
    runs : list of SimulationResult
        One result per run, in the order of the specs.
    wall_time_s : float
        Wall-clock time the batch took [s] (default 0).
    """

    runs: list[SimulationResult]
    wall_time_s: float = 0.0

    def __len__(self) -> int:
        return len(self.runs)

    def __getitem__(self, k: int) -> SimulationResult:
        return self.runs[k]

    def __iter__(self):
        return iter(self.runs)

    @property
    def status(self) -> list[str]:
        """Status of each run."""
        return [r.status for r in self.runs]

    def __repr__(self) -> str:
        from collections import Counter

        c = Counter(self.status)
        return (f"BatchResult({len(self.runs)} runs: " + ", ".join(
            f"{n} {k}" for k, n in c.most_common()) + f"; {self.wall_time_s:.3g} s)")

    def _repr_html_(self) -> str:
        import html

        shown = BatchResult(self.runs[:20]).to_pandas(metrics_only=True)  # only the rows shown
        head = html.escape(repr(self)) + (f" — the first 20 of {len(self.runs)}"
                                          if len(self.runs) > 20 else "")
        return f"<p>{head}</p>" + shown.to_html(max_cols=12, float_format="%.4g")

    def to_pandas(self, *, metrics_only: bool = False):
        """One row per run: its metrics and the settings that differ between the runs.

        The metrics are :func:`maglev_control.metrics.performance_metrics` (a run with
        several points gets only its status and end time); the settings are the
        flattened meta (the controller's parameters, the plant's mass offset, the delay
        model, the seed, ...) as ``a.b.c`` columns. Needs pandas.

        Parameters
        ----------
        metrics_only : bool, default False
            Leave the settings out.

        Returns
        -------
        pandas.DataFrame
            One row per run, with ``status`` and ``t_end_s`` [s] columns.
        """
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("to_pandas needs pandas: pip install 'maglev-control[data]'") from exc
        from ..metrics import performance_metrics

        rows = []
        for r in self.runs:
            row = {} if r.n_points > 1 else {
                k: v for k, v in performance_metrics(r).items()
                if not isinstance(v, (dict, list))}
            row["status"] = r.status
            row["t_end_s"] = r.t_end
            rows.append(row)
        df = pd.DataFrame(rows)
        if not metrics_only:
            flat = [_flatten(json_safe(r.meta)) for r in self.runs]
            keys = sorted({k for f in flat for k in f})
            varying = [k for k in keys if len({json.dumps(f.get(k), sort_keys=True,
                                                          default=str) for f in flat}) > 1]
            for k in varying:
                df[k] = [f.get(k) for f in flat]
        return df


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts as ``a.b.c`` keys; lists of scalars kept as values."""
    out: dict[str, Any] = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
    elif isinstance(d, list) and d and all(isinstance(x, dict) for x in d):
        for i, v in enumerate(d):
            out.update(_flatten(v, f"{prefix}{i}."))
    else:
        out[prefix[:-1]] = d
    return out
