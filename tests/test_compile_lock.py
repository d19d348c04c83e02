"""The kernel cache's compile lock: a process's first compiled call waits while another
process holds it, then loads what that one stored; a compiled process takes no lock."""

from __future__ import annotations

import errno
import fcntl
import json
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import numba
import numpy as np
import pytest

import maglev_control as mc
from maglev_control.engine import _compile_lock
from maglev_control.engine._dispatch import sealed_kernel


class _Cold:
    """A stand-in entry point never compiled in this process, cached in ``where``; its
    ``compile`` runs ``on_compile`` (with the lock file's state) and records the types."""

    def __init__(self, where=None, on_compile=None):
        self.signatures = []
        self.py_func = _Cold
        self.compiled = []
        self._on_compile = on_compile
        if where is not None:
            self._cache = type("Cache", (), {"cache_path": str(where)})()

    def typeof_pyval(self, value):
        return numba.typeof(value)

    def compile(self, sig):
        if self._on_compile is not None:
            self._on_compile()
        self.compiled.append(sig)
        self.signatures.append(sig)


def _hold(path):
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    fcntl.flock(fd, fcntl.LOCK_EX)
    return fd


def _free(path) -> bool:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)


@pytest.fixture
def cold(tmp_path):
    """A never compiled entry point cached in a directory of this test's own."""
    return _Cold(tmp_path)


@pytest.fixture
def own_cache_dir(cold):
    """The lock file of :func:`cold`."""
    return _compile_lock.lock_path(cold)


_CHILD = """
import json
import maglev_control as mc
from maglev_control.engine._dispatch import sealed_kernel
status = mc.simulate("pd", duration_s=1e-3).status
st = sealed_kernel().run_chunk.stats
print(json.dumps({"status": status, "hits": sum(st.cache_hits.values()),
                  "misses": sum(st.cache_misses.values())}))
"""


def test_a_fresh_process_waits_for_the_holder_then_loads_the_kernel():
    kern = sealed_kernel()
    path = _compile_lock.lock_path(kern.run_chunk)  # beside the kernel's cached code
    assert path is not None and path.parent == Path(kern.run_chunk._cache.cache_path)
    assert path.parent.is_relative_to(numba.config.CACHE_DIR)
    assert path.name == "run_chunk.compile.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    child = None
    fd = _hold(path)  # as a process compiling the kernel would
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, b"4242", 0)
        child = subprocess.Popen([sys.executable, "-c", _CHILD], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: [lines.put(ln) for ln in child.stderr],
                         daemon=True).start()
        deadline = time.monotonic() + 300
        seen = ""
        while "waiting for" not in seen and time.monotonic() < deadline:
            try:
                seen += lines.get(timeout=1.0)
            except queue.Empty:
                assert child.poll() is None, "the child ended without waiting for the lock"
        assert "waiting for process 4242, which is compiling into" in seen, seen
        time.sleep(0.5)
        assert child.poll() is None  # still waiting: the lock is held
        fcntl.flock(fd, fcntl.LOCK_UN)
        out, _ = child.communicate(timeout=300)
    finally:
        os.close(fd)
        if child is not None and child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 0, out
    d = json.loads(out.strip().splitlines()[-1])
    assert d == {"status": "completed", "hits": 1, "misses": 0}  # it loaded what was stored


def test_the_lock_is_held_while_compiling_only_and_the_call_runs_after(cold, own_cache_dir):
    states = []
    cold._on_compile = lambda: states.append(_free(own_cache_dir))
    _compile_lock.ensure_compiled(cold, 1, 2.0, np.zeros(3))
    assert states == [False]  # held while compiling
    assert _free(own_cache_dir)  # let go before the call
    assert cold.compiled == [(numba.int64, numba.float64, numba.typeof(np.zeros(3)))]
    _compile_lock.ensure_compiled(cold, 1, 2.0, np.zeros(3))  # compiled now: nothing
    assert len(cold.compiled) == 1 and states == [False]


def test_a_process_whose_kernel_is_compiled_takes_no_lock():
    mc.simulate("pd", duration_s=1e-3)  # compiled (or loaded) in this process
    fd = _hold(_compile_lock.lock_path(sealed_kernel().run_chunk))
    try:
        done = threading.Event()
        t = threading.Thread(target=lambda: (mc.simulate("pd", duration_s=1e-3), done.set()),
                             daemon=True)
        t.start()
        t.join(timeout=120)
        assert done.is_set(), "a compiled process waited for the compile lock"
    finally:
        os.close(fd)


def test_the_holder_writes_its_pid_and_lets_go_even_when_its_compile_fails(cold,
                                                                           own_cache_dir):
    def fail():
        assert not _free(own_cache_dir)
        assert own_cache_dir.read_text() == str(os.getpid())
        raise ZeroDivisionError("the compile failed")

    cold._on_compile = fail
    with pytest.raises(ZeroDivisionError, match="the compile failed") as info:
        _compile_lock.ensure_compiled(cold)
    assert info.value.__context__ is None  # not chained to anything of the lock's
    assert _free(own_cache_dir)


def test_a_wait_past_the_limit_warns_and_goes_on_alone(cold, own_cache_dir, monkeypatch,
                                                       capsys):
    monkeypatch.setattr(_compile_lock, "WAIT_LIMIT_S", 0.3)
    monkeypatch.setattr(_compile_lock, "POLL_S", 0.02)
    fd = _hold(own_cache_dir)
    try:
        t0 = time.monotonic()
        with pytest.warns(RuntimeWarning, match="compiling \\(or loading\\) here instead"):
            _compile_lock.ensure_compiled(cold)
        assert cold.compiled == [()] and time.monotonic() - t0 >= 0.3
    finally:
        os.close(fd)
    assert "waiting for another process" in capsys.readouterr().err  # no pid written


def test_a_file_system_without_flock_compiles_unlocked(cold, monkeypatch):
    def no_flock(fd, op):
        raise OSError(errno.ENOLCK, "no locks available")

    monkeypatch.setattr(fcntl, "flock", no_flock)
    _compile_lock.ensure_compiled(cold, 1)
    assert cold.compiled == [(numba.int64,)]


def test_an_entry_point_cached_nowhere_has_no_lock(tmp_path):
    assert _compile_lock.lock_path(_Cold()) is None
    nowhere = _Cold()
    _compile_lock.ensure_compiled(nowhere, 1.0)
    assert nowhere.compiled == [(numba.float64,)]
    assert _compile_lock.lock_path(_Cold(tmp_path)) == tmp_path / "_Cold.compile.lock"


def test_the_emulator_and_a_single_run_have_locks_of_their_own():
    kern = sealed_kernel()
    paths = {_compile_lock.lock_path(f) for f in (kern.run_chunk, kern.plant_setup)}
    assert len(paths) == 2 and None not in paths  # so they compile side by side
