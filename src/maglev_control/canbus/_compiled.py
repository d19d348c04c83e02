"""The discrete-event CAN bus of :mod:`.bus`, compiled: the same events in the same order,
the same random draws from the same generator, so the same frame timings, frame by frame.

:class:`~.bus.CanBus` stays the reference (a readable loop over a ``heapq`` of tuples);
this is its twin in numba for the runs that need speed (a CAN delay model plans one bus
per simulation run: some 13 000 frames per 5 s). What is written again, and how it is
kept equal (``tests/test_canbus.py`` compares every log of both, bit for bit, over
buffers, sporadic traffic, jitter, drift and bit errors):

* the heap: three parallel arrays, the time, ``kind << 56 | seq`` and ``(k + 1) << 40 |
  row``, ordered by the first two as the tuples ``(t, kind, seq, k, inst)`` of the
  reference are (``seq`` is unique, so ``k`` and ``inst`` never decide), sifted through
  a hole (measured with the frame length below, 90 % load: 380 -> 248 ns a frame);
* the random draws: numba's ``np.random.Generator`` methods give NumPy's streams (checked
  for ``uniform``, ``exponential``, ``random``, scalar ``integers``, ``uint8`` arrays and
  ``normal``), called in the reference's order on the generator the reference makes;
* the payloads: uniformly random bytes, or the loop's two DBC frames (``GapSensor``,
  ``CurrentCommand`` of the shipped ``maglev.dbc``) encoded here as cantools does (scale,
  round half to even, little-endian signals) from the same normal draws. A message with
  any other payload function runs on the reference (:meth:`CanBus.run` decides);
* the stuffed length: the header fed bit by bit through the CRC register and the stuff
  counter at once, once per message (it is the same for every instance), then each
  instance's data bytes and its CRC sequence through tables (no bit array: the
  frame-length function of :mod:`.frames` allocates one per call).

Instances live in one flat log in the order they are activated (a row per instance; its
number within its message in ``num``); events carry the row.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

PAY_RANDOM = 0  # uniformly random bytes
PAY_SENSOR = 1  # the GapSensor frame of maglev.dbc (traffic._sensor_payload)
PAY_COMMAND = 2  # the CurrentCommand frame (traffic._command_payload)

_ERROR_FRAME_BITS = 20
_IFS = 3
_TAIL_NO_IFS = 10

_J = dict(cache=True, error_model="numpy", inline="always")


# ---- frame length: CRC and stuffing in one pass -----------------------------------------
@njit(**_J)
def _feed(st, value, width, crc_on):
    """Feed ``width`` bits of ``value`` (MSB first) through the CRC register (while
    ``crc_on``) and the stuff counter; ``st = (crc, run_value, run_length, stuffed)``."""
    crc, rv, rl, stuffed = st
    for j in range(width):
        b = (value >> (width - 1 - j)) & 1
        if crc_on:
            nxt = b ^ ((crc >> 14) & 1)
            crc = (crc << 1) & 0x7FFF
            if nxt:
                crc ^= 0x4599
        if b == rv:
            rl += 1
        else:
            rv = b
            rl = 1
        if rl == 5:
            stuffed += 1
            rv = 1 - b
            rl = 1
    return crc, rv, rl, stuffed


def _tables():
    """CRC-15 of a byte fed MSB first into a zero register, and the stuff counter's step
    over 8 (and over 7) bits from each state (last bit, run length: 0 only before the
    first bit, then 1..4; the table also has rows for 5, never reached): ``(stuffed <<
    8) | (value << 4) | length`` after them. Built with :func:`_feed` itself, bit by
    bit."""
    crc = np.zeros(256, np.int64)
    stuff = np.zeros((2, 6, 256), np.int64)
    stuff7 = np.zeros((2, 6, 128), np.int64)
    for v in range(256):
        crc[v] = _feed.py_func((0, -1, 0, 0), v, 8, True)[0]
        for rv in range(2):
            for rl in range(6):
                for width, table in ((8, stuff), (7, stuff7)):
                    if v < 1 << width:
                        _c, nv, nl, ns = _feed.py_func((0, rv if rl else -1, rl, 0), v, width,
                                                       False)
                        table[rv, rl, v] = (ns << 8) | (nv << 4) | nl
    return crc, stuff, stuff7


_CRC_T, _STUFF_T, _STUFF7_T = _tables()


@njit(**_J)
def header_state(can_id, extended, n):
    """The CRC register and stuff counter after a data frame's SOF..DLC (``n`` data
    bytes), and the header's unstuffed bits: ``(crc, run_value, run_length, stuffed,
    bits)``. The same for every instance of a message, so the bus computes it once."""
    st = (0, -1, 0, 0)
    st = _feed(st, 0, 1, True)  # SOF
    if extended:
        st = _feed(st, can_id >> 18, 11, True)
        st = _feed(st, 3, 2, True)  # SRR, IDE
        st = _feed(st, can_id & 0x3FFFF, 18, True)
        nbits = 1 + 11 + 2 + 18
    else:
        st = _feed(st, can_id, 11, True)
        nbits = 1 + 11
    st = _feed(st, 0, 3, True)  # RTR, (r1,) r0 / RTR, IDE, r0
    st = _feed(st, n, 4, True)  # DLC
    return st[0], st[1], st[2], st[3], nbits + 3 + 4


@njit(**_J)
def _stuff_step(table, rv, rl, v):
    """The stuff counter's step over a table's bits (``table`` is a module global: numba
    freezes it into the code as a constant, so no reference counting)."""
    e = table[max(rv, 0), rl, v]
    return (e >> 4) & 0xF, e & 0xF, e >> 8


@njit(**_J)
def data_bits(crc, rv, rl, stuffed, hbits, word, n):
    """Stuffed SOF..CRC bits of a frame from its header's state (:func:`header_state`)
    and ``n`` data bytes, ``word``'s bytes 0 .. n-1 (byte 0 first on the bus): the bytes
    and the CRC sequence through the tables (CRC register, stuff counter)."""
    for b in range(n):
        v = np.int64((word >> np.uint64(8 * b)) & np.uint64(0xFF))
        crc = ((crc << 8) & 0x7FFF) ^ _CRC_T[((crc >> 7) ^ v) & 0xFF]
        rv, rl, s = _stuff_step(_STUFF_T, rv, rl, v)
        stuffed += s
    rv, rl, s = _stuff_step(_STUFF7_T, rv, rl, crc >> 8)  # the CRC sequence: 7 bits, 8 bits
    stuffed += s
    rv, rl, s = _stuff_step(_STUFF_T, rv, rl, crc & 0xFF)
    return hbits + 8 * n + 15 + stuffed + s


@njit(**_J)
def body_bits(can_id, extended, word, n):
    """Stuffed SOF..CRC bits of a data frame whose ``n`` data bytes are ``word``'s bytes
    0 .. n-1 (byte 0 first on the bus); equals ``frames._stuffed_body_bits_jit``. The
    header bit by bit, the data bytes and the CRC sequence through tables (bit by bit
    over the data the frame length cost about 480 ns, most of the bus's time). Scalars
    only: an array argument brought reference counting into the bus loop."""
    crc, rv, rl, stuffed, hbits = header_state(can_id, extended, n)
    return data_bits(crc, rv, rl, stuffed, hbits, word, n)


# ---- the loop's DBC frames --------------------------------------------------------------
@njit(**_J)
def _round_even(x):
    """Python's ``round(x)`` of a float: to the nearest integer, ties to even."""
    r = math.floor(x)
    d = x - r
    if d > 0.5 or (d == 0.5 and r % 2.0 != 0.0):
        r += 1.0
    return np.int64(r)


@njit(**_J)
def _clip(x, lo, hi):
    return min(max(x, lo), hi)


@njit(**_J)
def _b(value, at):
    """``value``'s low byte as byte ``at`` of a frame's data word."""
    return np.uint64(value & 0xFF) << np.uint64(8 * at)


@njit(**_J)
def _w16(raw, at):
    """A 16-bit little-endian signal (two's complement) at byte ``at``."""
    raw = raw & 0xFFFF
    return _b(raw, at) | _b(raw >> 8, at + 1)


@njit(**_J)
def payload_word(kind, n_bytes, num, rng):
    """Instance ``num``'s data bytes as a word (byte 0 lowest), drawn as the reference
    draws them."""
    w = np.uint64(0)
    if kind == PAY_RANDOM:
        d = rng.integers(0, 256, n_bytes, dtype=np.uint8)
        for b in range(n_bytes):
            w |= _b(np.int64(d[b]), b)
    elif kind == PAY_SENSOR:  # Gap, Velocity, Current, Counter, Status (in the dict's order)
        gap = _clip(8.5 + rng.normal(0.0, 0.02), 0.0, 65.0)
        vel = _clip(rng.normal(0.0, 2.0), -300.0, 300.0)
        cur = _clip(9.98 + rng.normal(0.0, 0.05), 0.0, 65.0)
        w = (_w16(_round_even(gap / 0.001), 0) | _w16(_round_even(vel / 0.01), 2)
             | _w16(_round_even(cur / 0.001), 4) | _b(num % 256, 6) | _b(1, 7))
    else:  # CurrentCmd, Counter, Tick, Reserved (0)
        cmd = _clip(9.98 + rng.normal(0.0, 0.05), 0.0, 65.0)
        w = _w16(_round_even(cmd / 0.001), 0) | _b(num % 256, 2) | _w16(num % 65536, 3)
    return w


# ---- the event heap ---------------------------------------------------------------------
# Written out inside run_bus, not as helper functions: an inlined numba function that takes
# arrays brings reference counting into the loop (measured: 575 instead of 34 ns per pop
# and push on a heap of 20 events).
@njit(cache=True, error_model="numpy")
def _overflow(L_msg, L_num, L_act, L_rel, L_start, L_recv, L_lost, L_retx):
    return ((L_msg[:0], L_num[:0], L_act[:0], L_rel[:0], L_start[:0], L_recv[:0],
             L_lost[:0], L_retx[:0]), (0.0, 0.0, -1, 0))


# ---- the bus ------------------------------------------------------------------------------
@njit(cache=True, error_model="numpy", nogil=True)
def run_bus(ids, ext, nbytes, period, phase, jitter, drift, sporadic, overwrite, qlen, pay,
            bitrate, ber, duration, rng, cap, cap_heap):
    """The reference's loop (:meth:`CanBus.run`) over message arrays. Returns the flat
    log ``(msg, num, act, rel, start, recv, lost, retx)`` and ``(busy, offered, sent,
    errors)``, or empty logs and ``sent = -1`` when ``cap`` rows or ``cap_heap`` pending
    events were not enough (the caller runs again with more and a fresh generator: the
    arrays are never grown inside the loop, where reassigning them cost twice the rest
    of the loop)."""
    M = ids.shape[0]
    bit_t = 1.0 / bitrate
    # flat log, grown by doubling
    L_msg = np.empty(cap, np.int64)
    L_num = np.empty(cap, np.int64)
    L_act = np.empty(cap)
    L_rel = np.empty(cap)
    L_start = np.empty(cap)
    L_recv = np.empty(cap)
    L_lost = np.empty(cap, np.bool_)
    L_retx = np.empty(cap, np.int64)
    rows = 0
    # transmit buffers: rings of (row, body bits)
    QC = max(1, qlen.max())
    q_row = np.empty((M, QC), np.int64)
    q_bits = np.empty((M, QC), np.int64)
    q_head = np.zeros(M, np.int64)
    q_n = np.zeros(M, np.int64)
    counters = np.zeros(M, np.int64)
    h_crc = np.empty(M, np.int64)  # each message's header, fed once
    h_rv = np.empty(M, np.int64)
    h_rl = np.empty(M, np.int64)
    h_st = np.empty(M, np.int64)
    h_bits = np.empty(M, np.int64)
    for k in range(M):
        h_crc[k], h_rv[k], h_rl[k], h_st[k], h_bits[k] = header_state(ids[k], ext[k], nbytes[k])
    hc = cap_heap
    H = np.empty(hc)
    HK = np.empty(hc, np.int64)
    HP = np.empty(hc, np.int64)
    n = 0
    seq = 0
    # the events an iteration schedules (at most two), pushed at its end
    n_new = M
    e_t = np.empty(max(M, 2))
    e_kind = np.empty(max(M, 2), np.int64)
    e_k = np.empty(max(M, 2), np.int64)
    e_row = np.empty(max(M, 2), np.int64)
    for k in range(M):
        e_t[k] = phase[k]
        e_kind[k] = 0
        e_k[k] = k
        e_row[k] = 0
    busy_until = 0.0
    busy = 0.0
    offered = 0.0
    bus_busy = False
    sent = 0
    errors = 0
    while True:
        # push what the last event scheduled (ordered by time, kind, sequence)
        if n + n_new > H.shape[0]:  # out of room: the caller runs again with more
            return _overflow(L_msg, L_num, L_act, L_rel, L_start, L_recv, L_lost, L_retx)
        for e in range(n_new):
            ht = e_t[e]
            # fields: kind 0..2 above a sequence < 2**56; message + 1 (0: the bus-idle
            # event's -1) above a log row < 2**40 (rows are `cap`, messages far fewer
            # than 2**23)
            hk = (e_kind[e] << 56) | seq
            hp = ((e_k[e] + 1) << 40) | e_row[e]
            seq += 1
            c = n
            n += 1
            while c > 0:  # sift up: move the parents down, the new event into the hole
                p = (c - 1) >> 1
                if ht < H[p] or (ht == H[p] and hk < HK[p]):
                    H[c] = H[p]
                    HK[c] = HK[p]
                    HP[c] = HP[p]
                    c = p
                else:
                    break
            H[c] = ht
            HK[c] = hk
            HP[c] = hp
        n_new = 0
        if n == 0:
            break
        # pop the earliest
        t = H[0]
        kind = HK[0] >> 56
        k = (HP[0] >> 40) - 1
        row = HP[0] & ((1 << 40) - 1)
        n -= 1
        ht = H[n]
        hk = HK[n]
        hp = HP[n]
        c = 0
        while True:  # sift the last event down from the root's hole
            a = 2 * c + 1
            if a >= n:
                break
            b = a + 1
            m = a
            if b < n and (H[b] < H[a] or (H[b] == H[a] and HK[b] < HK[a])):
                m = b
            if H[m] < ht or (H[m] == ht and HK[m] < hk):
                H[c] = H[m]
                HK[c] = HK[m]
                HP[c] = HP[m]
                c = m
            else:
                break
        if n > 0:
            H[c] = ht
            HK[c] = hk
            HP[c] = hp
        if t > duration:
            break
        if kind == 0:  # activation: the sample, the release after its jitter
            if rows == L_msg.shape[0]:
                return _overflow(L_msg, L_num, L_act, L_rel, L_start, L_recv, L_lost, L_retx)
            r = rows
            rows += 1
            L_msg[r] = k
            L_num[r] = counters[k]
            counters[k] += 1
            L_act[r] = t
            L_rel[r] = np.nan
            L_start[r] = np.nan
            L_recv[r] = np.nan
            L_lost[r] = False
            L_retx[r] = 0
            jit = rng.uniform(0.0, jitter[k]) if jitter[k] > 0.0 else 0.0
            e_t[0] = t + jit
            e_kind[0] = 1
            e_k[0] = k
            e_row[0] = r
            if not sporadic[k]:
                nxt = t + period[k] * (1.0 + 1e-6 * drift[k])
            else:
                nxt = t + rng.exponential(period[k])
            e_t[1] = nxt
            e_kind[1] = 0
            e_k[1] = k
            e_row[1] = 0
            n_new = 2
        elif kind == 1:  # release into the transmit buffer
            L_rel[row] = t
            body = data_bits(h_crc[k], h_rv[k], h_rl[k], h_st[k], h_bits[k],
                             payload_word(pay[k], nbytes[k], L_num[row], rng), nbytes[k])
            offered += (body + _TAIL_NO_IFS + _IFS) * bit_t
            if overwrite[k]:
                if q_n[k] > 0:
                    L_lost[q_row[k, q_head[k]]] = True
                    q_head[k] = (q_head[k] + 1) % QC
                    q_n[k] -= 1
                j = (q_head[k] + q_n[k]) % QC
                q_row[k, j] = row
                q_bits[k, j] = body
                q_n[k] += 1
            elif q_n[k] >= qlen[k]:
                L_lost[row] = True
            else:
                j = (q_head[k] + q_n[k]) % QC
                q_row[k, j] = row
                q_bits[k, j] = body
                q_n[k] += 1
            if not bus_busy:
                bus_busy = True
                e_t[0] = max(t, busy_until)
                e_kind[0] = 2
                e_k[0] = -1
                e_row[0] = 0
                n_new = 1
        else:  # bus idle: arbitration by identifier
            best = -1
            best_id = 1 << 30
            for j in range(M):
                if q_n[j] > 0 and ids[j] < best_id:
                    best = j
                    best_id = ids[j]
            if best < 0:
                bus_busy = False
                busy_until = t
                continue
            hrow = q_row[best, q_head[best]]
            nbits = q_bits[best, q_head[best]] + _TAIL_NO_IFS + _IFS
            L_start[hrow] = t
            if ber > 0.0 and rng.random() < 1.0 - math.pow(1.0 - ber, float(nbits)):
                errors += 1
                hit = rng.integers(1, nbits - _IFS + 1)
                dur = (hit + _ERROR_FRAME_BITS + _IFS) * bit_t
                L_retx[hrow] += 1
            else:
                q_head[best] = (q_head[best] + 1) % QC
                q_n[best] -= 1
                dur = nbits * bit_t
                L_recv[hrow] = t + (nbits - _IFS) * bit_t
                sent += 1
            end = t + dur
            busy += min(end, duration) - t
            busy_until = end
            e_t[0] = end
            e_kind[0] = 2
            e_k[0] = -1
            e_row[0] = 0
            n_new = 1
    for k in range(M):  # what is still queued at the end never arrived
        for j in range(q_n[k]):
            L_lost[q_row[k, (q_head[k] + j) % QC]] = True
    return ((L_msg[:rows], L_num[:rows], L_act[:rows], L_rel[:rows], L_start[:rows],
             L_recv[:rows], L_lost[:rows], L_retx[:rows]), (busy, offered, np.int64(sent),
                                                           np.int64(errors)))
