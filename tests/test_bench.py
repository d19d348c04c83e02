"""The real-time bench: emulator, codec, configuration, short real-time runs.

The real-time runs are short (1-2 s of wall clock each) and their assertions
have wide margins: CI machines have 2 shared cores. What must hold anyway:
levitation, the watchdog, clean shutdown, saved data, and replay agreement.
"""

from __future__ import annotations

import _thread
import contextlib
import json
import math
import multiprocessing
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from maglev_control import ConfigurationError, ParameterError, PlantModel, TraceDelay, simulate
from maglev_control.bench import (
    BenchConfig,
    PlantEmulator,
    assemble,
    compare_offline,
    replay_offline,
    run_bench,
)
from maglev_control.bench.link import Codec, Unwrapper, resolve_channel
from maglev_control.bench.result import STALL_WARN_S

# real-time nodes, held to their deadlines: make test runs this file after the rest of the
# suite, one test at a time (not beside another worker's tests on this 2-core machine)
pytestmark = pytest.mark.realtime

# ---- emulator -----------------------------------------------------------------------


def test_emulator_matches_offline_engine_under_constant_command():
    """Same RK4 on the same right-hand side: the offline engine with a constant
    command and the emulator advanced in uneven chunks agree to rounding."""
    plant = PlantModel(input="current_lag", current_lag_s=1e-3)
    i_cmd = 1.02 * plant.params.equilibrium_current()
    x0 = plant.initial_state("target", current_A=plant.params.equilibrium_current())
    off = simulate("constant", plant, controller_params={"current_A": i_cmd}, duration_s=0.05,
                   controller_rate_Hz=1e3, initial_state=x0)
    em = PlantEmulator(plant, 1e-5, initial_state=x0)
    em.command_A = i_cmd
    rng = np.random.default_rng(3)
    t = 0.0
    for t_rec, g_off in zip(off.time[1:], off.gap[1:], strict=True):
        while em.t < t_rec - 1e-12:  # uneven wall-clock chunks, as in real time
            t = min(t_rec, em.t + rng.uniform(1e-5, 4e-4))
            em.advance_to(t + 1e-12)
        assert em.state[0] == pytest.approx(g_off, rel=1e-9, abs=1e-12)
    assert em.status == "completed"


def test_emulator_rests_on_skids_then_hits_the_rail():
    plant = PlantModel(input="current")
    em = PlantEmulator(plant)
    em.command_A = 5.0  # far below the ~18.8 A that lifts at 16 mm
    em.advance_to(0.05)
    assert em.state[0] == plant.skid_gap_m and not em.lifted
    em.command_A = 40.0  # clipped to the 30 A limit: pulls it onto the rail
    assert em.advance_to(1.0) == "rail_contact"
    assert em.state[0] == plant.rail_gap_m
    t_hit = em.t
    em.advance_to(2.0)  # an ended run stays put
    assert em.t == t_hit


def test_emulator_rejects_the_state_delay_term():
    from maglev_control import StateDelayTerm

    with pytest.raises(ConfigurationError, match="A2"):
        term = StateDelayTerm(a2=((0.3, 0.0), (0.0, 0.02)), tau_s=1e-3)
        PlantEmulator(PlantModel(state_delay=term))


# ---- codec, counters, configuration ---------------------------------------------------


def test_codec_quantises_to_the_dbc_resolution_and_round_trips():
    c = Codec()
    g, v, i, k = c.decode_sensor(c.encode_sensor(0.0085004, -0.0123456, 9.98765, 258))
    assert (g, v, i, k) == (pytest.approx(0.0085), pytest.approx(-0.01235),
                            pytest.approx(9.988), 2)
    # saturates instead of wrapping
    assert c.decode_sensor(c.encode_sensor(0.1, 1.0, 99.0, 0))[:3] == (
        pytest.approx(0.065535), pytest.approx(0.32767), pytest.approx(65.535))
    assert c.decode_command(c.encode_command(12.3456, 300, 70000)) == (
        pytest.approx(12.346), 44, 70000 % 65536)
    assert c.decode_command(c.encode_command(1.0, -1, 5))[1] == -1  # no-sample flag


