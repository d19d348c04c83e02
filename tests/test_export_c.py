"""C99 export of the compiled laws: the translation, the bit-for-bit harness, the C
controller in closed loop (engine and bench), float32, and bad input.

The reference for every comparison is the numba law the simulations run. The C is
compiled by the system compiler with the harness flags (``-O2 -ffp-contract=off``,
no fast-math) and called through cffi. Equality is asserted on the bits
(``array_equal`` of float64: no tolerance) wherever the law needs no libm function;
for the laws whose translation calls libm (``tanh``), the difference per tick is
bounded in ULPs, from the same state.
"""

from __future__ import annotations

import math
import subprocess
import warnings

import numpy as np
import pytest
from numba import njit

from _export_helpers import useb
from maglev_control import ConfigurationError, Controller, ParameterError, UnknownNameError
from maglev_control.controllers import LawRunner, force_to_current, get_controller
from maglev_control.controllers._registry import registered_classes
from maglev_control.engine import simulate
from maglev_control.export import (
    CFLAGS,
    CLawRunner,
    ExportError,
    build,
    c_sources,
    compiler,
    export_c,
)

N_RANDOM = 100_000

# every built-in law, and each of its branches that a parameter selects
CASES = [
    ("constant", {"current_A": 7.5}),
    ("pd", {}),
    ("pd", {"feedforward": False}),
    ("pid", {}),
    ("pid", {"structure": "current-mm", "derivative": "velocity", "anti_windup": False}),
    ("pid", {"structure": "force-mm"}),
    ("smc", {}),
    ("smc", {"switching": "sat", "surface": "pid", "units": "mm"}),
    ("smc", {"switching": "tanh", "boundary_layer": 0.5, "units": "mm"}),
    ("lqr", {"q_int_per_m2_s2": 1e4}),
    ("arc", {}),
    ("arc", {"switching": "tanh"}),
    ("arc-paper", {}),
    ("arc-yt", {}),
    ("arc-yt", {"gamma_d": 50.0, "d_max_N": 40.0, "lift_time_s": 0.3}),
    ("current-pd", {}),
    ("current-observer", {"gain_changes": [(2.0, 4000.0, 40.0, 0.01), (6.0, 6000.0, 60.0, 0.0)]}),
    ("current-observer", {"velocity_source": "acceleration", "k_a_A_s2_per_m": 0.05}),
]


def _ids(case):
    name, prm = case
    return name + ("" if not prm else "-" + "-".join(f"{k}" for k in prm))


def _inputs(seed: int, n: int) -> tuple[np.ndarray, ...]:
    """Measurements across the operating range and beyond it: gaps from below zero
    (Eq. 12's clamp) to the skids, velocities of +-1 m/s, currents to 35 A, targets
    6..12 mm; tick times of a 10 kHz controller."""
    rng = np.random.default_rng(seed)
    g = rng.uniform(-1e-3, 0.02, n)
    g[::997] = 0.0
    v = rng.uniform(-1.0, 1.0, n)
    c = rng.uniform(0.0, 35.0, n)
    ref = rng.uniform(0.006, 0.012, n)
    t = np.arange(n) * 1e-4
    return t, g, v, c, ref


def _drive(runner, inputs, resync=None):
    t, g, v, c, ref = inputs
    n = t.size
    nsig = len(runner.controller.signal_names)
    cmd = np.empty(n)
    st = np.empty((n, runner.controller.n_state))
    sig = np.empty((n, nsig))
    for k in range(n):
        if resync is not None:
            resync(runner, k)
        cmd[k] = runner.step(float(t[k]), float(g[k]), float(v[k]), float(c[k]), float(ref[k]))
        st[k] = runner.values
        sig[k] = runner.signal_values
    return cmd, st, sig


def _ulps(a: np.ndarray, b: np.ndarray) -> int:
    ia, ib = a.view(np.int64), b.view(np.int64)
    ia = np.where(ia < 0, np.int64(-2**63) - ia, ia)  # monotone in the value
    ib = np.where(ib < 0, np.int64(-2**63) - ib, ib)
    return int(np.max(np.abs(ia - ib))) if a.size else 0


# ---- translation -------------------------------------------------------------------


