"""The CAN bus as a delay model for the engine's measurement path."""

from __future__ import annotations

import inspect
import numbers
import threading
from typing import Any, Literal

import numpy as np

from ..delay import DelayDraw, DelayModel, ages_from_arrivals
from ..errors import ParameterError, check_nonnegative, check_range
from .bus import CanBus
from .frames import BITRATES, parse_bitrate
from .rta import response_times
from .traffic import background_messages, loop_messages, sensor_name

__all__ = ["CanBusDelay", "DEFAULT_DRIFT_PPM", "DEFAULT_JITTER_FRACTION"]

#: the background nodes' clock drift bound [ppm] of a default :class:`CanBusDelay` (and
#: of ``maglev canbus``): crystal oscillators hold some tens of ppm
DEFAULT_DRIFT_PPM = 50.0
#: the background messages' release jitter, as a fraction of their period, by default
DEFAULT_JITTER_FRACTION = 0.05
#: planned frame sets, shared by every instance with the same settings (a sweep builds
#: one instance per run: planning and the analytic bound cost more than a short bus run)
_PLANNED: dict[tuple, tuple[tuple, tuple]] = {}  # (loop frames, background frames)
_PLANNED_MAX = 256
_BOUNDS: dict[tuple, float] = {}  # the analytic bound of a frame set's sensor frame
_LOCK = threading.Lock()  # both caches: a batch draws its runs' buses in threads


def _cached(cache: dict, key: tuple, make: Any) -> Any:
    """The value under ``key``, made by ``make()`` and kept when missing (the oldest entry
    going once the cache is full). Made outside the lock: two threads may both make one
    value, which is the same."""
    with _LOCK:
        got = cache.get(key)
    if got is None:
        got = make()
        with _LOCK:
            if key not in cache and len(cache) >= _PLANNED_MAX:
                cache.pop(next(iter(cache)))
            cache[key] = got
    return got


