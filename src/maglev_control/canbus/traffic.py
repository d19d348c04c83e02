"""Traffic: the maglev loop's own frames (from the shipped DBC) and background load.

The loop's frames are defined in ``maglev.dbc`` (shipped with the package) and
encoded with cantools: ``GapSensor`` (gap, velocity, current, counter, status;
8 bytes) from the sensor node to the controller, and optionally
``CurrentCommand`` from the controller to the chopper. Their identifiers
(priorities) and period are settings; the DBC fixes the layout.

:func:`background_messages` builds a periodic (or sporadic) message set whose
load — the sum of each frame's expected duration over its period — meets a
target; the simulated load is reported by the bus and tested to lie within
+-2 % of the target.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache
from importlib import resources
from typing import Literal

import numpy as np

from ..errors import ConfigurationError, ParameterError, check_positive
from .bus import Message
from .frames import stuffed_body_bits

__all__ = ["load_dbc", "loop_messages", "background_messages", "expected_frame_bits",
           "message_frame_bits", "DEFAULT_PERIODS_S", "SENSOR_NAME", "COMMAND_NAME",
           "sensor_name"]

SENSOR_NAME = "GapSensor"
COMMAND_NAME = "CurrentCommand"
DEFAULT_PERIODS_S = (1e-3, 2e-3, 5e-3, 10e-3, 20e-3, 50e-3, 100e-3)
_IDS_HIGHEST = 0x010  # loop frames above every background frame
_IDS_LOWEST = 0x7F0  # ... or below
_BG_FIRST, _BG_LAST = 0x020, 0x7E0


@lru_cache(maxsize=1)
def load_dbc():
    """The shipped DBC database (cantools).

    Returns
    -------
    cantools.database.can.Database
        ``maglev.dbc``, loaded once and cached.
    """
    try:
        import cantools
    except ImportError as exc:  # pragma: no cover - a core dependency
        raise ImportError("the CAN model needs cantools: pip install cantools") from exc
    text = resources.files("maglev_control.canbus").joinpath("maglev.dbc").read_text()
    return cantools.database.load_string(text, database_format="dbc")


@lru_cache(maxsize=4096)
def expected_frame_bits(can_id: int, n_bytes: int, samples: int = 64, seed: int = 0) -> float:
    """Mean stuffed length (SOF..IFS) of frames with uniformly random payloads (cached:
    planning a background set asks for it once per message, 8.5 ms of a 17 ms CAN delay
    draw before it was).

    Parameters
    ----------
    can_id : int
        11-bit identifier.
    n_bytes : int
        Data bytes, 0..8.
    samples : int
        Number of random payloads averaged (default 64).
    seed : int
        Seeds the payloads (with ``can_id``).

    Returns
    -------
    float
        Mean frame length [bit], interframe space included.
    """
    rng = np.random.default_rng([seed, can_id])
    tot = 0
    for _ in range(samples):
        tot += stuffed_body_bits(can_id, rng.integers(0, 256, n_bytes, dtype=np.uint8)) + 13
    return tot / samples


def message_frame_bits(m: Message, samples: int = 256, seed: int = 0) -> float:
    """Mean stuffed length (SOF..IFS) of message ``m``'s frames: from its own payloads
    (instances ``0 .. samples-1``) where it has a payload function, else
    :func:`expected_frame_bits` (uniformly random payloads). The loop's DBC frames
    stuff about two bits more than random bytes would: planned with random payloads,
    the background overshot every target by about 0.004 (0.999 gave an offered 1.003).

    Parameters
    ----------
    m : Message
        The message.
    samples : int
        Number of instances averaged when ``m`` has a payload function (default 256;
        random payloads use :func:`expected_frame_bits`' own 64).
    seed : int
        Seeds the payloads (default 0).

    Returns
    -------
    float
        Mean frame length [bit], interframe space included.
    """
    if m.payload is None:
        return expected_frame_bits(m.can_id, m.n_bytes, seed=seed)
    return _payload_frame_bits(m.payload, m.can_id, m.extended, samples, seed)


@lru_cache(maxsize=64)
def _payload_frame_bits(payload, can_id: int, extended: bool, samples: int,
                        seed: int) -> float:
    # cached: a CAN delay model plans its bus once per run (DBC encoding: 13 ms a time)
    rng = np.random.default_rng([seed, can_id, 7])
    tot = 0
    for k in range(samples):
        tot += stuffed_body_bits(can_id, bytes(payload(k, rng)), extended) + 13
    return tot / samples


def _sensor_payload(k: int, rng: np.random.Generator) -> bytes:
    db = load_dbc()
    return db.encode_message(SENSOR_NAME, {
        "Gap": float(np.clip(8.5 + rng.normal(0.0, 0.02), 0.0, 65.0)),
        "Velocity": float(np.clip(rng.normal(0.0, 2.0), -300.0, 300.0)),
        "Current": float(np.clip(9.98 + rng.normal(0.0, 0.05), 0.0, 65.0)),
        "Counter": k % 256, "Status": 1})


def _command_payload(k: int, rng: np.random.Generator) -> bytes:
    return load_dbc().encode_message(COMMAND_NAME, {
        "CurrentCmd": float(np.clip(9.98 + rng.normal(0.0, 0.05), 0.0, 65.0)),
        "Counter": k % 256, "Tick": k % 65536, "Reserved": 0})


def _priority_id(priority: str | int, offset: int) -> int:
    if isinstance(priority, str) and priority not in ("highest", "lowest"):
        try:
            priority = int(priority, 0)
        except ValueError:
            pass
    if priority == "highest":
        return _IDS_HIGHEST + offset
    if priority == "lowest":
        return _IDS_LOWEST + offset
    if isinstance(priority, (int, np.integer)) and 0 <= priority < 2048:
        return int(priority) + offset
    raise ParameterError(f"priority must be 'highest', 'lowest' or an 11-bit identifier, "
                         f"got {priority!r}")


def sensor_name(p: int) -> str:
    """The gap-sensor frame of levitation point ``p`` (0: ``GapSensor``, then
    ``GapSensor2``, ...).

    Parameters
    ----------
    p : int
        Levitation point index, from 0.

    Returns
    -------
    str
        The message name.
    """
    return SENSOR_NAME if p == 0 else f"{SENSOR_NAME}{p + 1}"


def loop_messages(period_s: float, priority: str | int = "lowest", *, command: bool = False,
                  buffer: Literal["fifo", "overwrite"] = "overwrite",
                  phase_s: float = 0.0, points: int = 1) -> list[Message]:
    """The gap-sensor frame of each of ``points`` levitation points (and the command
    frame) at ``period_s``, every sensor sampling at the same instants.

    ``priority`` sets the first sensor frame's identifier: ``"highest"`` (0x010),
    ``"lowest"`` (0x7F0) or an identifier; point ``p``'s frame gets the ``p``-th next
    one (the rear point wins arbitration), the command frame the one after them.

    Parameters
    ----------
    period_s : float
        Sensor (and command) period [s] (> 0).
    priority : {"lowest", "highest"} or int
        The first sensor frame's identifier (default ``"lowest"``); an 11-bit
        identifier may also be given as a string (``"0x100"``).
    command : bool
        Also the ``CurrentCommand`` frame (default False).
    buffer : {"fifo", "overwrite"}
        The frames' transmit buffer (default ``"overwrite"``: newest sample only).
    phase_s : float
        First activation of every frame [s] (default 0).
    points : int
        Number of levitation points, 1..8 (default 1).

    Returns
    -------
    list of Message
        The sensor frames (DBC payloads), then the command frame.

    Raises
    ------
    ParameterError
        For a non-positive period, ``points`` outside 1..8, or a bad ``priority``.
    """
    check_positive("period_s", period_s, "s")
    if not (isinstance(points, (int, np.integer)) and 1 <= points <= 8):
        raise ParameterError(f"points = {points!r} must be an integer in [1, 8]")
    db = load_dbc()
    sid = _priority_id(priority, 0)
    n = db.get_message_by_name(SENSOR_NAME).length
    out = [Message(sensor_name(p), sid + p, n, period_s=period_s, phase_s=phase_s,
                   buffer=buffer, payload=_sensor_payload) for p in range(points)]
    if command:
        out.append(Message(COMMAND_NAME, sid + points,
                           db.get_message_by_name(COMMAND_NAME).length,
                           period_s=period_s, phase_s=phase_s, buffer=buffer,
                           payload=_command_payload))
    return out


def background_messages(bitrate: int, target_load: float, *, reserved: list[Message] = (),
                        periods_s: tuple[float, ...] = DEFAULT_PERIODS_S, n_bytes: int = 8,
                        kind: Literal["periodic", "sporadic"] = "periodic",
                        jitter_fraction: float = 0.0, seed: int = 0,
                        drift_ppm: float = 0.0) -> list[Message]:
    """Background messages that bring the bus to ``target_load`` with ``reserved`` on it.

    Periods are drawn (seeded) from ``periods_s``; identifiers are assigned
    rate-monotonically in 0x020..0x7E0, between the loop's "highest" and "lowest"
    slots; the last message's period is tuned so the expected load meets the
    target. ``jitter_fraction`` gives each message a release jitter of that
    fraction of its period; ``drift_ppm`` gives each sending node a clock drift drawn
    uniformly in ``[-drift_ppm, drift_ppm]`` (from its own stream of ``seed``, so the
    periods and phases are those drawn without drift), so that the sensor frame's phase
    against the background wanders as on a real bus.

    Parameters
    ----------
    bitrate : int
        Bit rate [bit/s].
    target_load : float
        Total expected bus load to reach, in [0, 1).
    reserved : list of Message
        Frames already on the bus (the loop's; default none); their load counts
        towards the target.
    periods_s : tuple of float
        Periods the background messages are drawn from [s] (default
        :data:`DEFAULT_PERIODS_S`, 1 ms .. 100 ms).
    n_bytes : int
        Data bytes of every background frame (default 8).
    kind : {"periodic", "sporadic"}
        The background messages' kind (default ``"periodic"``).
    jitter_fraction : float
        Release jitter as a fraction of each message's period (default 0).
    seed : int
        Seeds the periods, phases and drifts (default 0).
    drift_ppm : float
        Largest clock drift of a background node [ppm], in [0, 1000] (default 0: every
        node on the nominal clock, the sensor-to-background phase frozen).

    Returns
    -------
    list of Message
        ``bg000``, ``bg001``, ... with random payloads and uniformly drawn phases;
        empty when nothing is left to fill.

    Raises
    ------
    ParameterError
        For a ``target_load`` outside [0, 1).
    ConfigurationError
        When ``reserved`` already loads the bus beyond the target, or the target needs
        more messages than the identifier range holds.
    """
    target_load = float(target_load)
    if not 0.0 <= target_load < 1.0:
        raise ParameterError(f"target bus load must lie in [0, 1), got {target_load} "
                             f"(a bus cannot carry more than its bit rate)")
    drift_ppm = float(drift_ppm)
    if not 0.0 <= drift_ppm <= 1000.0:
        raise ParameterError(f"drift_ppm must lie in [0, 1000] ppm, got {drift_ppm}")
    used = sum(message_frame_bits(m) / bitrate / m.period_s for m in reserved)
    if used > target_load + 1e-12:
        periods = sorted({m.period_s for m in reserved})
        raise ConfigurationError(
            f"the loop's own frames (period {periods[0] * 1e3:g} ms) already load the bus to "
            f"{used:.3f}, above the target {target_load}: use a longer period, a faster bit "
            f"rate or a higher target load")
    rng = np.random.default_rng([seed, 11])
    remaining = target_load - used
    specs: list[tuple[float, float]] = []  # (period, frame time)
    mean_bits = expected_frame_bits(0x400, n_bytes)
    ftime = mean_bits / bitrate
    while remaining > 1e-9:
        period = float(rng.choice(periods_s))
        share = ftime / period
        if share <= remaining:
            specs.append((period, ftime))
            remaining -= share
        else:
            p = ftime / remaining
            if p > 10.0:  # negligible rest
                break
            specs.append((p, ftime))
            remaining = 0.0
        if len(specs) > _BG_LAST - _BG_FIRST:
            raise ConfigurationError("too many background messages for the identifier range; "
                                     "use shorter periods")
    specs.sort(key=lambda s: s[0])
    ids = np.linspace(_BG_FIRST, _BG_LAST, num=max(len(specs), 1)).astype(int)
    out = []
    for k, ((period, _), cid) in enumerate(zip(specs, ids, strict=False)):
        out.append(Message(f"bg{k:03d}", int(cid), n_bytes, period_s=period,
                           phase_s=float(rng.uniform(0.0, period)), kind=kind,
                           jitter_s=jitter_fraction * period))
    # correct for the identifier's effect on stuffing: rescale the last period
    if out:
        actual = sum(expected_frame_bits(m.can_id, m.n_bytes) / bitrate / m.period_s
                     for m in out)
        want = target_load - used
        last = out[-1]
        share_last = expected_frame_bits(last.can_id, n_bytes) / bitrate / last.period_s
        new_share = share_last + (want - actual)
        if new_share > 0:
            p = expected_frame_bits(last.can_id, n_bytes) / bitrate / new_share
            out[-1] = Message(last.name, last.can_id, n_bytes, period_s=p,
                              phase_s=min(last.phase_s, p), kind=kind,
                              jitter_s=jitter_fraction * p)
    if drift_ppm > 0.0:  # its own stream: the draws above stay those without drift
        drifts = np.random.default_rng([seed, 13]).uniform(-drift_ppm, drift_ppm, len(out))
        out = [replace(m, drift_ppm=float(d)) for m, d in zip(out, drifts, strict=True)]
    return out
