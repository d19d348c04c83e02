"""Deployment: a registered controller with its parameters, as C99 a firmware engineer
drops in, proven to compute what the simulations computed.

How the C is produced: **from the law's own source**. A compiled law is written
once, as the numba function the engine inlines; :mod:`._translate` reads that same
Python source and writes the C step function from it (templates per law would be a
second description of every law, free to drift from the first). Everything that is
not arithmetic of one tick — the Riccati design, gains, the period, limits — is
already folded into the law's packed parameter vector by :meth:`Controller.pack`;
the export names each row (``Controller.packed_rows``) and writes the designed values
into ``<name>_default_params``. So every controller with a compiled law exports,
including a user's own and the ones later issues add; a controller written only in
Python (``_update_impl``) cannot be, and says so.

>>> from maglev_control.export import c_sources
>>> src = c_sources("pd")
>>> "double pd_step(pd_state_t *st" in src.source
True
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._build import CFLAGS, CLawRunner, build, compiler
from ._c99 import CSources, Row, c_identifier, emit
from ._translate import ExportError, LawLayout, translate_law

__all__ = ["export_c", "c_sources", "CSources", "CLawRunner", "ExportError", "ExportResult",
           "build", "compiler", "CFLAGS", "FLOAT_TYPES", "translate_law", "LawLayout",
           "c_identifier"]

FLOAT_TYPES = {"float64": "double", "float32": "float"}


def _rows(declared, n: int, prefix: str, what: str, who: str) -> tuple[Row, ...]:
    if declared is None:
        return tuple(Row(f"{prefix}{k}", "", f"{what} row {k}") for k in range(n))
    rows = tuple(Row(*r) if isinstance(r, tuple) else Row(str(r)) for r in declared)
    if len(rows) != n:
        raise ExportError(f"controller {who!r} names {len(rows)} {what} rows but packs {n}")
    names = [r.name for r in rows]
    bad = [x for x in names if c_identifier(x) != x]
    if bad or len(set(names)) != len(names):
        raise ExportError(f"controller {who!r}: {what} row names must be distinct C "
                          f"identifiers, got {names}")
    return rows


def _provenance(ctrl, plant, period_s: float, ctype: str) -> list[str]:
    from .. import __version__

    law = type(ctrl).kernel
    py = getattr(law, "py_func", law)
    ep = plant.params
    params = json.dumps(ctrl.params, default=str, sort_keys=True)
    return [f"Produced by maglev-control {__version__} (maglev_control.export_c) from the "
            f"compiled law",
            f"{py.__module__}.{py.__name__} of controller {ctrl.name!r} "
            f"({type(ctrl).__module__}.{type(ctrl).__name__}).",
            f"Controller parameters: {params}",
            f"Designed for: magnet mass {ep.mass_kg:g} kg, force constant "
            f"{ep.force_constant:.6g} N m^2/A^2, target gap {ep.target_gap_m:g} m, current "
            f"limit {plant.current_limit_A:g} A; controller period {period_s:g} s."]


def c_sources(controller: Any = "pd", *, params: dict[str, Any] | None = None, plant=None,
              period_s: float = 1e-4, float_type: str = "float64", name: str | None = None,
              packed: np.ndarray | None = None, init_state: np.ndarray | None = None,
              ) -> CSources:
    """The C sources (in memory) of ``controller`` designed for ``plant`` at ``period_s``.

    ``packed``/``init_state`` override the packed parameters and initial state (the
    C runner passes a run's own). Raises :class:`ExportError` for a controller without
    a compiled law or a law outside the translatable subset.

    Parameters
    ----------
    controller : str, Controller class or instance
        Any controller with a compiled law: a registered name, ``"pkg.mod:Class"``, a
        class or an instance (default ``"pd"``).
    params : dict or None
        The controller's parameters (with a name or class; not with an instance).
    plant : PlantModel or None
        The plant the law is designed for (default ``PlantModel()``, the Table 1
        magnet).
    period_s : float
        Controller period [s] (default 1e-4 s; finite and > 0).
    float_type : {"float64", "float32"}
        The C arithmetic: ``double`` (default) or ``float``.
    name : str or None
        The C prefix (default the controller's name; made a C identifier, ``-`` as
        ``_``).
    packed : numpy.ndarray or None
        Packed parameter vector to write instead of the designed one (None: designed
        by ``controller.init(plant, period_s)``, which also gives the initial state).
    init_state : numpy.ndarray or None
        Initial state values, used with ``packed`` only (default zeros).

    Returns
    -------
    CSources
        The header and source texts and what produced them (nothing is written).

    Raises
    ------
    ExportError
        For a controller without a compiled law, a law outside the translatable
        subset, non-finite values, or row names that are not distinct C identifiers.
    ParameterError
        For an unknown ``float_type``, ``params`` given with an instance, or a bad
        ``period_s``.
    """
    from ..controllers import get_controller
    from ..errors import ParameterError
    from ..plants import PlantModel

    if float_type not in FLOAT_TYPES:
        raise ParameterError(f"float_type must be one of {sorted(FLOAT_TYPES)}, got "
                             f"{float_type!r}")
    from ..controllers import Controller

    # an instance or a class is exported as it is: the export needs no registration (a
    # process whose compiled engine is sealed refuses new laws, not their export)
    if isinstance(controller, Controller):
        if params:
            raise ParameterError("give params with a controller name or class, not with an "
                                 "instance")
        ctrl = controller
    elif isinstance(controller, type) and issubclass(controller, Controller):
        ctrl = controller(**(params or {}))
    else:
        ctrl = get_controller(controller, **(params or {}))
    if type(ctrl).kernel is None:
        raise ExportError(f"controller {ctrl.name!r} cannot be exported to C: it is written "
                          f"only in Python (_update_impl), so there is no compiled law to "
                          f"translate; give it a compiled law (see "
                          f"maglev_control.controllers._base)")
    try:
        period_s = float(period_s)
    except (TypeError, ValueError):
        period_s = math.nan
    if not (math.isfinite(period_s) and period_s > 0):
        raise ParameterError(f"period_s must be a finite number > 0, got {period_s!r}")
    plant = PlantModel() if plant is None else plant
    if packed is None:
        st = ctrl.init(plant, period_s)
        packed, init_state = st.params, st.values
    packed = np.asarray(packed, dtype=float).reshape(-1)
    init_state = np.zeros(ctrl.n_state) if init_state is None else \
        np.asarray(init_state, dtype=float).reshape(-1)
    if not (np.all(np.isfinite(packed)) and np.all(np.isfinite(init_state))):
        raise ExportError(f"controller {ctrl.name!r}: non-finite packed parameters or state")
    ctype = FLOAT_TYPES[float_type]
    prow = _rows(getattr(ctrl, "packed_rows", None), packed.size, "p", "parameter", ctrl.name)
    srow = _rows(getattr(ctrl, "state_rows", None), ctrl.n_state, "s", "state", ctrl.name)
    channel_2 = "acceleration_m_s2" if ctrl.second_channel == "acceleration" else "velocity_m_s"
    return emit(name or ctrl.name, type(ctrl).kernel, prow, srow, tuple(ctrl.signal_names),
                channel_2, packed, init_state, ctype, _provenance(ctrl, plant, period_s, ctype))


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_c` wrote.

    Attributes
    ----------
    header : Path
        The written ``<name>.h``.
    source : Path
        The written ``<name>.c``.
    sources : CSources
        Their texts and what produced them.
    """

    header: Path
    source: Path
    sources: CSources

    def describe(self) -> dict[str, Any]:
        """A JSON-ready summary of the export.

        Returns
        -------
        dict
            ``header`` and ``source`` paths, the C ``name`` and ``float`` type, the
            ``parameters``, ``state`` and ``signals`` row names, and the ``notes``.
        """
        return {"header": str(self.header), "source": str(self.source),
                "name": self.sources.name, "float": self.sources.ctype,
                "parameters": [r.name for r in self.sources.param_rows],
                "state": [r.name for r in self.sources.state_rows],
                "signals": list(self.sources.layout.signals), "notes": self.sources.notes}


def export_c(controller: Any = None, *, out: str | os.PathLike,
             params: dict[str, Any] | None = None, plant=None, scenario=None,
             period_s: float | None = None,
             float_type: str = "float64", name: str | None = None,
             check_compiles: bool = True) -> ExportResult:
    """Write ``<name>.h`` and ``<name>.c`` of ``controller`` into ``out``.

    Parameters
    ----------
    controller : str, Controller class or instance, or None
        Any controller with a compiled law (a registered name, ``"pkg.mod:Class"``...);
        None: the scenario's.
    out : path
        Output directory (created when missing).
    params : dict
        The controller's parameters (when given by name or class).
    plant : PlantModel
        The plant the law is designed for (default the Table 1 magnet).
    scenario : Scenario or path
        Take the plant and the controller period from a scenario (a path or a shipped
        name), and its controller when ``controller`` is None (``params`` then override
        the file's).
    period_s : float
        Controller period [s] (default: the scenario's, else 1e-4 s).
    float_type : {"float64", "float32"}
        The C arithmetic: ``double`` (default) or ``float``.
    name : str
        The C prefix (default the controller's name with ``-`` as ``_``).
    check_compiles : bool
        Compile the files with the system compiler before writing them (default True).

    Returns
    -------
    ExportResult
        The two paths written and the sources.

    Raises
    ------
    ExportError
        When no controller is given, the controller cannot be exported, the C does
        not compile (``check_compiles``), or the files cannot be written.

    Notes
    -----
    Nothing is written unless everything succeeds: a bad controller, parameter or
    directory raises before any file appears, and the two files are moved into place
    together.
    """
    if scenario is not None:
        from ..scenario import Scenario, load_scenario

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        plant = sc.plant if plant is None else plant
        if period_s is None:
            period_s = sc.grid().period_s
        if controller is None:
            controller = sc.controller(**(params or {}))
            params = None
    if controller is None:
        raise ExportError("no controller given (and no scenario to take one from)")
    src = c_sources(controller, params=params, plant=plant,
                    period_s=1e-4 if period_s is None else period_s,
                    float_type=float_type, name=name)
    if check_compiles:
        build(src)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"cannot create the output directory {str(out)!r}: {exc.strerror}") \
            from exc
    temps: list[Path] = []
    backups: dict[Path, Path] = {}
    placed: list[Path] = []
    try:
        for fname, text in src.files.items():
            tmp = out / f".{fname}.tmp{os.getpid()}"
            temps.append(tmp)
            tmp.write_text(text)
        for tmp, fname in zip(temps, src.files, strict=True):
            dest = out / fname
            if dest.is_file():  # an earlier export: kept until both new files are in place
                bak = out / f".{fname}.bak{os.getpid()}"
                os.replace(dest, bak)
                backups[dest] = bak
            os.replace(tmp, dest)
            placed.append(dest)
    except OSError as exc:
        for f in placed + temps:
            f.unlink(missing_ok=True)
        for dest, bak in backups.items():
            os.replace(bak, dest)
        raise ExportError(f"cannot write the exported files into {str(out)!r}: "
                          f"{exc.strerror or exc}") from exc
    for bak in backups.values():
        bak.unlink(missing_ok=True)
    return ExportResult(header=out / f"{src.name}.h", source=out / f"{src.name}.c", sources=src)
