"""numba's inliner with one scope copy per call site (``engine/_inline_copy.py``).

The wrap must change how long a compile takes and nothing else: the compiled code is
compared byte for byte with numba's own (each compile in a fresh process, so that
numba's names, which count the functions compiled in a process, are the same), on a
small function with nested inlined calls and on the magnet's batch step, and the copies
it makes are checked against numba's copies and for independence.
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import textwrap

import pytest
from numba.core import ir
from numba.core.compiler import run_frontend

import maglev_control  # noqa: F401  (installs the wrap)
from maglev_control import ConfigurationError
from maglev_control.engine import _inline_copy as IC

# a callee with loops and branches that inlines another, inlined twice into its caller
_NESTED = """
import numpy as np
from numba import njit

@njit(inline="always", cache=False)
def inner(a, k):
    s = 0.0
    for i in range(a.shape[0]):
        if a[i] > k:
            s += a[i] * k
        elif a[i] < -k:
            s -= a[i]
        else:
            s += 1.0
    return s

@njit(inline="always", cache=False)
def middle(a, k):
    t = inner(a, k) + inner(a, 2.0 * k)
    while t > 10.0:
        t *= 0.5
    return t if k > 0.0 else -t

@njit(cache=False, error_model="numpy")
def outer(a, k):
    return middle(a, k) - middle(a, k + 1.0)
"""

_COMPILE = """
import hashlib, json, sys
import numba
import maglev_control  # the wrap, unless the environment says numba
from maglev_control.engine import _inline_copy
what = sys.argv[1]
if what == "nested":
    ns = {}
    exec(compile(open(sys.argv[2]).read(), "nested_inline", "exec"), ns)
    f, sig = ns["outer"], (numba.float64[::1], numba.float64)
else:
    from maglev_control.plants import _magnet
    f = numba.njit(error_model="numpy", nogil=True, _nrt=False)(_magnet._lanes_current.py_func)
    sig = (numba.float64, numba.float64[:, ::1], numba.float64[:, ::1], numba.int64)
f.compile(sig)
print(json.dumps({"wrapped": _inline_copy.installed(), **_inline_copy.stats(),
                  "llvm": hashlib.sha256(f.inspect_llvm(sig).encode()).hexdigest(),
                  "asm": hashlib.sha256(f.inspect_asm(sig).encode()).hexdigest()}))
"""


def _compiled(what: str, copy_mode: str, tmp_path) -> dict:
    src = tmp_path / "nested.py"
    src.write_text(_NESTED)
    env = dict(os.environ, **{IC.ENV: copy_mode})
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(_COMPILE), what, str(src)],
                         env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("what", ["nested", "magnet_step"])
def test_the_compiled_code_is_numbas_own_to_the_byte(what, tmp_path):
    theirs = _compiled(what, "numba", tmp_path)
    ours = _compiled(what, "shared", tmp_path)
    assert theirs["wrapped"] is False and ours["wrapped"] is True
    assert theirs["inlines"] == theirs["shared"] == 0
    assert ours["inlines"] >= 3 and ours["shared"] > ours["inlines"]  # it did share
    assert ours["llvm"] == theirs["llvm"]
    assert ours["asm"] == theirs["asm"]


def _ir_of_nested(tmp_path):
    ns: dict = {}
    src = tmp_path / "nested.py"
    src.write_text(_NESTED)
    exec(compile(src.read_text(), str(src), "exec"), ns)
    return run_frontend(ns["middle"].py_func)


def copy_ir(blocks):
    """Each block copied by a deepcopy of its own, as numba's inliner does (and by that
    name: only ``copy_ir``'s copies share their scope copy)."""
    out = {}
    for label, block in blocks.items():
        out[label] = copy.deepcopy(block)
    return out


def _other_copy(blocks):
    """:func:`copy_ir` under another name (the wrap tells its copies by the name)."""
    out = {}
    for label, block in blocks.items():
        out[label] = copy.deepcopy(block)
    return out


