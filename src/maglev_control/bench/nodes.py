"""The bench's nodes: plant, controller and background traffic.

Each node is a plain function run as a thread (``virtual`` interface) or as a
process (every other interface). They share nothing but the bus, a start time
on the system-wide monotonic clock (``time.perf_counter``: CLOCK_MONOTONIC on
Linux, one clock for every process of a machine) and a stop event. Each writes
its records to ``run_dir`` as it goes (:class:`ChunkLog`, flushed every 0.2 s),
so a node that is killed loses at most its last fraction of a second.

Plant node
    Advances the :class:`~.emulator.PlantEmulator` to the wall clock, applies
    each command frame from its arrival (the interface's receive stamp where it is
    on the wall clock, else when the loop reads it; zero-order hold, at the next
    step boundary), samples the gap sensor
    every sensor period (noise, DBC quantisation) and sends ``GapSensor`` —
    after an injected extra delay and the emulated arbitration delay when
    configured. Watchdog: no command for ``watchdog_s`` -> zero current from that
    deadline on (also when the loop itself was held off the CPU past it), the
    magnet lands on its skids, status ``watchdog_landing``; once lifted, a gap
    outside ``safe_band_m`` (checked once per loop) does the same with
    ``safe_band_landing``.

Scheduling
    A node process takes ``BenchConfig.scheduling`` (``SCHED_FIFO`` where allowed)
    once its kernels are loaded, just before it reports ready, so that other work on
    the machine does not hold the loop off the CPU; what it got is in its status.

Controller node
    Ticks at ``rate_Hz`` (phase ``controller_phase`` after the samples), drains
    the bus, runs the controller's compiled law (the offline code) on the newest
    sample and sends ``CurrentCommand`` echoing that sample's counter.
"""

from __future__ import annotations

import gc
import heapq
import json
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ChunkLog", "read_log", "plant_node", "controller_node", "background_node",
           "set_scheduling",
           "SAMPLE_COLUMNS", "TX_COLUMNS", "CMD_COLUMNS", "TICK_COLUMNS"]

clock = time.perf_counter

SAMPLE_COLUMNS = ("k", "t_sched", "t_sample", "gap", "velocity", "current", "command",
                  "meas_gap", "meas_velocity", "meas_current", "extra_delay", "tick_in_effect",
                  "latency_in_effect")
TX_COLUMNS = ("k", "t_tx")
CMD_COLUMNS = ("t_rx", "tick", "k_echo", "command", "latency")
TICK_COLUMNS = ("tick", "t_sched", "t_start", "t_sent", "k_used", "t_rx_used", "meas_gap",
                "meas_velocity", "meas_current", "command")
RX_COLUMNS = ("k", "t_rx")


class ChunkLog:
    """Rows of floats appended to ``<dir>/<name>.f64``, flushed in chunks.

    ``<name>.json`` names the columns. :func:`read_log` reads whatever was
    flushed, dropping a half-written last row.

    Parameters
    ----------
    run_dir : Path
        Directory of the files (it must exist).
    name : str
        Log name: the files are ``<name>.f64`` and ``<name>.json``.
    columns : tuple of str
        Column names; every row has one float per column.
    flush_every_s : float
        Longest time between flushes [s] (default 0.2 s), checked when a row is added.
    capacity : int
        Rows buffered in memory; a full buffer is flushed at once (default 4096).
    """

    def __init__(self, run_dir: Path, name: str, columns: tuple[str, ...],
                 flush_every_s: float = 0.2, capacity: int = 4096) -> None:
        self.path = Path(run_dir) / f"{name}.f64"
        (Path(run_dir) / f"{name}.json").write_text(json.dumps({"columns": list(columns)}))
        self._f = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._buf = np.zeros((capacity, len(columns)))
        self._n = 0
        self._every = flush_every_s
        self._last = clock()

    def add(self, *row: float) -> None:
        """Append one row (one float per column); flushes when due."""
        self._buf[self._n] = row
        self._n += 1
        if self._n == self._buf.shape[0] or clock() - self._last > self._every:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows to the file now."""
        if self._n:
            self._f.write(self._buf[: self._n].tobytes())
            self._f.flush()
            self._n = 0
        self._last = clock()

    def close(self) -> None:
        """Flush and close the file (again: nothing)."""
        if not self._f.closed:
            self.flush()
            self._f.close()


def read_log(run_dir: Path, name: str) -> dict[str, np.ndarray]:
    """Columns of a :class:`ChunkLog` (empty arrays when nothing was written).

    Parameters
    ----------
    run_dir : Path
        Directory of the log.
    name : str
        Log name (``<name>.json`` and ``<name>.f64``).

    Returns
    -------
    dict of str to numpy.ndarray
        Column name to its values (every whole row flushed); an empty dict when the
        log's ``<name>.json`` does not exist.
    """
    run_dir = Path(run_dir)
    head = run_dir / f"{name}.json"
    if not head.exists():
        return {}
    cols = json.loads(head.read_text())["columns"]
    path = run_dir / f"{name}.f64"
    raw = np.fromfile(path, dtype=np.float64) if path.exists() else np.zeros(0)
    n = raw.size // len(cols)
    data = raw[: n * len(cols)].reshape(n, len(cols))
    return {c: data[:, k].copy() for k, c in enumerate(cols)}


def _write_json(path: Path, obj: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(obj))
    os.replace(tmp, path)


def _as_process_child() -> None:
    """In a node process: ignore Ctrl-C (the supervisor decides), end on SIGTERM, and
    get SIGTERM when the supervisor dies (Linux)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def _term(signum, frame):  # noqa: ARG001
        raise SystemExit(143)

    signal.signal(signal.SIGTERM, _term)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except OSError:  # pragma: no cover - no libc: the parent-pid check below still works
            pass


