"""CAN bus: frame lengths, stuffing, CRC, arbitration, load, analysis, delay models."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import maglev_control as mc
from maglev_control import ConfigurationError, ParameterError, TraceDelay
from maglev_control.canbus import (
    CanBus,
    CanBusDelay,
    Message,
    background_messages,
    crc15,
    load_dbc,
    loop_messages,
    parse_bitrate,
    response_times,
    stuffed_body_bits,
    stuffed_frame_bits,
    unstuffed_bits,
    worst_case_bits,
)
from maglev_control.canbus.frames import count_stuff_bits, fd_frame_time, frame_bits


def test_frame_length_formulas():
    assert unstuffed_bits(8) == 111 and worst_case_bits(8) == 135
    for n in range(9):
        assert unstuffed_bits(n) == 47 + 8 * n
        assert unstuffed_bits(n, extended=True) == 67 + 8 * n
        for ext, g in ((False, 34), (True, 54)):
            assert worst_case_bits(n, ext) == g + 8 * n + 13 + (g + 8 * n - 1) // 4
        # the exact unstuffed body matches the formula
        assert len(frame_bits(0x123, bytes(n))) + 13 == unstuffed_bits(n)
        assert len(frame_bits(0x1234567, bytes(n), True)) + 13 == unstuffed_bits(n, True)


def _stuff(bits):
    out, run_val, run_len = [], -1, 0
    for b in bits:
        out.append(b)
        run_len = run_len + 1 if b == run_val else 1
        run_val = b
        if run_len == 5:
            out.append(1 - b)
            run_val, run_len = 1 - b, 1
    return out


def _destuff(stream):
    out, run_val, run_len, skip = [], -1, 0, False
    for b in stream:
        if skip:
            skip = False
            run_val, run_len = b, 1
            continue
        out.append(b)
        run_len = run_len + 1 if b == run_val else 1
        run_val = b
        if run_len == 5:
            skip = True
    return out


def test_hand_stuffed_examples():
    assert count_stuff_bits([0] * 4) == 0
    assert count_stuff_bits([0] * 5) == 1
    assert count_stuff_bits([0] * 9) == 1
    assert count_stuff_bits([0] * 10) == 2
    # the stuff bit (1) after five 0s joins four 1s: a run of five, stuffed again
    assert count_stuff_bits([0] * 5 + [1] * 4) == 2
    assert count_stuff_bits([0, 1] * 20) == 0
    assert _stuff([0] * 5 + [1] * 4) == [0] * 5 + [1] + [1] * 4 + [0]


def test_stuffing_against_an_independent_stuffer():
    rng = np.random.default_rng(3)
    for _ in range(300):
        ext = bool(rng.integers(0, 2))
        cid = int(rng.integers(0, 1 << (29 if ext else 11)))
        data = rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8).tobytes()
        bits = frame_bits(cid, data, ext)
        stream = _stuff(bits)
        runs = np.diff(np.flatnonzero(np.diff(np.r_[-1, stream, -1]) != 0))
        assert runs.max() <= 5
        assert _destuff(stream) == bits
        assert stuffed_frame_bits(cid, data, ext) == len(stream) + 13
        assert stuffed_body_bits(cid, data, ext) == len(stream)  # compiled twin
        assert len(stream) + 13 <= worst_case_bits(len(data), ext)


def test_the_compiled_stuffer_refuses_what_frame_bits_refuses():
    """Its compiled twin writes into a classic-CAN buffer: a 9-byte payload or an
    identifier out of range is refused before it runs (it wrote past the buffer)."""
    for cid, data, ext, match in ((1, bytes(9), False, "0..8 bytes"),
                                  (1, bytes(13), True, "0..8 bytes"),
                                  (2048, b"", False, "11-bit identifier"),
                                  (1 << 29, b"", True, "29-bit identifier"),
                                  (-1, b"", False, "11-bit identifier")):
        with pytest.raises(ParameterError, match=match):
            stuffed_body_bits(cid, data, ext)
        with pytest.raises(ParameterError):
            frame_bits(cid, data, ext)


def test_uniform_payloads_stuff_most():
    """All-zero and all-one payloads stuff more than any random payload of the same id."""
    rng = np.random.default_rng(5)
    for cid in (0x010, 0x3A5, 0x7F0):
        rand = [stuffed_frame_bits(cid, rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
                for _ in range(500)]
        assert stuffed_frame_bits(cid, bytes(8)) > max(rand)
        assert stuffed_frame_bits(cid, b"\xff" * 8) > max(rand)


def test_crc15_is_polynomial_division():
    rng = np.random.default_rng(9)
    for _ in range(50):
        bits = rng.integers(0, 2, int(rng.integers(1, 120))).tolist()
        value = int("".join(map(str, bits)), 2) << 15
        poly = 0xC599  # x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1
        while value.bit_length() > 15:
            value ^= poly << (value.bit_length() - 16)
        assert crc15(bits) == value


def test_bitrates_and_fd():
    assert parse_bitrate("500k") == 500_000 and parse_bitrate("1M") == 1_000_000
    assert parse_bitrate(250000) == 250_000
    with pytest.raises(ParameterError, match="unknown bit rate"):
        parse_bitrate("300k")
    # CAN FD with bit-rate switch is faster than without, and grows with the payload
    assert fd_frame_time(64, 500_000, 2_000_000) < fd_frame_time(64, 500_000, 500_000, brs=False)
    assert fd_frame_time(8, 500_000, 2_000_000) < fd_frame_time(64, 500_000, 2_000_000)
    with pytest.raises(ParameterError):
        fd_frame_time(9, 500_000, 2_000_000)


def _fixed(data: bytes):
    return lambda k, rng: data


def test_arbitration_order_on_a_hand_built_timeline():
    rate = 500_000
    data = bytes(8)
    msgs = [Message(f"m{i}", cid, 8, period_s=1.0, payload=_fixed(data))
            for i, cid in ((3, 3), (1, 1), (2, 2))]
    res = CanBus(msgs, rate).run(0.01)
    C = {m.name: stuffed_frame_bits(m.can_id, data) / rate for m in msgs}
    s = {m.name: res.logs[m.name].start[0] for m in msgs}
    assert s["m1"] == 0.0
    assert s["m2"] == pytest.approx(C["m1"], abs=1e-12)
    assert s["m3"] == pytest.approx(C["m1"] + C["m2"], abs=1e-12)
    # reception is at the end of EOF, 3 bits (the interframe space) before the bus frees
    assert res.logs["m1"].reception[0] == pytest.approx(C["m1"] - 3 / rate, abs=1e-12)
    # non-preemptive: a high-priority frame released during a low one waits for it
    msgs2 = [Message("low", 0x700, 8, period_s=1.0, payload=_fixed(data)),
             Message("high", 0x001, 8, period_s=1.0, phase_s=10e-6, payload=_fixed(data))]
    r2 = CanBus(msgs2, rate).run(0.01)
    c_low = stuffed_frame_bits(0x700, data) / rate
    assert r2.logs["high"].start[0] == pytest.approx(c_low, abs=1e-12)


@pytest.mark.parametrize("load", [0.3, 0.6, 0.9])
def test_achieved_load_within_two_percent(load):
    loop = loop_messages(1e-3, "lowest")
    bg = background_messages(500_000, load, reserved=loop, seed=2)
    res = CanBus(loop + bg, "500k", seed=1).run(10.0)
    assert abs(res.offered_load - load) <= 0.02
    # what the bus carries is less only by the frames it dropped (overwritten samples)
    lost_bits = sum(res.logs[m.name].lost.sum() * 112 for m in loop + bg) / 500_000 / 10.0
    assert res.load <= res.offered_load + 1e-9
    assert res.load >= res.offered_load - lost_bits - 0.02


@pytest.mark.parametrize("rate, period", [(125_000, 4e-3), (500_000, 1e-3)])
def test_the_offered_load_stays_within_two_percent_and_below_one_near_saturation(rate,
                                                                                 period):
    """Planned with the loop frames' own payloads (the DBC sensor frame stuffs more than
    random bytes), targets up to 0.999 stay below a saturated bus (issue 18: 0.999 gave
    an offered 1.0026, 0.99 at 125 kbit/s 1.0041)."""
    from maglev_control.canbus import message_frame_bits

    loop = loop_messages(period, "lowest")
    assert message_frame_bits(loop[0]) > message_frame_bits(
        Message("random", loop[0].can_id, 8, period_s=period))  # the reason
    for load in (0.95, 0.99, 0.999):
        bg = background_messages(rate, load, reserved=loop, seed=0)
        res = CanBus(loop + bg, rate, seed=1).run(2.0)
        assert abs(res.offered_load - load) <= 0.02 * load
        assert res.offered_load < 1.0, (load, res.offered_load)


def test_response_times_of_some_messages_equal_those_of_the_whole_analysis():
    rate = 500_000
    loop = loop_messages(1e-3)
    msgs = loop + background_messages(rate, 0.7, reserved=loop, seed=2, jitter_fraction=0.05,
                                      drift_ppm=50.0)
    full = response_times(msgs, rate)
    for names in ([msgs[0].name], [msgs[-1].name, msgs[3].name], [m.name for m in loop]):
        part = response_times(msgs, rate, names=names)
        assert sorted(part) == sorted(names)
        assert all(part[n] == full[n] for n in names)
    with pytest.raises(ParameterError, match="nope"):
        response_times(msgs, rate, names=["nope"])


def test_response_times_hand_example():
    rate = 500_000
    hi = Message("hi", 1, 8, period_s=10e-3)
    lo = Message("lo", 2, 8, period_s=10e-3)
    C = 135 / rate
    rt = response_times([hi, lo], rate)
    assert rt["hi"].blocking_s == pytest.approx(C)
    assert rt["hi"].R_s == pytest.approx(2 * C)  # blocked by one lo frame, then itself
    assert rt["lo"].R_s == pytest.approx(2 * C)  # waits for one hi frame
    assert rt["hi"].schedulable and rt["lo"].schedulable
    over = [Message(f"m{k}", k, 8, period_s=0.5e-3) for k in range(3)]  # 3 x 0.27 ms / 0.5 ms
    assert not response_times(over, rate)["m2"].schedulable
    # an iteration cut off before it converges proves no bound: inf, not its last value
    cut = response_times([hi, lo], rate, max_iterations=1)
    assert cut["lo"].R_s == math.inf and not cut["lo"].schedulable
    assert response_times([hi, lo], rate, max_iterations=3)["lo"].R_s == pytest.approx(2 * C)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(1, 2000), st.sampled_from([1, 2, 5, 10, 20]),
                          st.integers(0, 8), st.floats(0.0, 0.3)),
                min_size=2, max_size=7, unique_by=lambda t: t[0]),
       st.integers(0, 1000))
def test_simulated_delay_never_exceeds_the_analytic_bound(spec, seed):
    msgs = [Message(f"m{cid}", cid, n, period_s=p * 1e-3, jitter_s=j * p * 1e-3,
                    phase_s=0.0) for cid, p, n, j in spec]
    rt = response_times(msgs, 500_000)
    if not all(r.schedulable for r in rt.values()):
        return
    res = CanBus(msgs, "500k", seed=seed).run(0.5)
    for m in msgs:
        d = res.logs[m.name].delay
        d = d[np.isfinite(d)]
        if d.size:
            assert d.max() <= rt[m.name].R_s + 1e-12


def test_highest_priority_delay_is_at_most_one_blocking_frame_plus_its_own():
    loop = loop_messages(1e-3, "highest")
    bg = background_messages(500_000, 0.9, reserved=loop, seed=4)
    res = CanBus(loop + bg, "500k", seed=2).run(5.0)
    d = res.logs["GapSensor"].delay
    c_max_lp = max(m.worst_case_time(500_000) for m in bg)
    assert np.nanmax(d) <= c_max_lp + loop[0].worst_case_time(500_000)
    assert not res.logs["GapSensor"].lost.any()


def test_overwrite_and_fifo_differ_under_overload():
    bg = [Message(f"hp{k}", 0x010 + k, 8, period_s=1e-3) for k in range(3)]  # ~0.7 load
    out = {}
    for policy in ("fifo", "overwrite"):
        victim = Message("victim", 0x700, 8, period_s=0.5e-3, buffer=policy, queue_length=64)
        res = CanBus(bg + [victim], "500k", seed=0).run(1.0)
        log = res.logs["victim"]
        out[policy] = (np.nanmax(log.delay), log.lost.mean())
    assert out["fifo"][0] > 5 * out["overwrite"][0]  # the queue fills: stale data
    assert out["overwrite"][1] > 0.3  # the mailbox loses old samples instead
    assert out["overwrite"][0] < 2e-3


def test_bus_is_deterministic_by_seed():
    loop = loop_messages(1e-3, "lowest")
    bg = background_messages(500_000, 0.6, reserved=loop, seed=1, jitter_fraction=0.1)
    a = CanBus(loop + bg, "500k", seed=5, bit_error_rate=1e-4).run(1.0)
    b = CanBus(loop + bg, "500k", seed=5, bit_error_rate=1e-4).run(1.0)
    c = CanBus(loop + bg, "500k", seed=6, bit_error_rate=1e-4).run(1.0)
    np.testing.assert_array_equal(a.logs["GapSensor"].reception, b.logs["GapSensor"].reception)
    assert not np.array_equal(a.logs["GapSensor"].reception, c.logs["GapSensor"].reception,
                              equal_nan=True)
    assert a.error_frames > 0


def test_bad_bus_input():
    with pytest.raises(ParameterError, match="bus load"):
        background_messages(500_000, 1.0)
    with pytest.raises(ParameterError, match="bus load"):
        CanBusDelay(load=1.2)
    with pytest.raises(ConfigurationError, match="already load the bus"):
        background_messages(500_000, 0.3, reserved=loop_messages(0.2e-3, "lowest"))
    with pytest.raises(ParameterError, match="unknown bit rate"):
        CanBus([Message("a", 1)], "333k")
    with pytest.raises(ParameterError, match="period_s"):
        Message("a", 1, period_s=-1e-3)
    with pytest.raises(ParameterError, match="duplicate CAN identifiers"):
        CanBus([Message("a", 5), Message("b", 5)])
    with pytest.raises(ParameterError, match="can_id"):
        Message("a", 4096)


def test_dbc_frames_round_trip():
    db = load_dbc()
    msg = db.get_message_by_name("GapSensor")
    assert msg.length == 8
    raw = db.encode_message("GapSensor", {"Gap": 8.5, "Velocity": -1.25, "Current": 9.98,
                                          "Counter": 7, "Status": 1})
    dec = db.decode_message("GapSensor", raw)
    assert dec["Gap"] == pytest.approx(8.5) and dec["Velocity"] == pytest.approx(-1.25)
    assert dec["Counter"] == 7
    assert db.get_message_by_name("CurrentCommand").length == 8


def test_can_delay_model_in_the_closed_loop():
    dm = CanBusDelay(load=0.6, priority="lowest")
    r1 = mc.simulate("pd", delay=dm, duration_s=0.5, seed=3)
    r2 = mc.simulate("pd", delay=CanBusDelay(load=0.6, priority="lowest"), duration_s=0.5,
                     seed=3)
    assert r1.status == "completed"
    np.testing.assert_array_equal(r1.delay, r2.delay)
    settled = r1.delay[20:]
    assert settled.min() >= 111 / 500_000  # at least one frame time
    bus = r1.meta["delay"]  # the statistics of this run's own bus draw
    assert settled.max() <= bus["analytic_bound_s"] + 1e-3  # plus one sensor period of hold
    assert bus["achieved_load"] == pytest.approx(0.6, abs=0.05)


def test_runs_sharing_one_bus_model_each_record_their_own_bus():
    """One CanBusDelay instance in a batch: every run's meta shows the load its own bus
    draw reached (the model keeps nothing between draws)."""
    dm = CanBusDelay(load=0.6, priority="lowest", jitter_fraction=0.2)
    grid = mc.TimeGrid(duration_s=0.3)
    specs = [mc.RunSpec(controller="pd", delay=dm, seed=s) for s in (1, 2)]
    batch = mc.simulate_batch(specs, grid)
    for spec, r in zip(specs, batch, strict=True):
        alone = dm.draw(grid.tick_times(), np.random.default_rng([spec.seed, 1]))
        assert r.meta["delay"]["achieved_load"] == alone.stats["achieved_load"]
        np.testing.assert_array_equal(r.delay[:-1], alone.ages)  # (+ the final record)
    loads = [r.meta["delay"]["achieved_load"] for r in batch]
    assert loads[0] != loads[1]
    assert "achieved_load" not in dm.describe()


def test_a_batch_draws_its_buses_in_threads_and_equals_its_runs_alone():
    """The batch path draws CAN delays in parallel threads (the compiled bus lets go of
    the GIL); every run's ages and bus statistics equal its own draw, in any order."""
    from maglev_control.engine import api

    grid = mc.TimeGrid(duration_s=0.2)
    specs = [mc.RunSpec(controller="pd", delay=CanBusDelay(load=L, jitter_fraction=0.1),
                        seed=s) for s, L in ((3, 0.4), (4, 0.8), (5, 0.6), (6, 0.4))]
    threaded = api._pack_all(specs, grid)
    serial = [api._pack_run(s, grid) for s in specs]
    for a, b in zip(threaded, serial, strict=True):
        np.testing.assert_array_equal(a.ages, b.ages)
        assert a.delay_stats == b.delay_stats
    batch = mc.simulate_batch(specs, grid)
    for spec, r in zip(specs, batch, strict=True):
        alone = mc.simulate_batch([spec], grid)[0]
        np.testing.assert_array_equal(r.gap, alone.gap)
        assert r.meta["delay"] == alone.meta["delay"]


