"""The kernel cache's compile lock: a process's first compiled call waits while another
process holds it, then loads what that one stored; a compiled process takes no lock."""

from __future__ import annotations

import fcntl
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import numba
import pytest

import maglev_control as mc
from maglev_control.engine import _compile_lock
from maglev_control.engine._dispatch import sealed_kernel


class _Cold:
    """A stand-in entry point that was never compiled, cached in ``where``."""

    def __init__(self, where=None):
        self.signatures = []
        self.py_func = _Cold
        if where is not None:
            self._cache = type("Cache", (), {"_cache_path": str(where)})()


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


def test_a_fresh_process_waits_for_the_holder_then_loads_the_kernel():
    kern = sealed_kernel()
    path = _compile_lock.lock_path(kern.run_chunk)  # beside the kernel's cached code
    assert path is not None and path.parent == Path(kern.run_chunk._cache._cache_path)
    assert path.parent.is_relative_to(numba.config.CACHE_DIR)
    assert path.name == "run_chunk.compile.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = _hold(path)  # as a process compiling the kernels would
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, b"4242", 0)
        child = subprocess.Popen(
            [sys.executable, "-c", "import maglev_control as mc\n"
             "print(mc.simulate('pd', duration_s=1e-3).status)"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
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
        assert "waiting for process 4242, which is compiling the kernels" in seen, seen
        time.sleep(0.5)
        assert child.poll() is None  # still waiting: the lock is held
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
    out, _ = child.communicate(timeout=300)
    assert child.returncode == 0 and out.strip() == "completed"
    assert _free(path)  # and it let go of the lock when its first call returned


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


def test_the_holder_writes_its_pid_and_lets_go_even_when_its_call_raises(cold, own_cache_dir):
    with pytest.raises(ZeroDivisionError):
        with _compile_lock.first_call(cold, _Cold()):
            assert not _free(own_cache_dir)
            assert own_cache_dir.read_text() == str(os.getpid())
            raise ZeroDivisionError("the first call failed")
    assert _free(own_cache_dir)


def test_a_wait_past_the_limit_warns_and_goes_on_alone(cold, own_cache_dir, monkeypatch,
                                                       capsys):
    monkeypatch.setattr(_compile_lock, "WAIT_LIMIT_S", 0.3)
    monkeypatch.setattr(_compile_lock, "POLL_S", 0.02)
    fd = _hold(own_cache_dir)
    try:
        t0 = time.monotonic()
        ran = False
        with pytest.warns(RuntimeWarning, match="compiling here instead"):
            with _compile_lock.first_call(cold):
                ran = True
        assert ran and time.monotonic() - t0 >= 0.3
    finally:
        os.close(fd)
    assert "waiting for another process" in capsys.readouterr().err  # no pid written


def test_an_entry_point_cached_nowhere_has_no_lock(tmp_path):
    assert _compile_lock.lock_path(_Cold()) is None
    with _compile_lock.first_call(_Cold()):
        pass
    assert _compile_lock.lock_path(_Cold(tmp_path)) == tmp_path / "_Cold.compile.lock"


def test_the_emulator_and_a_single_run_have_locks_of_their_own():
    kern = sealed_kernel()
    paths = {_compile_lock.lock_path(f) for f in (kern.run_chunk, kern.plant_setup)}
    assert len(paths) == 2 and None not in paths  # so they compile side by side