def test_unwrapper_follows_a_wrapping_counter():
    u = Unwrapper(256)
    seq = [u(k % 256) for k in (250, 251, 255, 256, 300, 302, 299, 303, 400)]
    assert seq == [250, 251, 255, 256, 300, 302, 299, 303, 400]  # late frames stay old


@pytest.mark.parametrize("kw, match", [
    ({"rate_Hz": 20000}, "rate_Hz"),
    ({"duration_s": 0.01}, "duration_s"),
    ({"interface": "carrier-pigeon"}, "interface"),
    ({"interface": "socketcan"}, "channel"),
    ({"watchdog_s": 1e-3}, "watchdog_s"),
    ({"bus_load": 1.0}, "bus_load"),
    ({"safe_band_m": (0.01, 0.005)}, "safe_band_m"),
    ({"extra_delay_s": 1.0}, "extra delay"),
    ({"controller_phase": 1.0}, "controller_phase"),
    ({"scheduling": "fast"}, "scheduling"),
    ({"scheduling": "realtime", "rate_Hz": 2000, "spin_s": 3e-4}, "spin_s"),
])
def test_config_rejects_bad_values(kw, match):
    with pytest.raises((ParameterError, ConfigurationError), match=match):
        BenchConfig(**kw)


def _scheduling_in_a_child(mode, spin_ok=True):
    """What ``set_scheduling`` reports in a fresh process, and the policy it then has."""
    import subprocess
    import sys

    code = ("import os, sys\n"
            "from maglev_control.bench.nodes import set_scheduling\n"
            "from maglev_control import ConfigurationError\n"
            "try:\n"
            f"    got = set_scheduling({mode!r}, {spin_ok!r})\n"
            "except ConfigurationError as e:\n"
            "    got = 'refused: ' + str(e)\n"
            "fifo = hasattr(os, 'sched_getscheduler') and "
            "os.sched_getscheduler(0) == os.SCHED_FIFO\n"
            "print(got + '|' + str(fifo))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    got, fifo = out.rsplit("|", 1)
    return got, fifo == "True"


def test_node_scheduling_reports_what_the_os_gave():
    auto, fifo = _scheduling_in_a_child("auto")
    assert (auto, fifo) == ("SCHED_FIFO 10", True) or not fifo and (
        auto.startswith("normal (SCHED_FIFO refused") if hasattr(os, "sched_setscheduler")
        else auto == "normal (no SCHED_FIFO on this OS)")
    assert _scheduling_in_a_child("normal") == ("normal", False)
    assert _scheduling_in_a_child("auto", spin_ok=False) == (
        "normal (spin_s is half a controller period or more)", False)
    rt, rt_fifo = _scheduling_in_a_child("realtime")
    if fifo:
        assert (rt, rt_fifo) == ("SCHED_FIFO 10", True)
    else:  # required and refused: an error naming the setting, the policy unchanged
        assert rt.startswith("refused: scheduling='realtime'") and not rt_fifo


def test_udp_links_get_their_own_port():
    a = resolve_channel(BenchConfig(interface="udp_multicast"))
    b = resolve_channel(BenchConfig(interface="udp_multicast"))
    assert a["loopback_only"] and a["channel"] == b["channel"]
    v1, v2 = resolve_channel(BenchConfig()), resolve_channel(BenchConfig())
    assert v1["channel"] != v2["channel"]


def test_trace_delay_of_tick_uses_ages_as_given(tmp_path):
    ages = np.array([1e-3, 2e-3, 0.5e-3, 0.0])
    f = tmp_path / "trace.csv"
    np.savetxt(f, ages, header="age_s", comments="")
    tr = TraceDelay(f)
    assert tr.of == "tick"
    got = tr.ages(np.arange(4) * 1e-3, np.random.default_rng(0))
    np.testing.assert_array_equal(got, ages)
    with pytest.raises(ParameterError, match="finite"):
        TraceDelay([1e-3, np.nan], of="tick")


# ---- real-time runs -------------------------------------------------------------------


def _no_children_left():
    deadline = time.monotonic() + 5.0
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.05)
    return not multiprocessing.active_children()


