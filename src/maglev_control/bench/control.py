"""The supervisor's control block: start/stop flags, the start time and the live line,
in shared memory that no one locks.

A bench node may be killed at any instant (a test does it on purpose; a real node
crashes). ``multiprocessing.Event`` takes a shared semaphore inside ``is_set()`` and
``set()``, and a ``multiprocessing.Queue`` one inside every write: a node SIGKILLed
while holding either leaves it held for ever, and every other process that touches it
— the plant polling its stop flag, the supervisor setting it at the end — waits for
ever. Measured here: a process spinning on ``Event.is_set()``, SIGKILLed after 10 ms,
left the event locked in 20 of 40 tries; CI hung its 90 minutes on exactly that (the
watchdog test kills the controller). Everything here is a plain shared word instead:
one writer per word, readers never block, so a killed node leaves nothing held.

In one process (``interface="virtual"``: the nodes are threads) the same classes hold
ordinary Python memory.
"""

from __future__ import annotations

import array
import time
from typing import Any

__all__ = ["Flag", "SharedFloat", "LiveBoard", "control_block"]

_POLL_S = 0.001


class _Cell:
    def __init__(self, value: float) -> None:
        self.value = value


def _raw(ctx: Any, code: str, value: float) -> Any:
    return _Cell(value) if ctx is None else ctx.RawValue(code, value)


class Flag:
    """A one-way flag (clear → set) that never takes a lock.

    ``wait(timeout)`` polls every millisecond: the bench waits on it only before the
    start and at the end, never in a node's loop.

    Parameters
    ----------
    ctx : multiprocessing context or None
        The spawn context when the flag is shared between processes (a shared
        ``RawValue``); None (default): ordinary memory of this process.
    """

    def __init__(self, ctx: Any = None) -> None:
        self._cell = _raw(ctx, "b", 0)

    def set(self) -> None:
        """Set the flag (it stays set)."""
        self._cell.value = 1

    def is_set(self) -> bool:
        """Whether the flag is set (never blocks).

        Returns
        -------
        bool
            True once :meth:`set` was called.
        """
        return bool(self._cell.value)

    def wait(self, timeout: float | None = None) -> bool:
        """Poll (every millisecond) until the flag is set or ``timeout`` has passed.

        Parameters
        ----------
        timeout : float or None
            Longest wait [s]; None (default): wait for ever.

        Returns
        -------
        bool
            True when the flag is set, False when the timeout passed first.
        """
        end = None if timeout is None else time.monotonic() + timeout
        while not self._cell.value:
            if end is not None and time.monotonic() >= end:
                return False
            time.sleep(_POLL_S)
        return True


class SharedFloat:
    """One float written by one party (the supervisor's start time), read by all.

    Parameters
    ----------
    ctx : multiprocessing context or None
        The spawn context when the value is shared between processes (a shared
        ``RawValue``); None (default): ordinary memory of this process.
    value : float
        Initial value (default 0.0).
    """

    def __init__(self, ctx: Any = None, value: float = 0.0) -> None:
        self._cell = _raw(ctx, "d", value)

    @property
    def value(self) -> float:
        """The value now (setting it writes it)."""
        return float(self._cell.value)

    @value.setter
    def value(self, v: float) -> None:
        self._cell.value = float(v)


class LiveBoard:
    """The latest live values of each node, one slot per node name, one writer per
    slot (the node), read by the supervisor for its live line.

    A sequence word per slot (odd while the node writes) lets the reader skip a slot
    caught mid-write instead of showing a torn line; nothing waits on anything.

    Parameters
    ----------
    names : tuple of str
        The node names, one slot each.
    ctx : multiprocessing context or None
        The spawn context when the board is shared between processes (a shared
        ``RawArray``); None (default): ordinary memory of this process.
    """

    WIDTH = 4

    def __init__(self, names: tuple[str, ...], ctx: Any = None) -> None:
        self.names = tuple(names)
        n = len(self.names) * (1 + self.WIDTH)
        self._data = array.array("d", [0.0] * n) if ctx is None else ctx.RawArray("d", n)
        self._seen = [0.0] * len(self.names)

    def post(self, name: str, values: tuple[float, ...]) -> None:
        """Write ``name``'s slot (``WIDTH`` floats); an unknown name is ignored.

        Parameters
        ----------
        name : str
            The node whose slot is written.
        values : tuple of float
            Its live values; the first ``WIDTH`` are kept (fewer leave the rest of the
            slot as it was).
        """
        try:
            s = self.names.index(name) * (1 + self.WIDTH)
        except ValueError:
            return
        d = self._data
        d[s] += 1.0  # odd: being written
        for k, v in enumerate(values[: self.WIDTH]):
            d[s + 1 + k] = float(v)
        d[s] += 1.0  # even: complete

    def read(self) -> list[tuple]:
        """The slots written since the last read, as ``(name, v0, …)`` tuples.

        Returns
        -------
        list of tuple
            ``(name, v0, ..., v{WIDTH-1})`` for each slot completed since the last read;
            a slot caught mid-write is left for the next read.
        """
        out = []
        d = self._data
        for j, name in enumerate(self.names):
            s = j * (1 + self.WIDTH)
            seq = d[s]
            if seq == self._seen[j] or seq % 2.0:
                continue
            vals = tuple(d[s + 1 : s + 1 + self.WIDTH])
            if d[s] != seq:  # written meanwhile: take it at the next read
                continue
            self._seen[j] = seq
            out.append((name, *vals))
        return out


def control_block(cross_process: bool, ctx: Any = None) -> dict[str, Any]:
    """The flags and words the supervisor shares with its nodes.

    Parameters
    ----------
    cross_process : bool
        The nodes run as processes: the block lives in memory shared through ``ctx``;
        False: in this process's memory (``ctx`` is not used).
    ctx : multiprocessing context or None
        The spawn context when the nodes are processes.

    Returns
    -------
    dict
        ``"go"`` and ``"stop"`` (:class:`Flag`), ``"t0"`` (:class:`SharedFloat`: the
        common start time on ``time.perf_counter`` [s]) and ``"live"``
        (:class:`LiveBoard` with slots ``plant`` and ``controller``).
    """
    c = ctx if cross_process else None
    return {"go": Flag(c), "stop": Flag(c), "t0": SharedFloat(c),
            "live": LiveBoard(("plant", "controller"), c)}