def test_trace_delay_from_csv(tmp_path):
    f = tmp_path / "trace.csv"
    f.write_text("delay_s\n0.0012\n0.0008\nnan\n0.0010\n")
    tr = TraceDelay(f)
    ticks = np.arange(6) * 1e-3
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        ages = tr.ages(ticks, np.random.default_rng(0))
    assert any("repeats" in str(x.message) for x in w)
    expected = mc.ages_from_arrivals(ticks, np.resize(tr.delays, 6), ticks)
    np.testing.assert_array_equal(ages, expected)
    with pytest.raises(ParameterError, match="delay_s"):
        bad = tmp_path / "bad.csv"
        bad.write_text("latency\n0.001\n")
        TraceDelay(bad)


# ---- the compiled bus: the reference's frame timings, frame by frame (issue 14) ----------
def _assert_same_bus(a, b):
    assert a.logs.keys() == b.logs.keys()
    for name in a.logs:
        la, lb = a.logs[name], b.logs[name]
        for f in ("activation", "release", "start", "reception", "lost", "retransmissions"):
            np.testing.assert_array_equal(getattr(la, f), getattr(lb, f), err_msg=f"{name}.{f}")
    assert (a.busy_s, a.offered_s, a.frames_sent, a.error_frames) == \
        (b.busy_s, b.offered_s, b.frames_sent, b.error_frames)


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(load=st.floats(0.5, 0.95), jitter=st.sampled_from([0.0, 0.05, 0.3]),
       drift=st.sampled_from([0.0, 40.0, -25.0]), ber=st.sampled_from([0.0, 1e-4]),
       buffer=st.sampled_from(["overwrite", "fifo"]), command=st.booleans(),
       priority=st.sampled_from(["lowest", "highest"]), seed=st.integers(0, 2**31 - 2),
       extra=st.lists(st.tuples(st.integers(0x100, 0x1FFFFFFF), st.integers(0, 8),
                                st.sampled_from(["periodic", "sporadic"]),
                                st.sampled_from(["fifo", "overwrite"]), st.integers(1, 3),
                                st.booleans()), max_size=3, unique_by=lambda t: t[0]))
