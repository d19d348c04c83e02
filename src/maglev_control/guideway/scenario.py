"""Guideway scenarios as data: a TOML file describes one vehicle–guideway run.

Sections and keys (every key optional unless marked; unknown keys are errors)::

    name = "li2015-two-point"   # required, text
    title, description          # text
    seed = 0                    # integer >= 0: the run's seed (random delays, the bus)
    case = "li2015-two-point"   # the shipped case the file starts from (guideway.CASES)

    [vehicle]     fields of the case's vehicle class (SingleMagnetCarrier, TwoPointUnit
                  or FourPointBogie), e.g. common_mass_kg, positions_m, centre_m
    [girder]      span_m, mass_per_length_kg_m, bending_stiffness_Nm2 or f1_Hz,
                  damping_ratio, n_modes
    [controller]  law = "current-pd" | "current-observer" | any registered law;
                  k_p_A_m, k_d_As_m (a number, or one per point), k_I_V_A (the chopper's
                  current-loop gain, the plant's), velocity = "magnet" | "gap";
                  [controller.params] further parameters of the law (e.g. gain_changes)
    [run]         flexible, speed_m_s, spans, start_m, current_limit_A, skid_gap_m,
                  push_m (added to the rear magnet's displacement at t = 0)
    [irregularity] level = "none" | "low" | "high", scale, seed, wavelength_min_m,
                  wavelength_max_m, step_rad_m
    [delay]       model = "none" | "constant" | "uniform" | "can"; delay_s (a number or
                  one per point), min_s/max_s, load/bitrate/priority/period_s/
                  hop_latency_s/bit_error_rate/shared_bus/jitter_fraction/drift_ppm/
                  traffic_seed (can; shared_bus: one bus for every point's frame;
                  traffic_seed default: the scenario's seed)
    [simulation]  duration_s, dt_s, controller_rate_Hz, record_every

``current-observer`` reads the magnets' accelerometers (the plant's
``second_channel="acceleration"``), ``current-pd`` the magnet's velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MaglevError
from ..scenario import (
    CAN_TRAFFIC_KEYS,
    ScenarioError,
    _validate,
    load_file,
    shipped_in,
    shipped_path,
)

__all__ = ["GuidewayScenario", "load_guideway_scenario", "shipped_guideway_scenarios",
           "guideway_scenario_path"]

_NUM = (int, float)
_NUMS = (int, float, list)
_SCHEMA: dict[str, Any] = {
    "name": (str, None), "title": (str, None), "description": (str, None),
    "seed": (int, (0, 2**63 - 1)), "case": (str, None),
    "vehicle": ("any-table", None),
    "girder": {
        "span_m": (_NUM, (0.5, 200.0)), "mass_per_length_kg_m": (_NUM, (1.0, 1e6)),
        "bending_stiffness_Nm2": (_NUM, (1.0, 1e14)), "f1_Hz": (_NUM, (0.1, 500.0)),
        "damping_ratio": (_NUM, (0.0, 0.99)), "n_modes": (int, (1, 32)),
    },
    "controller": {
        "law": (str, None), "k_p_A_m": (_NUMS, None), "k_d_As_m": (_NUMS, None),
        "k_I_V_A": (_NUM, (1e-6, 1e6)), "velocity": (str, ("magnet", "gap")),
        "params": ("any-table", None),
    },
    "run": {
        "flexible": (bool, None), "speed_m_s": (_NUM, (0.0, 200.0)), "spans": (int, (1, 16)),
        "start_m": (_NUM, (-1e5, 1e5)), "current_limit_A": (_NUM, (1e-3, 1e4)),
        "skid_gap_m": (_NUM, (1e-4, 0.1)), "push_m": (_NUM, (-0.01, 0.01)),
    },
    "irregularity": {
        "level": (str, ("none", "low", "high")), "scale": (_NUM, (0.0, 100.0)),
        "seed": (int, (0, 2**63 - 1)), "wavelength_min_m": (_NUM, (0.05, 1e4)),
        "wavelength_max_m": (_NUM, (0.05, 1e4)), "step_rad_m": (_NUM, (1e-5, 10.0)),
    },
    "delay": {
        "model": (str, ("none", "constant", "uniform", "can")),
        "delay_s": (_NUMS, None), "min_s": (_NUM, (0.0, 1.0)), "max_s": (_NUM, (0.0, 1.0)),
        "load": (_NUM, (0.0, 0.999)), "bitrate": ((str, int), None),
        "priority": ((str, int), None), "period_s": (_NUM, (1e-5, 1.0)),
        "hop_latency_s": (_NUM, (0.0, 0.1)), "bit_error_rate": (_NUM, (0.0, 0.1)),
        "shared_bus": (bool, None), **CAN_TRAFFIC_KEYS,
    },
    "simulation": {
        "duration_s": (_NUM, (1e-4, 3600.0)), "dt_s": (_NUM, (1e-8, 1e-2)),
        "controller_rate_Hz": (_NUM, (1.0, 1e7)), "record_every": (int, (1, 10**6)),
    },
}


def _per_point(value, P: int, key: str, path: str, lo: float = -math.inf) -> list[float]:
    vals = value if isinstance(value, list) else [value] * P
    if len(vals) != P:
        raise ScenarioError(f"{path}: '{key}' must be a number or {P} numbers (one per "
                            f"point), got {len(vals)}")
    out = []
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, _NUM) or not math.isfinite(v) or v < lo:
            raise ScenarioError(f"{path}: '{key}' values must be finite numbers"
                                + (f" >= {lo:g}" if lo > -math.inf else "") + f", got {v!r}")
        out.append(float(v))
    return out


@dataclass
class GuidewayScenario:
    """A validated guideway scenario (see the module docs for the file format).

    Build it with :meth:`from_dict` or :func:`load_guideway_scenario`, which fill
    ``case``, ``plant`` and ``controllers``.

    Parameters
    ----------
    name : str
        The scenario's name (the file's ``name``).
    data : dict
        The file's contents as parsed (validated by :meth:`from_dict`).
    path : str
        Where the data came from, named in error messages (default ``"<dict>"``).
    title : str
        Title (default ``""``; :meth:`from_dict`: the file's ``title``, else ``name``).
    description : str
        Description (default ``""``).
    seed : int
        The run's seed, >= 0 (default 0): random delays, the bus, the profile's phases
        unless ``[irregularity] seed`` is given.
    case : GuidewayCase or None
        The vehicle, girder and controller gains (default None: not built yet).
    plant : GirderPlant or None
        The plant plug (default None: not built yet).
    controllers : list
        One controller per point (default empty: not built yet).
    """

    name: str
    data: dict[str, Any]
    path: str = "<dict>"
    title: str = ""
    description: str = ""
    seed: int = 0
    case: Any = None
    plant: Any = None
    controllers: list = field(default_factory=list)

    @classmethod
    def from_dict(cls, data: dict[str, Any], path: str = "<dict>") -> GuidewayScenario:
        """Validate scenario data and build its case, plant and controllers.

        Parameters
        ----------
        data : dict
            The contents of a scenario file (module docs for the keys).
        path : str
            Where the data came from, named in error messages (default ``"<dict>"``).

        Returns
        -------
        GuidewayScenario
            The scenario, its time grid and run specification checked to build.

        Raises
        ------
        ScenarioError
            For a missing ``name``, an unknown key, a value of the wrong type or out of
            range, or settings the models reject.
        """
        _validate(data, _SCHEMA, "", path)
        if "name" not in data:
            raise ScenarioError(f"{path}: missing required key 'name'")
        sc = cls(name=data["name"], data=data, path=path, title=data.get("title", data["name"]),
                 description=data.get("description", "").strip(), seed=int(data.get("seed", 0)))
        try:
            sc.case = sc._build_case()
            sc.plant = sc._build_plant()
            sc.controllers = sc._build_controllers()
            sc.grid()
            sc.run_spec()
        except ScenarioError:
            raise
        except (MaglevError, ValueError, TypeError, KeyError) as exc:
            msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
            raise ScenarioError(f"{path}: {msg}") from exc
        return sc

    # ---- builders ------------------------------------------------------------------
    def _build_case(self):
        from .params import CASES, Girder

        name = self.data.get("case", "li2015-two-point")
        if name not in CASES:
            raise ScenarioError(f"{self.path}: 'case' = {name!r} must be one of "
                                f"{sorted(CASES)}")
        case = CASES[name]
        veh = dict(self.data.get("vehicle", {}))
        if veh:
            allowed = {f.name for f in fields(case.unit)}
            extra = set(veh) - allowed
            if extra:
                raise ScenarioError(f"{self.path}: [vehicle] of {type(case.unit).__name__} has "
                                    f"no {sorted(extra)}; allowed: {sorted(allowed)}")
            veh = {k: tuple(v) if isinstance(v, list) else v for k, v in veh.items()}
            case = replace(case, unit=replace(case.unit, **veh))
        g = dict(self.data.get("girder", {}))
        if "f1_Hz" in g and "bending_stiffness_Nm2" in g:
            raise ScenarioError(f"{self.path}: give 'girder.f1_Hz' or "
                                f"'girder.bending_stiffness_Nm2', not both")
        f1 = g.pop("f1_Hz", None)
        girder = replace(case.girder, **g)
        if f1 is not None:
            kw = {k.name: getattr(girder, k.name) for k in fields(Girder)
                  if k.name != "bending_stiffness_Nm2"}
            girder = Girder.with_first_frequency(f1, **kw)
        c = self.data.get("controller", {})
        ctl = {k: c[k] for k in ("k_I_V_A", "velocity") if k in c}
        case = replace(case, girder=girder,
                       source=case.source + ("; changed by the scenario file "
                                             f"{self.path}" if veh or g else ""))
        return case.with_(**ctl) if ctl else replace(case)

    def _law(self) -> str:
        return self.data.get("controller", {}).get("law", "current-pd")

    def _build_plant(self):
        from .irregularity import synthesize
        from .plug import GirderPlant

        run = dict(self.data.get("run", {}))
        run.pop("push_m", None)
        irr = dict(self.data.get("irregularity", {}))
        profile = None
        level = irr.pop("level", "none")
        if level != "none":
            lo = 2 * math.pi / irr.pop("wavelength_max_m", 80.0)
            hi = 2 * math.pi / irr.pop("wavelength_min_m", 1.0)
            if not hi > lo:
                raise ScenarioError(f"{self.path}: irregularity wavelength_min_m must be below "
                                    f"wavelength_max_m")
            profile = synthesize(lo, hi, irr.pop("step_rad_m", 0.01), level=level,
                                 scale=irr.pop("scale", 1.0), seed=irr.pop("seed", self.seed))
        elif irr:
            raise ScenarioError(f"{self.path}: irregularity level 'none' takes no other keys, "
                                f"got {sorted(irr)}")
        channel = "acceleration" if self._law() == "current-observer" else "rate"
        duration = float(self.data.get("simulation", {}).get("duration_s", 5.0))
        return GirderPlant(self.case, profile=profile, second_channel=channel,
                           max_duration_s=max(60.0, duration + 1.0), **run)

    def _build_controllers(self) -> list:
        from ..controllers import get_controller

        c = dict(self.data.get("controller", {}))
        P = self.plant.n_points
        kp = _per_point(c.get("k_p_A_m", self.case.controller.k_p_A_m), P,
                        "controller.k_p_A_m", self.path)
        kd = _per_point(c.get("k_d_As_m", self.case.controller.k_d_As_m), P,
                        "controller.k_d_As_m", self.path)
        law = self._law()
        extra = dict(c.get("params", {}))
        out = []
        for p in range(P):
            if law in ("current-pd", "current-observer"):
                kw = {"k_p_A_per_m": kp[p], "k_d_A_s_per_m": kd[p]}
                if law == "current-observer":
                    kw["velocity_source"] = "acceleration"
                out.append(get_controller(law, **{**kw, **extra}))
            else:
                if "k_p_A_m" in c or "k_d_As_m" in c:
                    raise ScenarioError(f"{self.path}: k_p_A_m / k_d_As_m are the current laws' "
                                        f"gains; give {law!r}'s in [controller.params]")
                out.append(get_controller(law, **extra))
        return out

    def grid(self):
        """The ``[simulation]`` time grid.

        Returns
        -------
        TimeGrid
            From ``duration_s``, ``dt_s``, ``controller_rate_Hz`` and ``record_every``
            (the engine's defaults where not given).
        """
        from ..engine import TimeGrid

        return TimeGrid(**self.data.get("simulation", {}))

    def delay(self):
        """The ``[delay]`` model.

        Returns
        -------
        DelayModel or list of DelayModel
            ``ConstantDelay(0.0)`` for ``"none"``; for ``"constant"`` a ``ConstantDelay``
            (one per point when ``delay_s`` differs between points); ``UniformDelay``; or
            ``CanBusDelay`` with its traffic seeded by ``traffic_seed``, default
            ``seed``.

        Raises
        ------
        ScenarioError
            For a key the model does not take.
        """
        from ..delay import ConstantDelay, UniformDelay

        d = dict(self.data.get("delay", {}))
        model = d.pop("model", "none")
        allowed = {"none": set(), "constant": {"delay_s"}, "uniform": {"min_s", "max_s"},
                   "can": {"load", "bitrate", "priority", "period_s", "hop_latency_s",
                           "bit_error_rate", "shared_bus", *CAN_TRAFFIC_KEYS}}[model]
        extra = set(d) - allowed
        if extra:
            raise ScenarioError(f"{self.path}: delay model '{model}' does not take "
                                f"{sorted(extra)}; it takes {sorted(allowed) or 'no keys'}")
        P = self.plant.n_points
        if model == "none":
            return ConstantDelay(0.0)
        if model == "constant":
            vals = _per_point(d.get("delay_s", 0.0), P, "delay.delay_s", self.path, lo=0.0)
            return [ConstantDelay(v) for v in vals] if len(set(vals)) > 1 else \
                ConstantDelay(vals[0])
        if model == "uniform":
            return UniformDelay(d.get("min_s", 0.0), d.get("max_s", 0.0))
        from ..canbus import CanBusDelay

        return CanBusDelay(**{"traffic_seed": self.seed, **d})

    def initial_state(self) -> np.ndarray:
        """The plant's equilibrium start with ``[run] push_m`` [m] added to the rear
        magnet's displacement (down-positive).

        Returns
        -------
        ndarray
            The validated state, shape ``(plant.n_state,)`` (gaps derived).
        """
        x = self.plant.initial_state()
        x[0] += float(self.data.get("run", {}).get("push_m", 0.0))
        return self.plant.check_initial_state(x)

    def run_spec(self):
        """The run this scenario describes.

        Returns
        -------
        RunSpec
            The controllers, plant, initial state, delay and seed.
        """
        from ..engine import RunSpec

        return RunSpec(controller=self.controllers, plant=self.plant,
                       initial_state=self.initial_state(), delay=self.delay(), seed=self.seed)

    def describe(self) -> dict[str, Any]:
        """Settings for result metadata.

        Returns
        -------
        dict
            ``name``, ``title``, ``file``, ``seed``, ``case``, ``law`` and ``plant`` (the
            plant's :meth:`GirderPlant.describe`).
        """
        return {"name": self.name, "title": self.title, "file": self.path, "seed": self.seed,
                "case": self.data.get("case", "li2015-two-point"), "law": self._law(),
                "plant": self.plant.describe()}


_PACKAGE = "maglev_control.guideway.scenarios"


def load_guideway_scenario(path: str | Path) -> GuidewayScenario:
    """Read and validate a guideway scenario file (a path, or a shipped name).

    Parameters
    ----------
    path : str or pathlib.Path
        A TOML file, or the name of a shipped scenario (e.g. ``"li2015-ride"``; used when
        no such file exists and the path has no suffix).

    Returns
    -------
    GuidewayScenario
        The validated scenario.

    Raises
    ------
    ScenarioError
        For a file that is missing, unreadable or invalid.
    """
    return load_file(path, GuidewayScenario.from_dict, _PACKAGE, "guideway scenario")


def shipped_guideway_scenarios() -> list[str]:
    """Names of the guideway scenario files shipped with the package.

    Returns
    -------
    list of str
        The names, sorted, without ``.toml``.
    """
    return shipped_in(_PACKAGE)


def guideway_scenario_path(name: str) -> Path:
    """Path of a shipped guideway scenario file.

    Parameters
    ----------
    name : str
        The shipped scenario's name, without ``.toml``.

    Returns
    -------
    pathlib.Path
        The file's path.

    Raises
    ------
    ScenarioError
        When no scenario of that name is shipped.
    """
    return shipped_path(_PACKAGE, name, "guideway scenario")
