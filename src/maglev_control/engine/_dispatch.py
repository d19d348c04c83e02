"""The compiled dispatch, generated from the controller registry, and the sealed kernel.

The kernel (:mod:`._kernel`) calls ``controller_update(cid, ...)``: an ``if cid == k``
chain over every registered law, generated here from the registry's law table and
inlined into the kernel. A law is never passed to the kernel as a first-class
function (numba would then recompile the kernel in every process); the chain is a
plain global of the kernel module, set before its first compilation.

numba's on-disk cache keys the kernel on its own bytecode, not on the globals it
inlines, so the kernel is cached in a directory of its own whose name hashes the
law table: the package sources (already part of the cache directory's name, see
:mod:`._cache`), each law's module and qualified name, and the source files of every
law outside the package and of the compiled helpers it calls. A process with the
same laws loads the cached kernel; another set of laws compiles its own.

The first compiled run seals the table (:func:`sealed_kernel`); a later law is
refused by the registry with a message that names the fix. A ``cid`` with no law
(which the registry never hands out) writes NaN commands: the kernel then ends the
run ``diverged`` at its first tick, never a plausible trajectory.
"""

from __future__ import annotations

import hashlib
import inspect
import os
from pathlib import Path
from typing import Any

import numba
import numpy as np

from ..controllers import _registry

__all__ = ["sealed_kernel", "dispatch_source", "laws_key"]

_KERNEL: tuple[Any, Any] | None = None
_PACKAGE_ROOT = Path(__file__).resolve().parent.parent
_LAW_ARGS = "p, s, sig, t, y, ref, cmd"


def dispatch_source(n_laws: int) -> str:
    """Python source of the generated ``controller_update`` for laws ``law_0 ..``."""
    lines = [f"def controller_update(cid, {_LAW_ARGS}):",
             '    """Generated from the controller registry: law ``cid`` over every lane."""']
    for k in range(n_laws):
        lines.append(f"    {'if' if k == 0 else 'elif'} cid == {k}:")
        lines.append(f"        law_{k}({_LAW_ARGS})")
    body = "    else:\n" if n_laws else ""
    pad = "        " if n_laws else "    "
    lines.append(f"{body}{pad}for lane in range(cmd.shape[0]):  # no such law: never a trajectory")
    lines.append(f"{pad}    cmd[lane] = np.nan")
    return "\n".join(lines) + "\n"


def _source_files(fn: Any, seen: set[str]) -> None:
    """Source files of the compiled function ``fn`` and the compiled helpers it calls
    (through its module globals), outside the package."""
    py = getattr(fn, "py_func", None)
    if py is None:
        return
    try:
        path = str(Path(inspect.getsourcefile(py) or "").resolve())
    except TypeError:
        return
    if not path or path in seen:
        return
    seen.add(path)
    for name in py.__code__.co_names:
        g = py.__globals__.get(name)
        if g is not None and hasattr(g, "py_func"):
            _source_files(g, seen)


def laws_key(laws: tuple[Any, ...]) -> str:
    """Hash of the law table (see the module docs)."""
    h = hashlib.sha1()
    files: set[str] = set()
    for law in laws:
        h.update(f"{law.py_func.__module__}:{law.py_func.__qualname__};".encode())
        _source_files(law, files)
    for f in sorted(files):
        if Path(f).is_relative_to(_PACKAGE_ROOT):
            continue  # in the package hash of the cache directory already
        h.update(f.encode())
        try:
            h.update(Path(f).read_bytes())
        except OSError:
            h.update(b"unreadable")
    return h.hexdigest()[:16]


def sealed_kernel() -> tuple[Any, Any]:
    """``(run_chunk, run_parallel)`` with the dispatch of every registered law.

    Built once per process: seals the registry's law table, generates the dispatch,
    points the kernel's cache at the table's own directory."""
    global _KERNEL
    if _KERNEL is not None:
        return _KERNEL
    from . import _kernel

    laws = _registry.seal_laws()
    ns: dict[str, Any] = {"np": np}
    ns.update({f"law_{k}": law for k, law in enumerate(laws)})
    exec(compile(dispatch_source(len(laws)), "<maglev_control: generated dispatch>", "exec"),
         ns)
    _kernel.controller_update = numba.njit(inline="always")(ns["controller_update"])
    base = numba.config.CACHE_DIR
    entry = (_kernel.run_chunk, _kernel.run_parallel)
    if base:
        numba.config.CACHE_DIR = os.path.join(base, f"laws-{laws_key(laws)}")
        try:
            for fn in entry:
                fn.enable_caching()
        finally:
            numba.config.CACHE_DIR = base
    _KERNEL = entry
    return _KERNEL
