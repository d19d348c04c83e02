"""Delay models for the measurement path.

A delay model answers one question for the engine: at each controller tick
``t_j``, how old is the measurement the controller acts on? The engine then
reads the plant state at ``t_j - age_j`` from its stored history (cubic Hermite
interpolation between integration steps, exact at step multiples).

Models whose samples travel individually (random per-sample delays, a CAN bus,
a recorded trace) describe each sample by its sampling time and its delay; the
shared helper :func:`ages_from_arrivals` turns those into ages with the rule a
real controller follows: at each tick use the *newest sampled* value that has
arrived by then — never an older one that happens to arrive last — and hold
the last one when nothing new arrived (a stale measurement is physics here).
Before the first sample arrives the controller sees the initial state.

Writing a delay model: subclass :class:`DelayModel`, implement
:meth:`_ages_impl` (``tick_times -> ages``, seconds, may use the seeded ``rng``)
and :meth:`describe`; the base class validates the output.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from typing import Any, NamedTuple

import numpy as np

from .errors import ParameterError, check_nonnegative

__all__ = ["DelayModel", "DelayDraw", "ConstantDelay", "UniformDelay", "TraceDelay",
           "ages_from_arrivals", "as_delay_model"]


def ages_from_arrivals(sample_times: np.ndarray, delays: np.ndarray,
                       tick_times: np.ndarray) -> np.ndarray:
    """Measurement age at each tick under the newest-sample-arrived rule.

    Parameters
    ----------
    sample_times : ndarray, shape (K,)
        When each sample was taken [s], non-decreasing.
    delays : ndarray, shape (K,)
        Its delay to the controller [s]; NaN (or inf) marks a lost sample.
    tick_times : ndarray, shape (J,)
        Controller tick times [s].

    Returns
    -------
    ndarray, shape (J,)
        ``t_j - s_j`` where ``s_j`` is the largest sampling time among samples that
        arrived at or before ``t_j`` (``s_j = 0`` when none has arrived yet).

    Raises
    ------
    ParameterError
        When ``sample_times`` and ``delays`` are not 1-D of one length, or a delay is
        negative.

    Examples
    --------
    The sample taken at 0 arrives at 2.5 ms, after the one taken at 1 ms (arrived at
    1.5 ms), and is not used; the sample taken at 2 ms is lost, so the 1 ms sample is
    held:

    >>> ages_from_arrivals(np.array([0.0, 1e-3, 2e-3]), np.array([2.5e-3, 0.5e-3, np.nan]),
    ...                    np.array([0.0, 1e-3, 2e-3, 3e-3]))
    array([0.   , 0.001, 0.001, 0.002])
    """
    s = np.asarray(sample_times, dtype=float)
    d = np.asarray(delays, dtype=float)
    t = np.asarray(tick_times, dtype=float)
    if s.shape != d.shape or s.ndim != 1:
        raise ParameterError(f"sample_times and delays must be 1-D of equal length, "
                             f"got {s.shape} and {d.shape}")
    ok = np.isfinite(d)
    if np.any(d[ok] < 0.0):
        raise ParameterError(f"delays must be >= 0 s, got min {d[ok].min()}")
    arrival = s[ok] + d[ok]
    st = s[ok]
    order = np.argsort(arrival, kind="stable")
    arrival, st = arrival[order], st[order]
    newest = np.maximum.accumulate(st) if st.size else st
    # arrivals within 1e-12 s of a tick count as arrived (float noise of k*T)
    tt = t + 1e-12
    if t.ndim == 1 and st.size and np.all(tt[1:] >= tt[:-1]):
        # ticks in order (every engine grid): each arrival's first tick, found for the
        # few arrivals rather than the many ticks (a CAN run: 5 000 samples, 50 000
        # ticks; measured 1.0 -> 0.45 ms), then the newest sample from each such tick on,
        # held to the next (a step function: newest is non-decreasing). The same
        # comparisons, so the same ages, bit for bit
        first = np.searchsorted(tt, arrival, side="left")  # non-decreasing
        last = np.empty(first.size, dtype=bool)  # the last arrival counted from its tick
        last[:-1] = first[1:] != first[:-1]
        last[-1] = True
        last &= first < t.size
        at = first[last]
        held = np.concatenate(([0.0], newest[last]))  # before any arrival: s_j = 0
        used = np.repeat(held, np.diff(at, prepend=0, append=t.size))
        np.subtract(t, used, out=used)  # in place: a 5 s run's 50 000 ticks are 400 kB
        return np.maximum(used, 0.0, out=used)
    count = np.searchsorted(arrival, tt, side="right")
    have = count > 0
    used = np.zeros_like(t)
    used[have] = newest[count[have] - 1]
    return np.maximum(t - used, 0.0)


class DelayDraw(NamedTuple):
    """One draw of a delay model: the ages and what the draw measured on its way
    (``{}`` for most models; a CAN bus reports its achieved and carried load)."""

    ages: np.ndarray
    stats: dict[str, Any]


class DelayModel(ABC):
    """Base class: per-tick measurement ages (see module docs)."""

    name: str = ""

    def ages(self, tick_times: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Measurement age [s] at each controller tick, shape like ``tick_times``.

        Parameters
        ----------
        tick_times : numpy.ndarray
            Controller tick times [s].
        rng : numpy.random.Generator
            Source of the random draws (seeded by the caller).

        Returns
        -------
        numpy.ndarray
            Age of the measurement used at each tick [s], >= 0.
        """
        return self.draw(tick_times, rng).ages

    def draw(self, tick_times: np.ndarray, rng: np.random.Generator) -> DelayDraw:
        """The ages at ``tick_times`` and the statistics of this draw (for a CAN bus the
        load it reached). Nothing is kept on the model: runs that share one instance
        each get their own draw and their own statistics.

        Parameters
        ----------
        tick_times : numpy.ndarray
            Controller tick times [s].
        rng : numpy.random.Generator
            Source of the random draws (seeded by the caller).

        Returns
        -------
        DelayDraw
            The ages [s], shaped like ``tick_times``, and the draw's statistics.

        Raises
        ------
        ParameterError
            When the model's ages have the wrong shape or lie outside ``[0, inf)``.
        """
        t = np.asarray(tick_times, dtype=float)
        out = self._ages_impl(t, rng)
        out, stats = out if isinstance(out, tuple) else (out, {})
        a = np.asarray(out, dtype=float)
        if a.shape != t.shape:
            raise ParameterError(f"{type(self).__name__} returned ages of shape {a.shape}, "
                                 f"expected {t.shape}")
        if not np.all(np.isfinite(a)) or np.any(a < 0.0):
            raise ParameterError(f"{type(self).__name__} returned ages outside [0, inf)")
        return DelayDraw(a, dict(stats))

    @property
    def constant_value(self) -> float | None:
        """The age if it is the same at every tick (lets the engine store one number)."""
        return None

    @abstractmethod
    def _ages_impl(self, tick_times: np.ndarray, rng: np.random.Generator) \
            -> np.ndarray | tuple[np.ndarray, dict[str, Any]]:
        """Ages at ``tick_times``, or ``(ages, statistics of the draw)``."""

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """Name and settings, for summaries.

        Returns
        -------
        dict of str to Any
            ``delay_model`` (the model's name) and its settings.
        """