def test_every_compiled_controller_exports_and_compiles_cleanly():
    """All registered controllers with a compiled law translate, and the C compiles
    with -Wall -Wextra -pedantic without a single warning."""
    names = sorted(c.name for c in registered_classes() if c.kernel is not None)
    assert {"constant", "pd", "pid", "smc", "lqr", "arc", "arc-paper", "arc-yt", "current-pd",
            "current-observer"} <= set(names)
    for name in names:
        src = c_sources(name)
        warns: list[str] = []
        build(src, keep_warnings=warns)
        assert warns == [], (name, warns)
        # no dynamic memory, no globals beyond constants, no I/O
        for bad in ("malloc", "free(", "printf", "static double s_", "\nstatic int "):
            assert bad not in src.source, (name, bad)
        assert "maglev-control" in src.header and "Controller parameters:" in src.header
        assert f"{src.name}_step(" in src.header and f"{src.name}_init(" in src.header


def test_parameter_struct_names_units_and_designed_values():
    src = c_sources("arc")
    assert "double pb0;  /* 1: [1/unit] (B^T P)_1" in src.header
    assert "double eta_hat_N;  /* 0: [N] the adaptive gain */" in src.header
    st = get_controller("arc").init()
    # the designed values, written exactly (hexadecimal literals)
    for row, v in zip(src.param_rows, st.params, strict=True):
        assert f"prm->{row.name} = {float(v).hex()}" in src.source
    ffi, lib = build(src)
    prm = ffi.new("arc_params_t *")
    lib.arc_default_params(prm)
    got = np.frombuffer(ffi.buffer(prm), dtype=np.float64)
    np.testing.assert_array_equal(got[:st.params.size], st.params)


# ---- bit for bit -------------------------------------------------------------------


@pytest.mark.parametrize("case", CASES, ids=_ids)
def test_c_law_is_bit_for_bit_the_compiled_law_on_random_measurements(case):
    """100 000 ticks of random measurements through the numba law and the C law from
    the same initial state: commands, states and signals equal bit for bit (the states
    carry over from tick to tick, so every tick also tests the state update); a law
    whose C calls libm is bounded in ULPs per tick instead."""
    name, prm = case
    ctrl = get_controller(name, **prm)
    st = ctrl.init()
    inputs = _inputs(hash(_ids(case)) % 2**31, N_RANDOM)
    ref_cmd, ref_st, ref_sig = _drive(LawRunner(ctrl, st), inputs)
    c_run = CLawRunner(ctrl, st)
    uses_libm = bool(c_run.sources.law.libm)
    libm_used_here = uses_libm and ctrl.params.get("switching") == "tanh"
    if not libm_used_here:
        cmd, s, sig = _drive(c_run, inputs)
        np.testing.assert_array_equal(cmd, ref_cmd)
        np.testing.assert_array_equal(s, ref_st)
        np.testing.assert_array_equal(sig, ref_sig)
    else:
        # from the numba law's state at every tick: the difference is one tick's libm
        def resync(run, k):
            run._state_view[:ctrl.n_state] = st.values if k == 0 else ref_st[k - 1]

        cmd, s, sig = _drive(c_run, inputs, resync)
        assert _ulps(cmd, ref_cmd) <= 2
        assert _ulps(s.ravel(), ref_st.ravel()) <= 2
    assert np.all(np.isfinite(ref_cmd))


def test_numba_law_has_no_fused_multiply_add():
    """The bit-for-bit claim needs the numba side uncontracted as well: the machine
    code of the compiled laws holds no FMA instruction (numba's default, no fastmath)."""
    for name, prm in CASES:
        ctrl = get_controller(name, **prm)
        run = LawRunner(ctrl, ctrl.init())
        run.step(0.0, 0.0085, 0.0, 10.0, 0.0085)
        law = type(ctrl).kernel
        # the same source with the same options, uncached (numba cannot inspect cached
        # machine code), on the argument types the runner used
        opts = {k: v for k, v in law.targetoptions.items() if k not in ("cache", "nopython")}
        assert not opts.get("fastmath"), name
        fresh = njit(**opts)(law.py_func)
        for sig in law.signatures:
            fresh.compile(sig)
        asm = "\n".join(fresh.inspect_asm().values()).lower()
        assert "mulsd" in asm or "mulpd" in asm or name == "constant", name
        assert "vfmadd" not in asm and "vfmsub" not in asm and "vfnmadd" not in asm, name
    # the check can see a contraction: the same law with fastmath on this CPU
    import re

    with open("/proc/cpuinfo") as f:
        has_fma = re.search(r"\bfma\b", f.read()) is not None
    if has_fma:
        law = get_controller("pd").kernel
        fast = njit(fastmath=True, error_model="numpy")(law.py_func)
        for sig in law.signatures:
            fast.compile(sig)
        assert "vfmadd" in "\n".join(fast.inspect_asm().values()).lower()