class _NodeRun:
    """What every node does around its loop: the process set-up, its logs, its bus,
    and ``<name>_status.json`` written at the end whatever happened."""

    def __init__(self, name: str, cfg_dict: dict[str, Any], run_dir: str, as_process: bool,
                 **status: Any) -> None:
        from .config import BenchConfig

        if as_process:
            _as_process_child()
        self.name = name
        self.as_process = as_process
        self.cfg = BenchConfig(**cfg_dict)
        self.run_dir = Path(run_dir)
        self.final: dict[str, Any] = {"status": "not_started", **status}
        self.logs: list[ChunkLog] = []
        self.bus = None
        self._parent = os.getppid()

    def log(self, name: str, columns: tuple[str, ...]) -> ChunkLog:
        lg = ChunkLog(self.run_dir, name, columns)
        self.logs.append(lg)
        return lg

    def stop_reason(self, ctl: dict[str, Any], stopped: str) -> str | None:
        """``stopped`` when the stop event is set, ``supervisor_lost`` when a node
        process's supervisor is gone, else None."""
        if ctl["stop"].is_set():
            return stopped
        if self.as_process and os.getppid() != self._parent:
            return "supervisor_lost"
        return None

    def wait_start(self, ctl: dict[str, Any]) -> float | None:
        """Take the configured scheduling (node processes), then :func:`_wait_start`."""
        if self.as_process:
            spin_ok = self.cfg.spin_s < 0.5 * self.cfg.period_s
            self.final["scheduling"] = set_scheduling(self.cfg.scheduling, spin_ok)
        else:
            self.final["scheduling"] = "normal (threads of the calling process)"
        return _wait_start(ctl)

    def close(self) -> None:
        for lg in self.logs:
            lg.close()
        if self.bus is not None:
            self.bus.shutdown()
        _write_json(self.run_dir / f"{self.name}_status.json", self.final)


def set_scheduling(mode: str, spin_ok: bool = True) -> str:
    """Give the calling thread the CPU scheduling ``mode`` asks for (``BenchConfig.
    scheduling``); return what it got, in words.

    Parameters
    ----------
    mode : {"auto", "realtime", "normal"}
        ``realtime``: ``SCHED_FIFO`` at :data:`~.config.REALTIME_PRIORITY` or an error;
        ``auto``: ``SCHED_FIFO`` where the OS allows it (and ``spin_ok``), else normal;
        ``normal``: leave the scheduling as it is.
    spin_ok : bool
        The node's busy-wait is short enough for a real-time thread (``auto`` falls
        back to normal when not; default True).

    Returns
    -------
    str
        What the thread got: ``"SCHED_FIFO <priority>"``, or ``"normal"`` with the
        reason in parentheses when real-time scheduling was not taken.

    Raises
    ------
    ConfigurationError
        With ``mode="realtime"`` where the OS has no ``SCHED_FIFO`` or refuses it.
    """
    from ..errors import ConfigurationError
    from .config import REALTIME_PRIORITY

    if mode == "normal":
        return "normal"
    if mode == "auto" and not spin_ok:
        return "normal (spin_s is half a controller period or more)"
    if not hasattr(os, "sched_setscheduler"):
        if mode == "realtime":
            raise ConfigurationError("scheduling='realtime' needs SCHED_FIFO (Linux); this OS "
                                     "has no os.sched_setscheduler: use 'auto' or 'normal'")
        return "normal (no SCHED_FIFO on this OS)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
    except OSError as exc:
        if mode == "realtime":
            raise ConfigurationError(
                f"scheduling='realtime': the OS refused SCHED_FIFO ({exc.strerror}); run as "
                f"root or grant CAP_SYS_NICE, or use scheduling='auto' or 'normal'") from exc
        return f"normal (SCHED_FIFO refused: {exc.strerror})"
    return f"SCHED_FIFO {REALTIME_PRIORITY}"


