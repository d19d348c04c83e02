"""Scenarios as data: a TOML file describes one simulation study case.

Sections and keys (every key optional unless marked; unknown keys are errors)::

    name = "case1"            # required, text
    title, description        # text
    seed = 0                  # integer >= 0: A2 draw, noise, CAN traffic

    [plant]        input = "current" | "current_lag" | "voltage", current_limit_A,
                   mass_offset_kg, current_lag_s, chopper_gain_V_per_A,
                   voltage_limit_V, skid_gap_m, rail_gap_m, liftoff_margin_m
    [plant.params] mass_kg, coil_resistance_ohm, turns, pole_width_m, pole_length_m,
                   target_gap_m
    [plant.state_delay]  a2 = "paper" | [[a11, a12], [a21, a22]], tau_s, form
    [disturbance]  kind = "none" | "paper" | "custom", scale (paper), and for custom the
                   fields of Disturbance (amplitude_N, decay_per_s, ...)
    [initial]      start = "skids" | "target" | "paper-literal", or gap_m; velocity_m_s,
                   current_A
    [target]       gap_m
    [delay]        model = "none" | "constant" | "uniform" | "can" | "trace";
                   delay_s (constant), min_s/max_s (uniform), load/bitrate/priority/
                   period_s/buffer/hop_latency_s/bit_error_rate/command_frame/
                   jitter_fraction/drift_ppm/traffic_seed (can), file (trace)
    [sensor]       the fields of SensorModel
    [simulation]   duration_s, dt_s, controller_rate_Hz, actuation_delay_s, record_every
    [controller]   name; [controller.params] its parameters

``a2 = "paper"`` draws ``diag(0.03 randi(10), 0.001 randi(20))`` from the seed; the
draw is recorded in :attr:`Scenario.a2_draw` and in every result's metadata.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ._toml import read_toml
from .controllers import Controller, get_controller
from .delay import ConstantDelay, DelayModel, TraceDelay, UniformDelay
from .disturbance import Disturbance
from .engine import RunSpec, TimeGrid
from .errors import MaglevError
from .plants import ElectromagnetParams, PlantModel, StateDelayTerm
from .sensors import SensorModel

__all__ = ["Scenario", "ScenarioError", "load_scenario", "shipped_scenarios", "scenario_path"]


class ScenarioError(MaglevError, ValueError):
    """A scenario file is malformed: the message names the file, the key and the rule."""


_NUM = (int, float)
#: the CAN background traffic's keys of a ``[delay]`` table (magnet and guideway scenarios)
CAN_TRAFFIC_KEYS: dict[str, Any] = {
    "jitter_fraction": (_NUM, (0.0, 0.5)), "drift_ppm": (_NUM, (0.0, 1000.0)),
    "traffic_seed": (int, (0, 2**63 - 1)),  # the scenario seed's range: its default
}
# key -> (types, (lo, hi) or None)
_SCHEMA: dict[str, Any] = {
    "name": (str, None), "title": (str, None), "description": (str, None),
    "seed": (int, (0, 2**63 - 1)),
    "plant": {
        "input": (str, ("current", "current_lag", "voltage")),
        "current_limit_A": (_NUM, (1e-3, 1e4)), "mass_offset_kg": (_NUM, (-1e4, 1e4)),
        "current_lag_s": (_NUM, (1e-7, 10.0)), "chopper_gain_V_per_A": (_NUM, (0.0, 1e6)),
        "voltage_limit_V": (_NUM, (1e-3, 1e5)), "skid_gap_m": (_NUM, (1e-4, 0.1)),
        "rail_gap_m": (_NUM, (0.0, 0.1)), "liftoff_margin_m": (_NUM, (0.0, 0.01)),
        "params": {
            "mass_kg": (_NUM, (1e-3, 1e5)), "coil_resistance_ohm": (_NUM, (1e-6, 1e3)),
            "turns": (_NUM, (1, 1e6)), "pole_width_m": (_NUM, (1e-4, 10.0)),
            "pole_length_m": (_NUM, (1e-4, 10.0)), "target_gap_m": (_NUM, (1e-4, 0.1)),
        },
        "state_delay": {
            "a2": ((str, list), None), "tau_s": (_NUM, (0.0, 1.0)),
            "form": (str, ("deviation", "absolute")),
        },
    },
    "disturbance": {
        "kind": (str, ("none", "paper", "custom")), "scale": (_NUM, (-1e6, 1e6)),
        "amplitude_N": (_NUM, (-1e6, 1e6)), "decay_per_s": (_NUM, (0.0, 1e6)),
        "angular_frequency_rad_s": (_NUM, (-1e6, 1e6)), "phase_rad": (_NUM, (-1e3, 1e3)),
        "step_force_N": (_NUM, (-1e6, 1e6)), "step_time_s": (_NUM, (0.0, 1e6)),
        "mass_step_kg": (_NUM, (-1e4, 1e4)), "mass_step_time_s": (_NUM, (0.0, 1e6)),
    },
    "initial": {
        "start": (str, ("skids", "target", "paper-literal")), "gap_m": (_NUM, (0.0, 0.1)),
        "velocity_m_s": (_NUM, (-10.0, 10.0)), "current_A": (_NUM, (0.0, 1e4)),
    },
    "target": {"gap_m": (_NUM, (1e-4, 0.1))},
    "delay": {
        "model": (str, ("none", "constant", "uniform", "can", "trace")),
        "delay_s": (_NUM, (0.0, 1.0)), "min_s": (_NUM, (0.0, 1.0)), "max_s": (_NUM, (0.0, 1.0)),
        "load": (_NUM, (0.0, 0.999)), "bitrate": ((str, int), None),
        "priority": ((str, int), None), "period_s": (_NUM, (1e-5, 1.0)),
        "buffer": (str, ("overwrite", "fifo")), "hop_latency_s": (_NUM, (0.0, 0.1)),
        "bit_error_rate": (_NUM, (0.0, 0.1)), "file": (str, None),
        "command_frame": (bool, None), **CAN_TRAFFIC_KEYS,
    },
    "sensor": {
        "gap_noise_m": (_NUM, (0.0, 0.01)), "velocity_noise_m_s": (_NUM, (0.0, 10.0)),
        "current_noise_A": (_NUM, (0.0, 100.0)), "gap_step_m": (_NUM, (0.0, 0.01)),
        "velocity_step_m_s": (_NUM, (0.0, 10.0)), "current_step_A": (_NUM, (0.0, 100.0)),
    },
    "simulation": {
        "duration_s": (_NUM, (1e-4, 3600.0)), "dt_s": (_NUM, (1e-8, 1e-2)),
        "controller_rate_Hz": (_NUM, (1.0, 1e7)), "actuation_delay_s": (_NUM, (0.0, 1.0)),
        "record_every": (int, (1, 10**6)),
    },
    "controller": {"name": (str, None), "params": ("any-table", None)},
}


def _validate(data: dict, schema: dict, where: str, path: str) -> None:
    for key, value in data.items():
        full = f"{where}.{key}" if where else key
        if key not in schema:
            allowed = ", ".join(sorted(schema))
            raise ScenarioError(f"{path}: unknown key '{full}'; allowed here: {allowed}")
        rule = schema[key]
        if isinstance(rule, dict):
            if not isinstance(value, dict):
                raise ScenarioError(f"{path}: '{full}' must be a table [{full}]")
            _validate(value, rule, full, path)
            continue
        types, rng = rule
        if types == "any-table":
            if not isinstance(value, dict):
                raise ScenarioError(f"{path}: '{full}' must be a table")
            continue
        if isinstance(value, bool) and bool not in (types if isinstance(types, tuple)
                                                     else (types,)):
            raise ScenarioError(f"{path}: '{full}' must be {_tname(types)}, got {value!r}")
        if not isinstance(value, types):
            raise ScenarioError(f"{path}: '{full}' must be {_tname(types)}, got "
                                f"{type(value).__name__} {value!r}")
        if isinstance(rng, tuple) and rng and isinstance(rng[0], str):
            if value not in rng:
                raise ScenarioError(f"{path}: '{full}' must be one of {rng}, got {value!r}")
        elif rng is not None and isinstance(value, _NUM):
            lo, hi = rng
            if not (lo <= value <= hi):
                raise ScenarioError(f"{path}: '{full}' = {value!r} is out of range "
                                    f"[{lo:g}, {hi:g}]")


def _tname(types) -> str:
    ts = types if isinstance(types, tuple) else (types,)
    if set(ts) == {int, float}:
        return "a number"
    names = {int: "an integer", float: "a number", str: "a string", list: "a list",
             bool: "true/false"}
    return " or ".join(dict.fromkeys(names.get(t, t.__name__) for t in ts))


@dataclass
class Scenario:
    """A validated scenario (see the module docs for the file format).

    Build one with :meth:`from_dict` or :func:`load_scenario`, which validate the data
    and build the plant; the other methods build the run's pieces from ``data``.

    Attributes
    ----------
    name : str
        The scenario's name (key ``name``).
    data : dict
        The scenario's tables as read from the file (validated by :meth:`from_dict`).
    path : str
        The file it came from; ``"<dict>"`` for data given directly.
    title : str
        Title (key ``title``; :meth:`from_dict` defaults it to the name).
    description : str
        Description (key ``description``), stripped.
    seed : int
        Seeds the A2 draw, the sensor noise, random delays and the CAN traffic (>= 0).
    a2_draw : tuple of int or None
        ``(randi(10), randi(20))`` of the ``a2 = "paper"`` draw; None without one.
    plant : PlantModel
        The plant built from the ``[plant]`` and ``[disturbance]`` tables.
    """

    name: str
    data: dict[str, Any]
    path: str = "<dict>"
    title: str = ""
    description: str = ""
    seed: int = 0
    a2_draw: tuple[int, int] | None = None
    plant: PlantModel = field(default_factory=PlantModel)

    @classmethod
    def from_dict(cls, data: dict[str, Any], path: str = "<dict>") -> Scenario:
        """A scenario from its tables, validated against the file format.

        Checks every key's type and range, builds the plant, the time grid, the delay
        model, the initial state and (if the data names one) the controller, so that a
        malformed file fails here.

        Parameters
        ----------
        data : dict
            The scenario's tables, as read from a TOML file (``name`` is required).
        path : str, default "<dict>"
            Where the data came from: named in error messages; a relative
            ``delay.file`` is read relative to its directory.

        Returns
        -------
        Scenario
            The validated scenario.

        Raises
        ------
        ScenarioError
            When a key is unknown, missing, of the wrong type or out of range, or the
            settings are rejected by the model they build.
        """
        _validate(data, _SCHEMA, "", path)
        if "name" not in data:
            raise ScenarioError(f"{path}: missing required key 'name'")
        sc = cls(name=data["name"], data=data, path=path, title=data.get("title", data["name"]),
                 description=data.get("description", "").strip(), seed=int(data.get("seed", 0)))
        try:
            sc.plant = sc._build_plant()
            sc.grid()
            sc.delay_model()
            sc.initial_state()
            if "controller" in data:
                sc.controller()
        except ScenarioError:
            raise
        except (MaglevError, ValueError, TypeError, KeyError) as exc:
            # e.g. an unknown controller name (UnknownNameError is a KeyError): the file's
            # fault, reported as such
            msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
            raise ScenarioError(f"{path}: {msg}") from exc
        return sc

    # ---- builders ------------------------------------------------------------------
    def _build_plant(self) -> PlantModel:
        pd = dict(self.data.get("plant", {}))
        params = ElectromagnetParams(**pd.pop("params", {}))
        sd = pd.pop("state_delay", None)
        state_delay = StateDelayTerm()
        if sd is not None:
            tau = float(sd.get("tau_s", 0.0))
            form = sd.get("form", "deviation")
            a2 = sd.get("a2", "paper")
            if a2 == "paper":
                rng = np.random.default_rng([self.seed, 17])
                a, b = int(rng.integers(1, 11)), int(rng.integers(1, 21))
                self.a2_draw = (a, b)
                state_delay = StateDelayTerm(((0.03 * a, 0.0), (0.0, 0.001 * b)), tau, form)
            elif isinstance(a2, str):
                raise ScenarioError(f"{self.path}: 'plant.state_delay.a2' must be \"paper\" or "
                                    f"a 2x2 list, got {a2!r}")
            else:
                state_delay = StateDelayTerm(tuple(tuple(r) for r in a2), tau, form)
        return PlantModel(params=params, disturbance=self._disturbance(),
                          state_delay=state_delay, **pd)

    def _disturbance(self) -> Disturbance:
        d = dict(self.data.get("disturbance", {}))
        kind = d.pop("kind", "custom" if d else "none")
        if kind == "none":
            if d:
                raise ScenarioError(f"{self.path}: disturbance kind 'none' takes no other keys, "
                                    f"got {sorted(d)}")
            return Disturbance()
        if kind == "paper":
            extra = set(d) - {"scale"}
            if extra:
                raise ScenarioError(f"{self.path}: disturbance kind 'paper' takes only 'scale', "
                                    f"got {sorted(extra)}")
            return Disturbance.paper(scale=float(d.get("scale", 1.0)))
        if "scale" in d:
            raise ScenarioError(f"{self.path}: 'disturbance.scale' goes with kind = \"paper\"")
        return Disturbance(**d)

    def grid(self, **overrides: Any) -> TimeGrid:
        """The time grid of the ``[simulation]`` table.

        Parameters
        ----------
        **overrides
            :class:`~maglev_control.engine.TimeGrid` fields that replace the file's
            (e.g. ``duration_s`` [s]).

        Returns
        -------
        TimeGrid
            The grid (defaults of :class:`~maglev_control.engine.TimeGrid` for keys not
            given).
        """
        sim = dict(self.data.get("simulation", {}))
        sim.update(overrides)
        return TimeGrid(**sim)

    def delay_model(self) -> DelayModel:
        """The measurement delay model of the ``[delay]`` table.

        ``none`` (default) and ``constant`` give a
        :class:`~maglev_control.delay.ConstantDelay`, ``uniform`` a
        :class:`~maglev_control.delay.UniformDelay`, ``trace`` a
        :class:`~maglev_control.delay.TraceDelay` (a relative file is read relative to
        the scenario file), ``can`` a :class:`~maglev_control.canbus.CanBusDelay` whose
        background traffic is seeded by ``traffic_seed``, default :attr:`seed`.

        Returns
        -------
        DelayModel
            The delay model.

        Raises
        ------
        ScenarioError
            When the table has keys its model does not take, or ``trace`` has no file.
        """
        d = dict(self.data.get("delay", {}))
        model = d.pop("model", "none")
        allowed = {"none": set(), "constant": {"delay_s"}, "uniform": {"min_s", "max_s"},
                   "can": {"load", "bitrate", "priority", "period_s", "buffer",
                           "hop_latency_s", "bit_error_rate", "command_frame",
                           *CAN_TRAFFIC_KEYS},
                   "trace": {"file"}}[model]
        extra = set(d) - allowed
        if extra:
            raise ScenarioError(f"{self.path}: delay model '{model}' does not take "
                                f"{sorted(extra)}; it takes {sorted(allowed) or 'no keys'}")
        if model == "none":
            return ConstantDelay(0.0)
        if model == "constant":
            return ConstantDelay(d.get("delay_s", 0.0))
        if model == "uniform":
            return UniformDelay(d.get("min_s", 0.0), d.get("max_s", 0.0))
        if model == "trace":
            if "file" not in d:
                raise ScenarioError(f"{self.path}: delay model 'trace' needs 'delay.file'")
            f = Path(d["file"])
            if not f.is_absolute() and self.path not in ("<dict>",):
                f = Path(self.path).parent / f
            return TraceDelay(f)
        from .canbus import CanBusDelay

        return CanBusDelay(**{"traffic_seed": self.seed, **d})

    def initial_state(self) -> np.ndarray:
        """The initial state of the ``[initial]`` table (default: on the skids, at rest).

        Returns
        -------
        numpy.ndarray
            ``(gap_m, velocity_m_s, current_A)`` per point, from
            :meth:`maglev_control.plants.PlantModel.initial_state`.

        Raises
        ------
        ScenarioError
            When both ``start`` and ``gap_m`` are given.
        """
        ini = self.data.get("initial", {})
        start = ini.get("gap_m", ini.get("start", "skids"))
        if "gap_m" in ini and "start" in ini:
            raise ScenarioError(f"{self.path}: give 'initial.start' or 'initial.gap_m', not both")
        return self.plant.initial_state(start, velocity_m_s=ini.get("velocity_m_s", 0.0),
                                        current_A=ini.get("current_A", 0.0))

    def sensor(self) -> SensorModel:
        """The sensor model of the ``[sensor]`` table (default: ideal).

        Returns
        -------
        SensorModel
            The sensor model.
        """
        return SensorModel(**self.data.get("sensor", {}))

    def controller(self, name: str | None = None, **params: Any) -> Controller:
        """The scenario's controller (``params`` override the file's), or ``name``
        with ``params`` instead.

        Parameters
        ----------
        name : str, optional
            A registered controller name (e.g. ``"pid"``) to use instead of the file's
            ``[controller]``; the file's parameters are then not used.
        **params
            Controller parameters (override the file's ``[controller.params]``).

        Returns
        -------
        Controller
            The controller.

        Raises
        ------
        ScenarioError
            When no ``name`` is given and the file names no controller.
        """
        if name is not None:
            return get_controller(name, **params)
        c = self.data.get("controller", {})
        if "name" not in c:
            raise ScenarioError(f"{self.path}: no [controller] name given")
        return get_controller(c["name"], **{**c.get("params", {}), **params})

    def run_spec(self, controller: Controller | None = None, seed: int | None = None) -> RunSpec:
        """The RunSpec of this scenario (controller from the file unless given).

        Parameters
        ----------
        controller : Controller, optional
            The controller; default: :meth:`controller` (the file's).
        seed : int, optional
            The run's seed (sensor noise, random delay draws); default: :attr:`seed`.

        Returns
        -------
        RunSpec
            Plant, initial state, target gap (``[target] gap_m`` or the plant's), delay
            model, sensor and seed of the scenario.
        """
        tg = self.data.get("target", {}).get("gap_m")
        return RunSpec(controller=controller or self.controller(), plant=self.plant,
                       initial_state=self.initial_state(), target_gap_m=tg,
                       delay=self.delay_model(), sensor=self.sensor(),
                       seed=self.seed if seed is None else seed)

    def describe(self) -> dict[str, Any]:
        """The scenario's identity for result metadata.

        Returns
        -------
        dict
            ``name``, ``title``, ``file``, ``seed`` and ``a2_draw`` (None, or the two
            ``randi`` draws and the resulting ``A2`` [1/s]).
        """
        return {"name": self.name, "title": self.title, "file": self.path, "seed": self.seed,
                "a2_draw": None if self.a2_draw is None else
                {"randi10": self.a2_draw[0], "randi20": self.a2_draw[1],
                 "A2": [[round(v, 12) for v in row] for row in self.plant.state_delay.a2]}}


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (a path, or the name of a shipped scenario).

    Parameters
    ----------
    path : str or pathlib.Path
        A TOML file, or the name of a shipped scenario (e.g. ``"case1"``, see
        :func:`shipped_scenarios`), used when no such file exists and the name has no
        suffix.

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    ScenarioError
        When the file is unknown, not valid TOML, or not a valid scenario.
    """
    return load_file(path, Scenario.from_dict, "maglev_control.scenarios", "scenario")


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package.

    Returns
    -------
    list of str
        Sorted names (file stems), each accepted by :func:`load_scenario`.
    """
    return shipped_in("maglev_control.scenarios")


def scenario_path(name: str) -> Path:
    """Path of a shipped scenario.

    Parameters
    ----------
    name : str
        Name of the shipped scenario (without ``.toml``).

    Returns
    -------
    pathlib.Path
        Path of its TOML file.

    Raises
    ------
    ScenarioError
        When no such scenario is shipped (the message lists the shipped ones).
    """
    return shipped_path("maglev_control.scenarios", name, "scenario")


# ---- shipped files of any scenario kind (also guideway.scenario's) --------------------
def shipped_in(package: str) -> list[str]:
    """Names of the ``.toml`` files shipped in ``package``."""
    root = resources.files(package)
    return sorted(f.name[:-5] for f in root.iterdir() if f.name.endswith(".toml"))


def shipped_path(package: str, name: str, what: str) -> Path:
    """Path of the shipped ``name.toml`` of ``package``; a :class:`ScenarioError` naming
    the shipped ones when there is none."""
    p = Path(str(resources.files(package).joinpath(f"{name}.toml")))
    if not p.exists():
        raise ScenarioError(f"no shipped {what} {name!r}; shipped: "
                            f"{', '.join(shipped_in(package))}")
    return p


def load_file(path: str | Path, from_dict, package: str, what: str):
    """Read a TOML file (a path, or the name of one shipped in ``package``) and build it
    with ``from_dict(data, path)``."""
    p = Path(path)
    if not p.exists() and not p.suffix:
        p = shipped_path(package, str(path), what)
    data = read_toml(p, ScenarioError, what, f"; shipped: {', '.join(shipped_in(package))}")
    try:
        return from_dict(data, str(p))
    except RecursionError:
        raise ScenarioError(f"{p}: nested too deeply") from None