def test_recorded_closed_loop_with_can_bus_ages_replays_bit_for_bit():
    """The compiled engine's own record of a closed-loop run (ARC, the CAN bus at 60 %
    load with its random ages, the paper's case 1 scenario with the A2 term): the
    measurements the law received, tick by tick, through the C law give the recorded
    commands and signals bit for bit."""
    from maglev_control.scenario import load_scenario

    sc = load_scenario("case1")
    from maglev_control.engine import simulate_batch

    for ctrl in (sc.controller(), get_controller("pid"),
                 get_controller("current-observer",
                                gain_changes=[(0.2, 6000.0, 60.0, 0.0)])):
        grid = sc.grid(duration_s=0.6, record_every=1)
        res = simulate_batch([sc.run_spec(ctrl)], grid)[0]
        assert res.meta["engine"] == "compiled"
        ages = res.delay[:-1]
        assert np.ptp(ages) > 1e-5  # the CAN ages vary
        run = CLawRunner(ctrl, ctrl.init(sc.plant, grid.period_s))
        n = res.time.size - 1
        m = res.measured
        cmd = np.empty(n)
        sig = np.empty((n, len(ctrl.signal_names)))
        for k in range(n):
            cmd[k] = run.step(float(res.time[k]), float(m["gap"][k]), float(m["velocity"][k]),
                              float(m["current"][k]), float(res.reference))
            sig[k] = run.signal_values
        np.testing.assert_array_equal(cmd, res.command[:n])
        for j, s_name in enumerate(ctrl.signal_names):
            np.testing.assert_array_equal(sig[:, j], res.signals[s_name][:n])


