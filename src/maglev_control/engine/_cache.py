"""Where numba keeps the compiled kernels, keyed by the package's source.

numba's on-disk cache keys a function on its own source file: the engine kernel
in ``engine/_kernel.py`` inlines the controller laws of other modules, and a cached
kernel would keep an old law after that law's file changed (or after an upgrade).
So the cache lives in a directory named after a hash of every source file of the
package (and the numba version): any change anywhere compiles afresh, and
unchanged sources load in well under a second.

A user's ``NUMBA_CACHE_DIR`` is respected (then it is their job to clear it).
Called once from ``engine/__init__`` before any kernel module is imported.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def source_hash() -> str:
    """Hash of the package's Python sources and the numba version."""
    import numba

    h = hashlib.sha1(numba.__version__.encode())
    root = Path(__file__).resolve().parent.parent  # the package, not engine/
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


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
    except (OSError, RuntimeError) as exc:  # no writable home: a temporary directory
        import tempfile
        import warnings

        path = Path(tempfile.gettempdir()) / f"maglev-control-{os.getuid()}" / name
        path.mkdir(parents=True, exist_ok=True)
        warnings.warn(f"the compiled-kernel cache cannot live under the home directory "
                      f"({exc}); using {path} (set NUMBA_CACHE_DIR to choose the place)",
                      stacklevel=2)
    numba.config.CACHE_DIR = str(path)
    return str(path)
