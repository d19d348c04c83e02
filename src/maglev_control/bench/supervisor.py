"""Start, watch and stop the bench's nodes: one call, no process left behind.

``virtual`` runs the nodes as threads of this process (python-can's virtual bus
does not cross processes); every other interface runs each node in its own
process (``spawn``). The supervisor waits until every node has compiled and
opened its bus, gives them a common start time, prints a live line, and ends
the run when the plant node ends (completed, contact, watchdog landing) or on
Ctrl-C. A node that dies is reported; the plant's watchdog — not the
supervisor — lands the magnet when the controller goes, as on a rig. At the end
every node is stopped (stop event, then SIGTERM, then SIGKILL) and joined.
"""

from __future__ import annotations

import gc
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

from ..errors import ConfigurationError, MaglevError
from .config import BenchConfig
from .control import Flag, control_block
from .link import resolve_channel
from .nodes import background_node, controller_node, plant_node

__all__ = ["run_bench", "BenchError"]

_READY_TIMEOUT_S = 120.0  # first start compiles the kernels (cold cache: about 20 s here)


class BenchError(MaglevError, RuntimeError):
    """A bench node failed to start, or a node thread did not stop.

    A node that dies during the run does not raise: its exit code is in the result's
    ``node_status``.
    """


def _live_printer(cfg: BenchConfig, stream) -> Any:
    state = {"plant": None, "controller": None, "last": 0.0}

    def feed(item: tuple) -> None:
        state[item[0]] = item
        now = time.monotonic()
        if now - state["last"] < 0.5 or stream is None:
            return
        state["last"] = now
        p, c = state["plant"], state["controller"]
        txt = []
        if p:
            txt.append(f"t={p[1]:6.2f} s  gap={p[2] * 1e3:6.3f} mm  i={p[3]:6.2f} A")
        if c:
            txt.append(f"ticks={int(c[2]):6d}  skipped={int(c[3])}  "
                       f"jitter max {c[4] * 1e6:5.0f} us")
        stream.write("\r  " + "  ".join(txt) + "   ")
        stream.flush()

    return feed