def _wait_start(ctl: dict[str, Any]) -> float | None:
    """Report ready, wait for the start time; None when told to stop first.

    In a node process the garbage collector is frozen and paused from here on (the
    supervisor does the same for threads): a collection would stall the loop."""
    if ctl.get("own_process"):
        gc.collect()
        gc.freeze()
        gc.disable()
    ctl["ready"].set()
    while not ctl["go"].wait(0.05):
        if ctl["stop"].is_set():
            return None
    t0 = float(ctl["t0"].value)
    while clock() < t0 - 0.002:
        time.sleep(0.001)
    while clock() < t0:
        pass
    return t0


def _extra_delays(cfg, n: int) -> np.ndarray:
    """Per-sample injected delay [s]: constant/uniform extra delay plus the emulated CAN
    arbitration delay at ``bus_load`` (NaN: the bus model lost the frame)."""
    rng = np.random.default_rng([cfg.seed, 61])
    lo, hi = cfg.extra_delay_s, max(cfg.extra_delay_s, cfg.extra_delay_max_s)
    d = np.full(n, lo) if hi <= lo else rng.uniform(lo, hi, n)
    if cfg.bus_load > 0.0:
        d = d + arbitration_delays(cfg, n)
    return d


def arbitration_delays(cfg, n: int) -> np.ndarray:
    """Queueing + transmission delay of the sensor frame on a CAN bus at ``bitrate``
    carrying the loop frames and background traffic at ``bus_load`` (the package's
    discrete-event bus, :meth:`BenchConfig.can_model`).

    Parameters
    ----------
    cfg : BenchConfig
        The run's settings (``bus_load``, ``bitrate``, ``sensor_period_s``, ``seed``).
    n : int
        Number of sensor samples.

    Returns
    -------
    numpy.ndarray
        Delay of each of the ``n`` sensor frames [s] (NaN: the bus lost the frame).
    """
    from ..canbus.traffic import SENSOR_NAME

    bus = cfg.can_model().bus(cfg.sensor_period_s, cfg.seed)
    res = bus.run(n * cfg.sensor_period_s + 0.01)
    log = res.logs[SENSOR_NAME]
    d = np.where(log.lost, np.nan, res.delays(SENSOR_NAME))
    return np.resize(d, n)