def _signal(pid, sig):
    with contextlib.suppress(ProcessLookupError):  # that run ended before
        os.kill(pid, sig)


def _why(res):
    """A failed run's message with what the bench measured of the machine."""
    return (f"{res.run.message}; warnings {res.warnings()}; stalls {res.timing.get('stalls')}; "
            f"scheduling { {n: s.get('scheduling') for n, s in res.node_status.items()} }")


def _bench(cfg, path, expect, hook=None):
    """``run_bench`` that allows the machine one stall. When a run misses the
    ``expect``ed status *and* its own diagnostics (``BenchResult.warnings``) name a node
    held off the CPU shortly before it ended, the run is repeated once, in a fresh
    folder: the lift from the skids reaches the rail in about 50 ms under a stale
    command, so one long pause of a shared CI machine ends a run that the bench did
    right. A miss without a diagnosed stall, or a second miss, fails the test."""
    res = run_bench(cfg, path / "try1", _after_start=hook)
    if res.run.status != expect and res.warnings():
        print(f"repeating once after a diagnosed machine stall: {_why(res)}")
        res = run_bench(cfg, path / "try2", _after_start=hook)
    return res


def _check_levitates(res, duration):
    r = res.run
    assert r.status == "completed", _why(res)
    assert abs(r.gap[-1] - 0.0085) < 1e-4  # holds 8.5 mm within 0.1 mm
    assert np.all(np.isfinite(r.gap))
    t = res.timing
    # a measurement, not a promise: a loaded 2-core machine skips ticks (seen: 875 Hz
    # with both cores busy elsewhere); far off means the node does not keep time at all
    assert 600.0 < t["achieved_rate_Hz"] < 1010.0
    assert t["tick_jitter"]["n"] > 0.6 * duration * 1000
    assert 0.0 < t["loop_latency"]["median"] < 5e-3
    assert t["sensor_latency"]["n"] > 0.6 * duration * 1000
    for name in ("trajectory_csv", "ticks_csv", "latency_trace_csv", "summary_json", "figure",
                 "timing_figure"):
        assert os.path.exists(res.files[name]), name


def _stalled(res):
    """The nodes' own record of being held off the CPU for STALL_WARN_S or more."""
    return {n: st for n, st in res.timing.get("stalls", {}).items()
            if (st.get("max_s") or 0.0) >= STALL_WARN_S}


def test_bench_over_the_virtual_bus_levitates_and_replays(tmp_path):
    """The recorded trace replays offline and the trajectories agree closely. A run whose
    replay strays *and* whose nodes recorded being held off the CPU is repeated once (a
    fresh-clone CI run with two suites on 2 cores once strayed 26 % of the lift in the
    lift's transient); a second miss, or a miss without a recorded stall, fails."""
    for attempt in (1, 2):
        res = _bench(BenchConfig(controller="pd", duration_s=2.0), tmp_path / f"a{attempt}",
                     "completed")
        _check_levitates(res, 2.0)
        off = replay_offline(res)
        cmp = compare_offline(res, off, settle_after_s=1.0)
        close = (off.status == "completed" and cmp["gap_rms_diff_after_settle_um"] < 20.0
                 and cmp["gap_max_diff_pct_of_lift"] < 10.0)
        if close or attempt == 2 or not _stalled(res):
            break
        print(f"repeating once: the replay strayed ({cmp}) after recorded stalls "
              f"{_stalled(res)}")
    tmp_path = Path(res.files["summary_json"]).parent
    assert off.status == "completed"
    assert cmp["gap_rms_diff_after_settle_um"] < 20.0, (cmp, _stalled(res))
    assert cmp["gap_max_diff_pct_of_lift"] < 10.0, (cmp, _stalled(res))
    # ... also from the files alone: the raw logs and the CSV trace
    again = assemble(tmp_path / "raw")
    np.testing.assert_array_equal(again.run.gap, res.run.gap)
    tr = TraceDelay(res.files["latency_trace_csv"])
    assert tr.of == "tick" and tr.delays.size == res.latency_trace()[0].size
    summary = json.loads((tmp_path / "bench_summary.json").read_text())
    assert summary["status"] == "completed" and summary["timing"]["loop_latency"]["n"] > 0


