"""One first compile at a time per kernel cache: the others wait, then load it.

numba keeps what it compiled on disk but does not coordinate processes: on a cold cache
(a new version, a fresh clone) every process that starts at once compiles the whole
kernel itself, minutes each, all of them the same code. That is what a process-pool
sweep does on its first run, what a user's own worker pool does, and what the test
suite's workers did (on this 2-core machine two concurrent compiles took 276 s each
where one alone takes about 190 s; numba's callees, the plant steps, are most of it and
are shared by every kernel variant).

So the first compiled call of a process takes an exclusive lock for as long as that
call runs: a file beside the entry point's cached code (``<name>.compile.lock`` in the
directory numba caches it in: the kernel's own per law table, see ``_dispatch``). The
one process that holds it compiles and stores, the others wait, then find the compiled
code in the cache and load it in a second. Other entry points (the bench emulator's)
and other kernels (another law table: a user's own law) have locks of their own and
compile beside it. A process whose entry points are already compiled (every later
call) takes no lock. The lock is ``flock``'s: the operating system releases it when its
holder exits or dies, so a crashed compile leaves nothing behind. A wait longer than
:data:`WAIT_LIMIT_S` gives up with a warning and the process compiles on its own (a
holder that hangs blocks no one forever). Where there is no ``fcntl`` (Windows) or no
cache, nothing is locked and nothing changes.

What it saves is the waiting processes' cores and memory, not time: measured here (two
fresh processes on an empty cache, each compiling the kernel and the emulator's entry
points), 223 and 227 s with the lock, one of them waiting, against 226 and 228 s with
both compiling.
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock
    fcntl = None  # type: ignore[assignment]

#: the lock file's name beside an entry point's cached code (``name``: the entry point's)
LOCK_NAME = "{name}.compile.lock"
#: seconds a process waits for another's compile before it compiles on its own
WAIT_LIMIT_S = 1800.0
#: seconds between two tries while another process holds the lock
POLL_S = 0.1

__all__ = ["first_call", "lock_path", "LOCK_NAME", "WAIT_LIMIT_S"]


def lock_path(dispatcher: Any) -> Path | None:
    """The compile lock of ``dispatcher``: a file in the directory numba caches its code
    in (None: it is not cached, or this platform has no ``flock``)."""
    if fcntl is None:
        return None
    cache = getattr(dispatcher, "_cache", None)
    where = getattr(cache, "_cache_path", None)  # numba's FunctionCache; NullCache: none
    name = getattr(getattr(dispatcher, "py_func", None), "__name__", None)
    if not where or not name:
        return None
    return Path(where) / LOCK_NAME.format(name=name)


def _holder(fd: int) -> str:
    try:
        text = os.pread(fd, 64, 0).decode(errors="replace").strip()
    except OSError:
        return "another process"
    return f"process {text}" if text.isdigit() else "another process"


@contextmanager
def first_call(*dispatchers: Any) -> Iterator[None]:
    """Hold the kernel cache's compile lock around the call that follows, if it is the
    first of any of ``dispatchers`` in this process (none of them compiled or loaded
    yet); else do nothing.

    Parameters
    ----------
    *dispatchers : numba dispatcher
        The compiled entry points the call will use; the first one's lock is taken.
    """
    if not dispatchers or all(d.signatures for d in dispatchers):
        yield
        return
    path = lock_path(dispatchers[0])
    if path is None:
        yield
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:  # a read-only cache: numba will not store there either
        yield
        return
    locked = False
    try:
        start = time.monotonic()
        told = False
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                locked = True
                break
            except BlockingIOError:
                pass
            waited = time.monotonic() - start
            if waited >= WAIT_LIMIT_S:
                warnings.warn(
                    f"maglev-control: waited {waited:.0f} s for {_holder(fd)} compiling the "
                    f"kernels into {path.parent}; compiling here instead", RuntimeWarning,
                    stacklevel=3)
                break
            if not told:
                print(f"maglev-control: waiting for {_holder(fd)}, which is compiling the "
                      f"kernels into {path.parent} (then they load from there)",
                      file=sys.stderr, flush=True)
                told = True
            time.sleep(POLL_S)
        if locked:
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        if locked:
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
