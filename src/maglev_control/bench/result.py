"""What a bench run leaves: trajectories in the offline result format, timing,
the latency trace, its offline replay and the comparison.

Timing, all on the one monotonic clock of the machine (both ends of every frame
are timestamped by the nodes themselves):

* ``tick_jitter``: controller tick start minus its scheduled time;
* ``period``: time between consecutive tick starts;
* ``sensor_latency``: sample instant -> the controller has the frame (incl. any
  injected delay); ``transport_latency`` the same without the injected part;
* ``measurement_age``: tick start minus the instant of the sample it used;
* ``actuation_latency``: command sent -> the plant applies it;
* ``loop_latency``: sample instant -> the command computed from it acts on the
  coil (sensor-to-actuation; from the echoed counter, on the plant's clock);
* missed deadlines: ticks whose command left after the next tick was due, plus
  ticks skipped because the node fell a whole period behind;
* ``stalls``: each node loop's longest pause beyond its period (consecutive sensor
  samples for the plant, tick starts for the controller, the run's start counted as
  the first: a node late from the start paused too) and how many exceeded
  :data:`STALL_WARN_S`. A node held off the CPU shortly before a run failed is named
  in :meth:`BenchResult.warnings` (and the summary): a paused plant sent no samples
  (the controller worked on a stale one), a paused controller sent no commands.

The trajectory (:class:`~maglev_control.result.SimulationResult`) is sampled at
the sensor instants: true plant state, the command acting on the coil, what the
sensor sent, ``delay`` = the loop latency of the command acting, ``signals`` =
the controller internals of that command's tick.

Replay (:func:`replay_offline`): the offline engine at the bench's rate with a
``TraceDelay(of="tick")`` built from the record. It keeps each tick's
sensor-to-actuation latency exactly (``age_j = loop_latency_j - d``, constant
actuation delay ``d`` = the smallest loop latency, rounded down to ``dt``) and
puts the ticks on the nominal grid ``j T``: what it cannot reproduce is the
jitter of the tick instants, real noise realisations, and frames lost.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..engine.result import SimulationResult, json_safe
from .config import BenchConfig
from .nodes import read_log

__all__ = ["BenchResult", "assemble", "replay_offline", "compare_offline"]


def _stats(x: np.ndarray) -> dict[str, float]:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0}
    return {"n": int(x.size), "mean": float(x.mean()), "std": float(x.std()),
            "min": float(x.min()), "median": float(np.median(x)),
            "p99": float(np.percentile(x, 99)), "max": float(x.max())}


#: a node loop that was off the CPU this long [s] is reported as a stall
STALL_WARN_S = 0.01
#: ... and tied to the end of a failed run when it overlaps this long before it [s]
STALL_WINDOW_S = 0.25


def _stalls(times: np.ndarray, period_s: float, start: float = 0.0) -> dict[str, Any]:
    """The loop's longest pause beyond its period, from consecutive record times, with the
    run's start (``start``, t = 0: when every node began) counted as the first of them: a
    node held off the CPU before its first record paused too (seen: a run on a loaded
    machine whose controller's first tick came 72 ms late and whose plant logged one
    sample, landed by the watchdog, had no pause between records to show)."""
    t = np.asarray(times, float)
    t = t[np.isfinite(t)]
    t = np.concatenate(([start], t[t >= start]))
    if t.size < 2:
        return {"max_s": 0.0, "at_s": None, "n_over_warn": 0}
    extra = np.diff(t) - period_s
    k = int(np.argmax(extra))
    return {"max_s": float(max(extra[k], 0.0)), "at_s": float(t[k]),
            "n_over_warn": int(np.sum(extra > STALL_WARN_S))}


@dataclass
class BenchResult:
    """One bench run (see module docs).

    Attributes
    ----------
    run : SimulationResult
        The trajectory at the sensor instants (true state, command acting, what the
        sensor sent); with ``nodes="controller"``, what the controller measured at its
        ticks.
    timing : dict
        Timing statistics (module docs): per quantity a dict of ``n``, ``mean``,
        ``std``, ``min``, ``median``, ``p99``, ``max`` [s], plus counts
        (``missed_deadlines``, ``skipped_ticks``, lost frames), ``achieved_rate_Hz``
        [Hz] and ``stalls``.
    ticks : dict of str to numpy.ndarray
        The controller's per-tick log (:data:`~.nodes.TICK_COLUMNS` and ``signal_*``;
        times [s] from the start).
    samples : dict of str to numpy.ndarray
        The plant's per-sample log (:data:`~.nodes.SAMPLE_COLUMNS`; SI units).
    commands : dict of str to numpy.ndarray
        The commands the plant received (:data:`~.nodes.CMD_COLUMNS`).
    config : BenchConfig
        The run's settings.
    link : dict
        The interface settings the nodes used.
    node_status : dict
        Each node's final status (``status``, ``message``, ``scheduling``, ...;
        ``exit_code`` for a node that died).
    wall_s : float
        Wall-clock time of the whole run, start-up and shutdown included [s].
    files : dict of str to str
        What :meth:`write` wrote last: kind to path (empty before).
    """

    run: SimulationResult
    timing: dict[str, Any]
    ticks: dict[str, np.ndarray]
    samples: dict[str, np.ndarray]
    commands: dict[str, np.ndarray]
    config: BenchConfig
    link: dict[str, Any]
    node_status: dict[str, Any]
    wall_s: float = 0.0
    files: dict[str, str] = field(default_factory=dict)

    @property
    def status(self) -> str:
        """How the run ended (the trajectory's status)."""
        return self.run.status

    def latency_trace(self) -> tuple[np.ndarray, float]:
        """``(ages, actuation_delay_s)`` for the offline replay (see module docs).

        Returns
        -------
        ages : numpy.ndarray
            Measurement age of each tick ``j T`` of the run [s]: its loop latency minus
            ``actuation_delay_s`` (ticks before the first sample: the initial state;
            a skipped tick or lost command: the previous command's age, one period on).
        actuation_delay_s : float
            The constant actuation delay [s]: the smallest loop latency, rounded down
            to ``dt_s`` (0 when no command arrived).
        """
        cfg = self.config
        T = cfg.period_s
        n = int(math.floor(self.run.t_end * cfg.rate_Hz + 1e-9))
        tick = self.ticks.get("tick", np.zeros(0)).astype(int)
        loop = np.full(n, np.nan)
        if self.commands.get("tick") is not None and self.commands["tick"].size:
            ct = self.commands["tick"].astype(int)
            ok = (ct >= 0) & (ct < n)
            loop[ct[ok]] = self.commands["latency"][ok]
        has_sample = (tick >= 0) & (tick < n) & (self.ticks["k_used"] >= 0) if tick.size else tick
        first = int(tick[has_sample].min()) if np.any(has_sample) else n
        finite = np.isfinite(loop)
        d = float(np.nanmin(loop)) if finite.any() else 0.0
        d = math.floor(d / cfg.dt_s + 1e-9) * cfg.dt_s
        ages = np.empty(n)
        prev = 0.0
        for j in range(n):
            if j < first:
                ages[j] = (j + 1) * T + d  # before the first sample: the initial state
            elif finite[j]:
                ages[j] = max(loop[j] - d, 0.0)
            else:
                ages[j] = prev + T  # tick skipped or its command lost: the old one acts
            prev = ages[j]
        return ages, d

    def warnings(self) -> list[str]:
        """What may make this run's outcome the machine's, not the controller's: a node
        held off the CPU (``timing["stalls"]``) shortly before a run ended early.

        Returns
        -------
        list of str
            One sentence per node stalled for at least :data:`STALL_WARN_S` within
            :data:`STALL_WINDOW_S` before the run ended or began landing; empty for a
            completed or interrupted run.
        """
        out = []
        r = self.run
        if r.status in ("completed", "interrupted"):
            return out
        land = self.node_status.get("plant", {}).get("landing_started_s")
        end = land if land is not None else r.t_end
        for name, st in self.timing.get("stalls", {}).items():
            at = st.get("at_s")
            if at is not None and st["max_s"] >= STALL_WARN_S and \
                    end - STALL_WINDOW_S <= at + st["max_s"] and at <= end:  # overlaps
                out.append(f"the {name} node was held off the CPU for {st['max_s'] * 1e3:.0f} "
                           f"ms from t = {at:.4g} s, {(end - at) * 1e3:.0f} ms before the run "
                           f"{'began landing' if land is not None else 'ended'} "
                           f"({r.status}): the outcome may be this machine's load, not the "
                           f"controller's")
        return out

    def summary(self) -> dict[str, Any]:
        """The run's headline numbers.

        Returns
        -------
        dict
            JSON-safe: status and message, end time ``t_end_s`` [s], controller,
            interface, nominal and achieved rate [Hz], tick jitter (std, p99) [us], loop
            latency (median, p99, max) [ms], missed deadlines, skipped ticks, lost sensor
            frames, final gap ``gap_final_mm`` [mm], ``wall_s`` [s], the node status and
            :meth:`warnings`.
        """
        t = self.timing
        return json_safe({
            "status": self.run.status, "message": self.run.message, "t_end_s": self.run.t_end,
            "controller": self.config.controller, "interface": self.config.interface,
            "rate_Hz": self.config.rate_Hz, "achieved_rate_Hz": t.get("achieved_rate_Hz"),
            "jitter_std_us": 1e6 * t["tick_jitter"].get("std", math.nan),
            "jitter_p99_us": 1e6 * t["tick_jitter"].get("p99", math.nan),
            "loop_latency_median_ms": 1e3 * t["loop_latency"].get("median", math.nan),
            "loop_latency_p99_ms": 1e3 * t["loop_latency"].get("p99", math.nan),
            "loop_latency_max_ms": 1e3 * t["loop_latency"].get("max", math.nan),
            "missed_deadlines": t.get("missed_deadlines"), "skipped_ticks": t.get("skipped_ticks"),
            "lost_sensor_frames": t.get("lost_sensor_frames"),
            "gap_final_mm": 1e3 * float(self.run.gap[-1]) if self.run.gap.size else None,
            "wall_s": self.wall_s, "node_status": self.node_status,
            "warnings": self.warnings(),
        })

    def write(self, out_dir: str | Path, figures: bool = True) -> dict[str, str]:
        """Trajectory CSV (+ Parquet when pyarrow is there), per-tick timing CSV, the
        latency trace CSV, ``bench_summary.json`` and the figures.

        The latency trace is written for ``nodes="both"`` only (it needs both ends'
        records); the figures when ``figures`` and the run has more than one sample.

        Parameters
        ----------
        out_dir : str or Path
            Output directory (created when missing); existing files are overwritten.
        figures : bool
            Also draw ``bench.png`` and ``bench_timing.png`` (default True).

        Returns
        -------
        dict of str to str
            Kind (``trajectory_csv``, ``ticks_csv``, ``summary_json``, ...) to the path
            written; also kept in :attr:`files`.
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = {"trajectory_csv": str(self.run.to_csv(out / "bench_trajectory.csv"))}
        try:
            files["trajectory_parquet"] = str(self.run.to_parquet(out / "bench_trajectory.parquet"))
        except ImportError:
            pass
        if self.ticks:
            cols = list(self.ticks)
            np.savetxt(out / "bench_ticks.csv", np.column_stack([self.ticks[c] for c in cols]),
                       delimiter=",", header=",".join(cols), comments="", fmt="%.10g")
            files["ticks_csv"] = str(out / "bench_ticks.csv")
        summary = self.summary()
        if self.config.nodes == "both":  # the trace needs both ends' records
            ages, d = self.latency_trace()
            np.savetxt(out / "bench_latency_trace.csv", ages, header="age_s", comments="",
                       fmt="%.9g")
            files["latency_trace_csv"] = str(out / "bench_latency_trace.csv")
            summary["replay_actuation_delay_s"] = d
        summary["timing"] = json_safe(self.timing)
        summary["config"] = self.config.to_dict()
        (out / "bench_summary.json").write_text(json.dumps(summary, indent=1))
        files["summary_json"] = str(out / "bench_summary.json")
        if figures and self.run.time.size > 1:
            from ..plotting import plot_bench, plot_bench_timing

            files["figure"] = str(plot_bench(self, out / "bench.png"))
            files["timing_figure"] = str(plot_bench_timing(self, out / "bench_timing.png"))
        self.files = files
        return files


def _status(raw: Path, name: str) -> dict[str, Any]:
    p = raw / f"{name}_status.json"
    if not p.exists():
        return {"status": "no status written (the node was killed)"}
    return json.loads(p.read_text())


def assemble(raw: str | Path, wall_s: float = 0.0, interrupted: bool = False,
             deaths: dict[str, Any] | None = None) -> BenchResult:
    """Build the result from a run directory's node logs (also after a crash).

    Parameters
    ----------
    raw : str or Path
        The run's raw directory (``out_dir/raw`` of :func:`~.supervisor.run_bench`): its
        ``config.json``, node logs and status files.
    wall_s : float
        Wall-clock time of the run [s], kept in the result (default 0).
    interrupted : bool
        The run was stopped by Ctrl-C: a run that would otherwise count as completed
        gets status ``interrupted`` (default False).
    deaths : dict or None
        Node name to the exit code of a node that died during the run (recorded in its
        ``node_status`` as ``exit_code``).

    Returns
    -------
    BenchResult
        Timing, logs and the trajectory; the status is the plant node's (the
        controller node's with ``nodes="controller"``), ``plant_lost`` when the plant
        node left no status or never started.
    """
    raw = Path(raw)
    meta = json.loads((raw / "config.json").read_text())
    cd = dict(meta["config"])
    cd["safe_band_m"] = tuple(cd["safe_band_m"])
    cfg = BenchConfig(**cd)
    s = read_log(raw, "plant_samples")
    tx = read_log(raw, "plant_tx")
    cm = read_log(raw, "plant_commands")
    tk = read_log(raw, "controller_ticks")
    rx = read_log(raw, "controller_rx")
    ran = {"both": ("plant", "controller"), "controller": ("controller",),
           "plant": ("plant",)}[cfg.nodes]
    nstat = {n: _status(raw, n) for n in ran}
    if cfg.bus_load > 0 and cfg.background_frames:
        nstat["background"] = _status(raw, "background")
    for name, code in (deaths or {}).items():
        nstat.setdefault(name, {})["exit_code"] = code
    T = cfg.period_s
    plant_st = nstat.get("plant", {})
    if cfg.nodes == "controller":  # the plant is elsewhere: the controller's word
        status = nstat["controller"].get("status", "unknown")
        status = {"stopped": "completed", "terminated": "interrupted"}.get(status, status)
        if status.startswith("no status"):
            status = "controller_lost"
    else:
        status = plant_st.get("status", "unknown")
    if status in ("not_started", "no status written (the node was killed)"):
        status = "plant_lost"
    if interrupted and status in ("completed", "interrupted", "terminated"):
        status = "interrupted"
    empty = np.zeros(0)
    n = s.get("k", empty).size
    n_k = int(s["k"].max()) + 1 if n else 1  # sample indices skip when the plant fell behind
    # -- timing ----------------------------------------------------------------------
    timing: dict[str, Any] = {}
    st = np.full(n_k, np.nan)  # sample instant by sample index
    if n:
        st[s["k"].astype(int)] = s["t_sample"]
    if tk:
        jitter = tk["t_start"] - tk["t_sched"]
        per = np.diff(tk["t_start"])[np.diff(tk["tick"]) == 1]
        timing["tick_jitter"] = _stats(jitter)
        timing["period"] = _stats(per)
        sent = np.isfinite(tk["t_sent"])
        timing["compute_and_send"] = _stats((tk["t_sent"] - tk["t_start"])[sent])
        timing["missed_deadlines"] = int(np.sum(tk["t_sent"][sent] > tk["t_sched"][sent] + T))
        timing["skipped_ticks"] = int(np.sum(np.diff(tk["tick"]) - 1)) if tk["tick"].size else 0
        span = tk["t_start"][-1] - tk["t_start"][0] if tk["tick"].size > 1 else math.nan
        timing["achieved_rate_Hz"] = (tk["tick"].size - 1) / span if span > 0 else math.nan
        used = tk["k_used"] >= 0
        ku = tk["k_used"][used].astype(int)
        okk = ku < st.size
        timing["measurement_age"] = _stats(tk["t_start"][used][okk] - st[ku[okk]])
    else:
        for key in ("tick_jitter", "period", "compute_and_send", "measurement_age"):
            timing[key] = {"n": 0}
        timing.update(missed_deadlines=0, skipped_ticks=0, achieved_rate_Hz=math.nan)
    if rx and n:
        k = rx["k"].astype(int)
        ok = k < st.size
        lat = rx["t_rx"][ok] - st[k[ok]]
        timing["sensor_latency"] = _stats(lat)
        extra = np.full(st.size, np.nan)
        extra[s["k"].astype(int)] = s["extra_delay"]
        timing["transport_latency"] = _stats(lat - extra[k[ok]])
        # lost: sent before the controller's last logged receipt and never received (a
        # frame sent later cannot be judged: a killed node's last log chunk is gone), plus
        # the samples the bus model dropped (never sent at all)
        got = np.zeros(st.size, bool)
        got[k[ok]] = True
        t_last = float(np.max(rx["t_rx"])) if rx["t_rx"].size else -math.inf
        judged = np.zeros(0, int)
        if tx:
            sent_k = tx["k"].astype(int)
            judged = sent_k[(sent_k < st.size) & (tx["t_tx"] <= t_last)]
        dropped = int(np.sum(np.isnan(s["extra_delay"]))) if "extra_delay" in s else 0
        timing["lost_sensor_frames"] = int(np.sum(~got[judged])) + dropped
        timing["sensor_frames_dropped_by_bus_model"] = dropped
    else:
        timing.update(sensor_latency={"n": 0}, transport_latency={"n": 0}, lost_sensor_frames=0,
                      sensor_frames_dropped_by_bus_model=0)
    timing["loop_latency"] = _stats(cm["latency"]) if cm else {"n": 0}
    if cm and tk:
        t_sent = np.full(int(tk["tick"].max()) + 1 if tk["tick"].size else 1, np.nan)
        t_sent[tk["tick"].astype(int)] = tk["t_sent"]
        ct = cm["tick"].astype(int)
        ok = ct < t_sent.size
        timing["actuation_latency"] = _stats(cm["t_rx"][ok] - t_sent[ct[ok]])
        # lost: sent (in the controller's log) before the plant's last logged command and
        # never received; both logs may end early (a killed node), so count only there
        t_last = float(np.max(cm["t_rx"])) if cm["t_rx"].size else -math.inf
        sent = np.isfinite(tk["t_sent"]) & (tk["t_sent"] <= t_last)
        timing["lost_command_frames"] = int(np.sum(~np.isin(tk["tick"][sent].astype(int), ct)))
    else:
        timing["actuation_latency"] = {"n": 0}
        timing["lost_command_frames"] = 0
    sp = np.diff(s["t_sample"]) if n > 1 else empty
    timing["sensor_period"] = _stats(sp)
    timing["samples_missed"] = plant_st.get("samples_missed", 0)
    timing["stalls"] = {}
    if n and cfg.nodes != "controller":
        timing["stalls"]["plant"] = _stalls(s["t_sample"], cfg.sensor_period_s)
    t_end_loop = nstat.get("controller", {}).get("t_loop_end")
    if tk or t_end_loop is not None:  # up to the loop's end: a pause the run ended in
        # has no tick after it (and a loop that ended before its first tick, none at all)
        timing["stalls"]["controller"] = _stalls(
            np.append(tk["t_start"] if tk else [],
                      [] if t_end_loop is None else [t_end_loop]), T)
    # -- the trajectory ------------------------------------------------------------------
    from ..controllers import get_controller

    ctrl = get_controller(cfg.controller, **cfg.controller_params)
    plant = cfg.plant_model()
    signals: dict[str, np.ndarray] = {}
    if n:
        te = s["tick_in_effect"].astype(int)
        for name in ctrl.signal_names:
            col = tk.get(f"signal_{name}") if tk else None
            vals = np.zeros(n)
            if col is not None and col.size:
                lut = np.zeros(int(tk["tick"].max()) + 1)
                lut[tk["tick"].astype(int)] = col
                okj = (te >= 0) & (te < lut.size)
                vals[okj] = lut[te[okj]]
            signals[name] = vals
    if cfg.nodes == "controller":
        run = _controller_view(tk, ctrl, plant, status, cfg, meta, nstat)
        return BenchResult(run=run, timing=timing, ticks=tk, samples=s, commands=cm,
                           config=cfg, link=meta["link"], node_status=nstat, wall_s=wall_s)
    t_end = float(plant_st.get("t_end", s["t_sample"][-1] if n else 0.0))
    run = SimulationResult(
        time=s.get("t_sample", empty), gap=s.get("gap", empty), velocity=s.get("velocity", empty),
        current=s.get("current", empty), command=s.get("command", empty),
        measured={"gap": s.get("meas_gap", empty), "velocity": s.get("meas_velocity", empty),
                  "current": s.get("meas_current", empty)},
        delay=np.nan_to_num(s.get("latency_in_effect", empty), nan=0.0),
        signals=signals, status=status, t_end=t_end, reference=plant.params.target_gap_m,
        force_constant=plant.params.force_constant,
        meta={"engine": "bench", "bench": cfg.to_dict(), "link": meta["link"],
              "controller": ctrl.describe(), "skid_gap_m": plant.skid_gap_m,
              "plant": {"input": plant.input, "current_lag_s": plant.current_lag_s,
                        "mass_offset_kg": plant.mass_offset_kg},
              "node_status": nstat,
              "interpretation": "bench: delays measured on the machine's message path; "
                                "the trajectory is sampled at the sensor instants"})
    return BenchResult(run=run, timing=timing, ticks=tk, samples=s, commands=cm, config=cfg,
                       link=meta["link"], node_status=nstat, wall_s=wall_s)


def _controller_view(tk, ctrl, plant, status, cfg, meta, nstat) -> SimulationResult:
    """The trajectory as the controller saw it, for a plant elsewhere (a rig): at the
    tick instants, the measurements it used stand in for the state (there is no true
    state here) and ``delay`` is the time since that sample arrived."""
    empty = np.zeros(0)
    t = tk.get("t_start", empty)
    mg, mv, mc = (tk.get(k, empty) for k in ("meas_gap", "meas_velocity", "meas_current"))
    age = np.nan_to_num(t - tk.get("t_rx_used", empty), nan=0.0) if t.size else empty
    return SimulationResult(
        time=t, gap=mg, velocity=mv, current=mc, command=tk.get("command", empty),
        measured={"gap": mg, "velocity": mv, "current": mc}, delay=age,
        signals={k: tk.get(f"signal_{k}", np.zeros(t.size)) for k in ctrl.signal_names},
        status=status, t_end=float(t[-1]) if t.size else 0.0,
        reference=plant.params.target_gap_m, force_constant=plant.params.force_constant,
        meta={"engine": "bench", "bench": cfg.to_dict(), "link": meta["link"],
              "controller": ctrl.describe(), "skid_gap_m": plant.skid_gap_m,
              "node_status": nstat,
              "interpretation": "bench, controller node alone: gap, velocity and current "
                                "are the controller's measurements (the plant is external); "
                                "delay = time since the sample used arrived"})


def replay_offline(bench: BenchResult) -> SimulationResult:
    """The bench run replayed by the offline engine (see module docs).

    The same controller, plant, sensor-noise levels and DBC quantisation at the
    bench's rate, with
    the bench's per-tick latencies (:meth:`BenchResult.latency_trace`) as a
    ``TraceDelay(of="tick")`` and its constant actuation delay.

    Parameters
    ----------
    bench : BenchResult
        A run with ``nodes="both"`` and at least two ticks.

    Returns
    -------
    SimulationResult
        The offline run, ``floor(t_end * rate_Hz)`` controller periods long (the
        bench run's whole ticks).

    Raises
    ------
    ConfigurationError
        For a run of one node only, or one too short to replay.
    """
    from ..delay import TraceDelay
    from ..engine import simulate
    from ..sensors import SensorModel
    from .link import Codec

    cfg = bench.config
    if cfg.nodes != "both":
        from ..errors import ConfigurationError

        raise ConfigurationError(f"a bench run with nodes={cfg.nodes!r} has one end's records "
                                 f"only: replay needs nodes='both'")
    ages, d = bench.latency_trace()
    if ages.size < 2:
        from ..errors import ConfigurationError

        raise ConfigurationError("the bench run is too short to replay (fewer than 2 ticks)")
    sensor = SensorModel(gap_noise_m=cfg.gap_noise_m, velocity_noise_m_s=cfg.velocity_noise_m_s,
                         current_noise_A=cfg.current_noise_A, gap_step_m=Codec.GAP_STEP_M,
                         velocity_step_m_s=Codec.VELOCITY_STEP_M_S,
                         current_step_A=Codec.CURRENT_STEP_A)
    return simulate(cfg.controller, cfg.plant_model(), controller_params=cfg.controller_params,
                    duration_s=ages.size * cfg.period_s, dt_s=cfg.dt_s,
                    controller_rate_Hz=cfg.rate_Hz, delay=TraceDelay(ages, of="tick"),
                    actuation_delay_s=d, sensor=sensor, seed=cfg.seed)


def compare_offline(bench: BenchResult, offline: SimulationResult,
                    settle_after_s: float = 1.0) -> dict[str, Any]:
    """How closely the offline replay follows the bench, on the bench's sample instants.

    Parameters
    ----------
    bench : BenchResult
        The bench run.
    offline : SimulationResult
        Its replay (:func:`replay_offline`), interpolated to the bench's samples up to
        the earlier of the two end times.
    settle_after_s : float
        Start of the after-settling window [s] for ``gap_rms_diff_after_settle_um``
        (default 1 s).

    Returns
    -------
    dict
        JSON-safe: both statuses, ``compared_until_s`` [s], gap RMS and largest
        difference [um] (also after settling), the largest gap difference as a
        percentage of the lift (initial gap minus reference), and the coil-current RMS
        difference [A]; None where there is nothing to compare.
    """
    t = bench.run.time
    t_max = min(bench.run.t_end, offline.t_end)
    m = t <= t_max
    g_off = np.interp(t[m], offline.time, offline.gap)
    i_off = np.interp(t[m], offline.time, offline.current)
    dg = bench.run.gap[m] - g_off
    di = bench.run.current[m] - i_off
    late = t[m] >= settle_after_s
    lift = bench.run.gap[0] - bench.run.reference if bench.run.gap.size else math.nan
    return json_safe({
        "bench_status": bench.run.status, "offline_status": offline.status,
        "compared_until_s": float(t_max),
        "gap_rms_diff_um": 1e6 * float(np.sqrt(np.mean(dg ** 2))) if dg.size else None,
        "gap_max_diff_um": 1e6 * float(np.max(np.abs(dg))) if dg.size else None,
        "gap_rms_diff_after_settle_um": (1e6 * float(np.sqrt(np.mean(dg[late] ** 2)))
                                         if late.any() else None),
        "gap_max_diff_pct_of_lift": (100 * float(np.max(np.abs(dg))) / lift
                                     if dg.size and lift > 0 else None),
        "current_rms_diff_A": float(np.sqrt(np.mean(di ** 2))) if di.size else None,
        "settle_after_s": settle_after_s,
    })
