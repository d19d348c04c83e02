"""One first compile of an entry point at a time: the other processes wait, then load it.

numba keeps what it compiled on disk but does not coordinate processes: on a cold cache
(a new version, a fresh clone) every process that starts at once compiles the whole
kernel itself, minutes each, all of them the same code. That is what a process-pool
sweep does on its first run, what a user's own worker pool does, and what the test
suite's workers did.

So before a process first calls an entry point (:func:`ensure_compiled`), it compiles
or loads it for the call's argument types while holding an exclusive lock: a file
beside the entry point's cached code (``<name>.compile.lock`` in the directory numba
caches it in: the kernel's own per law table, see ``_dispatch``). The one process that
holds it compiles and stores, the others wait, then find the compiled code in the cache
and load it (well under a second, one after another); the call itself runs after the
lock is let go, so the processes' runs overlap. Other entry points (the bench
emulator's) and other kernels (another law table: a user's own law) have locks of their
own and compile beside it. An entry point already compiled or loaded in this process
takes no lock. The lock is ``flock``'s: the operating system releases it when its holder
exits or dies, so a crashed compile leaves nothing behind. A wait longer than
:data:`WAIT_LIMIT_S` gives up with a warning and the process compiles (or loads) on its
own: a holder that hangs blocks no one forever. Where there is no ``fcntl`` (Windows),
no cache, or a lock file that cannot be opened or locked (a read-only cache, a file
system without ``flock``), nothing is locked and nothing else changes.

On a cold cache what it saves is the waiting processes' cores and memory, not time:
measured here (two fresh processes on an empty cache, each compiling the kernel and the
emulator's entry points), 223 and 227 s with the lock, one of them waiting, against
226 and 228 s with both compiling.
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

__all__ = ["ensure_compiled", "lock_path", "LOCK_NAME", "WAIT_LIMIT_S"]


def lock_path(dispatcher: Any) -> Path | None:
    """The compile lock of ``dispatcher``: a file in the directory numba caches its code
    in (None: it is not cached, or this platform has no ``flock``)."""
    if fcntl is None:
        return None
    where = getattr(getattr(dispatcher, "_cache", None), "cache_path", None)  # None: no cache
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
def _held(path: Path | None) -> Iterator[None]:
    """Hold the lock at ``path`` for the block (waiting for its holder, at most
    :data:`WAIT_LIMIT_S`); where it cannot be opened or locked, run the block unlocked."""
    fd = _open(path) if path is not None else None
    if fd is None:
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
            except OSError:  # no flock on this file system: unlocked
                break
            waited = time.monotonic() - start
            if waited >= WAIT_LIMIT_S:
                warnings.warn(
                    f"maglev-control: waited {waited:.0f} s for {_holder(fd)} compiling "
                    f"into {path.parent}; compiling (or loading) here instead",
                    RuntimeWarning, stacklevel=4)
                break
            if not told:
                print(f"maglev-control: waiting for {_holder(fd)}, which is compiling into "
                      f"{path.parent} (then this process loads what it stored)",
                      file=sys.stderr, flush=True)
                told = True
            time.sleep(POLL_S)
        if locked:
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, str(os.getpid()).encode(), 0)
            except OSError:  # a read-only descriptor, a full disk: the pid is a courtesy
                pass
        yield
    finally:
        if locked:
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def _open(path: Path) -> int | None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    for flags in (os.O_RDWR | os.O_CREAT, os.O_RDONLY):  # another user's file: read-only
        try:
            return os.open(path, flags, 0o666)
        except OSError:
            continue
    return None


def ensure_compiled(dispatcher: Any, *args: Any) -> None:
    """Compile or load ``dispatcher`` for the types of ``args`` (the arguments of the
    call that follows), holding its compile lock, unless it is compiled or loaded in
    this process already; the call itself is the caller's, after this returns.

    Parameters
    ----------
    dispatcher : numba dispatcher
        The compiled entry point (compiled for one set of argument types, as the
        engine's are).
    *args
        The arguments it is about to be called with.
    """
    if dispatcher.signatures:
        return
    sig = tuple(dispatcher.typeof_pyval(a) for a in args)
    with _held(lock_path(dispatcher)):
        dispatcher.compile(sig)
