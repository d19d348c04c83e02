"""Where numba keeps the compiled kernels, keyed by the package's source.

numba's on-disk cache keys a function on its own source file: the engine kernel
in ``engine/_kernel.py`` inlines the controller laws of other modules, and a cached
kernel would keep an old law after that law's file changed (or after an upgrade).
So the cache lives in a directory named after a hash of the source files a
compiled function can see (and the numba version): every module that compiles
something (numba's decorators), and the package modules those import, transitively
(numba freezes the globals of the module a function is defined in; a name imported
from a package's namespace brings in that package's ``__init__`` and its imports). A
change there compiles afresh; an edit of the CLI, the report, the sweep driver, the
tuner or the analysis does not, and unchanged sources load in well under a second.

A user's ``NUMBA_CACHE_DIR`` is respected (then it is their job to clear it).
Called once from ``engine/__init__`` before any kernel module is imported.

Every source change leaves its directory behind (about 10-100 MB each), so
:func:`configure` marks the one it uses as used now and removes the others beyond
the :data:`KEEP_DIRS` most recently used or unused for :data:`MAX_AGE_DAYS` days
(:func:`prune`).
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import time
from pathlib import Path

#: kernel cache directories kept beside the one in use (the most recently used first)
KEEP_DIRS = 8
#: a kernel cache directory unused for this many days is removed
MAX_AGE_DAYS = 30
_DIR_NAME = re.compile(r"numba-[0-9a-f]{16}")

#: a module that compiles something: numba's decorators or their calls (a mention in a
#: docstring counts too: erring towards a larger closure is safe)
_COMPILES = re.compile(rb"\b(?:njit|jit|vectorize|guvectorize|cfunc|jitclass)\b")
_FROM_IMPORT = re.compile(rb"^[ \t]*from[ \t]+(\.*)([\w.]*)[ \t]+import[ \t]+"
                          rb"(\([^)]*\)|[^\n]*)", re.M)
_IMPORT = re.compile(rb"^[ \t]*import[ \t]+([^\n]+)", re.M)


def _module_files(root: Path) -> dict[str, Path]:
    """Dotted name (relative to the package, "" for the package) -> source file."""
    out = {}
    for f in root.rglob("*.py"):
        parts = list(f.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = f
    return out


def _imports(name: str, source: bytes, files: dict[str, Path], pkg: str) -> set[str]:
    """The package's modules that ``source`` (module ``name``) imports, read from its
    import statements (relative, or absolute through the package's name)."""
    is_pkg = files[name].name == "__init__.py"
    here = name.split(".") if name else []
    base = here if is_pkg else here[:-1]
    found = set()

    def add(dotted: str) -> bool:
        if dotted in files:
            found.add(dotted)
            return True
        return False

    for dots, mod, names in _FROM_IMPORT.findall(source):
        mod = mod.decode()
        if dots:
            up = base[:len(base) - (len(dots) - 1)] if len(dots) > 1 else base
            target = ".".join(up + ([mod] if mod else []))
        elif mod == pkg or mod.startswith(pkg + "."):
            target = mod[len(pkg) + 1:]
        else:
            continue
        items = [i.split("#")[0].split(" as ")[0].strip()
                 for i in names.decode().strip("()").replace("\n", " ").split(",")]
        for item in filter(None, items):
            # a submodule, or a name from the module's own namespace (then all of it)
            if not add(f"{target}.{item}" if target else item):
                add(target)
    for line in _IMPORT.findall(source):
        for item in line.decode().split("#")[0].split(","):
            item = item.split(" as ")[0].strip()
            if item == pkg or item.startswith(pkg + "."):
                add(item[len(pkg) + 1:])
    return found


def compiled_sources(root: Path | None = None) -> list[Path]:
    """The source files a compiled function can see: the modules that compile with
    numba and, transitively, the package modules they import. (A parent package's
    ``__init__`` runs on import but defines nothing a kernel reads unless a module
    imports from it, which the import statements show.)"""
    root = Path(__file__).resolve().parent.parent if root is None else root
    pkg = root.name
    files = _module_files(root)
    text = {name: f.read_bytes() for name, f in files.items()}
    todo = [name for name, src in text.items() if _COMPILES.search(src)]
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        todo.extend(_imports(name, text[name], files, pkg))
    return sorted(files[name] for name in seen)


def source_hash() -> str:
    """Hash of the sources a compiled function can see (:func:`compiled_sources`) and
    the numba version."""
    import numba

    h = hashlib.sha1(numba.__version__.encode())
    root = Path(__file__).resolve().parent.parent  # the package, not engine/
    for f in compiled_sources(root):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def is_cold() -> bool:
    """True when the kernel cache holds no compiled function yet (the first use of these
    sources: the first compiled run then takes minutes, once).

    Returns
    -------
    bool
        No numba index file (``*.nbi``) in the cache directory; False when the user's
        ``NUMBA_CACHE_DIR`` is in use (its state is theirs).
    """
    import numba

    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    root = Path(numba.config.CACHE_DIR or "")
    return not (root.is_dir() and any(root.rglob("*.nbi")))


def prune(base: Path, current: Path, keep: int = KEEP_DIRS,
          max_age_days: float = MAX_AGE_DAYS) -> list[Path]:
    """Remove the kernel cache directories under ``base`` other than ``current`` beyond
    the ``keep`` most recently used (by modification time) or unused for
    ``max_age_days``; only directories named like :func:`configure`'s are touched.

    Parameters
    ----------
    base : pathlib.Path
        The directory that holds them (``~/.cache/maglev-control``).
    current : pathlib.Path
        The directory in use (never removed).
    keep : int
        How many others to keep at most, >= 0.
    max_age_days : float
        Days after which an unused one goes, > 0.

    Returns
    -------
    list of pathlib.Path
        The directories removed (a failure to remove one is ignored: another process
        may be using it). A process still running on a removed directory's sources
        compiles afresh where it needs a kernel it has not loaded yet.
    """
    if not base.is_dir():
        return []
    now = time.time()
    found = []
    for d in base.iterdir():
        if d.name == current.name or not _DIR_NAME.fullmatch(d.name):
            continue
        try:
            if d.is_dir() and not d.is_symlink():
                found.append((d.stat().st_mtime, d))
        except OSError:
            continue
    found.sort(key=lambda e: e[0], reverse=True)
    removed = []
    for k, (mtime, d) in enumerate(found):
        if k >= keep or now - mtime > max_age_days * 86400.0:
            shutil.rmtree(d, ignore_errors=True)
            if not d.exists():
                removed.append(d)
    return removed


def configure() -> str | None:
    """Point numba's cache at a directory keyed by :func:`source_hash`; return it."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    import numba

    name = f"numba-{source_hash()}"
    try:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        path = base / "maglev-control" / name
        path.mkdir(parents=True, exist_ok=True)
        if not os.access(path, os.W_OK):
            raise PermissionError(f"{path} is not writable")
        os.utime(path)  # used now: what prune() keeps
    except (OSError, RuntimeError) as exc:  # no writable home: a temporary directory
        import tempfile
        import warnings

        path = Path(tempfile.gettempdir()) / f"maglev-control-{os.getuid()}" / name
        path.mkdir(parents=True, exist_ok=True)
        warnings.warn(f"the compiled-kernel cache cannot live under the home directory "
                      f"({exc}); using {path} (set NUMBA_CACHE_DIR to choose the place)",
                      stacklevel=2)
    else:
        try:  # a failure here must not cost the cache in use
            prune(path.parent, path)
        except OSError:
            pass
    numba.config.CACHE_DIR = str(path)
    return str(path)