def test_a_copy_shares_one_scope_copy_is_equal_to_numbas_and_independent(tmp_path):
    func_ir = _ir_of_nested(tmp_path)
    assert len(func_ir.blocks) > 5  # enough blocks for the sharing to show
    scope = next(iter(func_ir.blocks.values())).scope
    theirs = copy_ir(func_ir.blocks)  # outside a session: numba's copies
    assert len({id(b.scope) for b in theirs.values()}) == len(theirs)  # a scope per block

    IC._state["session"] = {}
    ir.Block.__deepcopy__ = IC._block_deepcopy
    try:
        first = copy_ir(func_ir.blocks)
        second = copy_ir(first)
        elsewhere = _other_copy(func_ir.blocks)  # not copy_ir: numba's copies, also in a session
    finally:
        del ir.Block.__deepcopy__
        IC._state["session"] = None

    scopes = {id(b.scope) for b in first.values()}
    assert len(scopes) == 1 and id(scope) not in scopes  # one copy, not the original
    assert len({id(b.scope) for b in second.values()}) == 1
    assert next(iter(second.values())).scope is not next(iter(first.values())).scope
    assert len({id(b.scope) for b in elsewhere.values()}) == len(elsewhere)
    one = next(iter(first.values())).scope
    assert one == scope and sorted(one.localvars._con) == sorted(scope.localvars._con)
    for label, block in func_ir.blocks.items():  # the same contents as numba's copy
        assert first[label] == theirs[label] == block
        assert second[label] == block
        assert first[label] is not block and first[label].body[0] is not block.body[0]
        for stmt in first[label].body:  # every variable points to the one copy
            for v in stmt.list_vars():
                assert v.scope is one
    # independent: renaming in one copy's scope leaves the original and the other alone
    n_vars = len(scope.localvars._con)
    one.redefine("renamed_by_the_test", loc=ir.Loc("test", 0))
    assert len(scope.localvars._con) == n_vars
    assert "renamed_by_the_test" not in next(iter(second.values())).scope.localvars._con


@pytest.fixture
def wrapped(monkeypatch):
    """The wrap installed for the test (also where the suite runs with
    ``MAGLEV_CONTROL_INLINE_COPY=numba``), and left as it was found."""
    was = IC.installed()
    if not was:
        monkeypatch.delenv(IC.ENV, raising=False)
        assert IC.install() is True
    yield
    if not was:
        IC.uninstall()


def test_a_compile_under_the_wrap_leaves_numbas_block_as_it_was(wrapped, tmp_path):
    before = IC.stats()
    ns: dict = {}
    exec(compile(_NESTED, "nested_inline_here", "exec"), ns)
    ns["outer"].compile("float64(float64[::1], float64)")
    after = IC.stats()
    assert after["inlines"] > before["inlines"] and after["shared"] > before["shared"]
    assert "__deepcopy__" not in vars(ir.Block)  # only while an inline_ir runs
    assert IC._state["session"] is None


def test_the_environment_chooses_the_copy_and_a_bad_value_is_named(monkeypatch):
    monkeypatch.setenv(IC.ENV, "numba")
    assert IC.choice() == "numba"
    monkeypatch.setenv(IC.ENV, " Shared ")
    assert IC.choice() == "shared"
    monkeypatch.setenv(IC.ENV, "fast")
    with pytest.raises(ConfigurationError, match="MAGLEV_CONTROL_INLINE_COPY='fast'.*"
                                                 "shared, numba"):
        IC.choice()


def test_uninstall_and_install_again(wrapped, monkeypatch):
    from numba.core import inline_closurecall as icc

    assert icc.InlineWorker.inline_ir is IC._inline_ir
    IC.uninstall()
    try:
        assert not IC.installed() and icc.InlineWorker.inline_ir is not IC._inline_ir
        monkeypatch.setenv(IC.ENV, "numba")
        assert IC.install() is False and not IC.installed()
        monkeypatch.delenv(IC.ENV)
    finally:
        assert IC.install() is True
    assert icc.InlineWorker.inline_ir is IC._inline_ir


def test_the_inlined_result_is_the_same_in_this_process():
    """A compile in this process, with the wrap, gives numba's numbers (a smoke test of
    the wrap inside a running suite; the byte comparison is the test above)."""
    import numpy as np

    ns: dict = {}
    exec(compile(_NESTED, "nested_inline", "exec"), ns)
    a = np.linspace(-3.0, 3.0, 41)
    for k in (0.5, 1.5, -0.7):
        assert ns["outer"](a, k) == ns["outer"].py_func(a, k)
