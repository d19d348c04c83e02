"""Shared fixtures and helpers."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from maglev_control import PlantModel, SimulationResult


@pytest.fixture
def plant() -> PlantModel:
    return PlantModel()


#: the suite's processes that start by compiling the example user law's kernel (tests
#: of ``examples/user_pid.py`` run it in fresh processes): the second pytest-xdist worker
_USER_LAW_WARMER = "gw1"
_USER_LAW_RUN = "import maglev_control as mc; mc.simulate('user_pid:UserPID', duration_s=1e-3)"
#: how long that compile may take (under pytest-timeout's 1200 s, which covers the set-up)
_USER_LAW_WAIT_S = 900


@pytest.fixture(scope="session", autouse=True)
def _kernel_compiled_before_the_first_test():
    """Every test process (each pytest-xdist worker) compiles or loads the engine's kernel
    and the bench emulator's entry points before its first test: with a cold cache (a
    fresh clone) that takes minutes, and no test's own deadline (a child process given
    two minutes, a real-time node) may depend on which test happened to come first.

    On a cold cache the first worker to get to an entry point compiles it and the others
    wait for it (``engine/_compile_lock.py``), then load it; the second worker
    meanwhile compiles, in a child process, the kernel with the example's user law (a law
    table of its own, so a lock of its own), which the tests of ``user_pid.py`` would
    otherwise compile later, each worker its own copy at once (106 s each, measured)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    import maglev_control as mc
    from maglev_control.bench.emulator import PlantEmulator

    warm = None
    if os.environ.get("PYTEST_XDIST_WORKER") == _USER_LAW_WARMER:
        examples = Path(__file__).resolve().parent.parent / "examples"
        path = [str(examples), *filter(None, [os.environ.get("PYTHONPATH")])]
        warm = subprocess.Popen([sys.executable, "-c", _USER_LAW_RUN],
                                env=dict(os.environ, PYTHONPATH=os.pathsep.join(path)),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        mc.simulate("pd", duration_s=1e-3)
        mc.simulate_batch([mc.RunSpec(controller=mc.get_controller("pd"))] * 2,
                          mc.TimeGrid(duration_s=1e-3))
        PlantEmulator(PlantModel())
        if warm is not None:  # a failure or a hang here is the user-law tests' to report
            warm.wait(timeout=_USER_LAW_WAIT_S)
    except subprocess.TimeoutExpired:
        pass
    finally:
        if warm is not None and warm.poll() is None:
            warm.kill()
            warm.wait()


@pytest.fixture(autouse=True)
def _quiet_python_engine_warning():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="the plain-Python engine")
        yield


def make_result(time, gap, reference, current=None, status="completed") -> SimulationResult:
    """A SimulationResult built from given signals (for metric tests)."""
    time = np.asarray(time, float)
    gap = np.asarray(gap, float)
    cur = np.zeros_like(time) if current is None else np.asarray(current, float)
    z = np.zeros_like(time)
    return SimulationResult(time=time, gap=gap, velocity=np.gradient(gap, time), current=cur,
                            command=cur, measured={"gap": gap, "velocity": z, "current": cur},
                            delay=z, signals={}, status=status, t_end=float(time[-1]),
                            reference=float(reference), force_constant=7.118e-4)