def test_bench_across_processes_over_udp_multicast(tmp_path, capsys):
    pids = []

    def note_pids(nodes):
        pids[:] = [n.pid for n in nodes.values()]

    res = _bench(BenchConfig(controller="pd", duration_s=2.0, interface="udp_multicast",
                             live=True), tmp_path, "completed", note_pids)
    _check_levitates(res, 2.0)
    # the live line crossed the processes through the shared board: the plant's gap and
    # the controller's tick count, as the nodes posted them
    line = capsys.readouterr().err.split("\r")[-1]
    gap_mm = float(line.split("gap=")[1].split("mm")[0])
    assert abs(gap_mm - 8.5) < 0.3, line
    assert int(line.split("ticks=")[1].split()[0]) > 500, line
    assert len(pids) == 2 and len(set(pids) | {os.getpid()}) == 3  # really two processes
    want = _scheduling_in_a_child("auto")[0]  # each node took what the OS gives a process
    assert [res.node_status[n]["scheduling"] for n in ("plant", "controller")] == [want] * 2
    assert _no_children_left()
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_watchdog_lands_the_magnet_when_the_controller_process_is_killed(tmp_path):
    kill_at = 1.0
    killed = {}

    def killer(nodes):
        def go():
            time.sleep(kill_at + 0.2)  # t0 is 0.2 s after the hook
            killed["t"] = time.perf_counter()
            _signal(nodes["controller"].pid, signal.SIGKILL)

        threading.Thread(target=go, daemon=True).start()

    cfg = BenchConfig(controller="pd", duration_s=4.0, interface="udp_multicast",
                      watchdog_s=0.05)
    res = _bench(cfg, tmp_path, "watchdog_landing", killer)
    r = res.run
    assert r.status == "watchdog_landing", _why(res)
    assert r.gap[-1] >= 0.0159  # back on its skids
    assert r.t_end < 3.0  # ended long before the 4 s
    land = res.node_status["plant"]["landing_started_s"]
    assert kill_at < land < kill_at + 0.05 + 0.3  # watchdog + slack for a loaded machine
    # the gap was held until the kill, and the controller's data up to then is saved
    before = r.time < kill_at
    assert np.all(np.abs(r.gap[before & (r.time > 0.5)] - 0.0085) < 2e-4)
    assert res.ticks["tick"].size > 0.6 * kill_at * 1000
    assert res.node_status["controller"]["exit_code"] == -signal.SIGKILL
    assert _no_children_left()
    # lost frames are counted only where both logs reach (the killed node's last log
    # chunk is gone): never negative, and loopback UDP loses next to nothing (was -8 to
    # -192 command and 98-280 sensor frames, issue 18)
    assert 0 <= res.timing["lost_command_frames"] <= 5
    assert 0 <= res.timing["lost_sensor_frames"] <= 5