def test_the_compiled_bus_gives_the_reference_frame_timings_frame_by_frame(
        load, jitter, drift, ber, buffer, command, priority, seed, extra):
    """Every instance's activation, release, start, reception, loss and retransmissions,
    and the bus totals, equal bit for bit: the loop's DBC frames, background traffic with
    jitter and drift, sporadic and extended-id messages, short FIFOs that drop, mailboxes
    that overwrite, bit errors with retransmission, a bus near saturation."""
    loop = loop_messages(1e-3, priority, command=command, buffer=buffer)
    bg = background_messages(500_000, min(load, 0.9), reserved=loop, seed=seed % 97,
                             jitter_fraction=jitter)
    bg = [Message(m.name, m.can_id, m.n_bytes, m.period_s, m.phase_s, m.jitter_s, drift,
                  m.kind) for m in bg]
    used = {m.can_id for m in loop + bg}
    for j, (cid, n, kind, buf, ql, ext) in enumerate(extra):
        cid = cid if ext else cid & 0x7FF
        if cid in used:
            continue
        used.add(cid)
        bg.append(Message(f"x{j}", cid, n, period_s=2e-3, phase_s=1e-4 * j, kind=kind,
                          buffer=buf, queue_length=ql, extended=ext, jitter_s=2e-4))
    bus = CanBus(loop + bg, "500k", bit_error_rate=ber, hop_latency_s=2e-5, seed=seed)
    assert bus.compiled_payloads() is not None
    _assert_same_bus(bus.run(0.25, engine="compiled"), bus.run(0.25, engine="python"))


