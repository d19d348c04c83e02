"""The compiled dispatch, generated from the registries, and the sealed kernel.

The kernel (:mod:`._kernel`) calls ``controller_update(cid, ...)``: an ``if cid == k``
chain over every registered law, and ``plant_<hook>(mid, ...)``: one chain per hook
of the plant-plug contract (:mod:`maglev_control.plants._base`) over every registered
plant kernel, each branch passing that plug's ``variant`` constant. Both are generated
here from the registries' tables and inlined into the kernel. A law or a plant is
never passed to the kernel as a first-class function (numba would then recompile the
kernel in every process); the chains are plain globals of the kernel module, set
before its first compilation.

numba's on-disk cache keys the kernel on its own bytecode, not on the globals it
inlines, so the kernel is cached in a directory of its own whose name hashes the
tables: the package sources (already part of the cache directory's name, see
:mod:`._cache`), each law's and hook's module and qualified name, and the source files
of every law and hook outside the package and of the compiled helpers they call. A
process with the same tables loads the cached kernel; other tables compile their own.

The first compiled run seals the tables (:func:`sealed_kernel`); a later law or plant
is refused by its registry with a message that names the fix. A ``cid`` with no law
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
from ..plants import _registry as _plant_registry
from ..plants._base import HOOKS

__all__ = ["sealed_kernel", "dispatch_source", "plant_dispatch_source", "laws_key"]

_KERNEL: Any = None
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


def plant_dispatch_source(hook: str, variants: list[int]) -> str:
    """Python source of the generated ``plant_<hook>`` for kernels ``k_0 ..``."""
    args, returns = HOOKS[hook]
    lines = [f"def plant_{hook}(mid, {args}):",
             f'    """Generated from the plant registry: hook {hook!r} of plant ``mid``."""']
    for k, v in enumerate(variants):
        lines.append(f"    {'if' if k == 0 else 'elif'} mid == {k}:")
        if returns:
            lines.append(f"        return k_{k}_{hook}({v}, {args})")
        else:
            lines.append(f"        k_{k}_{hook}({v}, {args})")
            lines.append("        return")
    lines.append("    raise ValueError('no plant kernel with this id')")
    return "\n".join(lines) + "\n"


def default_steps_one_source(k: int) -> str:
    """Python source of plant ``k``'s ``steps_one`` where its plug gives none: a loop of
    its own ``step_one`` (and ``sd_take``) with the end node's stores, the contract of
    :mod:`maglev_control.plants._base`, generated per plant so that its steps stay
    inside its branch of the dispatch."""
    return f"""def k_{k}_steps_one(v, plain, dt, n, k, S, Q, P, B, blk, W, w, L):
    N = W.shape[1] // 4
    for i in range(n):
        if blk:
            k_{k}_sd_take(v, B, k + i, Q, P)
        nflag = k_{k}_step_one(v, plain, dt, S, Q, P)
        if nflag > 0:
            return i, nflag
        w += 1
        if w == L:
            w = 0
        for q in range(N):
            W[w, q, 0] = S[q, 0]
            W[w, 2 * N + q, 0] = S[N + q, 0]
    return n, np.int64(0)
"""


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


def laws_key(laws: tuple[Any, ...], plants: tuple[Any, ...] = ()) -> str:
    """Hash of the law and plant tables (see the module docs)."""
    h = hashlib.sha1()
    files: set[str] = set()
    fns = list(laws)
    for pk in plants:
        h.update(f"plant {pk.name} {pk.variant};".encode())
        fns += [getattr(pk, hook) for hook in HOOKS if getattr(pk, hook) is not None]
        h.update(f"defaults {[hook for hook in HOOKS if getattr(pk, hook) is None]};".encode())
    for fn in fns:
        h.update(f"{fn.py_func.__module__}:{fn.py_func.__qualname__};".encode())
        _source_files(fn, files)
    for f in sorted(files):
        if Path(f).is_relative_to(_PACKAGE_ROOT):
            continue  # in the package hash of the cache directory already
        h.update(f.encode())
        try:
            h.update(Path(f).read_bytes())
        except OSError:
            h.update(b"unreadable")
    return h.hexdigest()[:16]


def sealed_kernel() -> Any:
    """The kernel module, its dispatch generated from every registered law and plant.

    Built once per process: seals the registries' tables, generates the dispatch,
    points the kernel's cache at the tables' own directory."""
    global _KERNEL
    if _KERNEL is not None:
        return _KERNEL
    from . import _kernel

    laws = _registry.seal_laws()
    plants = _plant_registry.seal_plants()
    ns: dict[str, Any] = {"np": np}
    ns.update({f"law_{k}": law for k, law in enumerate(laws)})
    for k, pk in enumerate(plants):
        ns.update({f"k_{k}_{hook}": getattr(pk, hook) for hook in HOOKS})
        if pk.steps_one is None:  # the engine's default loop (OPTIONAL_HOOKS)
            exec(compile(default_steps_one_source(k), "<maglev_control: generated dispatch>",
                         "exec"), ns)
            ns[f"k_{k}_steps_one"] = numba.njit(inline="always")(ns[f"k_{k}_steps_one"])
    src = dispatch_source(len(laws)) + "\n" + "\n".join(
        plant_dispatch_source(hook, [pk.variant for pk in plants]) for hook in HOOKS)
    exec(compile(src, "<maglev_control: generated dispatch>", "exec"), ns)
    _kernel.controller_update = numba.njit(inline="always")(ns["controller_update"])
    for hook in HOOKS:
        setattr(_kernel, f"plant_{hook}", numba.njit(inline="always")(ns[f"plant_{hook}"]))
    base = numba.config.CACHE_DIR
    entry = [getattr(_kernel, name) for name in _kernel.SEALED]
    if base:
        numba.config.CACHE_DIR = os.path.join(base, f"tables-{laws_key(laws, plants)}")
        try:
            for fn in entry:
                fn.enable_caching()
        finally:
            numba.config.CACHE_DIR = base
    _KERNEL = _kernel
    return _KERNEL
