"""Controllers as one-file plugs: the registry, the generated dispatch, users' own laws.

The user's controller is the shipped example ``examples/user_pid.py`` (its own compiled
law). It is *not* registered when this file is imported (the suite's own process seals
its compiled engine with the built-in laws at its first compiled run), so the tests that
run it compiled do so in fresh processes, reaching it as ``user_pid:UserPID`` the way a
user would (and the example's own test then loads the same cached kernel).
"""

from __future__ import annotations

import importlib
import inspect
import json
import os
import pkgutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from numba import njit

import maglev_control as mc
from maglev_control import ConfigurationError, Controller, PDController, UnknownNameError
from maglev_control.controllers import registered_classes

TESTS = Path(__file__).resolve().parent
EXAMPLES = TESTS.parent / "examples"
sys.path.insert(0, str(EXAMPLES))  # the user's controller is the shipped example's

from user_pid import user_pid_law  # noqa: E402


@njit(cache=True, inline="always")
def late_law(p, s, sig, t, y, ref, cmd):
    for lane in range(cmd.shape[0]):
        cmd[lane] = 10.0


class LateController(Controller):
    name = "late"
    kernel = staticmethod(late_law)

    def _pack(self, plant, period_s):
        return np.zeros(1)


def _run(code: str, *extra_path: Path, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([*map(str, extra_path), str(TESTS), str(EXAMPLES),
                                         env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=600)


_USER_RUN = """
    import json
    import numpy as np
    import maglev_control as mc
    from maglev_control.engine import _kernel
    kw = dict(duration_s=0.3, delay=1.5e-3, start="skids", record_every=3)
    a = mc.simulate("user_pid:UserPID", **kw)
    b = mc.simulate("user_pid:UserPID", engine="python", **kw)
    rel = max(float(np.max(np.abs(getattr(a, k) - getattr(b, k))) / np.max(np.abs(getattr(b, k))))
              for k in ("gap", "velocity", "current", "command"))
    sig = float(np.max(np.abs(a.signals["force_cmd_N"] - b.signals["force_cmd_N"])))
    sts = [getattr(_kernel, name).stats for name in _kernel.SEALED]  # what Python calls
    print(json.dumps({"engine": [a.meta["engine"], b.meta["engine"]], "status": a.status,
                      "rel": rel, "sig": sig, "gap_end": float(a.gap[-1]),
                      "hits": sum(sum(st.cache_hits.values()) for st in sts),
                      "misses": sum(sum(st.cache_misses.values()) for st in sts),
                      "names": list(mc.controller_names())}))
"""


def test_a_users_compiled_law_runs_compiled_agrees_with_python_and_is_cached():
    first = _run(_USER_RUN)
    assert first.returncode == 0, first.stderr
    second = _run(_USER_RUN)  # a fresh process with the same laws: the cached kernel loads
    assert second.returncode == 0, second.stderr
    for out in (first, second):
        d = json.loads(out.stdout.strip().splitlines()[-1])
        assert d["engine"] == ["compiled", "python"]
        assert d["status"] == "completed" and abs(d["gap_end"] - 0.0085) < 1.5e-3  # it lifted
        assert d["rel"] <= 1e-12 and d["sig"] <= 1e-12 * 2e3, d
        assert "user-pid" in d["names"]
    d2 = json.loads(second.stdout.strip().splitlines()[-1])
    assert d2["hits"] >= 1 and d2["misses"] == 0, d2


def test_the_cli_runs_a_users_controller_compiled(tmp_path):
    out = tmp_path / "run"
    r = _run(f"""
        import sys
        from maglev_control.cli import main
        sys.exit(main(["simulate", "--controller", "user_pid:UserPID", "--param",
                       "kp_N_per_m=8e4", "--duration", "0.05", "--out", {str(out)!r}]))
    """)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["engine"] == "compiled"
    assert summary["settings"]["controller"]["controller"] == "user-pid"
    assert summary["settings"]["controller"]["params"]["kp_N_per_m"] == 8e4


def test_an_installed_entry_point_registers_a_controller(tmp_path):
    """A package that declares the entry point is listed and runs by its name."""
    (tmp_path / "ep_plugin.py").write_text(textwrap.dedent("""
        from user_pid import UserPID

        class EpPID(UserPID):
            name = "ep-pid"
    """))
    info = tmp_path / "ep_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ep-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        f"[{mc.controllers.ENTRY_POINT_GROUP}]\nep-pid = ep_plugin:EpPID\n")
    out = tmp_path / "run"
    r = _run(f"""
        import json, sys
        from maglev_control.cli import main
        main(["controllers"])
        rc = main(["simulate", "--controller", "ep-pid", "--duration", "0.05",
                   "--out", {str(out)!r}])
        sys.exit(rc)
    """, tmp_path)
    assert r.returncode == 0, r.stderr
    assert "ep-pid" in r.stdout
    assert json.loads((out / "summary.json").read_text())["settings"]["engine"] == "compiled"


def test_a_law_registered_after_the_kernel_is_sealed_is_refused():
    mc.simulate("pd", duration_s=0.001)  # the first compiled run of a process seals it
    with pytest.raises(ConfigurationError, match="sealed.*register the controller before"):
        mc.register_controller(LateController)
    with pytest.raises(ConfigurationError, match="start a new process"):
        mc.simulate(LateController, duration_s=0.001)
    assert "late" not in mc.controller_names()
    # a law the kernel already has may still come under a new class and name
    sub = type("PDAlias", (PDController,), {"name": "pd-alias-test"})
    assert mc.simulate(sub, duration_s=0.01).meta["engine"] == "compiled"


class OrphanPD(PDController):
    """PD whose kernel id has no branch in the dispatch (the registry never does this)."""

    name = "orphan-pd"

    @property
    def kernel_id(self) -> int:
        return 10_000


def test_a_missing_law_never_produces_a_trajectory():
    r = mc.simulate(OrphanPD(), duration_s=0.2, engine="compiled")
    assert r.status == "diverged" and r.t_end == 0.0
    assert "not a finite number" in r.message and "missing" in r.message
    assert r.time.size == 1  # the initial state only
    for arr in (r.gap, r.velocity, r.current, r.command, *r.signals.values()):
        assert np.all(np.isfinite(arr))


class NaNAfter(Controller):
    """Python-only: a constant current, then NaN (a law that divided by zero)."""

    name = "nan-after"
    params_spec = {"t_nan_s": 0.01}

    def _pack(self, plant, period_s):
        return np.array([self.params["t_nan_s"]])

    def _update_impl(self, p, s, t, y, ref, sig):
        return 5.0 if t < p[0] else float("nan")


def test_a_non_finite_command_ends_the_run_diverged_on_both_engines():
    r = mc.simulate(NaNAfter, duration_s=0.1)
    assert r.meta["engine"] == "python"
    assert r.status == "diverged" and r.t_end == pytest.approx(0.01)
    assert np.all(np.isfinite(r.command)) and "not a finite number" in r.message


def test_every_controller_module_registers_exactly_one_class():
    pkg = mc.controllers
    seen = []
    for info in pkgutil.iter_modules(pkg.__path__):
        mod = importlib.import_module(f"{pkg.__name__}.{info.name}")
        mine = [c for c in registered_classes() if c.__module__ == mod.__name__]
        if info.name.startswith("_"):
            assert mine == [], (info.name, mine)  # infrastructure
        else:
            assert len(mine) == 1, (info.name, mine)
            seen += mine
    builtins = [c for c in registered_classes() if c.__module__.startswith(pkg.__name__)]
    assert sorted(c.name for c in seen) == sorted(c.name for c in builtins)
    # no class writes a kernel id by hand; the registry hands them out, one per law
    for cls in builtins:
        assert "kernel_id" not in vars(cls) and cls.kernel is not None
    ids = {cls.kernel: cls().kernel_id for cls in builtins}
    assert sorted(ids.values()) == list(range(len(ids)))


def test_the_cli_and_the_registry_agree_on_the_controllers():
    from maglev_control.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices["simulate"]
    help_text = sub.format_help().replace("\n", " ")
    for name in mc.controller_names():
        assert name in help_text, name
    assert "package.module:Class" in help_text


def test_references_to_controllers_are_checked():
    with pytest.raises(UnknownNameError, match="cannot import module"):
        mc.get_controller("no_such_module_xyz:Thing")
    with pytest.raises(UnknownNameError, match="has no 'Nope'"):
        mc.get_controller("test_plugins:Nope")
    with pytest.raises(TypeError, match="Controller subclass"):
        mc.get_controller("test_plugins:TESTS")
    with pytest.raises(ConfigurationError, match="taken by"):
        mc.register_controller(type("PD2", (PDController,), {"name": "pd"}))
    # a reference reaches a class already here without a second registration
    assert type(mc.get_controller(f"{PDController.__module__}:PDController")) is PDController


def test_the_dispatch_is_generated_from_the_law_table():
    from maglev_control.engine._dispatch import dispatch_source, laws_key

    src = dispatch_source(3)
    assert src.count("elif cid ==") == 2 and "law_2(p, s, sig, t, y, ref, cmd)" in src
    assert "np.nan" in src
    laws = mc.controllers._registry.laws()
    assert laws_key(laws) != laws_key(laws + (user_pid_law,))
    assert inspect.getsourcefile(user_pid_law.py_func) == str(EXAMPLES / "user_pid.py")


def test_a_plant_kernels_steps_one_is_optional_and_checked():
    """``steps_one`` is the one optional hook: a kernel built without it has ``None`` (the
    engine then generates a loop of the plug's ``step_one``: the girder runs on it, see
    test_guideway_engine); one that is given must be compiled, and the registry says so
    before it registers anything."""
    from maglev_control.errors import ParameterError
    from maglev_control.plants import HOOKS, MAGNET_KERNEL, PlantKernel, plant_kernels
    from maglev_control.plants._registry import register_plant_kernel

    bare = PlantKernel("no-steps", 0, **{h: getattr(MAGNET_KERNEL, h) for h in HOOKS
                                         if h != "steps_one"})
    assert bare.steps_one is None
    before = plant_kernels()
    with pytest.raises(ParameterError, match="'steps_one' must be a numba njit function or None"):
        register_plant_kernel(bare._replace(steps_one=lambda *a: (0, 0)))
    with pytest.raises(ParameterError, match="'step_one' must be a numba njit function$"):
        register_plant_kernel(bare._replace(step_one=None))
    assert plant_kernels() == before
