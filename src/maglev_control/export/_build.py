"""Compile exported C with the system compiler and run it from Python.

The generated ``<name>.c`` is compiled exactly as a firmware build should compile it
(:data:`CFLAGS`: C99, ``-O2``, no floating-point contraction, no fast-math) into a
shared library, cached under the user's cache directory by a hash of the sources and
the flags, and loaded with cffi in ABI mode (``ffi.dlopen``: no Python headers needed,
only the C compiler). :class:`CLawRunner` steps it with the interface of
:class:`~maglev_control.controllers.LawRunner`, so the plain-Python engine and the
bench's controller node can run the C controller in their loops.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ._c99 import CSources, c_values
from ._translate import ExportError

__all__ = ["CFLAGS", "compiler", "build", "CLawRunner", "cache_dir"]

#: how the harness (and a firmware build that wants the simulations' numbers) compiles
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-Wall", "-Wextra",
          "-pedantic")


def compiler() -> str:
    """The C compiler: ``$CC`` or ``cc``/``gcc`` on the PATH.

    Returns
    -------
    str
        The first of ``$CC``, ``cc``, ``gcc`` found on the PATH.

    Raises
    ------
    ExportError
        When none is found.
    """
    for cand in (os.environ.get("CC"), "cc", "gcc"):
        if cand and shutil.which(cand):
            return cand
    raise ExportError("no C compiler found (set CC, or install gcc): the exported C cannot "
                      "be compiled here")


def cache_dir() -> Path:
    """Where compiled exports are cached.

    Returns
    -------
    Path
        ``$XDG_CACHE_HOME/maglev_control/c`` (default ``~/.cache/maglev_control/c``).
    """
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "maglev_control" / "c"


_LOADED: dict[str, tuple[Any, Any]] = {}


def build(src: CSources, *, keep_warnings: list[str] | None = None) -> tuple[Any, Any]:
    """Compile ``src`` (cached) and load it: ``(ffi, lib)``. Compiler warnings go to
    ``keep_warnings`` when given; an error raises :class:`ExportError` with the
    compiler's message.

    Parameters
    ----------
    src : CSources
        The exported sources (:func:`c_sources`).
    keep_warnings : list of str or None
        A list the compiler's warning lines are appended to; given, the sources are
        compiled again even when cached. None (default): reuse the cache.

    Returns
    -------
    ffi : cffi.FFI
        Holds the header's declarations (``src.cdef``).
    lib : object
        The loaded shared library (cffi ABI mode): ``<name>_init``, ``<name>_step``,
        ``<name>_default_params``.

    Raises
    ------
    ExportError
        When no compiler is found, the cache directory cannot be used, or the
        compilation fails.
    """
    import cffi

    cc = compiler()
    h = hashlib.sha1("\0".join((src.header, src.source, cc, *CFLAGS)).encode()).hexdigest()[:20]
    if h in _LOADED and keep_warnings is None:
        return _LOADED[h]
    where = cache_dir() / h
    so = where / f"lib{src.name}.so"
    log = where / "compiler.txt"
    if not so.exists() or keep_warnings is not None:
        try:
            where.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ExportError(f"cannot use the cache directory {str(where)!r} for the "
                              f"compiled C ({exc.strerror or exc}); set XDG_CACHE_HOME") from exc
        with tempfile.TemporaryDirectory(dir=where) as tmp:
            for fname, text in src.files.items():
                Path(tmp, fname).write_text(text)
            out = Path(tmp, so.name)
            cmd = [cc, *CFLAGS, "-shared", "-o", str(out), str(Path(tmp, f"{src.name}.c")),
                   "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if proc.returncode != 0:
                raise ExportError(f"the C compiler failed on the exported {src.name}.c "
                                  f"({' '.join(cmd)}):\n{proc.stderr.strip()}")
            Path(tmp, "compiler.txt").write_text(proc.stderr)
            os.replace(out, so)
            os.replace(Path(tmp, "compiler.txt"), log)
    if keep_warnings is not None:
        keep_warnings.extend(line for line in log.read_text().splitlines() if line.strip())
    ffi = cffi.FFI()
    ffi.cdef(src.cdef)
    lib = ffi.dlopen(str(so))
    _LOADED[h] = (ffi, lib)
    return ffi, lib


class CLawRunner:
    """Steps a controller's exported C law, with :class:`LawRunner`'s interface.

    Parameters
    ----------
    controller : Controller
        A controller with a compiled law.
    state : ControllerState
        From :meth:`Controller.init`: its packed parameters fill the C parameter struct
        and its values the C state (through ``<name>_init``).
    float_type : {"float64", "float32"}
        The export's arithmetic.
    """

    def __init__(self, controller, state, *, float_type: str = "float64") -> None:
        from . import c_sources

        self.controller = controller
        p = np.asarray(state.params, dtype=float)
        v = np.asarray(state.values, dtype=float)
        self.sources = src = c_sources(controller, packed=p, init_state=v,
                                       float_type=float_type, period_s=state.period_s)
        self._ffi, self._lib = ffi, lib = build(src)
        dtype = np.float64 if src.ctype == "double" else np.float32
        n = src.name
        self._prm = ffi.new(f"{n}_params_t *")
        self._st = ffi.new(f"{n}_state_t *")
        self._sigs = ffi.new(f"{n}_signals_t *")
        prm = np.frombuffer(ffi.buffer(self._prm), dtype=dtype)
        prm[:p.size] = c_values(p, src.ctype)
        prm[p.size:p.size + v.size] = c_values(v, src.ctype)
        self._n_state = v.size
        self._state_view = np.frombuffer(ffi.buffer(self._st), dtype=dtype)
        self._sig_view = np.frombuffer(ffi.buffer(self._sigs), dtype=dtype)
        self._nsig = len(controller.signal_names)
        self._init = getattr(lib, f"{n}_init")
        self._step = getattr(lib, f"{n}_step")
        self._init(self._st, self._prm)

    def step(self, t: float, gap_m: float, velocity_m_s: float, current_A: float,
             reference_m: float) -> float:
        """One tick (see :meth:`LawRunner.step`); returns the C function's command [A].

        Parameters
        ----------
        t : float
            Time of the tick from the run's start [s].
        gap_m : float
            Measured gap [m].
        velocity_m_s : float
            Second measured channel: the gap rate [m/s] (the magnet's acceleration
            [m/s^2] for a law whose ``second_channel`` is ``"acceleration"``).
        current_A : float
            Measured coil current [A].
        reference_m : float
            Target gap [m].

        Returns
        -------
        float
            The coil-current command [A], as the C step function returns it.
        """
        return float(self._step(self._st, self._prm, t, gap_m, velocity_m_s, current_A,
                                reference_m, self._sigs))

    @property
    def values(self) -> np.ndarray:
        """A copy of the C state now (as float64)."""
        return self._state_view[:self._n_state].astype(float)

    @property
    def signal_values(self) -> np.ndarray:
        """The signals of the last tick (a view of the C struct)."""
        return self._sig_view[:self._nsig]

    def signals(self) -> dict[str, float]:
        """The controller's signals of the last tick, by name.

        Returns
        -------
        dict of str to float
            Signal name to its value.
        """
        return dict(zip(self.controller.signal_names, self.signal_values.tolist(), strict=True))