def plant_node(cfg_dict: dict[str, Any], link: dict[str, Any], run_dir: str,
               ctl: dict[str, Any], as_process: bool) -> None:
    """The plant node (see module docs); writes ``plant_*`` logs and ``plant_status.json``.

    Parameters
    ----------
    cfg_dict : dict
        The run's :class:`~.config.BenchConfig` as keyword arguments (``safe_band_m`` a
        tuple).
    link : dict
        Interface settings (:func:`~.link.resolve_channel`).
    run_dir : str
        Directory the node writes its logs and its status file to.
    ctl : dict
        The supervisor's control block (:func:`~.control.control_block`) plus this
        node's ``"ready"`` flag and ``"own_process"``.
    as_process : bool
        The node runs as a process of its own (signals handled, scheduling taken);
        False: as a thread of the supervisor's process.
    """
    from ..engine._rng import normal_py
    from .emulator import PlantEmulator
    from .link import COMMAND_ID, SENSOR_ID, Codec, Unwrapper, open_bus

    node = _NodeRun("plant", cfg_dict, run_dir, as_process, t_end=0.0, message="")
    cfg, final = node.cfg, node.final
    try:
        em = PlantEmulator(cfg.plant_model(), cfg.dt_s)
        codec = Codec()
        bus = node.bus = open_bus(link, (COMMAND_ID,))
        Ts = cfg.sensor_period_s
        n_samples = int(math.ceil(cfg.duration_s / Ts)) + 2
        extra = _extra_delays(cfg, n_samples)
        sd = (cfg.gap_noise_m, cfg.velocity_noise_m_s, cfg.current_noise_A)
        seed = int(np.random.SeedSequence(cfg.seed).generate_state(1, np.uint64)[0])
        samples = node.log("plant_samples", SAMPLE_COLUMNS)
        tx = node.log("plant_tx", TX_COLUMNS)
        cmds = node.log("plant_commands", CMD_COLUMNS)
        sample_time = np.full(n_samples, np.nan)
        unwrap_k, unwrap_tick = Unwrapper(256), Unwrapper(65536)
        lo, hi = cfg.safe_band_m
        t0 = node.wait_start(ctl)
        if t0 is None:
            final.update(status="interrupted", message="stopped before the start")
            return
        # receive stamps on the wall clock (udp_multicast: the kernel's; virtual: the
        # sender's) -> this node's clock; other interfaces' stamps have bases of their own
        stamp_offset = (time.time() - clock() + t0 if link["interface"] in _WALL_STAMPED
                        else None)
        pending: list[tuple[float, int, bytes]] = []
        k = 0
        next_sample = 0.0
        last_cmd = 0.0  # watchdog armed from the start (alone: at the first command)
        armed = cfg.nodes == "both"
        tick_eff, lat_eff = -1.0, 0.0
        landing = ""
        t_land = 0.0
        band_armed = False  # the safe band acts once the gap has entered it
        missed = 0
        status = "completed"
        next_live = 0.0
        hold = _Hold.from_env()
        while True:
            now = clock() - t0
            if hold:
                hold("top", now)
            why = node.stop_reason(ctl, "interrupted")
            if why:
                status = why
                break
            if now >= cfg.duration_s:
                break
            due = min(next_sample, pending[0][0] if pending else math.inf, cfg.duration_s)
            msg = bus.recv(timeout=max(0.0, due - now))
            if msg is None:
                # nothing came within the timeout. If this loop is held off the CPU right
                # here, commands queue up meanwhile: the clock is read first and the queue
                # looked at once more, so that a command that waits is applied before the
                # emulator advances to the wall clock (else every queued command's stamp
                # would be clamped to the resume instant and all act at once)
                if hold:
                    hold("empty_recv", now)
                now = clock() - t0
                msg = bus.recv(timeout=0.0)
                if msg is not None:
                    now = clock() - t0
                elif hold:
                    hold("rechecked", now)
            else:
                now = clock() - t0
            is_cmd = msg is not None and msg.arbitration_id == COMMAND_ID
            # a command acts from when it arrived: the interface's receive stamp where it
            # has one on this clock (within the last step and now), else now. The emulator
            # advances to that instant only, so commands queued while this loop was late
            # act in their order and at their times, one per pass; with none left it
            # catches up to the wall clock.
            t_arr = _arrival(msg, stamp_offset, em.t, now) if is_cmd else now
            started = False
            t_wd = last_cmd + cfg.watchdog_s
            if armed and not landing and t_arr > t_wd:
                # the watchdog keeps its own time (a rig's is in the chopper): nothing came
                # by the deadline, so the current is cut then, also when this loop was
                # held off the CPU past it
                if em.advance_to(t_wd) == "completed":
                    landing, t_land, started = "watchdog_landing", t_wd, True
                    em.command_A = 0.0
            st = em.advance_to(t_arr)
            if st != "completed":
                status = st
                break
            if is_cmd and not landing:
                cmd, ce, tick = codec.decode_command(msg.data)
                kk = unwrap_k(ce) if ce >= 0 else -1
                tk = unwrap_tick(tick)
                lat = t_arr - sample_time[kk] if 0 <= kk < n_samples else math.nan
                em.command_A = cmd
                last_cmd = t_arr
                armed = True
                tick_eff, lat_eff = float(tk), lat
                cmds.add(t_arr, tk, kk, cmd, lat)
            if not landing:
                x = em.state[0]
                if band_armed and not lo <= x <= hi:
                    landing, t_land, started = "safe_band_landing", now, True
                    em.command_A = 0.0
                band_armed = band_armed or (em.lifted and lo <= x <= hi)
            if started and not em.lifted:  # still on the skids: nothing to land
                status = landing
                break
            if landing and now - t_land > 2.0:  # should have reached the skids long ago
                status = landing
                break
            if now >= next_sample and not is_cmd:  # sampled with the emulator at the wall clock
                x, v, i = em.state
                y = [x, v, i]
                for c in range(3):
                    if sd[c] > 0.0:
                        y[c] += sd[c] * normal_py(seed, 3 * k + c)
                sample_time[k] = em.t
                payload = codec.encode_sensor(y[0], y[1], y[2], k, status=0 if landing else 1)
                mg, mv, mi, _ = codec.decode_sensor(payload)
                samples.add(k, next_sample, em.t, x, v, i, em.command_A, mg, mv, mi, extra[k],
                            tick_eff, lat_eff)
                if math.isfinite(extra[k]):
                    heapq.heappush(pending, (now + extra[k], k, payload))
                k += 1
                next_sample += Ts
                if now - next_sample > Ts:  # fell behind: skip, do not burst
                    skip = int((now - next_sample) / Ts)
                    missed += skip
                    next_sample += skip * Ts
                    k += skip
                if now >= next_live:
                    next_live = now + 0.25
                    _put(ctl, ("plant", now, x, i, em.command_A))
                if hold:
                    hold("sampled", now)
            while pending and pending[0][0] <= now:
                _, kk, payload = heapq.heappop(pending)
                _send(bus, payload, SENSOR_ID)
                tx.add(kk, clock() - t0)
        if landing and status in ("skid_contact", "completed"):
            status = landing
        if k == 0 or em.t > np.nanmax(sample_time[:k]):  # the final instant
            x, v, i = em.state
            mg, mv, mi, _ = codec.decode_sensor(codec.encode_sensor(x, v, i, k))
            samples.add(k, em.t, em.t, x, v, i, em.command_A, mg, mv, mi, math.nan, tick_eff,
                        lat_eff)
        t_end = em.t
        msg_text = {
            "completed": "ran to the end",
            "watchdog_landing": f"no command for {cfg.watchdog_s * 1e3:g} ms at t = "
                                f"{t_land:.4g} s: current cut, magnet landed on its skids",
            "safe_band_landing": f"gap left the safe band {lo * 1e3:g}-{hi * 1e3:g} mm at t = "
                                 f"{t_land:.4g} s: current cut, magnet landed on its skids",
            "interrupted": "stopped by the supervisor",
            "supervisor_lost": "the supervisor disappeared",
        }.get(status, status.replace("_", " "))
        final.update(status=status, t_end=t_end, message=f"{msg_text} (t_end = {t_end:.4g} s)",
                     samples_missed=missed, steps=em.steps, landing_started_s=t_land if landing
                     else None)
    except SystemExit:
        final.update(status="terminated", message="plant node terminated by a signal")
    except BaseException as exc:  # noqa: BLE001 - recorded, then the bench ends
        final.update(status="plant_error", message=f"{type(exc).__name__}: {exc}")
        ctl["stop"].set()
        raise
    finally:
        node.close()
        ctl["stop"].set()  # the run is over for everyone