def test_the_compiled_frame_length_and_dbc_encoding_equal_the_reference():
    from numba import njit

    from maglev_control.canbus import _compiled as C
    from maglev_control.canbus.frames import _stuffed_body_bits_jit
    from maglev_control.canbus.traffic import _command_payload, _sensor_payload

    rng = np.random.default_rng(3)
    for _ in range(3000):
        ext = bool(rng.integers(0, 2))
        cid = int(rng.integers(0, 1 << (29 if ext else 11)))
        n = int(rng.integers(0, 9))
        data = rng.integers(0, 256, 8, dtype=np.uint8)
        if rng.random() < 0.3:  # long runs of equal bits: the stuffing's hard case
            data[:] = rng.choice([0, 255])
        word = np.uint64(int.from_bytes(data.tobytes(), "little"))
        assert C.body_bits(cid, ext, word, n) == _stuffed_body_bits_jit(cid, ext, data[:n])

    @njit
    def encode(kind, num, rng):
        return C.payload_word(kind, 8, num, rng)

    for kind, ref in ((C.PAY_SENSOR, _sensor_payload), (C.PAY_COMMAND, _command_payload)):
        a, b = np.random.default_rng(11), np.random.default_rng(11)
        for num in range(0, 140_000, 97):  # counters and ticks wrap
            got = int(encode(kind, num, a)).to_bytes(8, "little")
            assert got == ref(num, b), (kind, num)
    # round half to even, as Python's round
    for x in (0.5, 1.5, 2.5, -0.5, -1.5, 8500.5, 8499.5, 2.4999999999, -2.5000001, 1e6 + 0.5):
        assert C._round_even.py_func(x) == round(x), x