class ConstantDelay(DelayModel):
    """Every measurement is ``delay_s`` old (0: no delay).

    Parameters
    ----------
    delay_s : float, optional
        Age of every measurement [s], finite and >= 0; default 0.

    Examples
    --------
    >>> ConstantDelay(1e-3).ages(np.array([0.0, 1e-4]), np.random.default_rng(0))
    array([0.001, 0.001])
    """

    name = "constant"

    def __init__(self, delay_s: float = 0.0) -> None:
        self.delay_s = check_nonnegative("delay_s", delay_s, "s")

    @property
    def constant_value(self) -> float:
        """``delay_s`` [s]."""
        return self.delay_s

    def _ages_impl(self, tick_times, rng):
        return np.full_like(tick_times, self.delay_s)

    def describe(self) -> dict[str, Any]:
        """Name and settings, for summaries.

        Returns
        -------
        dict of str to Any
            ``delay_model`` (``"constant"``) and ``delay_s`` [s].
        """
        return {"delay_model": self.name, "delay_s": self.delay_s}


class UniformDelay(DelayModel):
    """Each sample (taken at every tick) is delayed by ``U[min_s, max_s]``, seeded.

    Samples may overtake each other; the controller uses the newest arrived
    (:func:`ages_from_arrivals`), so the age at a tick lies in
    ``[min_s, max_s + one period]`` once the first sample arrived.

    Parameters
    ----------
    min_s : float
        Shortest delay [s], finite and >= 0.
    max_s : float
        Longest delay [s], finite and >= ``min_s``.
    """

    name = "uniform"

    def __init__(self, min_s: float, max_s: float) -> None:
        self.min_s = check_nonnegative("min_s", min_s, "s")
        self.max_s = check_nonnegative("max_s", max_s, "s")
        if self.max_s < self.min_s:
            raise ParameterError(f"max_s ({max_s}) must be >= min_s ({min_s})")

    def _ages_impl(self, tick_times, rng):
        d = rng.uniform(self.min_s, self.max_s, size=tick_times.shape)
        return ages_from_arrivals(tick_times, d, tick_times)

    def describe(self) -> dict[str, Any]:
        """Name and settings, for summaries.

        Returns
        -------
        dict of str to Any
            ``delay_model`` (``"uniform"``), ``min_s`` and ``max_s`` [s].
        """
        return {"delay_model": self.name, "min_s": self.min_s, "max_s": self.max_s}


