"""numba's inliner, one copy of a callee's variable table per call site instead of one per block.

numba inlines a function compiled with ``inline="always"`` into each of its callers by
copying the callee's IR (``InlineWorker.inline_ir``, twice per call site: the copy it
splices in and an untouched one it returns). It copies the IR block by block, each
with a :func:`copy.deepcopy` of its own, and every variable of a block points to the
function's variable table (``ir.Scope``), which holds every variable of the function:
so each block copy copies the whole table again, and one call site costs about
blocks x variables. A callee that inlines others is large in both, and the kernel's
tick loop inlines the plant hooks and controller laws of every registered plug. On this
2-core machine (numba 0.68.1) the first compile of one run (the ``case1`` scenario,
a cold cache, one core) took 549 s, 166 s of them in the tick loop's inlining pass
alone; a magnet batch step (``plants._magnet._lanes_current``) compiled in 10.6 s.

:func:`install` wraps ``inline_ir``: while it runs, a block being copied copies its
scope only the first time, and the other blocks of the same IR point to that one copy
(what a single deep copy of the whole IR would give). Everything else in a block is
copied by :func:`copy.deepcopy` as before, and the two copies of one call site are
still independent (the second copies the first, whose scope is a different object).
Only the copies made by ``copy_ir`` share (the caller's frame is checked): any other deep
copy of a block, also one made by a compile that an inline sets off, is numba's own;
should numba rename ``copy_ir``, nothing is shared and numba's speed returns, not its
behaviour changed. The compiled code is the same to the byte: ``tests/test_inline_copy.py``
compares the LLVM IR and the machine code, compiled with and without it, of a function
with nested inlined calls and of the magnet's batch step (the whole kernel is not
compared: the suite's results are its check). The kernels' cache is not affected. With
it (``benchmarks/bench_compile.py``, one core): the first compile of that run 549 ->
296 s, the tick loop's inlining pass 13 s, the magnet step 2.8 s.

Installed by ``engine/__init__`` before anything compiles. The environment variable
``MAGLEV_CONTROL_INLINE_COPY=numba`` leaves numba as it is (and any other value than
``numba`` or ``shared``, the default, is refused). Where numba's internals are not what
this expects (no ``InlineWorker.inline_ir``, or an ``ir.Block`` that copies itself), it
does nothing. numba compiles under a global lock, so one ``inline_ir`` runs at a time
(a nested one, which numba's typed inlining might set off, gets a session of its own).
"""

from __future__ import annotations

import copy
import os
import sys
from typing import Any

from ..errors import ConfigurationError

#: the environment variable that chooses the copy (``shared``: this module's, ``numba``)
ENV = "MAGLEV_CONTROL_INLINE_COPY"
CHOICES = ("shared", "numba")

_state: dict[str, Any] = {"original": None, "session": None, "inlines": 0, "shared": 0}


def _block_deepcopy(block: Any, memo: dict) -> Any:
    """``copy.deepcopy`` of an ``ir.Block``: inside ``inline_ir``'s ``copy_ir`` with its
    scope copied once per session, anywhere else as numba does (a default deep copy)."""
    cls = type(block)
    new = cls.__new__(cls)
    memo[id(block)] = new
    session = _state["session"]
    # only the copies ``copy_ir`` makes share a scope copy (frame 1 is copy.deepcopy):
    # a pass run by a compile that ``inline_ir`` set off keeps numba's own copies
    if session is not None and sys._getframe(2).f_code.co_name == "copy_ir":
        scope = block.scope
        key = id(scope)
        seen = session.get(key)
        if seen is None:  # the first block of this IR: its copy of the scope is the one
            session[key] = (scope, copy.deepcopy(scope, memo))  # (holding the original
        else:  # keeps its id its own while the session lasts)
            memo[key] = seen[1]
            _state["shared"] += 1
    new.__dict__.update(copy.deepcopy(block.__dict__, memo))
    return new


def _inline_ir(self: Any, *args: Any, **kwargs: Any) -> Any:
    from numba.core import ir

    _state["inlines"] += 1
    if _state["session"] is not None:  # a nested inline (not expected): its own session
        outer = _state["session"]
        _state["session"] = {}
        try:
            return _state["original"](self, *args, **kwargs)
        finally:
            _state["session"] = outer
    _state["session"] = {}
    ir.Block.__deepcopy__ = _block_deepcopy
    try:
        return _state["original"](self, *args, **kwargs)
    finally:
        if vars(ir.Block).get("__deepcopy__") is _block_deepcopy:
            del ir.Block.__deepcopy__
        _state["session"] = None


def choice() -> str:
    """The copy chosen by :data:`ENV` (``shared`` when unset).

    Raises
    ------
    ConfigurationError
        For a value other than those in :data:`CHOICES` (a ``ValueError``).
    """
    value = os.environ.get(ENV, "shared").strip().lower() or "shared"
    if value not in CHOICES:
        raise ConfigurationError(f"{ENV}={os.environ.get(ENV)!r}: expected one of "
                                 f"{', '.join(CHOICES)}")
    return value


def installed() -> bool:
    """Whether numba's ``inline_ir`` is wrapped now."""
    return _state["original"] is not None


def stats() -> dict[str, int]:
    """What the wrap did in this process: ``inlines``, the wrapped ``inline_ir`` calls
    (one per inlined call site), and ``shared``, the block copies that reused their
    IR's scope copy instead of copying it again."""
    return {"inlines": _state["inlines"], "shared": _state["shared"]}


def install() -> bool:
    """Wrap numba's ``InlineWorker.inline_ir`` (see the module docs), once.

    Returns
    -------
    bool
        Whether it is wrapped now: False where :data:`ENV` chose ``numba`` or numba's
        internals are not what this expects.
    """
    if installed():
        return True
    if choice() == "numba":
        return False
    try:
        from numba.core import inline_closurecall as icc
        from numba.core import ir
    except ImportError:  # pragma: no cover - numba without these modules
        return False
    worker = getattr(icc, "InlineWorker", None)
    if worker is None or not callable(getattr(worker, "inline_ir", None)) \
            or hasattr(ir.Block, "__deepcopy__"):
        return False
    _state["original"] = worker.inline_ir
    worker.inline_ir = _inline_ir
    return True


def uninstall() -> None:
    """Give numba back its own ``inline_ir`` (for the tests' comparison)."""
    if not installed():
        return
    from numba.core import inline_closurecall as icc

    icc.InlineWorker.inline_ir = _state["original"]
    _state["original"] = None