def test_the_bus_engine_choice_is_checked():
    msgs = [Message("a", 1, 8, payload=lambda k, rng: bytes(8)), Message("b", 2, 8)]
    bus = CanBus(msgs, "500k")
    assert bus.compiled_payloads() is None
    with pytest.raises(ConfigurationError, match=r"engine='python'"):
        bus.run(0.01, engine="compiled")
    with pytest.raises(ParameterError, match="engine must be"):
        bus.run(0.01, engine="fast")
    assert bus.run(0.01).frames_sent == bus.run(0.01, engine="python").frames_sent  # auto


def test_the_compiled_bus_reports_when_its_room_ran_out_and_the_bus_runs_again():
    from maglev_control.canbus._compiled import run_bus

    msgs = [Message("s", 5, 8, period_s=1e-4, kind="sporadic", jitter_s=1e-3),
            Message("p", 9, 2, period_s=1e-3)]
    bus = CanBus(msgs, "1M", seed=4)
    a = np.array
    args = (a([5, 9]), a([False, False]), a([8, 2]), a([1e-4, 1e-3]), a([0.0, 0.0]),
            a([1e-3, 0.0]), a([0.0, 0.0]), a([True, False]), a([False, False]), a([16, 16]),
            a([0, 0]), 1e6, 0.0, 0.05)
    for rows, pend in ((10, 64), (4096, 3)):  # too few rows; too few pending events
        assert run_bus(*args, np.random.default_rng(0), rows, pend)[1][2] == -1
    _assert_same_bus(bus.run(0.05, engine="compiled"), bus.run(0.05, engine="python"))