def test_simulate_with_the_c_controller_gives_the_numba_law_trajectory():
    """controller_impl='c' runs the exported C in the engine's loop: the trajectory is
    bit for bit the one the numba law gives in the same loop, and matches the compiled
    engine to its stated 2e-14-level agreement."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in ("arc", "pid"):
            a = simulate(name, duration_s=0.25, delay=1e-3, engine="python",
                         controller_impl="numba")
            b = simulate(name, duration_s=0.25, delay=1e-3, controller_impl="c")
            assert b.meta["controller_impl"] == "c" and b.meta["engine"] == "python"
            np.testing.assert_array_equal(a.gap, b.gap)
            np.testing.assert_array_equal(a.command, b.command)
            comp = simulate(name, duration_s=0.25, delay=1e-3)
            assert np.max(np.abs(comp.gap - b.gap)) < 1e-12


def test_controller_impl_is_validated():
    with pytest.raises(ParameterError, match="controller_impl must be one of"):
        simulate("pd", duration_s=0.01, controller_impl="fortran")
    with pytest.raises(ConfigurationError, match="plain-Python engine"):
        simulate("pd", duration_s=0.01, engine="compiled", controller_impl="c")


# ---- float32 -----------------------------------------------------------------------


def test_float32_export_against_a_float32_run_of_the_law_and_in_closed_loop():
    """float32 C against the numba law run on float32 arrays (numba keeps float64
    literals, so the two round differently): per tick within 1e-3 of max(|command|,
    1 A) over 20 000 ticks in the operating range (measured: 1.4e-7 (pd) to 2.5e-4
    (current-observer, whose observer matrix rows are close to 1)); and the effect in
    closed loop: the gap of a 0.3 s lift differs from float64 by under 10 nm
    (measured 1.4e-10 .. 7.3e-10 m)."""
    f32 = np.float32
    rng = np.random.default_rng(5)
    n = 20_000
    g = rng.uniform(0.004, 0.016, n)
    v = rng.uniform(-0.3, 0.3, n)
    c = rng.uniform(0.0, 30.0, n)
    for name, prm in CASES:
        ctrl = get_controller(name, **prm)
        st = ctrl.init()
        law = type(ctrl).kernel
        p = np.clip(st.params, -3.4e38, 3.4e38).astype(f32).reshape(-1, 1)
        s = (st.values if ctrl.n_state else np.zeros(1)).astype(f32).reshape(-1, 1)
        sig = np.zeros((max(1, len(ctrl.signal_names)), 1), f32)
        y, ref, cmd = np.zeros((3, 1), f32), np.full(1, 0.0085, f32), np.zeros(1, f32)
        c32 = CLawRunner(ctrl, st, float_type="float32")
        assert c32.sources.ctype == "float"
        worst = 0.0
        for k in range(n):
            y[:, 0] = (g[k], v[k], c[k])
            law(p, s, sig, f32(k * 1e-4), y, ref, cmd)
            got = c32.step(k * 1e-4, g[k], v[k], c[k], 0.0085)
            worst = max(worst, abs(float(cmd[0]) - got) / max(abs(float(cmd[0])), 1.0))
        assert worst < 1e-3, (name, worst)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in ("pd", "arc"):
            a = simulate(name, duration_s=0.3, delay=1e-3, controller_impl="c")
            b = simulate(name, duration_s=0.3, delay=1e-3, controller_impl="c-float32")
            assert b.status == "completed"
            assert 0.0 < np.max(np.abs(a.gap - b.gap)) < 1e-8


# ---- the files, as a firmware engineer uses them --------------------------------------


def test_exported_files_build_into_a_program_that_computes_the_law(tmp_path):
    """maglev export-c's files, compiled with a main() of our own into an executable
    (no Python involved): its commands print (as exact hex) equal to the numba law's."""
    from maglev_control.cli import main

    assert main(["export-c", "--controller", "smc", "--param", "switching=sat",
                 "--param", "units=mm", "--out", str(tmp_path / "fw")]) == 0
    prog = tmp_path / "fw" / "main.c"
    prog.write_text("""
#include <stdio.h>
#include "smc.h"
int main(void) {
    smc_params_t prm; smc_state_t st; smc_signals_t sig; int k;
    smc_default_params(&prm);
    smc_init(&st, &prm);
    for (k = 0; k < 2000; ++k) {
        double g = 0.016 - 7.5e-3 * (1.0 - 1.0 / (1.0 + 0.002 * k));
        double v = -3.0e-3 / (1.0 + 0.01 * k);
        double u = smc_step(&st, &prm, k * 1e-4, g, v, 9.0, 0.0085, &sig);
        printf("%a %a\\n", u, sig.sliding_variable);
    }
    return 0;
}
""")
    exe = tmp_path / "fw" / "prog"
    subprocess.run([compiler(), *CFLAGS, "-o", str(exe), str(prog),
                    str(tmp_path / "fw" / "smc.c"), "-lm"], check=True, capture_output=True)
    lines = subprocess.run([str(exe)], check=True, capture_output=True,
                           text=True).stdout.split("\n")
    ctrl = get_controller("smc", switching="sat", units="mm")
    run = LawRunner(ctrl, ctrl.init())
    for k in range(2000):
        g = 0.016 - 7.5e-3 * (1.0 - 1.0 / (1.0 + 0.002 * k))
        v = -3.0e-3 / (1.0 + 0.01 * k)
        u = run.step(k * 1e-4, g, v, 9.0, 0.0085)
        cu, cs = (float.fromhex(x) for x in lines[k].split())
        assert (cu, cs) == (u, run.signals()["sliding_variable"]), k


def test_export_c_writes_both_files_from_a_scenario(tmp_path):
    import maglev_control as mc

    assert mc.export_c is export_c  # the package's own entry point
    res = mc.export_c(None, scenario="case1", out=tmp_path / "x", float_type="float32")
    assert res.header.name == "arc.h" and res.source.exists()
    text = res.header.read_text()
    assert "Arithmetic: float (IEEE 754 binary32)" in text
    assert "float arc_step(arc_state_t *st" in text


# ---- a user's own law and bad input -------------------------------------------------


