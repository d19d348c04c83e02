"""numba's inliner, one copy of a callee's variable table per call site instead of one per block.

numba inlines a function compiled with ``inline="always"`` into each of its callers by
copying the callee's IR (``InlineWorker.inline_ir``, twice per call site: the copy it
splices in and an untouched one it returns). It copies the IR block by block, each
with a :func:`copy.deepcopy` of its own, and every variable of a block points to the
function's variable table (``ir.Scope``), which holds every variable of the function:
so each block copy copies the whole table again, and one call site costs about
blocks x variables. A callee that inlines others is large in both, and the kernel's
tick loop inlines the plant hooks and controller laws of every registered plug. On this
2-core machine (numba 0.68.1) the first compile of one batch run (the ``case1``
scenario, a cold cache, one core) took 555 s, 166 s of them in the tick loop's
inlining pass alone; a magnet batch step (``plants._magnet._lanes_current``) compiled
in 10.6 s.

:func:`install` wraps ``inline_ir``: while it runs, a block being copied copies its
scope only the first time, and the other blocks of the same IR point to that one copy
(what a single deep copy of the whole IR would give). Everything else in a block is
copied by :func:`copy.deepcopy` as before, and the two copies of one call site are
still independent (the second copies the first, whose scope is a different object).
The compiled code is the same to the byte (``tests/test_inline_copy.py`` compares the
LLVM IR and the machine code of a function compiled with and without it), so the
kernels' cache is not affected. With it: the first batch run's compile 291 s (the
tick loop's inlining pass 13 s), the magnet step 2.8 s.

Installed by ``engine/__init__`` before anything compiles. The environment variable
``MAGLEV_CONTROL_INLINE_COPY=numba`` leaves numba as it is (and any other value than
``numba`` or ``shared``, the default, is refused). Where numba's internals are not what
this expects (no ``InlineWorker.inline_ir``, or an ``ir.Block`` that copies itself), it
does nothing. numba compiles under a global lock, so one ``inline_ir`` runs at a time.
"""

from __future__ import annotations

import copy
import os
from typing import Any

from ..errors import ConfigurationError

#: the environment variable that chooses the copy (``shared``: this module's, ``numba``)
ENV = "MAGLEV_CONTROL_INLINE_COPY"
CHOICES = ("shared", "numba")

_state: dict[str, Any] = {"original": None, "session": None}


def _block_deepcopy(block: Any, memo: dict) -> Any:
    """``copy.deepcopy`` of an ``ir.Block`` whose scope is copied once per session."""
    session = _state["session"]
    scope = block.scope
    key = id(scope)
    if session is not None:
        seen = session.get(key)
        if seen is None:  # the first block of this IR: its copy of the scope is the one
            session[key] = (scope, copy.deepcopy(scope, memo))  # (holds the original:
        else:  # its id stays its own while the session lasts)
            memo[key] = seen[1]
    cls = type(block)
    new = cls.__new__(cls)
    memo[id(block)] = new
    new.__dict__.update(copy.deepcopy(block.__dict__, memo))
    return new


def _inline_ir(self: Any, *args: Any, **kwargs: Any) -> Any:
    from numba.core import ir

    if _state["session"] is not None:  # not expected (inline_ir does not nest): as numba
        return _state["original"](self, *args, **kwargs)
    _state["session"] = {}
    ir.Block.__deepcopy__ = _block_deepcopy
    try:
        return _state["original"](self, *args, **kwargs)
    finally:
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
            or "__deepcopy__" in vars(ir.Block):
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