def test_a_killed_plant_process_ends_the_run_and_nothing_survives(tmp_path):
    pids = {}

    def killer(nodes):
        pids.update({k: n.pid for k, n in nodes.items()})
        threading.Timer(0.8, _signal, (nodes["plant"].pid, signal.SIGKILL)).start()

    res = _bench(BenchConfig(controller="pd", duration_s=5.0, interface="udp_multicast"),
                 tmp_path, "plant_lost", killer)
    assert res.run.status == "plant_lost", _why(res)
    # ended at the kill (0.6 s into the run), not after 5 s: the controller node's own
    # clock says when its loop stopped (the wall time also holds the nodes' start-up,
    # seconds on a loaded machine: CI saw 5.3 s of wall time for a run that ended at
    # the kill)
    assert res.node_status["controller"]["t_loop_end"] < 4.0, res.node_status
    assert res.node_status["plant"]["exit_code"] == -signal.SIGKILL
    assert res.run.time.size > 200  # the plant's records up to its last flush are kept
    assert _no_children_left()
    for pid in pids.values():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def _spin_on_the_control_block(ctl, started):
    started.set()
    k = 0.0
    while True:  # as a node's loop: poll the flags, post live values
        ctl["stop"].is_set()
        ctl["go"].is_set()
        k += 1.0
        ctl["live"].post("controller", (k, k, k, k))


def test_a_node_killed_at_any_instant_leaves_the_control_block_usable():
    """CI hung 90 minutes: the controller, SIGKILLed inside ``multiprocessing.Event.
    is_set()``, left the event's semaphore held, and the supervisor's ``stop.set()``
    waited for ever (a spinning process killed after 10 ms left an Event locked in 20 of
    40 tries here). The control block holds no lock: after each of 30 kills at random
    instants the supervisor's side sets, reads and waits within its timeouts."""
    from maglev_control.bench.control import Flag, control_block

    ctx = multiprocessing.get_context("fork")  # the block does not depend on the start
    rng = np.random.default_rng(7)            # method; fork makes 30 children cheap
    for _ in range(30):
        ctl = control_block(True, ctx)
        started = Flag(ctx)
        p = ctx.Process(target=_spin_on_the_control_block, args=(ctl, started), daemon=True)
        p.start()
        assert started.wait(10.0)
        time.sleep(rng.uniform(0.001, 0.02))
        os.kill(p.pid, signal.SIGKILL)
        p.join(5.0)
        done = threading.Event()

        def supervisor_side(ctl=ctl, done=done):
            ctl["stop"].set()
            assert ctl["stop"].wait(0.5) and not ctl["go"].wait(0.01)
            ctl["t0"].value = 1.5
            ctl["live"].read()
            done.set()

        t = threading.Thread(target=supervisor_side, daemon=True)
        t.start()
        t.join(5.0)
        assert done.is_set(), "the supervisor's side blocked on what the killed node held"
        assert ctl["t0"].value == 1.5


def test_live_board_skips_a_slot_caught_mid_write_and_reads_each_post_once():
    from maglev_control.bench.control import LiveBoard

    b = LiveBoard(("plant", "controller"))
    assert b.read() == []
    b.post("plant", (0.5, 0.0085, 18.2, 18.0))
    b.post("nobody", (1.0, 2.0, 3.0, 4.0))  # not a slot: ignored
    assert b.read() == [("plant", 0.5, 0.0085, 18.2, 18.0)]
    assert b.read() == []  # nothing new
    b._data[0] += 1.0  # the plant is half-way through its next post
    b._data[1] = 0.75
    assert b.read() == []  # a torn line is not shown
    b._data[2], b._data[3], b._data[4] = 0.0086, 18.3, 18.1
    b._data[0] += 1.0
    b.post("controller", (0.75, 750.0, 0.0, 2e-5))
    assert b.read() == [("plant", 0.75, 0.0086, 18.3, 18.1),
                        ("controller", 0.75, 750.0, 0.0, 2e-5)]