@njit(cache=True, inline="always", error_model="numpy")
def _user_law(p, s, sig, t, y, ref, cmd):
    for lane in range(cmd.shape[0]):
        e = y[0, lane] - ref[lane]
        k = 0
        acc = 0.0
        while k < 3:
            acc += p[k, lane] * (e if k == 0 else (y[1, lane] if k == 1 else s[0, lane]))
            k += 1
        s[0, lane] = s[0, lane] + p[4, lane] * e
        sig[0, lane] = acc
        cmd[lane] = force_to_current(p[3, lane] + acc, y[0, lane], p[5, lane]) \
            if not (e > 0.01 or e < -0.01) else 0.0


class _UserLaw(Controller):
    name = "user-law-export"
    signal_names = ("force_N",)
    n_state = 1
    params_spec = {"kp": 9.0e4}
    kernel = staticmethod(_user_law)

    def _pack(self, plant, period_s):
        ep = plant.params
        return np.array([self.params["kp"], 5.4e3, 2.0e5, ep.weight_N, period_s,
                         ep.force_constant])


@njit(cache=True)
def _power_law(p, s, sig, t, y, ref, cmd):
    for lane in range(cmd.shape[0]):
        cmd[lane] = (y[0, lane] - ref[lane]) ** 2


class _PowerLaw(_UserLaw):
    name = "user-power"
    kernel = staticmethod(_power_law)


class _PythonOnly(Controller):
    name = "python-only"

    def _pack(self, plant, period_s):
        return np.zeros(1)

    def _update_impl(self, p, s, t, y, reference, sig):
        return 1.0


def test_a_users_own_law_exports_bit_for_bit():
    ctrl = _UserLaw()
    st = ctrl.init()
    inputs = _inputs(11, 20_000)
    a = _drive(LawRunner(ctrl, st), inputs)
    b = _drive(CLawRunner(ctrl, st), inputs)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert "p0" in c_sources(ctrl).header  # unnamed rows get row names