class _Hold:
    """Fault injection for the tests: the plant loop holds itself off the CPU for
    ``for_s`` at the first pass that reaches loop point ``phase`` at or after ``at_s``
    (``MAGLEV_BENCH_HOLD=phase@at_s+for_s``; phases ``top``, ``empty_recv``,
    ``rechecked``, ``sampled``: where a SIGSTOP may land), so that where the stop lands is
    chosen, not left to a signal's timing."""

    PHASES = ("top", "empty_recv", "rechecked", "sampled")

    def __init__(self, phase: str, at_s: float, for_s: float) -> None:
        if phase not in self.PHASES:
            raise ValueError(f"MAGLEV_BENCH_HOLD phase must be one of {self.PHASES}, got "
                             f"{phase!r}")
        self.phase, self.at_s, self.for_s, self.done = phase, at_s, for_s, False

    @classmethod
    def from_env(cls) -> _Hold | None:
        spec = os.environ.get("MAGLEV_BENCH_HOLD")
        if not spec:
            return None
        try:
            phase, rest = spec.split("@")
            at, dur = rest.split("+")
            return cls(phase, float(at), float(dur))
        except ValueError as exc:
            raise ValueError(f"MAGLEV_BENCH_HOLD must read phase@at_s+for_s, got {spec!r}: "
                             f"{exc}") from None

    def __bool__(self) -> bool:
        return not self.done

    def __call__(self, phase: str, now: float) -> None:
        if phase == self.phase and now >= self.at_s and not self.done:
            self.done = True
            time.sleep(self.for_s)