def _pause(pid, at_s, for_s):
    """SIGSTOP the process ``at_s`` after the start (0.2 s after the hook), SIGCONT it
    ``for_s`` later: a node held off the CPU, as a loaded machine does."""
    threading.Timer(0.2 + at_s, _signal, (pid, signal.SIGSTOP)).start()
    threading.Timer(0.2 + at_s + for_s, _signal, (pid, signal.SIGCONT)).start()


def test_a_node_held_off_the_cpu_shows_as_a_stall_and_is_named_when_the_run_fails(tmp_path):
    def pauses(nodes):
        _pause(nodes["plant"].pid, 0.6, 0.03)  # short: the loop rides it out
        _pause(nodes["controller"].pid, 1.2, 0.15)  # longer than the 50 ms watchdog

    res = run_bench(BenchConfig(controller="pd", duration_s=3.0, interface="udp_multicast"),
                    tmp_path, _after_start=pauses)
    st = res.timing["stalls"]
    assert res.run.status == "watchdog_landing", _why(res)
    land = res.node_status["plant"]["landing_started_s"]
    assert 1.2 + 0.05 - 0.01 < land < 1.2 + 0.15  # the watchdog, during the pause
    # the pauses, measured from the nodes' own records (signals land within a few ms)
    assert 0.02 < st["plant"]["max_s"] < 0.06 and 0.55 < st["plant"]["at_s"] < 0.7
    assert 0.12 < st["controller"]["max_s"] < 0.2 and 1.15 < st["controller"]["at_s"] < 1.3
    assert st["plant"]["n_over_warn"] >= 1 and st["controller"]["n_over_warn"] >= 1
    # the commands that queued up while the plant was stopped act from their arrival (the
    # kernel's receive stamps), a period apart, not from when the loop read them
    t_rx = res.commands["t_rx"]
    queued = t_rx[(t_rx > st["plant"]["at_s"]) & (t_rx < st["plant"]["at_s"] + st["plant"][
        "max_s"])]
    assert queued.size > 15 and 0.8e-3 < np.median(np.diff(queued)) < 1.2e-3, queued
    # only the controller's pause came shortly before the landing: it alone is named
    (w,) = res.warnings()
    assert w.startswith("the controller node was held off the CPU for 1")
    summary = json.loads(Path(res.files["summary_json"]).read_text())
    assert summary["warnings"] == [w]
    assert _no_children_left()


@pytest.mark.parametrize("phase", ["top", "empty_recv", "rechecked", "sampled"])
def test_commands_queued_while_the_plant_loop_is_held_act_at_their_own_times(
        tmp_path, monkeypatch, phase):
    """Where a stop lands in the plant loop, chosen (the loop holds itself there for
    40 ms; a SIGSTOP lands anywhere): at the top of a pass, after a receive that timed
    out, after the second look at the queue, between taking a sample and sending it.
    In every case the commands that queued meanwhile act at their receive stamps, a
    controller period apart and in order, not all at the resume instant (before the
    fix in b7a8706, a stop after an empty receive made all of them act at once)."""
    monkeypatch.setenv("MAGLEV_BENCH_HOLD", f"{phase}@0.6+0.04")
    res = run_bench(BenchConfig(controller="pd", duration_s=1.2, interface="udp_multicast"),
                    tmp_path)
    assert res.run.status == "completed", _why(res)
    st = res.timing["stalls"]["plant"]
    assert st["max_s"] >= 0.035 and 0.55 < st["at_s"] < 0.7, st  # the node's own record
    t_rx = res.commands["t_rx"]
    queued = t_rx[(t_rx > st["at_s"]) & (t_rx < st["at_s"] + st["max_s"])]
    assert queued.size > 20, queued
    gaps = np.diff(queued)
    assert np.all(gaps > 0.0) and 0.8e-3 < np.median(gaps) < 1.2e-3, gaps
    assert _no_children_left()