# ---- several levitation points on one bus (issue 13) --------------------------------


def test_the_points_frames_share_one_bus_and_queue_in_identifier_order():
    """Two sensors sampled at the same instants on one bus: the rear point's frame
    (lower identifier) wins arbitration, the front point's starts after it and the
    3-bit intermission; its delay exceeds the rear's by that frame, and each stays
    within its own analytic worst case (which counts the other point's frame)."""
    from maglev_control.canbus import CanBusDelay

    d = CanBusDelay(load=0.6, shared_bus=True)
    bus = d.bus(1e-3, 11, points=2)
    res = bus.run(0.5)
    a, b = res.logs["GapSensor"], res.logs["GapSensor2"]
    bits = 1.0 / bus.bitrate
    clean = (a.start == a.release) & (b.start > a.start) & (b.start - a.reception < 4 * bits)
    assert clean.sum() > 100
    np.testing.assert_allclose((b.start - a.reception)[clean] / bits, 3.0, atol=1e-6)
    ticks = np.arange(5000) * 1e-4
    one, two = d.draw_points(ticks, np.random.default_rng(3), 2)
    late = ticks > 0.01
    assert np.mean(two.ages[late] - one.ages[late]) > 0.8 * 113 * bits
    for draw in (one, two):
        assert draw.stats["shared_bus_points"] == 2
    # at the lowest priorities the other point's frame blocks the rear one (it may be
    # on the wire at release) and interferes with the front one: the same worst case,
    # as the two frames have the same worst-case length
    assert one.stats["analytic_bound_s"] == pytest.approx(two.stats["analytic_bound_s"],
                                                          rel=1e-12)
    alone = d.draw_points(ticks, np.random.default_rng(3), 1)[0]
    assert "sensor_frame" not in alone.stats
    for name, draw in (("GapSensor", one), ("GapSensor2", two)):
        assert draw.stats["sensor_frame"] == name
        assert np.max(res.delays(name)) <= draw.stats["analytic_bound_s"] + 1e-12