#: interfaces whose received messages carry a ``time.time()`` stamp of their arrival,
#: checked here (udp_multicast: the kernel's SO_TIMESTAMPNS; virtual: the send, in one
#: process); hardware interfaces' stamps may have other bases: their loop reads count
_WALL_STAMPED = ("udp_multicast", "virtual")


def _arrival(msg, stamp_offset: float | None, t_last: float, now: float) -> float:
    """When ``msg`` arrived, on the node's clock (``now`` when its stamp is unknown),
    kept within ``[t_last, now]``: the emulator cannot act before its last step."""
    ts = getattr(msg, "timestamp", 0.0)
    if stamp_offset is None or not ts:
        return now
    return min(max(ts - stamp_offset, t_last), now)


def _put(ctl: dict[str, Any], item: tuple) -> None:
    """Post the node's live values (``(name, v0, ...)``) for the supervisor's live line."""
    board = ctl.get("live")
    if board is not None:
        board.post(item[0], item[1:])


def _send(bus, payload: bytes, can_id: int) -> None:
    import can

    bus.send(can.Message(arbitration_id=can_id, data=payload, is_extended_id=False))


def controller_node(cfg_dict: dict[str, Any], link: dict[str, Any], run_dir: str,
                    ctl: dict[str, Any], as_process: bool) -> None:
    """The controller node (see module docs); writes ``controller_*`` logs and
    ``controller_status.json``.

    Parameters
    ----------
    cfg_dict : dict
        The run's :class:`~.config.BenchConfig` as keyword arguments (``safe_band_m`` a
        tuple).
    link : dict
        Interface settings (:func:`~.link.resolve_channel`).
    run_dir : str
        Directory the node writes its logs and its status file to.
    ctl : dict
        The supervisor's control block (:func:`~.control.control_block`) plus this
        node's ``"ready"`` flag and ``"own_process"``.
    as_process : bool
        The node runs as a process of its own (signals handled, scheduling taken);
        False: as a thread of the supervisor's process.
    """
    from ..controllers import get_controller
    from ..engine._reference import law_runner
    from .link import COMMAND_ID, SENSOR_ID, Codec, Unwrapper, open_bus

    node = _NodeRun("controller", cfg_dict, run_dir, as_process)
    cfg, final = node.cfg, node.final
    try:
        ctrl = get_controller(cfg.controller, **cfg.controller_params)
        plant = cfg.plant_model()
        T = cfg.period_s
        state = ctrl.init(plant, T)
        ref = plant.params.target_gap_m
        # the offline law on its own state: numba (compiled or loaded now) or the law
        # exported to C (compiled by the system compiler now), both before the start
        law = law_runner(ctrl, state, cfg.controller_impl, warm_at_m=ref)
        sig = law.signal_values
        codec = Codec()
        bus = node.bus = open_bus(link, (SENSOR_ID,))
        ticks = node.log("controller_ticks", TICK_COLUMNS + tuple(
            f"signal_{s}" for s in ctrl.signal_names))
        rx = node.log("controller_rx", RX_COLUMNS)
        unwrap = Unwrapper(256)
        x_init = plant.initial_state("skids")
        latest = (float(x_init[0]), float(x_init[1]), float(x_init[2]), -1, math.nan)
        t0 = node.wait_start(ctl)
        if t0 is None:
            final.update(status="interrupted")
            return

        def take(msg) -> None:
            nonlocal latest
            if msg is None or msg.arbitration_id != SENSOR_ID:
                return
            g, v, c, cnt = codec.decode_sensor(msg.data)
            kk = unwrap(cnt)
            t_rx = clock() - t0
            rx.add(kk, t_rx)
            if kk > latest[3]:
                latest = (g, v, c, kk, t_rx)

        j = 0
        skipped = 0
        silent = False
        late_max = 0.0  # tick lateness over the live window (the jitter on the live line)
        status = "completed"
        next_live = 0.0
        while True:
            t_sched = (j + cfg.controller_phase) * T
            while True:
                now = clock() - t0
                if ctl["stop"].is_set() or now >= cfg.duration_s:
                    break
                wait = t_sched - now - cfg.spin_s
                if wait <= 0.0:
                    break
                take(bus.recv(timeout=wait))
            why = node.stop_reason(ctl, "stopped")
            if why:
                status = why
                break
            if clock() - t0 >= cfg.duration_s:
                break
            while clock() - t0 < t_sched:  # spin phase (spin_s > 0)
                take(bus.recv(timeout=0.0))
            msg = bus.recv(timeout=0.0)
            while msg is not None:  # drain: use the newest sample
                take(msg)
                msg = bus.recv(timeout=0.0)
            t_start = clock() - t0
            g, v, c, kk, t_rx = latest
            cmd = law.step(t_sched, g, v, c, ref)
            if cfg.stop_commands_at_s is not None and t_start >= cfg.stop_commands_at_s:
                silent = True
            t_sent = clock() - t0  # handed to the interface
            if not silent:
                _send(bus, codec.encode_command(cmd, kk, j), COMMAND_ID)
            ticks.add(j, t_sched, t_start, t_sent if not silent else math.nan, kk, t_rx, g, v,
                      c, cmd, *sig)
            late_max = max(late_max, t_start - t_sched)
            if t_start >= next_live:
                next_live = t_start + 0.25
                _put(ctl, ("controller", t_start, j, skipped, late_max))
                late_max = 0.0
            j += 1
            late = (clock() - t0) - (j + cfg.controller_phase) * T
            if late > T:  # fell more than a period behind: skip ticks, do not burst
                n = int(late / T)
                skipped += n
                j += n
        final.update(status=status, ticks=j, skipped=skipped, silent_from=(
            cfg.stop_commands_at_s if silent else None), t_loop_end=clock() - t0)
    except SystemExit:
        final.update(status="terminated")
    except BaseException as exc:  # noqa: BLE001
        final.update(status="controller_error", message=f"{type(exc).__name__}: {exc}")
        raise
    finally:
        node.close()