def test_the_watchdog_cuts_at_its_deadline_also_when_the_plant_loop_was_held_off(tmp_path):
    """The controller goes silent at 0.6 s; the plant process is stopped from 0.61 s (the
    last command is in by then) to 0.86 s, across the watchdog's deadline. The current
    must be cut at the deadline, as a rig's own watchdog would, not when the loop gets
    back 0.2 s later (until then the magnet would have flown under the held command)."""
    cfg = BenchConfig(controller="pd", duration_s=2.0, interface="udp_multicast",
                      stop_commands_at_s=0.6)
    res = run_bench(cfg, tmp_path,
                    _after_start=lambda nodes: _pause(nodes["plant"].pid, 0.61, 0.25))
    assert res.run.status == "watchdog_landing", _why(res)
    last = float(res.commands["t_rx"].max())  # when the plant had the last command
    deadline = last + cfg.watchdog_s
    st = res.timing["stalls"]["plant"]
    assert st["at_s"] < deadline < st["at_s"] + st["max_s"], st  # the pause spans it
    assert res.node_status["plant"]["landing_started_s"] == deadline
    r = res.run
    after = r.time > st["at_s"] + 1e-9  # the first samples after the pause
    assert after.any() and np.all(r.command[after] == 0.0)
    assert r.gap[-1] >= 0.0159 and r.gap.min() > 0.0  # landed, never near the rail
    assert _no_children_left()


def test_watchdog_and_safe_band_in_process(tmp_path):
    res = _bench(BenchConfig(controller="pd", duration_s=3.0, stop_commands_at_s=0.6),
                 tmp_path / "silent", "watchdog_landing")
    assert res.run.status == "watchdog_landing", _why(res)
    assert 0.6 < res.node_status["plant"]["landing_started_s"] < 0.6 + 0.05 + 0.3
    assert res.run.gap[-1] >= 0.0159
    # a constant 19.5 A (18.8 A holds it at 16 mm) lifts the magnet and pulls it up, ever
    # faster; leaving a 12-15.5 mm band cuts the current and it drops back onto the skids
    res = run_bench(BenchConfig(controller="constant", controller_params={"current_A": 19.5},
                                duration_s=2.0, safe_band_m=(0.012, 0.0155)),
                    tmp_path / "band")
    assert res.run.status == "safe_band_landing", res.run.message
    assert res.run.gap.min() > 0.0 and res.run.gap[-1] >= 0.0159


def test_injected_delay_and_bus_load_show_in_the_latency(tmp_path):
    cfg = BenchConfig(controller="pd", duration_s=1.5, extra_delay_s=2e-3, bus_load=0.6)
    res = _bench(cfg, tmp_path, "completed")
    assert res.run.status == "completed", _why(res)
    sl, tl = res.timing["sensor_latency"], res.timing["transport_latency"]
    # 2 ms injected + arbitration at 60 % load (a frame is ~0.25 ms at 500 kbit/s)
    assert 2.1e-3 < sl["median"] < 4e-3
    assert tl["median"] < sl["median"] - 2e-3
    assert res.node_status["background"]["frames"] > 0.5 * 1.5 * 1000


def test_ctrl_c_stops_the_bench_and_keeps_the_data(tmp_path):
    # the interrupt 1 s after the nodes run (a fixed 1.2 s from the call once landed
    # before the run had started: the supervisor's garbage collection in a large test
    # process, and the summary was never written). The magnet stays on its skids under
    # a constant 2 A, with a 2 s watchdog: nothing but the interrupt can end the run (with
    # PD and the 50 ms watchdog, two suites at once on 2 cores once starved the
    # controller at its start: "watchdog_landing" before the interrupt came)
    def arm(nodes):
        threading.Timer(1.0, _thread.interrupt_main).start()

    cfg = BenchConfig(controller="constant", controller_params={"current_A": 2.0},
                      duration_s=10.0, watchdog_s=2.0)
    with pytest.raises(KeyboardInterrupt):
        run_bench(cfg, tmp_path, _after_start=arm)
    summary = json.loads((tmp_path / "bench_summary.json").read_text())
    assert summary["status"] == "interrupted"
    data = np.genfromtxt(tmp_path / "bench_trajectory.csv", delimiter=",", names=True)
    # what the run itself says it did (how far it got before the interrupt depends on how
    # long this machine took to start the nodes: a fresh-clone run once had 0.25 s, where
    # a fixed "more than 300 samples" failed), and the saved trajectory holds all of it
    t_end, rate = summary["t_end_s"], summary["rate_Hz"]
    missed = summary["node_status"]["plant"].get("samples_missed") or 0
    assert 0.0 < t_end < 5.0  # it ran, and the interrupt stopped it long before its 10 s
    assert data["time_s"][-1] == pytest.approx(t_end, abs=2.0 / rate)  # kept to the stop
    assert data.size >= 0.9 * t_end * rate - missed  # every sample the plant took
    assert math.isfinite(float(data["gap_m"][-1]))