def test_a_shared_bus_in_the_engine_gives_each_point_its_own_frames_ages():
    """The two-point unit with one shared CAN bus: both points' ages come from one bus
    run (the front point's later), separate instances are refused, and a one-point
    plant draws exactly what the unshared model draws."""
    from maglev_control.canbus import CanBusDelay
    from maglev_control.engine.api import RunSpec, TimeGrid, simulate_batch
    from maglev_control.guideway import LI2015_TWO_POINT, GirderPlant, current_pd_for

    case = LI2015_TWO_POINT.with_(k_I_V_A=100.0)
    plant = GirderPlant(case)
    bus = CanBusDelay(load=0.6, shared_bus=True)
    grid = TimeGrid(duration_s=0.2, dt_s=1e-5, controller_rate_Hz=1e4)
    r = simulate_batch([RunSpec(controller=current_pd_for(case), plant=plant, delay=bus,
                                seed=4)], grid)[0]
    assert r.status == "completed"
    late = r.time > 0.01
    assert np.mean(r.delay[late, 1] - r.delay[late, 0]) > 0.1e-3
    meta = r.meta["delay"]
    assert [m["sensor_frame"] for m in meta] == ["GapSensor", "GapSensor2"]
    with pytest.raises(ConfigurationError, match="one delay model instance"):
        simulate_batch([RunSpec(controller=current_pd_for(case), plant=plant,
                                delay=[bus, CanBusDelay(load=0.6, shared_bus=True)])], grid)
    kw = dict(duration_s=0.05, start="target", seed=2)
    a = mc.simulate("pd", delay=CanBusDelay(load=0.5, shared_bus=True), **kw)
    b = mc.simulate("pd", delay=CanBusDelay(load=0.5), **kw)
    assert np.array_equal(a.delay, b.delay)


def test_background_drift_is_drawn_apart_from_the_periods_and_phases():
    """Drift comes from its own stream: the messages drawn with drift are those drawn
    without, plus a drift within the bound; out-of-range drift is refused."""
    loop = loop_messages(1e-3, "lowest")
    plain = background_messages(500_000, 0.6, reserved=loop, seed=3)
    drifted = background_messages(500_000, 0.6, reserved=loop, seed=3, drift_ppm=50.0)
    assert [(m.name, m.can_id, m.period_s, m.phase_s) for m in plain] == \
        [(m.name, m.can_id, m.period_s, m.phase_s) for m in drifted]
    d = np.array([m.drift_ppm for m in drifted])
    assert np.all(np.abs(d) <= 50.0) and np.unique(d).size == d.size and np.all(
        [m.drift_ppm == 0.0 for m in plain])
    with pytest.raises(ParameterError, match="drift_ppm"):
        background_messages(500_000, 0.6, reserved=loop, drift_ppm=-1.0)


