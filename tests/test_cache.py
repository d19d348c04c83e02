"""The compiled-kernel cache is keyed by the sources a compiled function can see."""

from pathlib import Path

from maglev_control.engine import _cache


def _write(root: Path, rel: str, text: str) -> None:
    f = root / rel
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(text)


def test_the_closure_follows_imports_from_the_modules_that_compile(tmp_path):
    root = tmp_path / "pkg"
    _write(root, "__init__.py", "from . import core\nfrom .report import R\n")
    _write(root, "core/__init__.py", "from .consts import A\nSCALE = 2.0\n")
    _write(root, "core/kernel.py", "from numba import njit\nfrom .consts import (\n    A,\n"
                                   "    B,\n)\nfrom ..shared import helper as h  # noqa\n"
                                   "from ..tables import LIMIT\n\n@njit\ndef f(x):\n"
                                   "    return x * A\n")
    _write(root, "core/consts.py", "A = 1\nB = 2\n")
    _write(root, "shared/__init__.py", "")
    _write(root, "shared/helper.py", "import pkg.deep.leaf\n")
    _write(root, "deep/__init__.py", "")
    _write(root, "deep/leaf.py", "X = 3\n")
    _write(root, "tables/__init__.py", "from .limits import LIMIT\n")
    _write(root, "tables/limits.py", "LIMIT = 4.0\n")
    _write(root, "cli.py", "from .core import kernel\nfrom . import report\n")
    _write(root, "report.py", "R = 1\n")
    got = {str(f.relative_to(root)) for f in _cache.compiled_sources(root)}
    # the kernel's own imports, transitively; a package's __init__ where a name comes
    # from its namespace (tables); not the modules that only use the kernel (cli, report)
    assert got == {"core/kernel.py", "core/consts.py", "shared/helper.py", "deep/leaf.py",
                   "tables/__init__.py", "tables/limits.py"}


def test_the_package_closure_holds_the_kernel_and_the_laws_but_not_the_cli():
    root = Path(_cache.__file__).resolve().parent.parent
    got = {str(f.relative_to(root)) for f in _cache.compiled_sources(root)}
    for must in ("engine/_kernel.py", "engine/_dispatch.py", "controllers/pd.py",
                 "controllers/arc_yt.py", "plants/_magnet.py", "plants/_girder.py",
                 "canbus/_compiled.py", "errors.py"):
        assert must in got, must
    for outside in ("cli.py", "report.py", "reproduce.py", "sweep.py",
                    "analysis/critical.py", "bench/supervisor.py"):
        assert outside not in got, outside


def test_a_cold_cache_is_told_apart_from_a_warm_one(tmp_path, monkeypatch):
    """``maglev`` announces the first compile: the cache is cold until numba has written
    an index file (``*.nbi``) into it; a user's NUMBA_CACHE_DIR is theirs (never cold)."""
    import numba

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "numba-x"))
    assert _cache.is_cold()  # no directory yet
    (tmp_path / "numba-x" / "maglev_control" / "engine").mkdir(parents=True)
    assert _cache.is_cold()  # a directory without an index
    (tmp_path / "numba-x" / "maglev_control" / "engine" / "k.f-1.py311.nbi").write_bytes(b"")
    assert not _cache.is_cold()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert not _cache.is_cold()


def test_old_kernel_caches_are_pruned(tmp_path):
    """The directory in use stays; of the others the KEEP most recently used stay, and
    any unused for MAX_AGE days goes; other names and symbolic links are not touched."""
    import os
    import time

    now = time.time()
    cur = tmp_path / "numba-00000000000000ff"
    cur.mkdir()
    os.utime(cur, (now - 400 * 86400, now - 400 * 86400))  # old, but in use
    dirs = []
    for k in range(6):  # used 0, 1, ..., 5 days ago
        d = tmp_path / f"numba-{k:016x}"
        (d / "sub").mkdir(parents=True)
        (d / "sub" / "kernel.nbi").write_bytes(b"x")
        os.utime(d, (now - k * 86400, now - k * 86400))
        dirs.append(d)
    stale = tmp_path / "numba-aaaaaaaaaaaaaaaa"
    stale.mkdir()
    os.utime(stale, (now - 31 * 86400, now - 31 * 86400))
    other = tmp_path / "numba-notahash"
    other.mkdir()
    os.utime(other, (now - 99 * 86400, now - 99 * 86400))
    target = tmp_path.parent / f"{tmp_path.name}-elsewhere"
    target.mkdir()
    link = tmp_path / "numba-bbbbbbbbbbbbbbbb"
    link.symlink_to(target, target_is_directory=True)
    # by age alone: room for all of them, only the one unused for 31 days goes
    assert _cache.prune(tmp_path, cur, keep=10, max_age_days=30) == [stale]
    assert all(d.is_dir() for d in dirs)
    # by count: the four most recently used stay
    removed = _cache.prune(tmp_path, cur, keep=4, max_age_days=30)
    assert sorted(removed) == sorted(dirs[4:])
    assert all(d.is_dir() for d in dirs[:4]) and cur.is_dir() and other.is_dir()
    assert not any(d.exists() for d in dirs[4:] + [stale])
    assert link.is_symlink() and target.is_dir()  # a link is not followed nor removed
    assert _cache.prune(tmp_path / "missing", cur) == []