def test_controller_alone_against_a_separate_plant_rig(tmp_path):
    """The hardware path: the controller node alone on the interface, the plant a
    separate program (here the emulator started as a software rig by the CLI)."""
    import subprocess
    import sys

    from maglev_control.bench.link import free_udp_port

    port = free_udp_port()
    rig = subprocess.Popen(
        [sys.executable, "-m", "maglev_control.cli", "bench", "--nodes", "plant", "--interface",
         "udp_multicast", "--port", str(port), "--duration", "8", "--quiet",
         "--out", str(tmp_path / "rig")], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        res = run_bench(BenchConfig(controller="pd", duration_s=2.5, interface="udp_multicast",
                                    port=port, nodes="controller"), tmp_path / "ctrl")
        out, _ = rig.communicate(timeout=30)
    finally:
        if rig.poll() is None:
            rig.kill()
    r = res.run
    assert r.status == "completed", r.message
    assert r.meta["interpretation"].startswith("bench, controller node alone")
    assert abs(r.gap[-1] - 0.0085) < 2e-4  # what it measured: the rig levitates
    assert res.timing["tick_jitter"]["n"] > 1500
    # the rig: lifted, held while the controller ran, landed when it went silent
    rig_summary = json.loads((tmp_path / "rig" / "bench_summary.json").read_text())
    assert rig_summary["status"] == "watchdog_landing", out.decode()[-2000:]
    rig_traj = np.genfromtxt(tmp_path / "rig" / "bench_trajectory.csv", delimiter=",",
                             names=True)
    assert rig_traj["gap_m"].min() < 0.0087 and rig_traj["gap_m"][-1] >= 0.0159
    with pytest.raises(ConfigurationError, match="nodes='both'"):
        replay_offline(res)
    with pytest.raises(ConfigurationError, match="port"):
        BenchConfig(interface="udp_multicast", nodes="controller")


def test_a_run_is_assembled_from_its_nodes_logs_after_the_supervisor_died(tmp_path, capsys):
    """The supervisor writes the results after the nodes stop; killed, it leaves only the
    nodes' logs in raw/. ``maglev bench --assemble DIR`` builds the same result from them."""
    from maglev_control.cli import main

    out = tmp_path / "run"
    res = run_bench(BenchConfig(controller="pd", duration_s=1.0), out)
    before = json.loads(Path(res.files["summary_json"]).read_text())
    for f in res.files.values():  # what a dead supervisor never wrote
        Path(f).unlink()
    rc = main(["bench", "--assemble", str(out), "--no-replay"])
    assert rc == (0 if res.run.status == "completed" else 1)
    after = json.loads((out / "bench_summary.json").read_text())
    for k in ("status", "t_end_s", "controller", "interface"):
        assert after[k] == before[k], k
    assert (out / "bench_trajectory.csv").stat().st_size > 0
    assert "assembled" in capsys.readouterr().err
    assert main(["bench", "--assemble", str(tmp_path / "nothing")]) == 2
    assert "holds no bench run" in capsys.readouterr().err