def run_bench(cfg: BenchConfig, out_dir: str | Path, *, live: bool | None = None,
              _after_start=None):
    """Run the bench once; return a :class:`~.result.BenchResult` (also written to
    ``out_dir``: raw node logs under ``out_dir/raw``).

    Parameters
    ----------
    cfg : BenchConfig
        The run's settings.
    out_dir : str or Path
        Output directory (created when missing); the files of an earlier run in
        ``out_dir/raw`` are deleted first.
    live : bool or None
        Print a live status line to stderr; None (default): ``cfg.live``.
    _after_start : callable or None
        Test hook: ``_after_start(nodes)`` is called once with ``{name: thread or
        process}`` after the start (e.g. to kill a node).

    Returns
    -------
    BenchResult
        The run, after :meth:`~.result.BenchResult.write` into ``out_dir``.

    Raises
    ------
    BenchError
        When a node ends before the start, the nodes are not ready within 120 s, or a
        node thread does not stop at the end.
    ConfigurationError
        For a ``cfg`` that is not a :class:`BenchConfig`, or a hardware interface
        that cannot be opened.
    KeyboardInterrupt
        After Ctrl-C, once the (interrupted) run is assembled and written.
    """
    from .result import assemble

    if not isinstance(cfg, BenchConfig):
        raise ConfigurationError(f"run_bench needs a BenchConfig, got {type(cfg).__name__}")
    out_dir = Path(out_dir)
    raw = out_dir / "raw"
    link = resolve_channel(cfg)
    if link["interface"] not in ("virtual", "udp_multicast"):
        # a hardware interface: open it here once, so that a missing device is one clear
        # error before any node starts or any file is written (not a traceback per node)
        from .link import open_bus

        open_bus(link).shutdown()
    raw.mkdir(parents=True, exist_ok=True)
    for old in raw.glob("*"):
        old.unlink()
    (raw / "config.json").write_text(json.dumps({"config": cfg.to_dict(), "link": link},
                                                indent=1))
    cfg_dict = cfg.to_dict()
    cfg_dict["safe_band_m"] = tuple(cfg_dict["safe_band_m"])
    live = cfg.live if live is None else live
    stream = sys.stderr if live else None
    targets = {"both": [("plant", plant_node), ("controller", controller_node)],
               "controller": [("controller", controller_node)],
               "plant": [("plant", plant_node)]}[cfg.nodes]
    if cfg.bus_load > 0.0 and cfg.background_frames:
        targets.append(("background", background_node))
    if cfg.cross_process:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        make = ctx.Process
    else:
        ctx = None
        make = threading.Thread
    ctl = control_block(cfg.cross_process, ctx)  # lock-free: a killed node holds nothing
    nodes = []
    readies = []
    for name, fn in targets:
        node_ctl = dict(ctl)
        node_ctl["ready"] = Flag(ctx)
        node_ctl["own_process"] = cfg.cross_process
        readies.append(node_ctl["ready"])
        kw = {"target": fn, "args": (cfg_dict, link, str(raw), node_ctl, cfg.cross_process),
              "name": f"maglev-bench-{name}", "daemon": True}
        nodes.append((name, make(**kw)))
    feed = _live_printer(cfg, stream)
    interrupted = False
    # a full collection walks every object of this process (after a long study, millions):
    # measured here, a 160 ms stall of both node threads. Freeze what exists, pause the
    # collector while the nodes run (they make little cyclic garbage), restore after.
    gc_was_enabled = gc.isenabled()
    deaths: dict[str, Any] = {}
    t_wall = time.perf_counter()
    try:
        # inside the try: in a large process the collection itself can take a second or
        # more, and a Ctrl-C then must still end in a written (interrupted) run
        gc.collect()
        gc.freeze()
        gc.disable()
        for _, n in nodes:
            n.start()
        t_ready = time.monotonic()
        while not all(r.is_set() for r in readies):
            dead = [name for name, n in nodes if not n.is_alive()]
            if dead:
                why = "; ".join(f"{d}: {_status_text(raw, d)}" for d in dead)
                raise BenchError(f"bench node(s) {dead} ended before the start ({why})")
            if time.monotonic() - t_ready > _READY_TIMEOUT_S:
                raise BenchError(f"bench nodes not ready after {_READY_TIMEOUT_S:g} s")
            time.sleep(0.02)
        ctl["t0"].value = time.perf_counter() + 0.2
        ctl["go"].set()
        if _after_start is not None:
            _after_start(dict(nodes))
        main = nodes[0][1]  # the plant ends the run (the controller when it runs alone)
        limit = time.monotonic() + cfg.duration_s + 30.0
        while main.is_alive():
            # not main.join(0.1): a Ctrl-C inside Thread.join marks a running thread
            # stopped on Python 3.11 (bpo-45274's fix releases the live thread's lock)
            time.sleep(0.05)
            for item in ctl["live"].read():
                feed(item)
            for name, n in nodes[1:]:
                if name not in deaths and not n.is_alive():
                    deaths[name] = getattr(n, "exitcode", None)
            if time.monotonic() > limit:
                ctl["stop"].set()
                break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        ctl["stop"].set()
        _shutdown(nodes, cfg.cross_process)
        gc.unfreeze()
        if gc_was_enabled:
            gc.enable()
        if stream is not None:
            stream.write("\n")
    for name, n in nodes:
        code = getattr(n, "exitcode", None)
        if name not in deaths and code not in (None, 0):
            deaths[name] = code
    res = assemble(raw, wall_s=time.perf_counter() - t_wall, interrupted=interrupted,
                   deaths=deaths)
    res.write(out_dir)
    if interrupted:
        raise KeyboardInterrupt  # after the data is safe
    return res


def _status_text(raw: Path, name: str) -> str:
    p = raw / f"{name}_status.json"
    if not p.exists():
        return "no status written"
    st = json.loads(p.read_text())
    return st.get("message") or st.get("status", "?")


def _started(n) -> bool:
    """A thread or process that was started (one that failed to start has no id)."""
    return (getattr(n, "pid", None) if hasattr(n, "pid") else n.ident) is not None


def _shutdown(nodes, processes: bool) -> None:
    nodes = [(name, n) for name, n in nodes if _started(n)]  # a failed start joins nothing
    deadline = time.monotonic() + 5.0
    for _, n in nodes:
        n.join(max(0.0, deadline - time.monotonic()))
    if not processes:
        stuck = [name for name, n in nodes if n.is_alive()]
        if stuck:  # pragma: no cover - a thread that ignores the stop event
            raise BenchError(f"bench threads {stuck} did not stop")
        return
    for _, n in nodes:
        if n.is_alive():
            n.terminate()
    for _, n in nodes:
        n.join(2.0)
        if n.is_alive():  # pragma: no cover - ignores SIGTERM
            n.kill()
            n.join(2.0)