def test_bad_input_is_refused_and_nothing_is_written(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(UnknownNameError, match="unknown controller 'nope'"):
        export_c("nope", out=out)
    with pytest.raises(ParameterError, match="unknown parameter"):
        export_c("pd", params={"gain": 1.0}, out=out)
    with pytest.raises(ParameterError, match="finite"):
        export_c("pd", params={"kp_N_per_m": math.inf}, out=out)
    with pytest.raises(ExportError, match="written only in Python"):
        export_c(_PythonOnly(), out=out)
    with pytest.raises(ExportError, match=r"test_export_c.py:\d+: .*'\(y\[0, lane\] - "
                                          r"ref\[lane\]\) \*\* 2'"):
        export_c(_PowerLaw(), out=out)
    with pytest.raises(ParameterError, match="float_type"):
        export_c("pd", out=out, float_type="float16")
    assert not out.exists()
    blocker = tmp_path / "file"
    blocker.write_text("in the way")
    with pytest.raises(ExportError, match="cannot create the output directory"):
        export_c("pd", out=blocker / "sub")
    # a directory where the source file should go: the header written first is taken
    # back, no temporary file is left
    taken = tmp_path / "taken"
    (taken / "pd.c").mkdir(parents=True)
    with pytest.raises(ExportError, match="cannot write the exported files"):
        export_c("pd", out=taken)
    assert [p.name for p in taken.iterdir()] == ["pd.c"]


def test_cli_export_c_prints_what_it_wrote(tmp_path, capsys):
    from maglev_control.cli import main

    assert main(["export-c", "--controller", "current-observer", "--param",
                 "velocity_source=acceleration", "--rate", "5kHz",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "acceleration_m_s2" in out and "current_observer.h" in out
    text = (tmp_path / "current_observer.c").read_text()
    assert "controller period 0.0002 s" in text


@pytest.mark.realtime  # real-time nodes: run after the rest, alone (see test_bench.py)
def test_bench_runs_the_c_controller_and_its_commands_are_the_numba_laws(tmp_path):
    """The bench's controller node runs the exported C in real time. What its own log
    proves, whatever the machine's load did to the timing: every command it sent is,
    bit for bit, what the numba law computes on the measurement and tick time the node
    logged, replayed in order from the same initial state."""
    from maglev_control.bench import BenchConfig, run_bench

    cfg = BenchConfig(controller="arc", duration_s=1.5, controller_impl="c")
    res = run_bench(cfg, tmp_path / "run")
    tk = res.ticks
    n = tk["tick"].size
    assert n > 100, res.run.message
    ctrl = get_controller("arc")
    plant = cfg.plant_model()
    law = LawRunner(ctrl, ctrl.init(plant, cfg.period_s))
    ref = plant.params.target_gap_m
    want = np.array([law.step(float(tk["t_sched"][k]), float(tk["meas_gap"][k]),
                              float(tk["meas_velocity"][k]), float(tk["meas_current"][k]), ref)
                     for k in range(n)])
    np.testing.assert_array_equal(tk["command"], want)
    assert res.config.controller_impl == "c"


# ---- the translation keeps Python's semantics (found by review: each was wrong once) --


@njit(inline="always")
def sat(x):
    """Not _export_helpers.sat: same name, another function."""
    return x * x if x > 0.0 else -x


@njit(inline="always")
def _leaf(x):
    return x * 0.5 + 1.0


@njit(inline="always")
def _via_a(x):
    return _leaf(x) - 2.0


@njit(inline="always")
def _via_c(x):
    return _leaf(x) * 3.0


@njit(cache=True, inline="always", error_model="numpy")
def _semantics_law(p, s, sig, t, y, ref, cmd):
    for lane in range(cmd.shape[0]):
        n = 3
        acc = 0.0
        for k in range(n):  # the bound is read once, however n changes
            if n < 10:
                n += 1
            acc += k
            k = 100  # rebinding the loop name lasts until the next pass binds it again
        after = k  # 100: the last pass's rebinding
        w = math.ceil(y[1, lane] * 0.3)  # an int: ceil(-0.3) is 0, not -0.0
        f = math.floor(y[0, lane] * 1e3)
        ia = abs(f - 7)
        sig[0, lane] = acc + after + n
        sig[1, lane] = w * 1.0
        cmd[lane] = _via_c(y[0, lane]) + _via_a(ia * 1.0) + sat(y[1, lane]) \
            + useb(y[1, lane]) + p[0, lane] * s[0, lane]
        s[0, lane] = s[0, lane] + 1e-3 * (f * 1.0)


class _SemanticsLaw(Controller):
    name = "semantics-export"
    signal_names = ("loops", "ceil")
    n_state = 1
    kernel = staticmethod(_semantics_law)

    def _pack(self, plant, period_s):
        return np.array([0.5])


@njit(cache=True)
def _assigns_time(p, s, sig, t, y, ref, cmd):
    for lane in range(cmd.shape[0]):
        t = t - 1.0
        cmd[lane] = t


@njit(inline="always")
def _with_default(x, k=2.0):
    return k * x


@njit(cache=True)
def _calls_default(p, s, sig, t, y, ref, cmd):
    for lane in range(cmd.shape[0]):
        cmd[lane] = _with_default(y[0, lane])


def test_translation_keeps_pythons_semantics():
    """range() bounds read once, rebinding the loop name in the body, the name after it,
    math.floor/ceil as integers (ceil(-0.3) is +0), abs of an integer, two different
    helpers of the same Python name (``sat`` here and in _export_helpers), helpers that
    share a helper (prototypes first):
    the C agrees with the numba law bit for bit."""
    ctrl = _SemanticsLaw()
    st = ctrl.init()
    inputs = _inputs(3, 5000)
    a = _drive(LawRunner(ctrl, st), inputs)
    run = CLawRunner(ctrl, st)
    b = _drive(run, inputs)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert np.all(a[2][:, 0] == (0 + 1 + 2) + 100 + 6)
    assert np.signbit(a[2][:, 1]).sum() == np.signbit(b[2][:, 1]).sum() == 0
    src = run.sources.source
    assert "mcf_sat(" in src and "mcf_sat_2(" in src
    # mcf__via_c is defined before the helper it calls: the prototypes come first
    assert src.index("static double mcf__leaf(double x);") < src.index("mcf__via_c(double x)\n{")


def test_constructs_outside_the_subset_are_refused_with_their_line():
    class _T(_UserLaw):
        name = "assigns-time"
        kernel = staticmethod(_assigns_time)

    class _D(_UserLaw):
        name = "calls-default"
        kernel = staticmethod(_calls_default)

    with pytest.raises(ExportError, match=r"test_export_c.py:\d+: .*assigning to the argument 't'"):
        c_sources(_T())
    with pytest.raises(ExportError, match="default, keyword-only or variable arguments"):
        c_sources(_D())