class TraceDelay(DelayModel):
    """Delays from a recorded trace (a real bus log, a bench run).

    Two kinds of trace:

    * ``of="sample"`` (default): per-sample transport delays. The sensor samples at
      every controller tick; sample ``k`` gets ``delays[k]`` (NaN: lost), and the
      ages follow the newest-sample-arrived rule. CSV column ``delay_s``.
    * ``of="tick"``: the measurement age at each controller tick, used as is (what
      the bench records). CSV column ``age_s``.

    A trace shorter than the run repeats from its start (with a warning). A CSV
    file has one header row; ``of`` defaults to the kind its columns name.

    Parameters
    ----------
    delays : array-like or path
        Delays or ages [s], or the CSV file.
    of : {"sample", "tick"} or None
        What the numbers are (None: ``"sample"``, or what the CSV's columns say).
    """

    name = "trace"
    _COLUMNS = {"sample": "delay_s", "tick": "age_s"}

    def __init__(self, delays, of: str | None = None) -> None:
        import os

        if of is not None and of not in self._COLUMNS:
            raise ParameterError(f"TraceDelay of= must be 'sample' or 'tick', got {of!r}")
        if isinstance(delays, (str, os.PathLike)):
            self.source = str(delays)
            try:
                data = np.genfromtxt(delays, delimiter=",", names=True)
            except OSError as exc:
                raise ParameterError(f"cannot read delay trace {delays!r}: {exc}") from exc
            names = data.dtype.names or ()
            if of is None:
                of = "tick" if ("age_s" in names and "delay_s" not in names) else "sample"
            col = self._COLUMNS[of]
            if col not in names:
                raise ParameterError(f"delay trace {delays!r} needs a {col!r} column "
                                     f"(of={of!r}), found {names or None}")
            arr = np.atleast_1d(np.asarray(data[col], dtype=float))
        else:
            self.source = "array"
            arr = np.asarray(delays, dtype=float).reshape(-1)
        self.of = of or "sample"
        if arr.size == 0:
            raise ParameterError("a delay trace needs at least one delay")
        ok = np.isfinite(arr)
        if np.any(arr[ok] < 0.0):
            raise ParameterError(f"trace delays must be >= 0 s, got min {arr[ok].min()}")
        if not ok.any():
            raise ParameterError("every delay of the trace is NaN (all samples lost)")
        if self.of == "tick" and not ok.all():
            raise ParameterError("a tick-age trace must be finite at every tick "
                                 f"({int((~ok).sum())} NaN)")
        self.delays = arr

    def _ages_impl(self, tick_times, rng):
        n = tick_times.size
        if n > self.delays.size:
            warnings.warn(f"delay trace has {self.delays.size} samples for {n} ticks; it "
                          f"repeats from its start", stacklevel=3)
        d = np.resize(self.delays, n)
        if self.of == "tick":
            return d
        return ages_from_arrivals(tick_times, d, tick_times)

    def describe(self) -> dict[str, Any]:
        """Name, settings and a summary of the trace.

        Returns
        -------
        dict of str to Any
            ``delay_model`` (``"trace"``), ``of``, ``source`` (the CSV path or
            ``"array"``), ``samples`` (the trace's length) and the mean and largest
            finite delay, ``mean_s`` and ``max_s`` [s].
        """
        ok = np.isfinite(self.delays)
        return {"delay_model": self.name, "of": self.of, "source": self.source,
                "samples": int(self.delays.size),
                "mean_s": float(self.delays[ok].mean()), "max_s": float(self.delays[ok].max())}


def as_delay_model(spec: DelayModel | float | None) -> DelayModel:
    """A delay model from a model, a constant delay in seconds, or None (no delay).

    Parameters
    ----------
    spec : DelayModel or float or None
        A model (returned as is), a constant delay [s] (a :class:`ConstantDelay`), or
        None (``ConstantDelay(0.0)``).

    Returns
    -------
    DelayModel
        The delay model.

    Raises
    ------
    ParameterError
        When ``spec`` is none of these (booleans are refused) or a negative or non-finite
        delay.
    """
    if spec is None:
        return ConstantDelay(0.0)
    if isinstance(spec, DelayModel):
        return spec
    if isinstance(spec, (int, float)) and not isinstance(spec, bool):
        return ConstantDelay(float(spec))
    raise ParameterError(f"delay must be a DelayModel, a number of seconds or None, got {spec!r}")
