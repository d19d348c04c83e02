"""A discrete-event CAN bus: arbitration, non-preemptive frames, errors, buffers.

The kernel follows SimPy's idea (``simpy/core.py``): a heap of
``(time, priority, sequence, event)``, where the sequence number breaks ties so
equal-time events keep their order. It is a dedicated loop rather than SimPy
processes: the bus has only three kinds of events, and it keeps SimPy out of the
dependencies. Measured (``benchmarks/bench_canbus.py``), a simplified SimPy version
of the same bus (no jitter, errors or per-instance logs) runs at about the same
speed (the dedicated loop at 0.8x to 1x of it, while doing more): speed was not
the reason, and either meets the 3 s budget for 20 s at 90 % load.

Model:

* every :class:`Message` has its own transmit buffer at its node: ``"fifo"`` (a
  queue of ``queue_length`` frames; a release into a full queue is dropped) or
  ``"overwrite"`` (a one-frame mailbox whose content a new release replaces: the
  older sample is lost);
* periodic messages are activated every ``period_s * (1 + drift_ppm 1e-6)`` from
  ``phase_s`` (the sample is taken at activation) and released after a uniform
  jitter in ``[0, jitter_s]``; sporadic messages have exponential inter-arrival
  times of mean ``period_s``;
* whenever the bus goes idle, the pending frame with the lowest identifier wins
  arbitration and is sent without preemption; its duration is its exact stuffed
  length (actual payload bits) over the bit rate, interframe space included;
* with a bit-error rate, a frame is hit with probability ``1 - (1 - ber)^bits``; it
  is then aborted at a random bit, an error frame (20 bits) and the interframe
  space follow, and the frame competes again (automatic retransmission);
* a receiver has the frame at the end of its end-of-frame field (before the
  interframe space); the delay of a sample is reception minus activation plus the
  software latency of the two hops.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..errors import ConfigurationError, ParameterError, check_nonnegative, check_positive
from .frames import BITRATES, _stuffed_body_bits_jit, parse_bitrate, worst_case_bits

__all__ = ["Message", "CanBus", "BusResult", "MessageLog"]

_ERROR_FRAME_BITS = 20  # error flag (6), echo (up to 6), delimiter (8)
_IFS = 3
_TAIL_NO_IFS = 10  # CRC delimiter, ACK slot, ACK delimiter, EOF


@dataclass(frozen=True)
class Message:
    """A message stream on the bus.

    Parameters
    ----------
    name : str
        Message name (unique on a bus; the key of its log).
    can_id : int
        Identifier: lower wins arbitration (11-bit unless ``extended``).
    n_bytes : int
        Data bytes, 0..8 (default 8).
    period_s : float
        Period (periodic) or mean inter-arrival time (sporadic) [s] (default 1 ms; > 0).
    phase_s, jitter_s : float
        First activation [s] and largest release jitter [s] (default 0; >= 0).
    drift_ppm : float
        Clock drift of the sending node [ppm] (periodic messages).
    kind : {"periodic", "sporadic"}
        Periodic activations (default) or exponential inter-arrival times.
    buffer : {"fifo", "overwrite"}
        Transmit buffer: a queue of ``queue_length`` frames (default) or a one-frame
        mailbox whose frame a new release replaces.
    queue_length : int
        Capacity of the FIFO buffer (default 16; >= 1).
    extended : bool
        29-bit identifier (default False).
    payload : callable or None
        ``payload(k, rng) -> bytes`` for instance ``k``; default: uniformly random bytes.
    """

    name: str
    can_id: int
    n_bytes: int = 8
    period_s: float = 1e-3
    phase_s: float = 0.0
    jitter_s: float = 0.0
    drift_ppm: float = 0.0
    kind: Literal["periodic", "sporadic"] = "periodic"
    buffer: Literal["fifo", "overwrite"] = "fifo"
    queue_length: int = 16
    extended: bool = False
    payload: Callable[[int, np.random.Generator], bytes] | None = field(default=None,
                                                                       compare=False)

    def __post_init__(self) -> None:
        lim = 1 << (29 if self.extended else 11)
        if not isinstance(self.can_id, (int, np.integer)) or not 0 <= self.can_id < lim:
            raise ParameterError(f"message {self.name!r}: can_id must lie in [0, {lim}), "
                                 f"got {self.can_id!r}")
        if not isinstance(self.n_bytes, (int, np.integer)) or not 0 <= self.n_bytes <= 8:
            raise ParameterError(f"message {self.name!r}: n_bytes must be 0..8, got "
                                 f"{self.n_bytes!r}")
        check_positive(f"message {self.name!r}: period_s", self.period_s, "s")
        check_nonnegative(f"message {self.name!r}: phase_s", self.phase_s, "s")
        check_nonnegative(f"message {self.name!r}: jitter_s", self.jitter_s, "s")
        if self.kind not in ("periodic", "sporadic"):
            raise ParameterError(f"message {self.name!r}: kind must be 'periodic' or "
                                 f"'sporadic', got {self.kind!r}")
        if self.buffer not in ("fifo", "overwrite"):
            raise ParameterError(f"message {self.name!r}: buffer must be 'fifo' or "
                                 f"'overwrite', got {self.buffer!r}")
        if not isinstance(self.queue_length, (int, np.integer)) or self.queue_length < 1:
            raise ParameterError(f"message {self.name!r}: queue_length must be >= 1")

    def worst_case_time(self, bitrate: int) -> float:
        """Worst-case frame time C [s] (Davis et al.), interframe space included.

        Parameters
        ----------
        bitrate : int
            Bit rate [bit/s].

        Returns
        -------
        float
            Worst-case stuffed frame length over the bit rate [s].
        """
        return worst_case_bits(self.n_bytes, self.extended) / bitrate


@dataclass
class MessageLog:
    """What happened to every instance of one message (arrays, one entry per instance).

    Attributes
    ----------
    activation : numpy.ndarray
        Activation (sample) time [s].
    release : numpy.ndarray
        Time the frame was queued for transmission [s].
    start : numpy.ndarray
        Start of its (last) transmission attempt [s]; NaN if never sent.
    reception : numpy.ndarray
        Reception time [s] (end of the end-of-frame field); NaN if lost.
    lost : numpy.ndarray
        bool: overwritten, dropped from a full queue, or unsent at the end.
    retransmissions : numpy.ndarray
        int: attempts hit by a bit error and repeated.
    """

    activation: np.ndarray  # sample time [s]
    release: np.ndarray  # queued for transmission [s]
    start: np.ndarray  # transmission start (last attempt) [s], NaN if never sent
    reception: np.ndarray  # received [s], NaN if lost
    lost: np.ndarray  # bool: overwritten, dropped from a full queue, or unsent at the end
    retransmissions: np.ndarray

    @property
    def delay(self) -> np.ndarray:
        """Reception minus activation [s] (NaN for lost instances), no hop latency."""
        return self.reception - self.activation


@dataclass
class BusResult:
    """Output of :meth:`CanBus.run`.

    Attributes
    ----------
    bitrate : int
        Bit rate [bit/s].
    duration_s : float
        Simulated time [s].
    busy_s : float
        Time the bus carried frames, error frames and interframe spaces [s], within
        ``duration_s``.
    frames_sent : int
        Frames received without error.
    error_frames : int
        Transmission attempts hit by a bit error.
    logs : dict of str to MessageLog
        Each message's per-instance record, by message name.
    hop_latency_s : float
        Software latency of both hops together [s] (twice the bus's per-hop value),
        added by :meth:`delays`.
    wall_s : float
        Wall-clock time of the simulation [s].
    offered_s : float
        Frame time of every released frame [s], also those later overwritten or
        dropped.
    """

    bitrate: int
    duration_s: float
    busy_s: float
    frames_sent: int
    error_frames: int
    logs: dict[str, MessageLog]
    hop_latency_s: float
    wall_s: float = 0.0

    offered_s: float = 0.0

    @property
    def load(self) -> float:
        """Carried bus load: busy time over simulated time (a fraction, 0..1)."""
        return self.busy_s / self.duration_s

    @property
    def offered_load(self) -> float:
        """Offered load: the frame time of every released frame (also those later
        overwritten or dropped) over simulated time."""
        return self.offered_s / self.duration_s

    def delays(self, name: str) -> np.ndarray:
        """Per-instance delay of message ``name`` incl. both hops' latency [s], NaN = lost.

        Parameters
        ----------
        name : str
            Message name.

        Returns
        -------
        numpy.ndarray
            Reception minus activation plus :attr:`hop_latency_s`, per instance [s];
            NaN where the frame never arrived.
        """
        return self.logs[name].delay + self.hop_latency_s

    def delay_statistics(self, name: str) -> dict[str, Any]:
        """Message ``name``'s delays [s] of the instances that arrived (mean, p50, p99,
        max; None when none did) and how many were lost or overwritten.

        Parameters
        ----------
        name : str
            Message name.

        Returns
        -------
        dict
            ``mean``, ``p50``, ``p99``, ``max`` [s] (float or None), ``samples`` (the
            instances) and ``lost`` (int).
        """
        ok = ~self.logs[name].lost
        return {**delay_summary(self.delays(name)[ok]), "samples": int(ok.size),
                "lost": int((~ok).sum())}


def delay_summary(delays_s: np.ndarray) -> dict[str, float | None]:
    """Mean, median, 99th percentile and maximum of delays that arrived.

    Parameters
    ----------
    delays_s : numpy.ndarray
        Delays [s] (no lost samples among them).

    Returns
    -------
    dict
        ``mean``, ``p50``, ``p99``, ``max`` [s], each None when there are none.
    """
    d = np.asarray(delays_s, dtype=float)

    def stat(f):
        return float(f(d)) if d.size else None

    return {"mean": stat(np.mean), "p50": stat(np.median),
            "p99": stat(lambda a: np.percentile(a, 99)), "max": stat(np.max)}


class CanBus:
    """A CAN bus carrying ``messages`` at ``bitrate``.

    Parameters
    ----------
    messages : list of Message
        Identifiers must be unique.
    bitrate : str or int
        ``"125k"``, ``"250k"``, ``"500k"``, ``"1M"`` or the number [bit/s].
    bit_error_rate : float
        Probability that a bit is corrupted, 0 <= ber < 1 (default 0).
    hop_latency_s : float
        Software latency per hop [s]; sender and receiver add ``2 * hop_latency_s``.
    seed : int
        Seeds jitter, sporadic arrivals, payloads and errors (an integer >= 0).

    Raises
    ------
    ParameterError
        For no messages, duplicate identifiers or names, an unknown bit rate, or
        ``bit_error_rate``, ``hop_latency_s`` or ``seed`` out of range.
    """

    def __init__(self, messages: list[Message], bitrate: str | int = "500k",
                 bit_error_rate: float = 0.0, hop_latency_s: float = 0.0,
                 seed: int = 0) -> None:
        self.bitrate = parse_bitrate(bitrate, BITRATES)
        self.messages = list(messages)
        if not self.messages:
            raise ParameterError("a bus needs at least one message")
        ids = [m.can_id for m in self.messages]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ParameterError(f"duplicate CAN identifiers {dup}: arbitration needs "
                                 f"unique identifiers")
        names = [m.name for m in self.messages]
        if len(set(names)) != len(names):
            raise ParameterError(f"duplicate message names in {names}")
        self.bit_error_rate = float(bit_error_rate)
        if not 0.0 <= self.bit_error_rate < 1.0:
            raise ParameterError(f"bit_error_rate must lie in [0, 1), got {bit_error_rate}")
        self.hop_latency_s = check_nonnegative("hop_latency_s", hop_latency_s, "s")
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ParameterError(f"seed must be an integer >= 0, got {seed!r}")
        self.seed = int(seed)

    @property
    def nominal_load(self) -> float:
        """Sum of worst-case frame time over period (an upper bound of the load)."""
        return sum(m.worst_case_time(self.bitrate) / m.period_s for m in self.messages)

    def compiled_payloads(self) -> list[int] | None:
        """Each message's payload kind for the compiled bus, or None when some message
        has a payload function it does not know (then only the reference runs it).

        Returns
        -------
        list of int or None
            One payload code of :mod:`._compiled` per message (random bytes, the DBC
            sensor frame, the DBC command frame), or None.
        """
        from . import _compiled as C
        from .traffic import _command_payload, _sensor_payload

        known = {None: C.PAY_RANDOM, _sensor_payload: C.PAY_SENSOR,
                 _command_payload: C.PAY_COMMAND}
        kinds = [known.get(m.payload, -1) for m in self.messages]
        return None if -1 in kinds else kinds

    def run(self, duration_s: float,
            engine: Literal["auto", "compiled", "python"] = "auto") -> BusResult:
        """Simulate ``duration_s`` of traffic.

        Parameters
        ----------
        duration_s : float
            Simulated time [s] (> 0).
        engine : {"auto", "compiled", "python"}
            ``"compiled"`` (numba, :mod:`._compiled`: the same frame timings, frame by
            frame, some 50x faster), ``"python"`` (this class's reference loop) or
            ``"auto"`` (default: compiled unless a message has a payload function other
            than random bytes or the loop's DBC frames).

        Returns
        -------
        BusResult
            Every instance's timing and the bus totals.

        Raises
        ------
        ConfigurationError
            With ``engine="compiled"`` when a message has a payload function the
            compiled bus does not know.
        """
        duration_s = check_positive("duration_s", duration_s, "s")
        if engine not in ("auto", "compiled", "python"):
            raise ParameterError(f"engine must be 'auto', 'compiled' or 'python', got "
                                 f"{engine!r}")
        if engine != "python":
            kinds = self.compiled_payloads()
            if kinds is not None:
                return self._run_compiled(duration_s, kinds)
            if engine == "compiled":
                odd = [m.name for m in self.messages if m.payload is not None]
                raise ConfigurationError(
                    f"the compiled bus knows random payloads and the loop's DBC frames; "
                    f"messages {odd} have other payload functions: use engine='python'")
        return self._run_python(duration_s)

    def _run_compiled(self, duration_s: float, kinds: list[int]) -> BusResult:
        import time as _time

        from ._compiled import run_bus

        t_wall = _time.perf_counter()
        msgs = self.messages
        arr = np.array
        # rows: every activation (periodic: exact up to drift; sporadic: mean + 8 sd);
        # pending events: an activation and the releases still in their jitter per message
        rows = 16
        for m in msgs:
            lam = duration_s / m.period_s
            rows += int(lam * (1.0 + abs(m.drift_ppm) * 1e-6)) + 2 if m.kind == "periodic" \
                else int(lam + 8.0 * math.sqrt(lam)) + 16
        pend = 8 + sum(2 + int(math.ceil(m.jitter_s / m.period_s)) for m in msgs)
        arrays = (arr([m.can_id for m in msgs], np.int64), arr([m.extended for m in msgs]),
                  arr([m.n_bytes for m in msgs], np.int64),
                  arr([m.period_s for m in msgs], float), arr([m.phase_s for m in msgs], float),
                  arr([m.jitter_s for m in msgs], float), arr([m.drift_ppm for m in msgs], float),
                  arr([m.kind == "sporadic" for m in msgs]),
                  arr([m.buffer == "overwrite" for m in msgs]),
                  arr([m.queue_length for m in msgs], np.int64), arr(kinds, np.int64))
        while True:
            (msg, num, act, rel, start, recv, lost, retx), (busy, offered, sent, errors) = \
                run_bus(*arrays, float(self.bitrate), self.bit_error_rate, duration_s,
                        np.random.default_rng([self.seed, 7]), rows, pend)
            if sent >= 0:
                break
            rows, pend = 2 * rows, 2 * pend  # (sporadic bursts) run again with more room
        logs = {}
        order = np.argsort(msg, kind="stable")
        bounds = np.searchsorted(msg[order], np.arange(len(msgs) + 1))
        for k, m in enumerate(msgs):
            ix = order[bounds[k]:bounds[k + 1]]
            logs[m.name] = MessageLog(activation=act[ix], release=rel[ix], start=start[ix],
                                      reception=recv[ix], lost=lost[ix] | np.isnan(recv[ix]),
                                      retransmissions=retx[ix])
        return BusResult(bitrate=self.bitrate, duration_s=duration_s, busy_s=busy,
                         frames_sent=int(sent), error_frames=int(errors), logs=logs,
                         hop_latency_s=2.0 * self.hop_latency_s,
                         wall_s=_time.perf_counter() - t_wall, offered_s=offered)

    def _run_python(self, duration_s: float) -> BusResult:
        import time as _time

        t_wall = _time.perf_counter()
        rng = np.random.default_rng([self.seed, 7])
        bit_t = 1.0 / self.bitrate
        msgs = self.messages
        M = len(msgs)
        # per-message instance records (lists, converted at the end)
        act: list[list[float]] = [[] for _ in range(M)]
        rel: list[list[float]] = [[] for _ in range(M)]
        start: list[list[float]] = [[] for _ in range(M)]
        recv: list[list[float]] = [[] for _ in range(M)]
        lost: list[list[bool]] = [[] for _ in range(M)]
        retx: list[list[int]] = [[] for _ in range(M)]
        queues: list[deque] = [deque() for _ in range(M)]
        ber = self.bit_error_rate
        heap: list[tuple[float, int, int, int, int]] = []
        seq = 0
        # event kinds: 0 activation (sample), 1 release into the buffer, 2 bus idle
        for k, m in enumerate(msgs):
            heapq.heappush(heap, (m.phase_s, 0, seq, k, 0))
            seq += 1
        busy_until = 0.0
        busy = 0.0
        offered = 0.0
        bus_busy = False
        sent = 0
        errors = 0
        counters = [0] * M
        # the bus-idle event has priority 2 so that releases at the same instant are
        # queued before arbitration
        while heap:
            t, kind, _, k, inst = heapq.heappop(heap)
            if t > duration_s:
                break
            if kind == 0:  # activation: take the sample, schedule the release
                m = msgs[k]
                i = counters[k]
                counters[k] += 1
                act[k].append(t)
                rel[k].append(np.nan)
                start[k].append(np.nan)
                recv[k].append(np.nan)
                lost[k].append(False)
                retx[k].append(0)
                jit = rng.uniform(0.0, m.jitter_s) if m.jitter_s > 0.0 else 0.0
                heapq.heappush(heap, (t + jit, 1, seq, k, i))
                seq += 1
                if m.kind == "periodic":
                    nxt = t + m.period_s * (1.0 + 1e-6 * m.drift_ppm)
                else:
                    nxt = t + rng.exponential(m.period_s)
                heapq.heappush(heap, (nxt, 0, seq, k, 0))
                seq += 1
            elif kind == 1:  # release into the transmit buffer
                m = msgs[k]
                rel[k][inst] = t
                q = queues[k]
                body = self._payload(m, inst, rng)
                offered += (body + _TAIL_NO_IFS + _IFS) * bit_t
                if m.buffer == "overwrite":
                    if q:
                        old = q.popleft()
                        lost[k][old[0]] = True
                    q.append((inst, body))
                elif len(q) >= m.queue_length:
                    lost[k][inst] = True
                else:
                    q.append((inst, body))
                if not bus_busy:
                    bus_busy = True
                    heapq.heappush(heap, (max(t, busy_until), 2, seq, -1, 0))
                    seq += 1
            else:  # bus idle: arbitrate
                best = -1
                best_id = 1 << 30
                for j in range(M):
                    if queues[j] and msgs[j].can_id < best_id:
                        best, best_id = j, msgs[j].can_id
                if best < 0:
                    bus_busy = False
                    busy_until = t
                    continue
                m = msgs[best]
                inst, nbits_body = queues[best][0]
                nbits = nbits_body + _TAIL_NO_IFS + _IFS
                start[best][inst] = t
                if ber > 0.0 and rng.random() < 1.0 - (1.0 - ber) ** nbits:
                    errors += 1
                    hit = int(rng.integers(1, nbits - _IFS + 1))
                    dur = (hit + _ERROR_FRAME_BITS + _IFS) * bit_t
                    retx[best][inst] += 1
                else:
                    queues[best].popleft()
                    dur = nbits * bit_t
                    recv[best][inst] = t + (nbits - _IFS) * bit_t
                    sent += 1
                end = t + dur
                busy += min(end, duration_s) - t
                busy_until = end
                heapq.heappush(heap, (end, 2, seq, -1, 0))
                seq += 1
        for k in range(M):  # what is still queued at the end never arrived
            for inst, _ in queues[k]:
                lost[k][inst] = True
        logs = {}
        for k, m in enumerate(msgs):
            logs[m.name] = MessageLog(
                activation=np.array(act[k]), release=np.array(rel[k]),
                start=np.array(start[k]), reception=np.array(recv[k]),
                lost=np.array(lost[k], dtype=bool) | np.isnan(np.array(recv[k])),
                retransmissions=np.array(retx[k], dtype=np.int64))
        return BusResult(bitrate=self.bitrate, duration_s=duration_s, busy_s=busy,
                         frames_sent=sent, error_frames=errors, logs=logs,
                         hop_latency_s=2.0 * self.hop_latency_s,
                         wall_s=_time.perf_counter() - t_wall, offered_s=offered)

    @staticmethod
    def _payload(m: Message, inst: int, rng: np.random.Generator) -> int:
        """Stuffed bits of SOF..CRC for instance ``inst`` (computed when queued)."""
        if m.payload is not None:
            raw = bytes(m.payload(inst, rng))
            if len(raw) != m.n_bytes:
                raise ConfigurationError(f"message {m.name!r}: payload has {len(raw)} bytes, "
                                         f"expected {m.n_bytes}")
            data = np.frombuffer(raw, dtype=np.uint8)
        else:
            data = rng.integers(0, 256, m.n_bytes, dtype=np.uint8)
        return int(_stuffed_body_bits_jit(m.can_id, m.extended, data))