def test_the_canbus_command_reports_each_traffic_draw_and_their_spread(tmp_path, capsys):
    """maglev canbus runs several background draws (drifting clocks, release jitter) and
    gives each draw's statistics, the pooled ones and the spread; the files agree with
    what it printed (pooled statistics recomputed from the CSV)."""
    import json

    from maglev_control.cli import main

    out = tmp_path / "cb"
    assert main(["canbus", "--duration", "2s", "--traffic-seeds", "3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "per traffic seed" in text and "spread across seeds" in text
    s = json.loads((out / "summary.json").read_text())
    assert s["traffic_seeds"] == [0, 1, 2] and len(s["per_seed"]) == 3
    assert s["drift_ppm"] == 50.0 and s["jitter_fraction"] == 0.05
    rows = np.loadtxt(out / "delays.csv", delimiter=",", skiprows=1)
    assert set(rows[:, 0].astype(int)) == {0, 1, 2}
    ok = rows[:, 3] == 0
    assert s["delay_s"]["mean"] == pytest.approx(rows[ok, 2].mean(), rel=1e-6)
    assert s["delay_s"]["max"] == pytest.approx(rows[ok, 2].max(), rel=1e-6)
    means = [p["delay_s"]["mean"] for p in s["per_seed"]]
    assert min(means) <= s["delay_s"]["mean"] <= max(means)
    assert s["samples"] == sum(p["samples"] for p in s["per_seed"]) == rows.shape[0]
    assert all(p["delay_s"]["max"] <= p["analytic_bound_s"] + 1e-12 for p in s["per_seed"]
               if math.isfinite(p["analytic_bound_s"]))
    assert main(["canbus", "--traffic-seeds", "0", "--out", str(tmp_path / "x")]) == 2
    assert "--traffic-seeds must be in [1, 100], got 0" in capsys.readouterr().err


def test_a_default_bus_model_drifts_and_jitters_its_background():
    """CanBusDelay's default background has drifting clocks and release jitter (the same
    defaults as maglev canbus): its frame set is background_messages with them, every
    instance with the same settings shares one planned set, replace() keeps every other
    setting, and bad drifts and traffic seeds are refused with the name."""
    from maglev_control.canbus import DEFAULT_DRIFT_PPM, DEFAULT_JITTER_FRACTION

    d = CanBusDelay(load=0.6, traffic_seed=4)
    assert (d.drift_ppm, d.jitter_fraction) == (DEFAULT_DRIFT_PPM, DEFAULT_JITTER_FRACTION)
    assert DEFAULT_DRIFT_PPM > 0.0 and DEFAULT_JITTER_FRACTION > 0.0
    loop, bg = d.messages(1e-3)
    want = background_messages(d.bitrate, 0.6, reserved=loop_messages(1e-3, "lowest"),
                               jitter_fraction=DEFAULT_JITTER_FRACTION, seed=4,
                               drift_ppm=DEFAULT_DRIFT_PPM)
    assert bg == want and all(m.drift_ppm != 0.0 and m.jitter_s > 0.0 for m in bg)
    again = CanBusDelay(load=0.6, traffic_seed=4).messages(1e-3)[1]
    assert all(a is b for a, b in zip(again, bg, strict=True))  # planned once
    desc = d.describe()
    assert desc["drift_ppm"] == DEFAULT_DRIFT_PPM
    assert desc["jitter_fraction"] == DEFAULT_JITTER_FRACTION
    shared = CanBusDelay(load=0.5, shared_bus=True, buffer="fifo", drift_ppm=10.0)
    moved = shared.replace(traffic_seed=9)
    assert moved.describe() == {**shared.describe(), "traffic_seed": 9}
    frozen = CanBusDelay(load=0.6, traffic_seed=4, drift_ppm=0.0, jitter_fraction=0.0)
    assert all(m.drift_ppm == 0.0 and m.jitter_s == 0.0 for m in frozen.messages(1e-3)[1])
    for bad, match in (({"drift_ppm": 1001.0}, "drift_ppm must lie in \\[0, 1000\\]"),
                       ({"traffic_seed": -1}, "traffic_seed must be an integer >= 0"),
                       ({"traffic_seed": 1.5}, "traffic_seed must be an integer >= 0")):
        with pytest.raises(ParameterError, match=match):
            CanBusDelay(**bad)
    with pytest.raises(ParameterError, match="no setting \\['speed'\\]"):
        d.replace(speed=1.0)


def test_a_scenario_sets_the_bus_background_and_its_ranges_are_checked():
    """[delay] of model "can" takes jitter_fraction, drift_ppm and traffic_seed (default:
    the scenario's seed); values outside the schema's ranges are refused with the key."""
    import json

    from maglev_control.scenario import Scenario, ScenarioError, load_scenario

    d = json.loads(json.dumps(load_scenario("case1").data))
    assert load_scenario("case1").delay_model().traffic_seed == load_scenario("case1").seed
    d["delay"].update(jitter_fraction=0.1, drift_ppm=20.0, traffic_seed=7)
    bus = Scenario.from_dict(d, "s.toml").delay_model()
    assert (bus.jitter_fraction, bus.drift_ppm, bus.traffic_seed) == (0.1, 20.0, 7)
    # the default is the scenario's seed, so any seed a scenario takes is a traffic seed
    big = json.loads(json.dumps(d))
    big["delay"]["traffic_seed"] = 2**63 - 1
    assert Scenario.from_dict(big, "s.toml").delay_model().traffic_seed == 2**63 - 1
    for key, value in (("drift_ppm", 2000.0), ("jitter_fraction", -0.1), ("traffic_seed", -3),
                       ("traffic_seed", 1.5)):
        bad = json.loads(json.dumps(d))
        bad["delay"][key] = value
        with pytest.raises(ScenarioError, match=f"delay.{key}"):
            Scenario.from_dict(bad, "s.toml")


def test_the_planned_frame_sets_are_shared_safely_by_drawing_threads():
    """A batch draws its buses in threads; with a drawn load every run plans a new set and
    the shared cache evicts. Eight threads planning 400 distinct settings at once: no
    error, every returned set is the one planned for its setting, the cache stays bounded."""
    import threading

    from maglev_control.canbus import delaymodel

    errors, sets = [], {}

    def plan(k0):
        try:
            for k in range(k0, 400, 8):
                d = CanBusDelay(load=0.3 + k * 1e-4, traffic_seed=k)
                sets[k] = (d.load, d.messages(1e-3)[1])
                d._bound(d.bus(1e-3, 1), "GapSensor")
        except Exception as exc:  # noqa: BLE001 - collected and asserted below
            errors.append(exc)

    threads = [threading.Thread(target=plan, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == [] and len(sets) == 400
    assert len(delaymodel._PLANNED) <= delaymodel._PLANNED_MAX
    assert len(delaymodel._BOUNDS) <= delaymodel._PLANNED_MAX
    for k in (0, 199, 399):
        load, bg = sets[k]
        assert bg == background_messages(500_000, load, reserved=loop_messages(1e-3, "lowest"),
                                         jitter_fraction=0.05, seed=k, drift_ppm=50.0)