def background_node(cfg_dict: dict[str, Any], link: dict[str, Any], run_dir: str,
                    ctl: dict[str, Any], as_process: bool) -> None:
    """Background frames at ``bus_load`` (rate-monotonic set of the CAN model), random
    payloads; writes ``background_status.json``.

    Parameters
    ----------
    cfg_dict : dict
        The run's :class:`~.config.BenchConfig` as keyword arguments (``safe_band_m`` a
        tuple).
    link : dict
        Interface settings (:func:`~.link.resolve_channel`).
    run_dir : str
        Directory the node writes its logs and its status file to.
    ctl : dict
        The supervisor's control block (:func:`~.control.control_block`) plus this
        node's ``"ready"`` flag and ``"own_process"``.
    as_process : bool
        The node runs as a process of its own (signals handled, scheduling taken);
        False: as a thread of the supervisor's process.
    """
    from .link import open_bus

    node = _NodeRun("background", cfg_dict, run_dir, as_process, frames=0)
    cfg, final = node.cfg, node.final
    try:
        import can

        _, msgs = cfg.can_model().messages(cfg.sensor_period_s)
        rng = np.random.default_rng([cfg.seed, 71])
        bus = node.bus = open_bus(link, (0x7FF,))  # receives nothing it cares about
        heap = [(m.phase_s, q) for q, m in enumerate(msgs)]
        heapq.heapify(heap)
        t0 = node.wait_start(ctl)
        if t0 is None:
            return
        sent = 0
        while heap and not ctl["stop"].is_set():
            t_next, q = heap[0]
            now = clock() - t0
            if now >= cfg.duration_s:
                break
            if t_next > now:
                time.sleep(min(t_next - now, 0.01))
                continue
            heapq.heapreplace(heap, (t_next + msgs[q].period_s, q))
            bus.send(can.Message(arbitration_id=msgs[q].can_id, is_extended_id=False,
                                 data=rng.integers(0, 256, msgs[q].n_bytes,
                                                   dtype=np.uint8).tobytes()))
            sent += 1
        final.update(status="completed", frames=sent, messages=len(msgs),
                     frames_per_s=sent / max(cfg.duration_s, 1e-9))
    except SystemExit:
        final.update(status="terminated")
    except BaseException as exc:  # noqa: BLE001
        final.update(status="background_error", message=f"{type(exc).__name__}: {exc}")
        raise
    finally:
        node.close()
