"""Monte Carlo sweeps: distributions over parameters, a resumable store, three executors.

A sweep file (TOML)::

    name = "arc-robustness"
    scenario = "case1"        # a shipped scenario name or a path: the base of every run
    controller = "arc"        # optional: override the scenario's controller
    runs = 500
    seed = 1
    duration_s = 3.0          # optional: override the scenario's duration
    record_every = 10         # optional: record one controller tick in N (speed; the
                              #   chattering figure then sees up to rate / (2 N))
    failure_sse_m = 5e-4      # optional: a completed run with a larger steady-state
                              #   error also counts as a failure (default: only contact)

    [params.mass_offset_kg]   dist = "uniform", low = -20.0, high = 20.0
    [params.bus_load]         dist = "uniform", low = 0.3, high = 0.9      # CAN delay
    [params.delay_s]          dist = "uniform", low = 0.0, high = 0.01     # constant delay
    [params.gap_noise_m]      dist = "normal", mean = 1e-5, std = 3e-6, min = 0.0
    [params.a2]               dist = "paper"          # diag(0.03 randi(10), 0.001 randi(20))
    [params.traffic_seed]     dist = "integers", low = 0, high = 999   # CAN background set
    [params."controller.xi"]  dist = "loguniform", low = 10.0, high = 200.0

Distributions: ``uniform`` (low, high), ``loguniform`` (low, high > 0), ``normal``
(mean, std, optional min/max clipping), ``integers`` (integers low .. high, both
included), ``choice`` (values), ``constant`` (value) and ``paper`` (for ``a2`` only).
Parameters: ``mass_offset_kg``, ``bus_load``, ``delay_s``, ``delay_min_s``/``delay_max_s``
(a uniform per-sample delay range; give both), ``gap_noise_m``, ``velocity_noise_m_s``,
``current_noise_A``, ``a2``, ``traffic_seed`` (the CAN bus's background message set:
periods, phases and clock drifts; an integer distribution, with a CAN delay) and
``controller.<name>`` for any controller parameter.

Run ``k`` draws its parameters from ``numpy.random.default_rng([seed, k])`` and is
simulated with seed ``seed + k``: its numbers depend on nothing but the file and
``k``, so every executor (in-process batches, local processes, a Dask cluster)
gives identical results, and an interrupted sweep resumes exactly. Results go to
an SQLite store keyed by run index, one transaction per finished block; a resumed
sweep computes only the missing runs and refuses a store made by another sweep (the
store's digest covers the sweep file, the resolved base scenario and the package
version), a damaged or empty store (saying what can still be read), and a store another
sweep process holds (a lock file beside it).

Every value is validated when the file loads: numbers are finite numbers (not
booleans) within the scenario schema's ranges, and every distribution's whole range
(a normal's mean +- 6 std, within its min and max) must lie inside the range of its
parameter, and the run must build at both ends of it, before any run starts.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import sqlite3
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import metrics
from ._toml import read_toml
from .engine.result import json_safe
from .errors import MaglevError
from .scenario import _SCHEMA, load_scenario

__all__ = ["SweepError", "Sweep", "load_sweep", "run_sweep", "SweepStore", "summarize",
           "wilson_interval", "write_runs_csv"]

_PARAMS = {"mass_offset_kg", "bus_load", "delay_s", "delay_min_s", "delay_max_s",
           "gap_noise_m", "velocity_noise_m_s", "current_noise_A", "a2", "traffic_seed"}
_DISTS = {"uniform": {"low", "high"}, "loguniform": {"low", "high"},
          "normal": {"mean", "std", "min", "max"}, "integers": {"low", "high"},
          "choice": {"values"},
          "constant": {"value"}, "paper": set()}
_TOP = {"name", "scenario", "controller", "runs", "seed", "duration_s", "params",
        "failure_sse_m", "description", "record_every"}
_METRIC_KEYS = ("status", "settling_time_s", "overshoot_percent", "steady_state_error_m",
                "max_error_after_settling_m", "iae_m_s", "peak_current_A", "rms_current_A",
                "chattering_hf_rms_A", "lost_at_s")


class SweepError(MaglevError, ValueError):
    """A sweep file or store is malformed: the message names the file and the key."""


#: where each physical parameter a sweep draws stands in the scenario schema: its range
#: is the schema's (one table of ranges for both file kinds)
_SCHEMA_KEYS = {"mass_offset_kg": ("plant", "mass_offset_kg"), "bus_load": ("delay", "load"),
                "delay_s": ("delay", "delay_s"), "delay_min_s": ("delay", "min_s"),
                "delay_max_s": ("delay", "max_s"), "gap_noise_m": ("sensor", "gap_noise_m"),
                "velocity_noise_m_s": ("sensor", "velocity_noise_m_s"),
                "current_noise_A": ("sensor", "current_noise_A"),
                "traffic_seed": ("delay", "traffic_seed")}
#: parameters that take integers only (and so only the integer distributions)
_INTEGER_PARAMS = {"traffic_seed"}
_RANGES = {name: _SCHEMA[a][b][1] for name, (a, b) in _SCHEMA_KEYS.items()}
#: controller parameters have no schema range: finite and at most this in magnitude (the
#: controller's own validation then decides)
_CONTROLLER_BOUND = 1e12
#: a normal draw's support for the range check: mean +- this many std (within min, max)
_NORMAL_SIGMAS = 6.0


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(path: str, key: str, v: Any, lo: float, hi: float, *, integer: bool = False,
            lo_open: bool = False) -> Any:
    """``v`` if it is a finite number (an integer with ``integer``) in [lo, hi] (lo
    excluded with ``lo_open``), else a SweepError naming the key and the range."""
    kind = "an integer" if integer else "a number"
    if not (isinstance(v, int) if integer else _is_number(v)) or isinstance(v, bool):
        raise SweepError(f"{path}: '{key}' must be {kind}, got {type(v).__name__} {v!r}")
    left = "(" if lo_open else "["
    if not (math.isfinite(v) and (lo < v if lo_open else lo <= v) and v <= hi):
        raise SweepError(f"{path}: '{key}' = {v!r} is out of range {left}{lo:g}, {hi:g}]")
    return v


def _support(spec: dict[str, Any]) -> tuple[float, float] | None:
    """Smallest and largest value a distribution draws (normal: within 6 std), or None
    for a non-numeric choice or constant. Integers stay integers (compared exactly with
    a range's bounds: ``float(2**63 - 1)`` is ``2**63``)."""
    d = spec["dist"]
    if d == "integers":
        return spec["low"], spec["high"]
    if d in ("uniform", "loguniform"):
        return float(spec["low"]), float(spec["high"])
    if d == "normal":
        m, sd = float(spec["mean"]), float(spec["std"])
        return (max(spec.get("min", -math.inf), m - _NORMAL_SIGMAS * sd),
                min(spec.get("max", math.inf), m + _NORMAL_SIGMAS * sd))
    vals = spec["values"] if d == "choice" else [spec["value"]] if d == "constant" else []
    if vals and all(_is_number(v) for v in vals):
        if all(isinstance(v, int) for v in vals):
            return min(vals), max(vals)
        return float(min(vals)), float(max(vals))
    return None


@dataclass(frozen=True)
class Sweep:
    """A validated sweep (see the module docs).

    Build one with :func:`load_sweep` or :meth:`Sweep.from_dict`, which validate every
    value and compute the digest; the constructor itself checks nothing.

    Parameters
    ----------
    name : str
        Name of the sweep (the file's ``name``).
    scenario : str
        Base scenario of every run: a shipped scenario name or a scenario file's path.
    controller : str or None
        Controller name that overrides the scenario's; None: the scenario's controller.
    runs : int
        Number of runs, in [1, 10000000].
    seed : int
        Base seed, in [0, 2**63 - 1]: run ``k`` draws from
        ``numpy.random.default_rng([seed, k])`` and is simulated with seed ``seed + k``.
    params : dict of str to dict
        Distribution of each drawn parameter: ``{name: {"dist": ..., <its keys>}}``.
    duration_s : float or None, optional
        Simulated duration of every run [s]; None (default): the scenario's.
    failure_sse_m : float or None, optional
        Steady-state error [m], in (0, 0.1], above which a completed run also counts
        as failed; None (default): only a run that does not complete fails.
    record_every : int or None, optional
        Record one controller tick in N; None (default): the scenario's setting.
    path : str, optional
        Where the sweep came from, used in error messages (default ``"<dict>"``).
    digest : str, optional
        SHA-1 hex digest of the sweep table, the resolved base scenario and the package
        version, which keys a :class:`SweepStore` (default ``""``).
    """

    name: str
    scenario: str
    controller: str | None
    runs: int
    seed: int
    params: dict[str, dict[str, Any]]
    duration_s: float | None = None
    failure_sse_m: float | None = None
    record_every: int | None = None
    path: str = "<dict>"
    digest: str = ""

    @classmethod
    def from_dict(cls, data: dict[str, Any], path: str = "<dict>") -> Sweep:
        """Validate a sweep table (a parsed sweep file) and build the sweep.

        Checks every key, value and distribution range (see the module docs), loads the
        base scenario and builds run 0 and every parameter at both ends of its range.

        Parameters
        ----------
        data : dict
            The sweep table, with the keys of a sweep file.
        path : str, optional
            Name of the source, used in error messages (default ``"<dict>"``).

        Returns
        -------
        Sweep
            The validated sweep, with its store digest.

        Raises
        ------
        SweepError
            A key is unknown or missing, a value is of the wrong type or out of range, or
            the base scenario or a run cannot be built.
        """
        for k in data:
            if k not in _TOP:
                raise SweepError(f"{path}: unknown key '{k}'; allowed: {', '.join(sorted(_TOP))}")
        for k in ("name", "scenario", "runs"):
            if k not in data:
                raise SweepError(f"{path}: missing required key '{k}'")
        for k in ("name", "scenario"):
            if not isinstance(data[k], str) or not data[k].strip():
                raise SweepError(f"{path}: '{k}' must be a non-empty string, got {data[k]!r}")
        for k in ("controller", "description"):
            if k in data and not isinstance(data[k], str):
                raise SweepError(f"{path}: '{k}' must be a string, got {data[k]!r}")
        runs = data["runs"]
        if not isinstance(runs, int) or isinstance(runs, bool) or not 1 <= runs <= 10_000_000:
            raise SweepError(f"{path}: 'runs' must be an integer in [1, 10000000], got {runs!r}")
        seed = _number(path, "seed", data.get("seed", 0), 0, 2**63 - 1, integer=True)
        sim = _SCHEMA["simulation"]  # the scenario schema's ranges
        if "duration_s" in data:
            _number(path, "duration_s", data["duration_s"], *sim["duration_s"][1])
        if "record_every" in data:
            _number(path, "record_every", data["record_every"], *sim["record_every"][1],
                    integer=True)
        if "failure_sse_m" in data:  # a steady-state error above it fails a run
            _number(path, "failure_sse_m", data["failure_sse_m"], 0.0, 0.1, lo_open=True)
        params = data.get("params", {})
        if not isinstance(params, dict):
            raise SweepError(f"{path}: 'params' must be a table")
        for name, spec in params.items():
            where = f"params.{name}"
            if name not in _PARAMS and not name.startswith("controller."):
                raise SweepError(f"{path}: unknown parameter '{where}'; allowed: "
                                 f"{', '.join(sorted(_PARAMS))} or controller.<name>")
            if not isinstance(spec, dict) or "dist" not in spec:
                raise SweepError(f"{path}: '{where}' must be a table with a 'dist' key")
            dist = spec["dist"]
            if not isinstance(dist, str) or dist not in _DISTS:
                raise SweepError(f"{path}: '{where}.dist' must be one of {sorted(_DISTS)}, "
                                 f"got {dist!r}")
            extra = set(spec) - {"dist"} - _DISTS[dist]
            if extra:
                raise SweepError(f"{path}: '{where}' ({dist}) does not take {sorted(extra)}")
            need = {"uniform": {"low", "high"}, "loguniform": {"low", "high"},
                    "normal": {"mean", "std"}, "integers": {"low", "high"},
                    "choice": {"values"},
                    "constant": {"value"}, "paper": set()}[dist]
            missing = need - set(spec)
            if missing:
                raise SweepError(f"{path}: '{where}' ({dist}) needs {sorted(missing)}")
            physical = name in _RANGES
            for key in sorted(set(spec) - {"dist", "values", "value"}):
                _number(path, f"{where}.{key}", spec[key], -math.inf, math.inf)
            if dist == "choice":
                vals = spec["values"]
                if not isinstance(vals, list) or not vals:
                    raise SweepError(f"{path}: '{where}.values' must be a non-empty list")
                for v in vals:  # numbers, or for a controller option strings/booleans
                    if physical or _is_number(v):
                        _number(path, f"{where}.values", v, -math.inf, math.inf)
                    elif not isinstance(v, (str, bool)):
                        raise SweepError(f"{path}: '{where}.values' holds {v!r}")
            if dist == "constant":
                v = spec["value"]
                if physical or _is_number(v):
                    _number(path, f"{where}.value", v, -math.inf, math.inf)
                elif not isinstance(v, (str, bool)):
                    raise SweepError(f"{path}: '{where}.value' must be a number, a string or "
                                     f"true/false, got {v!r}")
            integer = name in _INTEGER_PARAMS
            if integer and dist not in ("integers", "choice", "constant"):
                raise SweepError(f"{path}: '{where}' takes an integer distribution "
                                 f"('integers', 'choice' or 'constant'), got {dist!r}")
            if dist == "integers" or integer:
                for key in ("low", "high", "value"):
                    if key in spec:
                        _number(path, f"{where}.{key}", spec[key], -math.inf, math.inf,
                                integer=True)
                for v in spec.get("values", []):
                    _number(path, f"{where}.values", v, -math.inf, math.inf, integer=True)
            if dist in ("uniform", "loguniform", "integers") \
                    and not spec["low"] <= spec["high"]:
                raise SweepError(f"{path}: '{where}': low ({spec['low']}) must be <= high "
                                 f"({spec['high']})")
            if dist == "loguniform" and spec["low"] <= 0:
                raise SweepError(f"{path}: '{where}': loguniform needs low > 0")
            if dist == "normal" and spec["std"] < 0:
                raise SweepError(f"{path}: '{where}': std must be >= 0")
            if dist == "normal" and spec.get("min", -math.inf) > spec.get("max", math.inf):
                raise SweepError(f"{path}: '{where}': min ({spec['min']}) must be <= max "
                                 f"({spec['max']})")
            if (dist == "paper") != (name == "a2"):
                raise SweepError(f"{path}: '{where}': dist 'paper' is for 'a2' only, and 'a2' "
                                 f"takes only dist 'paper'")
            sup = _support(spec)
            if sup is not None:  # every value the distribution can draw, before any run
                lo, hi = _RANGES.get(name, (-_CONTROLLER_BOUND, _CONTROLLER_BOUND))
                if not (lo <= sup[0] and sup[1] <= hi):
                    how = (f" (a normal is checked at mean +- {_NORMAL_SIGMAS:g} std: give "
                           f"min and max)" if dist == "normal" else "")
                    raise SweepError(f"{path}: '{where}' draws values in [{sup[0]:g}, "
                                     f"{sup[1]:g}], outside the allowed [{lo:g}, {hi:g}]{how}")
        if ("delay_min_s" in params) != ("delay_max_s" in params):
            raise SweepError(f"{path}: give both params.delay_min_s and params.delay_max_s")
        exclusive = [p for p in ("bus_load", "delay_s", "delay_min_s") if p in params]
        if len(exclusive) > 1:
            raise SweepError(f"{path}: {exclusive} each set the delay model: choose one")
        if "traffic_seed" in params and ("delay_s" in params or "delay_min_s" in params):
            raise SweepError(f"{path}: params.traffic_seed is the CAN bus's: it does not go "
                             f"with {exclusive[0]}")
        try:
            base = load_scenario(str(data["scenario"]))
        except (MaglevError, ValueError) as exc:
            raise SweepError(f"{path}: scenario: {exc}") from exc
        sw = cls(name=str(data["name"]), scenario=str(data["scenario"]),
                 controller=data.get("controller"), runs=runs, seed=seed, params=params,
                 duration_s=data.get("duration_s"), failure_sse_m=data.get("failure_sse_m"),
                 record_every=data.get("record_every"), path=path)
        # the base scenario, one draw and every parameter at the ends of its range must
        # build (a mass offset that makes the mass negative, a gain the law refuses)
        p0 = sw.draw(0)
        trials = [("run 0", p0)]
        for name, spec in params.items():
            sup = _support(spec)
            if sup is not None:
                ends = [int(v) for v in sup] if name in _INTEGER_PARAMS else sup
                trials += [(f"params.{name} = {v:g}", {**p0, name: v}) for v in ends]
        for what, p in trials:
            try:
                run = sw.build_from(p, base)
            except SweepError:
                raise
            except (MaglevError, ValueError, TypeError) as exc:
                raise SweepError(f"{path}: with {what}: {exc}") from exc
            if what == "run 0":
                delays = [d.describe() for d in run.delays]
        # the store's key: the sweep file, the resolved base scenario, run 0's delay models
        # as resolved (their defaults included: a default changed between a run and
        # --resume would mix two bus models) and the package version (a scenario edited
        # between a run and --resume would mix two models)
        digest = hashlib.sha1(json.dumps(
            {"sweep": data, "scenario": base.data, "delays": delays, "version": _version()},
            sort_keys=True, default=str).encode()).hexdigest()
        return replace(sw, digest=digest)

    # ---- one run ------------------------------------------------------------------------
    def draw(self, k: int) -> dict[str, Any]:
        """The parameters of run ``k`` (a pure function of the file and ``k``).

        Parameters
        ----------
        k : int
            Run index (draws from ``numpy.random.default_rng([seed, k])``).

        Returns
        -------
        dict of str to Any
            The drawn value of each parameter, by name: a float, an int (``integers``),
            a ``choice`` or ``constant`` value, or ``[a, b]`` (two integers) for ``a2``.
        """
        rng = np.random.default_rng([self.seed, int(k)])
        out: dict[str, Any] = {}
        for name in sorted(self.params):
            spec = self.params[name]
            d = spec["dist"]
            if d == "uniform":
                v = float(rng.uniform(spec["low"], spec["high"]))
            elif d == "loguniform":
                v = float(math.exp(rng.uniform(math.log(spec["low"]), math.log(spec["high"]))))
            elif d == "normal":
                v = float(rng.normal(spec["mean"], spec["std"]))
                v = min(max(v, spec.get("min", -math.inf)), spec.get("max", math.inf))
            elif d == "integers":
                v = int(rng.integers(spec["low"], spec["high"], endpoint=True))
            elif d == "choice":
                v = spec["values"][int(rng.integers(0, len(spec["values"])))]
            elif d == "constant":
                v = spec["value"]
            else:  # paper A2
                v = [int(rng.integers(1, 11)), int(rng.integers(1, 21))]
            out[name] = v
        return out

    def _base(self):
        return load_scenario(self.scenario)

    def grid(self):
        """The time grid of every run.

        Returns
        -------
        TimeGrid
            The base scenario's grid with the sweep's ``duration_s`` and
            ``record_every``, where set.
        """
        over = {}
        if self.duration_s is not None:
            over["duration_s"] = self.duration_s
        if self.record_every is not None:
            over["record_every"] = self.record_every
        return self._base().grid(**over)

    def build(self, k: int, base=None):
        """RunSpec of run ``k``: its drawn parameters, simulated with seed ``seed + k``.

        Parameters
        ----------
        k : int
            Run index.
        base : Scenario, optional
            The loaded base scenario (saves loading it again); default: load
            ``self.scenario``.

        Returns
        -------
        RunSpec
            The run, for :func:`maglev_control.engine.simulate_batch`.
        """
        return self.build_from(self.draw(k), base, seed=self.seed + int(k))

    def build_from(self, p: dict[str, Any], base=None, seed: int | None = None):
        """RunSpec with the drawn parameters ``p``.

        Parameters
        ----------
        p : dict of str to Any
            Parameter values by name, as :meth:`draw` returns them.
        base : Scenario, optional
            The loaded base scenario; default: load ``self.scenario``.
        seed : int, optional
            Seed of the run; default: ``self.seed``.

        Returns
        -------
        RunSpec
            The base scenario's run with the values of ``p`` applied.

        Raises
        ------
        SweepError
            Neither the sweep nor the scenario names a controller.
        """
        from .canbus import CanBusDelay
        from .delay import ConstantDelay, UniformDelay
        from .plants import StateDelayTerm

        sc = base or self._base()
        plant = sc.plant
        if "mass_offset_kg" in p:
            plant = replace(plant, mass_offset_kg=p["mass_offset_kg"])
        if "a2" in p:
            a, b = p["a2"]
            tau = plant.state_delay.tau_s or 1e-3
            plant = replace(plant, state_delay=StateDelayTerm(((0.03 * a, 0.0),
                                                               (0.0, 0.001 * b)), tau,
                                                              plant.state_delay.form))
        cparams = {n.split(".", 1)[1]: v for n, v in p.items() if n.startswith("controller.")}
        if self.controller is not None:
            base_params = (sc.data.get("controller", {}).get("params", {})
                           if sc.data.get("controller", {}).get("name") == self.controller
                           else {})
            ctrl = sc.controller(self.controller, **{**base_params, **cparams})
        else:
            c = sc.data.get("controller", {})
            ctrl = sc.controller(c.get("name"), **{**c.get("params", {}), **cparams}) \
                if "name" in c else None
            if ctrl is None:
                raise SweepError(f"{self.path}: the scenario has no controller; set 'controller'")
        delay = sc.delay_model()
        if "bus_load" in p:
            # every other setting of the scenario's bus stays (a default bus otherwise)
            delay = (delay if isinstance(delay, CanBusDelay)
                     else CanBusDelay(traffic_seed=sc.seed)).replace(load=p["bus_load"])
        if "traffic_seed" in p:
            if not isinstance(delay, CanBusDelay):
                raise SweepError(f"{self.path}: params.traffic_seed needs a CAN delay: the "
                                 f"scenario's delay model 'can', or params.bus_load")
            delay = delay.replace(traffic_seed=p["traffic_seed"])
        if "delay_s" in p:
            delay = ConstantDelay(p["delay_s"])
        if "delay_min_s" in p:
            lo, hi = sorted((p["delay_min_s"], p["delay_max_s"]))
            delay = UniformDelay(lo, hi)
        sensor = sc.sensor()
        noise = {f: p[f] for f in ("gap_noise_m", "velocity_noise_m_s", "current_noise_A")
                 if f in p}
        if noise:
            sensor = replace(sensor, **noise)
        from .engine import RunSpec

        tg = sc.data.get("target", {}).get("gap_m")
        return RunSpec(controller=ctrl, plant=plant, initial_state=sc.initial_state(),
                       target_gap_m=tg, delay=delay, sensor=sensor,
                       seed=self.seed if seed is None else seed)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("maglev-control")
    except PackageNotFoundError:  # pragma: no cover - a source tree without metadata
        return "unknown"


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file (TOML; see the module docs).

    Parameters
    ----------
    path : str or pathlib.Path
        Path of the sweep file.

    Returns
    -------
    Sweep
        The validated sweep.

    Raises
    ------
    SweepError
        The file cannot be read, is not valid TOML or is not a valid sweep.
    """
    p = Path(path)
    data = read_toml(p, SweepError, "sweep")
    try:
        return Sweep.from_dict(data, str(p))
    except RecursionError:
        raise SweepError(f"{p}: nested too deeply") from None


# ---- executing blocks ---------------------------------------------------------------------
def run_block(sweep: Sweep, indices: list[int]) -> list[tuple[int, dict, dict]]:
    """Simulate runs ``indices``; return ``(k, params, metrics)`` rows (any process).

    Parameters
    ----------
    sweep : Sweep
        The sweep.
    indices : list of int
        Run indices to simulate, in one batch.

    Returns
    -------
    list of tuple
        One ``(k, params, metrics)`` per run, in the order of ``indices``: the drawn
        parameters and the metrics of the store (with ``failed``), JSON-safe.
    """
    from .engine import simulate_batch

    base = sweep._base()
    grid = sweep.grid()
    specs = [sweep.build(k, base) for k in indices]
    res = simulate_batch(specs, grid)
    rows = []
    for k, r in zip(indices, res, strict=True):
        m = metrics.performance_metrics(r)
        row = {key: m[key] for key in _METRIC_KEYS}
        row["failed"] = _failed(sweep, m)
        rows.append((k, sweep.draw(k), json_safe(row)))
    return rows


def _failed(sweep: Sweep, m: dict) -> bool:
    if m["status"] != "completed":
        return True
    if sweep.failure_sse_m is not None and not (m["steady_state_error_m"] <= sweep.failure_sse_m):
        return True
    return False


class SweepStore:
    """SQLite store of a sweep's results, keyed by run index.

    Opening it takes a lock file beside it (``<name>.lock``): one process per store.

    Parameters
    ----------
    path : str or pathlib.Path
        Path of the SQLite file (created when it does not exist).
    sweep : Sweep
        The sweep; its digest is stored with a new store and must match an existing one.
    resume : bool
        Open an existing store; False: an existing file is an error.

    Raises
    ------
    SweepError
        The file exists without ``resume``, is empty, unreadable or holds another sweep's
        results, or another process holds the store.
    """

    def __init__(self, path: str | Path, sweep: Sweep, resume: bool) -> None:
        self.path = Path(path)
        exists = self.path.exists()
        if exists and not resume:
            raise SweepError(f"{self.path} exists: use --resume to continue it, or another "
                             f"output directory")
        if exists and self.path.stat().st_size == 0:
            raise SweepError(f"{self.path} is empty (0 bytes): no results to resume; move it "
                             f"away (or delete it) to start the sweep afresh")
        self._lock = None
        try:
            self.db = sqlite3.connect(self.path)
            self._take_lock()
            self._open(sweep)
        except sqlite3.DatabaseError as exc:
            self.close()
            raise SweepError(self._corrupt(exc)) from None
        except SweepError:  # refused (another sweep's store, or in use): let go of it
            if self._lock is not None:
                self.close()
            raise

    def _take_lock(self) -> None:
        """One process per store: a second ``--resume`` on the same output would compute
        the same blocks again."""
        import fcntl

        self._lock = open(self.path.with_name(self.path.name + ".lock"), "w")  # noqa: SIM115
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            self._lock = None
            self.db.close()
            raise SweepError(f"{self.path} is in use by another sweep process; wait for it "
                             f"to end (or stop it) and resume then") from None

    def _corrupt(self, exc: Exception) -> str:
        """What is wrong with an unreadable store and what of it can be read."""
        readable = None
        try:
            db = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True)
            readable = db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
            db.close()
        except sqlite3.DatabaseError:
            pass
        what = (f"{readable} run rows can still be read (e.g. `sqlite3 {self.path.name} "
                f".recover`)" if readable else "no rows can be read from it")
        return (f"{self.path} is not a readable sweep store ({exc}); {what}. Move it away "
                f"to start afresh")

    def _open(self, sweep: Sweep) -> None:
        self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
        self.db.execute("CREATE TABLE IF NOT EXISTS runs (idx INTEGER PRIMARY KEY, "
                        "params TEXT NOT NULL, metrics TEXT NOT NULL)")
        row = self.db.execute("SELECT value FROM meta WHERE key = 'digest'").fetchone()
        if row is None:
            self.db.execute("INSERT INTO meta VALUES ('digest', ?)", (sweep.digest,))
            self.db.execute("INSERT INTO meta VALUES ('sweep', ?)", (sweep.name,))
            self.db.commit()
        elif row[0] != sweep.digest:
            raise SweepError(f"{self.path} holds results of another sweep (the sweep file, its "
                             f"base scenario or the package version differ: digest "
                             f"{row[0][:8]} != {sweep.digest[:8]}): refusing to mix them")

    def done(self) -> set[int]:
        """Indices of the stored runs.

        Returns
        -------
        set of int
            The run indices that have a row.

        Raises
        ------
        SweepError
            The store cannot be read.
        """
        try:
            return {r[0] for r in self.db.execute("SELECT idx FROM runs")}
        except sqlite3.DatabaseError as exc:
            raise SweepError(self._corrupt(exc)) from None

    def write(self, rows: Iterable[tuple[int, dict, dict]]) -> None:
        """Store rows in one transaction (a row replaces a stored one of the same index).

        Parameters
        ----------
        rows : iterable of tuple
            ``(k, params, metrics)`` rows, as :func:`run_block` returns them.
        """
        with self.db:
            self.db.executemany("INSERT OR REPLACE INTO runs VALUES (?, ?, ?)",
                                [(k, json.dumps(p), json.dumps(m)) for k, p, m in rows])

    def rows(self) -> list[tuple[int, dict, dict]]:
        """Every stored row in memory (small sweeps; see :meth:`iter_rows`).

        Returns
        -------
        list of tuple
            ``(k, params, metrics)`` rows in run order.
        """
        return list(self.iter_rows())

    def iter_rows(self, batch: int = 4096) -> Iterator[tuple[int, dict, dict]]:
        """The stored rows in run order, read ``batch`` at a time (a 10-million-run
        store never sits in memory at once).

        Parameters
        ----------
        batch : int, optional
            Rows fetched from the database per read (default 4096).

        Yields
        ------
        tuple of (int, dict, dict)
            ``(k, params, metrics)`` of each stored run.
        """
        cur = self.db.execute("SELECT idx, params, metrics FROM runs ORDER BY idx")
        while chunk := cur.fetchmany(batch):
            for k, p, m in chunk:
                yield k, json.loads(p), json.loads(m)

    def count(self) -> int:
        """Number of stored runs.

        Returns
        -------
        int
            The number of rows.
        """
        return int(self.db.execute("SELECT COUNT(*) FROM runs").fetchone()[0])

    def close(self) -> None:
        """Close the database and release the lock file."""
        self.db.close()
        if self._lock is not None:
            self._lock.close()
            self._lock = None


def default_block_size(runs: int, cores: int | None = None) -> int:
    """Runs per block: ``min(128 x cores, max(16 x cores, ceil(runs / 10)))``.

    Parameters
    ----------
    runs : int
        Number of runs of the sweep.
    cores : int, optional
        Number of cores; default: ``os.cpu_count()``.

    Returns
    -------
    int
        Runs per block.
    """
    cores = cores or os.cpu_count() or 1
    return int(min(128 * cores, max(16 * cores, -(-int(runs) // 10))))


def _blocks(todo: Iterable[int], size: int) -> Iterator[list[int]]:
    it = iter(todo)
    while block := list(itertools.islice(it, size)):
        yield block


def run_sweep(sweep: Sweep, out: str | Path, *, resume: bool = False,
              executor: str = "inprocess", workers: int = 2, scheduler: str | None = None,
              block_size: int | None = None,
              progress: bool | Callable[[int, int], None] = True,
              stop_after_blocks: int | None = None) -> Path:
    """Run (or resume) ``sweep`` into ``out/results.sqlite``; return the store's path.

    Parameters
    ----------
    sweep : Sweep
        The sweep to run.
    out : str or pathlib.Path
        Output directory (created if missing); the store is ``out/results.sqlite``.
    resume : bool, optional
        Continue an existing store, computing only the missing runs (default False: an
        existing store is an error).
    executor : {"inprocess", "processes", "dask"}, optional
        ``"inprocess"`` (default: batches on the engine's parallel path),
        ``"processes"`` (``workers`` local processes) or ``"dask"`` (an existing
        dask.distributed cluster at ``scheduler``).
    workers : int, optional
        Number of local processes for ``"processes"``, >= 1 (default 2).
    scheduler : str or dask.distributed.Client, optional
        Scheduler address, or a ``Client`` object; required by ``"dask"``.
    block_size : int, optional
        Runs per unit of work, written to the store together (an interruption loses at
        most the blocks in flight), >= 1; default: :func:`default_block_size` (Notes).
    progress : bool or callable, optional
        True (default): a progress bar and a time estimate on stderr; False: silent; a
        callable ``progress(done, total)`` is called at the start and after each block.
    stop_after_blocks : int, optional
        Stop after this many blocks (what an interruption does; for tests).

    Returns
    -------
    pathlib.Path
        Path of the store, ``out/results.sqlite``.

    Raises
    ------
    SweepError
        ``block_size``, ``executor`` or ``workers`` is invalid, ``"dask"`` has no
        ``scheduler``, or the store is refused (see :class:`SweepStore`).

    Notes
    -----
    The default block size is 128 runs per core, so that the engine's batch path gets
    chunks of about 128 runs per thread (measured: chunks of 32 cost 1.8x the step time
    of chunks of 128), but at most a tenth of the sweep (at least 16 per core), so that
    the progress bar moves on a small sweep too.
    """
    if block_size is None:
        block_size = default_block_size(sweep.runs)
    if isinstance(block_size, bool) or not isinstance(block_size, int) or block_size < 1:
        raise SweepError(f"block_size must be an integer >= 1, got {block_size!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    store = SweepStore(out / "results.sqlite", sweep, resume)
    try:
        stored = store.done()  # planned lazily: 10 million runs' indices took 1.2 GB
        total, done0 = sweep.runs, len(stored)
        blocks = _blocks((k for k in range(sweep.runs) if k not in stored), block_size)
        if stop_after_blocks is not None:
            blocks = itertools.islice(blocks, stop_after_blocks)
        cb = _printer() if progress is True else (progress or None)
        done = done0
        if progress is True:
            sys.stderr.write(f"  {total - done0} of {total} runs to do ({done0} stored), in "
                             f"blocks of {block_size}\n")
        if cb:  # at the start (also with nothing stored): the bar's clock starts here
            cb(done0, total)
        t_first = time.perf_counter()
        for rows in _execute(sweep, blocks, executor, workers, scheduler):
            store.write(rows)
            if progress is True and done == done0 and total - done0 > len(rows):
                from tqdm import tqdm

                tqdm.write(_first_estimate(len(rows), time.perf_counter() - t_first,
                                           total - done0 - len(rows)).rstrip("\n"),
                           file=sys.stderr)
            done += len(rows)
            if cb:
                cb(done, total)
    finally:
        store.close()
    return out / "results.sqlite"


#: blocks submitted ahead per worker: enough to keep every worker busy, few enough that
#: a 10-million-run sweep never holds its whole plan (or its futures) in memory
_IN_FLIGHT_PER_WORKER = 2


def _wait_futures(futs):
    from concurrent.futures import FIRST_COMPLETED, wait

    return wait(futs, return_when=FIRST_COMPLETED).done


def _added(queue, fut):
    queue.add(fut)
    return fut


def _windowed(submit, blocks, window: int, wait_some):
    """Submit blocks as they are needed (at most ``window`` in flight) and yield each
    finished block's rows, in the order they finish."""
    it = iter(blocks)
    live: set = set()
    for b in itertools.islice(it, window):
        live.add(submit(b))
    while live:
        for f in wait_some(live):
            live.discard(f)
            rows = f.result()
            for b in itertools.islice(it, 1):
                live.add(submit(b))
            yield rows


def _execute(sweep: Sweep, blocks, executor: str, workers: int, scheduler):
    if executor == "inprocess":
        for b in blocks:
            yield run_block(sweep, b)
    elif executor == "processes":
        from concurrent.futures import ProcessPoolExecutor

        if not isinstance(workers, int) or workers < 1:
            raise SweepError(f"workers must be an integer >= 1, got {workers!r}")
        import multiprocessing

        # spawn, not fork: a forked child inherits numba's thread pool in an unusable state
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            yield from _windowed(lambda b: pool.submit(run_block, sweep, b), blocks,
                                 _IN_FLIGHT_PER_WORKER * workers, _wait_futures)
    elif executor == "dask":
        try:
            from dask.distributed import Client, as_completed
        except ImportError as exc:
            raise ImportError("the dask executor needs dask.distributed: "
                              "pip install 'maglev-control[dask]'") from exc
        if scheduler is None:
            raise SweepError("the dask executor needs a scheduler address (--scheduler)")
        own = not isinstance(scheduler, Client)
        client = Client(scheduler) if own else scheduler
        try:
            n_workers = max(len(client.scheduler_info().get("workers", {})), 1)
            done_q = as_completed()
            yield from _windowed(
                lambda b: _added(done_q, client.submit(run_block, sweep, b, pure=False)),
                blocks, _IN_FLIGHT_PER_WORKER * n_workers, lambda futs: {next(done_q)})
        finally:
            if own:
                client.close()
    else:
        raise SweepError(f"executor must be 'inprocess', 'processes' or 'dask', got "
                         f"{executor!r}")


def _duration(sec: float) -> str:
    if sec < 120:
        return f"{sec:.0f} s"
    if sec < 7200:
        return f"{sec / 60:.0f} min"
    if sec < 172800:
        return f"{sec / 3600:.1f} h"
    return f"{sec / 86400:.1f} days"


def _first_estimate(n: int, wall: float, left: int) -> str:
    """The estimate stated once, after the first block: what the rest will take."""
    eta = left / n * wall if n else math.inf
    line = (f"  first block: {n} runs in {wall:.1f} s; the remaining {left} runs take about "
            f"{_duration(eta)}")
    if eta > 600:
        line += " (Ctrl-C stops it; --resume continues from the stored blocks)"
    return line + "\n"


def _printer():
    """A progress bar (tqdm) on stderr: runs done of the total, the rate and the time
    left, from the first finished block on (the rate counts from the start of this
    process's work: runs stored by an earlier process are the bar's initial count)."""
    from tqdm import tqdm

    bar: list = []

    def cb(done: int, total: int) -> None:
        if not bar:
            bar.append(tqdm(total=total, initial=done, unit="run", file=sys.stderr,
                            dynamic_ncols=True, mininterval=0.5, smoothing=0.3,
                            desc="  sweep"))
        b = bar[0]
        b.update(done - b.n)
        if done >= total:
            b.close()

    return cb


# ---- summary --------------------------------------------------------------------------------
def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default).

    Parameters
    ----------
    k : int
        Number of events (e.g. failed runs), 0 <= k <= n.
    n : int
        Number of trials (runs).
    z : float, optional
        Standard normal quantile of the confidence level (default 1.95996...: 95 %).

    Returns
    -------
    tuple of (float, float)
        Lower and upper bound of the proportion, within [0, 1]; ``(0.0, 1.0)`` for
        ``n == 0``.

    Examples
    --------
    >>> [round(x, 4) for x in wilson_interval(0, 10)]
    [0.0, 0.2775]
    >>> [round(x, 4) for x in wilson_interval(5, 10)]
    [0.2366, 0.7634]
    """
    if n == 0:
        return 0.0, 1.0
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, c - h), min(1.0, c + h)


SUMMARY_METRICS = ("settling_time_s", "overshoot_percent", "steady_state_error_m",
                   "peak_current_A", "chattering_hf_rms_A")


def summarize(rows: Iterable[tuple[int, dict, dict]]) -> dict[str, Any]:
    """Failure probability with its 95 % interval, and statistics of each metric (n,
    mean, std, min, p05, p50, p95, max; percentiles as numpy's linear rule).

    Streaming: the rows are read once and their finite metric values go to a private
    on-disk SQLite table, where the order statistics are read off an index, so memory
    does not grow with the number of runs (a store's :meth:`SweepStore.iter_rows`).

    Parameters
    ----------
    rows : iterable of tuple
        ``(k, params, metrics)`` rows; each ``metrics`` needs ``failed`` and may hold
        the metrics of ``SUMMARY_METRICS`` (missing, None or non-finite values are left
        out of that metric's statistics).

    Returns
    -------
    dict of str to Any
        ``runs``, ``failures``, ``failure_probability`` (NaN without rows),
        ``failure_ci95`` (``[low, high]``, :func:`wilson_interval`) and ``metrics``:
        per metric ``n``, ``mean``, ``std`` (population, ddof 0), ``min``, ``p05``,
        ``p50``, ``p95`` and ``max`` in the metric's unit, or only ``{"n": 0}``.
    """
    db = sqlite3.connect("")  # a temporary database on disk, deleted on close
    try:
        db.execute("CREATE TABLE v (metric INTEGER, x REAL)")
        n = fails = 0
        buf: list[tuple[int, float]] = []
        for _, _, m in rows:
            n += 1
            fails += bool(m["failed"])
            for j, key in enumerate(SUMMARY_METRICS):
                x = m.get(key)
                if x is not None and _is_number(x) and math.isfinite(x):
                    buf.append((j, float(x)))
            if len(buf) >= 65536:
                db.executemany("INSERT INTO v VALUES (?, ?)", buf)
                buf.clear()
        db.executemany("INSERT INTO v VALUES (?, ?)", buf)
        db.execute("CREATE INDEX vi ON v (metric, x)")
        stats = {key: _metric_stats(db, j) for j, key in enumerate(SUMMARY_METRICS)}
    finally:
        db.close()
    lo, hi = wilson_interval(fails, n)
    return {"runs": n, "failures": fails, "failure_probability": fails / n if n else math.nan,
            "failure_ci95": [lo, hi], "metrics": stats}


def _metric_stats(db: sqlite3.Connection, j: int) -> dict[str, Any]:
    cnt, mean, vmin, vmax = db.execute(
        "SELECT COUNT(*), AVG(x), MIN(x), MAX(x) FROM v WHERE metric = ?", (j,)).fetchone()
    if not cnt:
        return {"n": 0}
    var = db.execute("SELECT AVG((x - ?) * (x - ?)) FROM v WHERE metric = ?",
                     (mean, mean, j)).fetchone()[0]

    def pct(q: float) -> float:
        h = (cnt - 1) * q
        k = math.floor(h)
        two = [r[0] for r in db.execute("SELECT x FROM v WHERE metric = ? ORDER BY x "
                                        "LIMIT 2 OFFSET ?", (j, k))]
        return two[0] if len(two) == 1 else two[0] + (h - k) * (two[1] - two[0])

    return {"n": int(cnt), "mean": float(mean), "std": math.sqrt(max(var, 0.0)),
            "min": float(vmin), "p05": pct(0.05), "p50": pct(0.5), "p95": pct(0.95),
            "max": float(vmax)}


def write_runs_csv(rows: Iterable[tuple[int, dict, dict]] | Callable[[], Iterable],
                   path: str | Path) -> Path:
    """One CSV row per run: its index, its drawn parameters (JSON values, so a list
    stays one cell), its metrics; columns sorted by name, a header row. ``rows`` may be
    a function returning a fresh iterator (a store's ``iter_rows``): it is read twice,
    for the columns and for the rows, and never held in memory.

    Parameters
    ----------
    rows : iterable of tuple, or callable
        ``(k, params, metrics)`` rows: a function returning a fresh iterator of them
        (read twice, never held), or any iterable (a one-pass iterator such as a
        generator is read once into a list).
    path : str or pathlib.Path
        Path of the CSV file (overwritten).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    import csv
    import json

    path = Path(path)
    if not callable(rows) and iter(rows) is rows:
        rows = list(rows)  # a one-pass iterator: the column scan would use it up
    again = rows if callable(rows) else (lambda: rows)
    pk: set[str] = set()
    mk: set[str] = set()
    for _, p, m in again():
        pk.update(p)
        mk.update(m)
    pkeys, mkeys = sorted(pk), sorted(mk)
    rows = again()
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", *pkeys, *mkeys])
        for k, p, m in rows:
            w.writerow([k, *(json.dumps(p.get(n)) for n in pkeys),
                        *("" if m.get(n) is None else m.get(n) for n in mkeys)])
    return path