class CanBusDelay(DelayModel):
    """Measurement delay of the gap-sensor frame crossing a loaded CAN bus.

    The sensor samples every ``period_s`` (default 1 ms: an 8-byte frame takes about
    0.23 ms at 500 kbit/s, so a sensor frame at the 10 kHz controller rate would need
    more than the whole bus) and sends the ``GapSensor`` frame of the shipped DBC;
    background traffic brings the bus to ``load``. The controller uses the newest
    received sample (:func:`~maglev_control.delay.ages_from_arrivals`); lost or
    overwritten samples leave it with the previous one. Each draw
    (:meth:`~maglev_control.delay.DelayModel.draw`) reports the load that bus run
    reached, its carried load, the sensor frame's analytic worst case and the samples
    lost; a run's result keeps them in ``meta["delay"]`` (the model keeps nothing of a
    run — only the planned frame set — so runs that share one instance each show their
    own bus).

    Parameters
    ----------
    load : float
        Target total bus load in [0, 1) (default 0.6): loop frames plus background.
    bitrate : str or int
        ``"125k"``, ``"250k"``, ``"500k"`` (default), ``"1M"``, or the number [bit/s].
    priority : {"lowest", "highest"} or int
        The sensor frame's identifier relative to the background traffic (default
        ``"lowest"``), or an 11-bit identifier.
    period_s : float or None
        Sensor period [s] (default 1 ms); None: the controller period.
    command_frame : bool
        Also carry the controller-to-chopper frame (default False; it loads the bus;
        its own delay is not applied to the plant: the engine's actuation delay is
        constant).
    buffer : {"overwrite", "fifo"}
        The sensor node's transmit buffer (default overwrite-latest mailbox).
    hop_latency_s : float
        Software latency per hop [s] (default 20 us; sender and receiver: twice this).
    bit_error_rate : float
        Probability that a bit is corrupted, in [0, 1) (default 0); a hit frame is
        retransmitted.
    jitter_fraction : float
        Release jitter of the background messages, as a fraction of their period
        (default :data:`DEFAULT_JITTER_FRACTION`, 0.05; >= 0).
    traffic_seed : int
        Seeds the background message set: periods, phases and clock drifts (>= 0; the
        bus run itself uses the run's seed). A sweep may draw it per run
        (``params.traffic_seed``).
    drift_ppm : float
        Each background node's clock drift is drawn within +-this [ppm], in [0, 1000]
        (default :data:`DEFAULT_DRIFT_PPM`, 50: a crystal's tolerance). With 0 and no
        jitter the sensor frame's phase against the background is frozen for the whole
        run, and a run's statistics depend on the phases that ``traffic_seed`` drew.
    shared_bus : bool
        For a plant of several levitation points given this one instance for every
        point: one bus carries every point's sensor frame (identifiers in point order,
        all sampled at the same instants), so a point's frame may wait behind another
        point's; each point's ages come from its own frame on that bus. False: each
        point has a bus of its own (the points' frames never meet; default).

    Raises
    ------
    ParameterError
        For a ``load`` outside [0, 1), an unknown bit rate, a negative
        ``hop_latency_s`` or ``jitter_fraction``, a ``drift_ppm`` outside [0, 1000], a
        negative ``traffic_seed`` or a ``shared_bus`` that is not a bool.
    """

    name = "can"

    def __init__(self, load: float = 0.6, bitrate: str | int = "500k",
                 priority: Literal["lowest", "highest"] | int = "lowest",
                 period_s: float | None = 1e-3, command_frame: bool = False,
                 buffer: Literal["overwrite", "fifo"] = "overwrite",
                 hop_latency_s: float = 20e-6, bit_error_rate: float = 0.0,
                 jitter_fraction: float = DEFAULT_JITTER_FRACTION, traffic_seed: int = 0,
                 shared_bus: bool = False, drift_ppm: float = DEFAULT_DRIFT_PPM) -> None:
        self.bitrate = parse_bitrate(bitrate, BITRATES)
        self.load = float(load)
        if not 0.0 <= self.load < 1.0:
            raise ParameterError(f"bus load must lie in [0, 1), got {load}")
        self.priority = priority
        self.period_s = None if period_s is None else float(period_s)
        self.command_frame = bool(command_frame)
        self.buffer = buffer
        self.hop_latency_s = check_nonnegative("hop_latency_s", hop_latency_s, "s")
        self.bit_error_rate = float(bit_error_rate)
        self.jitter_fraction = check_nonnegative("jitter_fraction", jitter_fraction)
        if isinstance(traffic_seed, bool) or not isinstance(traffic_seed, numbers.Integral) \
                or traffic_seed < 0:
            raise ParameterError(f"traffic_seed must be an integer >= 0, got {traffic_seed!r}")
        self.traffic_seed = int(traffic_seed)
        self.drift_ppm = check_range("drift_ppm", drift_ppm, 0.0, 1000.0, "ppm")
        if not isinstance(shared_bus, bool):
            raise ParameterError(f"shared_bus = {shared_bus!r} must be True or False")
        self.shared_bus = shared_bus

    #: its draws run the compiled bus, which lets go of the GIL: a batch draws its runs'
    #: buses in parallel threads (``simulate_batch``)
    draws_in_threads = True

    def messages(self, period_s: float, points: int = 1):
        """The loop's frames (``points`` sensor frames) and the background set for a
        sensor period (planned once per setting and kept: every run's bus has the same
        frame set, and its own seed).

        Parameters
        ----------
        period_s : float
            Sensor period [s] (also the command frame's).
        points : int
            Number of sensor frames, one per levitation point, 1..8 (default 1).

        Returns
        -------
        loop : list of Message
            The sensor frames (and the command frame), :func:`~.traffic.loop_messages`.
        background : list of Message
            The background set that brings the bus to ``load``.

        Raises
        ------
        ConfigurationError
            When the loop's own frames already exceed ``load``.
        """
        key = (float(period_s), self.bitrate, self.load, repr(self.priority),
               self.command_frame, self.buffer, self.jitter_fraction, self.traffic_seed,
               self.drift_ppm, int(points))
        def plan() -> tuple[tuple, tuple]:
            loop = loop_messages(period_s, self.priority, command=self.command_frame,
                                 buffer=self.buffer, points=points)
            bg = background_messages(self.bitrate, self.load, reserved=loop,
                                     jitter_fraction=self.jitter_fraction,
                                     seed=self.traffic_seed, drift_ppm=self.drift_ppm)
            return tuple(loop), tuple(bg)

        got = _cached(_PLANNED, key, plan)
        return list(got[0]), list(got[1])

    def replace(self, **changes: Any) -> CanBusDelay:
        """A copy with some settings changed (validated like the constructor's).

        Parameters
        ----------
        **changes
            Constructor arguments by name (e.g. ``load=0.8``, ``traffic_seed=3``).

        Returns
        -------
        CanBusDelay
            Every other setting as in this model.

        Raises
        ------
        ParameterError
            For a name the constructor does not take, or a value it refuses.
        """
        names = [n for n in inspect.signature(type(self).__init__).parameters if n != "self"]
        bad = sorted(set(changes) - set(names))
        if bad:
            raise ParameterError(f"{type(self).__name__} has no setting {bad}; it has {names}")
        return type(self)(**{**{n: getattr(self, n) for n in names}, **changes})

    def _bound(self, bus: CanBus, name: str) -> float:
        """A sensor frame's analytic worst-case response time (kept per frame set)."""
        key = (tuple(bus.messages), bus.bitrate, name)
        return _cached(_BOUNDS, key, lambda: response_times(bus.messages, bus.bitrate,
                                                            names=(name,))[name].R_s)

    def bus(self, period_s: float, seed: int, points: int = 1) -> CanBus:
        """The bus of one run: the planned frame set (:meth:`messages`), seeded.

        Parameters
        ----------
        period_s : float
            Sensor period [s].
        seed : int
            Seed of the bus run (jitter, payloads, bit errors; >= 0).
        points : int
            Number of sensor frames (default 1).

        Returns
        -------
        CanBus
            At this model's bit rate, bit-error rate and hop latency.
        """
        loop, bg = self.messages(period_s, points)
        return CanBus(loop + bg, self.bitrate, bit_error_rate=self.bit_error_rate,
                      hop_latency_s=self.hop_latency_s, seed=seed)

    def draw_points(self, tick_times: np.ndarray, rng: np.random.Generator,
                    points: int) -> list[DelayDraw]:
        """One bus run carrying ``points`` sensor frames: each point's ages at
        ``tick_times`` and statistics (``shared_bus``; the engine calls it once per run
        with the first point's generator, so one point is the unshared draw).

        Parameters
        ----------
        tick_times : numpy.ndarray
            Controller tick instants [s]; the bus runs up to the last plus two sensor
            periods.
        rng : numpy.random.Generator
            Draws the bus run's seed.
        points : int
            Number of levitation points (sensor frames on the bus).

        Returns
        -------
        list of DelayDraw
            Per point: the measurement age at each tick [s] and the statistics
            (``achieved_load``, ``carried_load``, ``analytic_bound_s`` [s],
            ``sensor_samples``, ``sensor_lost``).

        Raises
        ------
        ParameterError
            With fewer than two ticks and no ``period_s``, or (a consistency check)
            when an age comes out non-finite or negative.
        """
        t = np.asarray(tick_times, dtype=float)
        if t.size < 2 and self.period_s is None:
            raise ParameterError("CanBusDelay needs at least two ticks or an explicit period_s")
        period = self.period_s or float(t[1] - t[0])
        bus = self.bus(period, int(rng.integers(0, 2**31 - 1)), points)
        res = bus.run(float(t[-1]) + 2 * period)
        out = []
        for p in range(points):
            name = sensor_name(p)
            log = res.logs[name]
            delays = np.where(log.lost, np.nan, res.delays(name))
            stats = {"achieved_load": res.offered_load, "carried_load": res.load,
                     "analytic_bound_s": self._bound(bus, name) + 2 * self.hop_latency_s,
                     "sensor_samples": int(log.lost.size), "sensor_lost": int(log.lost.sum())}
            if points > 1:
                stats.update(sensor_frame=name, shared_bus_points=points)
            ages = ages_from_arrivals(log.activation, delays, t)
            if not (np.all(np.isfinite(ages)) and np.all(ages >= 0.0)):
                raise ParameterError(f"{name}: ages outside [0, inf)")
            out.append(DelayDraw(ages, stats))
        return out

    def _ages_impl(self, tick_times: np.ndarray,
                   rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
        d = self.draw_points(tick_times, rng, 1)[0]
        return d.ages, d.stats

    def describe(self) -> dict[str, Any]:
        """Name and settings, for summaries.

        Returns
        -------
        dict
            ``delay_model`` (``"can"``) and the settings: bit rate [bit/s], target
            load, priority, ``period_s`` [s], command frame, buffer, ``hop_latency_s``
            [s], bit-error rate, traffic seed, background release jitter (fraction of
            the period), clock drift bound [ppm] and ``shared_bus``.
        """
        d = {"delay_model": self.name, "bitrate": self.bitrate, "target_load": self.load,
             "priority": self.priority, "period_s": self.period_s,
             "command_frame": self.command_frame, "buffer": self.buffer,
             "hop_latency_s": self.hop_latency_s, "bit_error_rate": self.bit_error_rate,
             "traffic_seed": self.traffic_seed, "jitter_fraction": self.jitter_fraction,
             "drift_ppm": self.drift_ppm, "shared_bus": self.shared_bus}
        return d
