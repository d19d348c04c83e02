"""Tuning to a specification: gains of any registered controller against delay and load
distributions, with CMA-ES, verified on draws the tuning never saw.

A specification file (TOML)::

    name = "table2-pid"
    controller = "pid"            # any registered controller
    seed = 1
    generations = 30              # CMA-ES generations
    population = 12               # candidates per generation (CMA-ES's lambda)
    draws = 6                     # scenario draws per case and candidate (the same
                                  #   draws for every candidate: common random numbers)
    held_out_runs = 1000          # verification on fresh draws, split over the cases
    objective = "p95_iae"         # p95_iae | mean_iae | p95_settling (see below)
    penalty = 100.0               # weight of the requirements' violations
    bench_s = 20.0                # 0: no bench check
    min_delay_margin_s = 0.005    # the exact linear delay margin must be at least this

    [controller_params]           # fixed (not tuned) parameters of the controller
    structure = "force-si"

    [parameters.kp]               # tuned: low, high, scale = "linear" | "log"
    low = 1e4
    high = 1e5
    scale = "log"

    [requirements]                # for every case (a case may override any of them)
    settling_s = 0.82             # 2 % band about the target (settling_about = "final":
    overshoot_percent = 1.0       #   about the final value, python-control's convention)
    steady_state_error_m = 1e-5
    peak_current_A = 30.0
    no_chattering = true          # metrics.chattering's verdict

    [[cases]]                     # a sweep's base scenario and distributions
    scenario = "case1"
    duration_s = 3.0
    [cases.params.bus_load]       dist = "uniform", low = 0.3, high = 0.9
    [cases.params.mass_offset_kg] dist = "uniform", low = -10.0, high = 30.0
    [cases.requirements]
    settling_s = 0.82

Every case is validated as a sweep file is (:mod:`maglev_control.sweep`: the same
distributions, ranges and build checks), with the tuned parameters at both ends of
their ranges. Draw ``k`` of a case is the sweep's run ``k``; tuning uses ``k`` in
``[0, draws)``, verification ``k`` from :data:`HELD_OUT_START` on, so the two sets never
meet.

**Cost** of a candidate: the objective over all its tuning runs — ``p95_iae`` the 95th
percentile of the IAE [mm s] (a run that loses levitation counts as
:data:`LOST_IAE_MM_S`), ``mean_iae`` its mean, ``p95_settling`` the 95th percentile of the
settling time [s], in each case's convention, over the cases that require one — plus
``penalty`` times the mean over runs of the sum of the requirements' relative excesses
(``(value - limit) / limit``, each capped at :data:`EXCESS_CAP`; an unsettled run or
chattering counts the cap for that requirement, a lost run the cap for every requirement
and for levitation). The minimum delay margin is a constraint, not something to trade:
a candidate below it costs :data:`MARGIN_INFEASIBLE` x (1 + its relative shortfall) more
(the cap as shortfall when a case's loop cannot be linearised), so every candidate that
holds the margin ranks before every one that does not. A candidate whose controller
cannot be built for some drawn plant (a design without a solution) is not simulated and
costs :data:`INVALID_COST`, with the reason stored.

**Optimiser**: CMA-ES (the ``cma`` package, Hansen's reference implementation): the
cost is a noisy, non-smooth black box (settling times jump, runs are lost) of a handful
of continuous gains, which is what CMA-ES is for; it needs no gradients, is invariant to
the gains' scaling (the parameters are searched in [0, 1] on their linear or log scale),
and its ask/tell interface hands a whole generation to the batch engine at once (one
``simulate_batch`` call per case and generation). optuna's TPE proposes one trial at a
time and is built for hyper-parameters with categorical structure; it would waste the
batch engine.

**Resume**: every evaluated candidate is stored (``tune.sqlite``, keyed by generation and
index, with a digest of what shapes the search: :attr:`TuneSpec.search_digest`).
CMA-ES is deterministic for a seed, so a resumed run replays the stored generations
(the same candidates, their stored costs) and computes only what is missing; more
generations than a finished run had extend it.

**Verification**: the best candidate on ``held_out_runs`` fresh draws (failure rate of
"every requirement held" with its Wilson 95 % interval), its exact linear delay margin
(:func:`maglev_control.analysis.delay_margin`), and optionally a run on the real-time bench
with a CAN-like delay. The tuned gains are **our design**, never the paper's.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import sqlite3
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import metrics
from ._toml import read_toml
from .engine.result import json_safe
from .errors import MaglevError
from .sweep import Sweep, SweepError, _is_number, _version, wilson_interval

__all__ = ["TuneError", "TuneSpec", "TunedParameter", "Requirements", "TuneCase",
           "TuneResult", "load_spec", "shipped_specs", "tune", "evaluate", "pareto_front",
           "HELD_OUT_START"]

#: first draw index of the held-out set (tuning draws are 0 .. draws - 1)
HELD_OUT_START = 1_000_000
#: a requirement's relative excess counts at most this much (lost / unsettled: this)
EXCESS_CAP = 10.0
#: the IAE a lost run counts in the objective [mm s]
LOST_IAE_MM_S = 1e3
#: what a candidate below the required delay margin costs more (so that every candidate
#: holding the margin ranks before it: feasible costs stay far below this)
MARGIN_INFEASIBLE = 1e6
#: the cost of a candidate whose controller cannot be built (above every other cost)
INVALID_COST = 1e9
#: runs per simulate_batch call (a generation of a large specification is split)
_BATCH = 512

_TOP = {"name", "controller", "seed", "generations", "population", "draws", "held_out_runs",
        "objective", "penalty", "bench_s", "bench_rate_Hz", "bench_bus_load",
        "min_delay_margin_s", "sigma0", "controller_params", "parameters", "requirements",
        "cases", "description"}
_CASE = {"scenario", "duration_s", "record_every", "params", "requirements", "name"}
_REQ = {"settling_s": (0.0, math.inf), "overshoot_percent": (0.0, math.inf),
        "steady_state_error_m": (0.0, 0.1), "peak_current_A": (0.0, math.inf)}
_REQ_FLAGS = {"no_chattering", "settling_about"}
OBJECTIVES = ("p95_iae", "mean_iae", "p95_settling")


class TuneError(MaglevError, ValueError):
    """A tuning specification or store is malformed: the message names the file and key."""


@dataclass(frozen=True)
class TunedParameter:
    """One tuned controller parameter, searched in [0, 1] on its scale.

    Parameters
    ----------
    name : str
        Controller parameter name, or ``P[i]`` for element ``i`` of the vector
        parameter ``P``.
    low : float
        Lower end of the range, in the parameter's unit (<= ``high``).
    high : float
        Upper end of the range, in the parameter's unit.
    scale : {"linear", "log"}, optional
        Scale of the search (default ``"linear"``); ``"log"`` needs ``low > 0``.

    Examples
    --------
    >>> TunedParameter("kp", 0.0, 2.0).value(0.25)
    0.5
    >>> TunedParameter("kp", 1e4, 1e6, "log").unit(1e5)
    0.5
    """

    name: str
    low: float
    high: float
    scale: str = "linear"

    def value(self, u: float) -> float:
        """The parameter's value at the unit-interval point ``u``.

        Parameters
        ----------
        u : float
            Point in [0, 1] (clipped to it): 0 gives ``low``, 1 gives ``high``.

        Returns
        -------
        float
            ``low + u (high - low)``, or its geometric counterpart on a log scale.
        """
        u = float(u)
        if u <= 0.0 or u >= 1.0:  # the range's ends exactly (and clipped to them)
            return self.low if u <= 0.0 else self.high
        if self.scale == "log":
            return float(math.exp(math.log(self.low) + u * (math.log(self.high)
                                                            - math.log(self.low))))
        return float(self.low + u * (self.high - self.low))

    def unit(self, v: float) -> float:
        """The unit-interval point of the value ``v`` (the inverse of :meth:`value`).

        Parameters
        ----------
        v : float
            Parameter value, in its unit (> 0 on a log scale).

        Returns
        -------
        float
            Point in [0, 1] (clipped to it); 0.5 when ``low == high``.
        """
        if self.high == self.low:
            return 0.5
        if self.scale == "log":
            u = (math.log(v) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        else:
            u = (v - self.low) / (self.high - self.low)
        return min(max(u, 0.0), 1.0)


@dataclass(frozen=True)
class Requirements:
    """What every run of a case must hold (limits in SI units; inf: not required).

    Parameters
    ----------
    settling_s : float, optional
        Largest settling time (2 % band) [s]; default inf: not required.
    settling_about : {"target", "final"}, optional
        Settle about the target gap (default) or about the final value (python-control's
        convention): the metric ``settling_time_s`` or ``settling_time_final_value_s``.
    overshoot_percent : float, optional
        Largest overshoot [%]; default inf: not required.
    steady_state_error_m : float, optional
        Largest steady-state error [m]; default inf: not required.
    peak_current_A : float, optional
        Largest peak current [A]; default inf: not required.
    no_chattering : bool, optional
        Require no chattering (:func:`maglev_control.metrics.chattering`'s verdict);
        default False.
    """

    settling_s: float = math.inf
    settling_about: str = "target"
    overshoot_percent: float = math.inf
    steady_state_error_m: float = math.inf
    peak_current_A: float = math.inf
    no_chattering: bool = False

    def checks(self, m: dict[str, Any]) -> dict[str, tuple[bool, float]]:
        """``{requirement: (held, relative excess)}`` for the metrics ``m`` of one run.

        Parameters
        ----------
        m : dict of str to Any
            Metrics of one run, as :func:`maglev_control.metrics.performance_metrics`
            returns them.

        Returns
        -------
        dict of str to tuple of (bool, float)
            ``levitation`` and each required limit (and ``no_chattering`` if required):
            whether it held, and the relative excess ``(value - limit) / limit``, 0 when
            held, capped at :data:`EXCESS_CAP` (the cap for a lost run, a non-finite
            value or chattering).
        """
        lost = m["status"] != "completed"
        out = {"levitation": (not lost, EXCESS_CAP if lost else 0.0)}
        settle = m["settling_time_s"] if self.settling_about == "target" \
            else m["settling_time_final_value_s"]
        for key, value in (("settling_s", settle),
                           ("overshoot_percent", m["overshoot_percent"]),
                           ("steady_state_error_m", m["steady_state_error_m"]),
                           ("peak_current_A", m["peak_current_A"])):
            lim = getattr(self, key)
            if math.isinf(lim):
                continue
            v = float(value)
            if lost or not math.isfinite(v):
                out[key] = (False, EXCESS_CAP)
            elif v <= lim:
                out[key] = (True, 0.0)
            else:
                out[key] = (False, min((v - lim) / lim if lim > 0 else EXCESS_CAP, EXCESS_CAP))
        if self.no_chattering:
            ch = bool(m["chattering"]) or lost
            out["no_chattering"] = (not ch, EXCESS_CAP if ch else 0.0)
        return out

    def to_dict(self) -> dict[str, Any]:
        """The requirements as a table.

        Returns
        -------
        dict of str to Any
            Every field by name.
        """
        return {k: getattr(self, k) for k in ("settling_s", "settling_about",
                                              "overshoot_percent", "steady_state_error_m",
                                              "peak_current_A", "no_chattering")}


@dataclass(frozen=True)
class TuneCase:
    """One case of a specification: a sweep's base scenario and distributions, with the
    requirements its runs must hold.

    Parameters
    ----------
    name : str
        Name of the case (its ``name`` key; default: the scenario).
    sweep : Sweep
        The validated sweep of the case (the specification's controller and seed); its
        run ``k`` is the case's draw ``k``.
    requirements : Requirements
        The specification's requirements with the case's overrides.
    """

    name: str
    sweep: Sweep
    requirements: Requirements


@dataclass(frozen=True)
class TuneSpec:
    """A validated specification (see the module docs).

    Build one with :func:`load_spec` or :meth:`TuneSpec.from_dict`, which validate every
    value; the constructor itself checks nothing.

    Parameters
    ----------
    name : str
        Name of the specification.
    controller : str
        Name of a registered controller.
    parameters : tuple of TunedParameter
        The tuned parameters with their ranges.
    cases : tuple of TuneCase
        The cases every candidate runs.
    controller_params : dict of str to Any, optional
        Fixed (not tuned) controller parameters.
    seed : int, optional
        Seed of CMA-ES and of the cases' draws, in [1, 2**31 - 1] (default 1).
    generations : int, optional
        CMA-ES generations, in [1, 10000] (default 20).
    population : int, optional
        Candidates per generation (CMA-ES's lambda), in [2, 1000] (default 10).
    draws : int, optional
        Tuning draws per case and candidate (draws ``0 .. draws - 1``), in [1, 10000]
        (default 4).
    held_out_runs : int, optional
        Verification runs on fresh draws, split over the cases, in [0, 10000000]
        (default 1000; 0: no held-out check).
    objective : {"p95_iae", "mean_iae", "p95_settling"}, optional
        What the cost minimises (default ``"p95_iae"``; see the module docs).
    penalty : float, optional
        Weight of the requirements' violations in the cost, in [0, 1e9] (default 100).
    bench_s : float, optional
        Duration of the real-time bench check [s], in [0, 3600] (default 20; 0: none).
    bench_rate_Hz : float, optional
        Control rate of the bench check [Hz], in [10, 20000] (default 1000).
    bench_bus_load : float, optional
        CAN bus load of the bench's CAN-like delay (fraction), in [0, 0.95] (default 0.6).
    min_delay_margin_s : float, optional
        Required exact linear delay margin [s], in [0, 10] (default 0: none).
    sigma0 : float, optional
        Initial CMA-ES step size in the unit cube, in (0, 1] (default 0.25).
    path : str, optional
        Where the specification came from, used in messages (default ``"<dict>"``).
    data : dict of str to Any, optional
        The specification table as given (:meth:`with_overrides` validates it again).
    """

    name: str
    controller: str
    parameters: tuple[TunedParameter, ...]
    cases: tuple[TuneCase, ...]
    controller_params: dict[str, Any] = field(default_factory=dict)
    seed: int = 1
    generations: int = 20
    population: int = 10
    draws: int = 4
    held_out_runs: int = 1000
    objective: str = "p95_iae"
    penalty: float = 100.0
    bench_s: float = 20.0
    bench_rate_Hz: float = 1000.0
    bench_bus_load: float = 0.6
    min_delay_margin_s: float = 0.0
    sigma0: float = 0.25
    path: str = "<dict>"
    data: dict[str, Any] = field(default_factory=dict)

    # ---- loading -----------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict[str, Any], path: str = "<dict>") -> TuneSpec:
        """Validate a specification table (a parsed specification file) and build it.

        Every case is validated as a sweep, and the controller is built with the tuned
        parameters at both ends of their ranges.

        Parameters
        ----------
        data : dict of str to Any
            The specification table, with the keys of a specification file.
        path : str, optional
            Name of the source, used in error messages (default ``"<dict>"``).

        Returns
        -------
        TuneSpec
            The validated specification.

        Raises
        ------
        TuneError
            A key is unknown or missing, a value is of the wrong type or out of range,
            the controller is not registered or refuses the parameters, or a case is
            not a valid sweep.
        """
        if not isinstance(data, dict):
            raise TuneError(f"{path}: a specification is a table")
        unknown = sorted(set(data) - _TOP)
        if unknown:
            raise TuneError(f"{path}: unknown keys {unknown}; allowed: {sorted(_TOP)}")
        for key in ("name", "controller", "parameters", "cases"):
            if key not in data:
                raise TuneError(f"{path}: missing required key '{key}'")
        for key in ("name", "controller"):
            if not isinstance(data[key], str) or not data[key]:
                raise TuneError(f"{path}: '{key}' must be a non-empty string")
        from .controllers import controller_names, get_controller

        try:
            get_controller(data["controller"])
        except (MaglevError, ValueError, TypeError, KeyError):
            raise TuneError(f"{path}: 'controller' = {data['controller']!r} is not a "
                            f"registered controller; registered: "
                            f"{', '.join(controller_names())}") from None

        def integer(key, default, lo, hi):
            v = data.get(key, default)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise TuneError(f"{path}: '{key}' must be an integer in [{lo}, {hi}], got "
                                f"{v!r}")
            return v

        def number(key, default, lo, hi, lo_open=False):
            v = data.get(key, default)
            ok = _is_number(v) and math.isfinite(v) and (lo < v if lo_open else lo <= v) \
                and v <= hi
            if not ok:
                left = "(" if lo_open else "["
                raise TuneError(f"{path}: '{key}' must be a number in {left}{lo:g}, {hi:g}], "
                                f"got {v!r}")
            return float(v)

        seed = integer("seed", 1, 1, 2**31 - 1)
        kw = dict(seed=seed, generations=integer("generations", 20, 1, 10_000),
                  population=integer("population", 10, 2, 1000),
                  draws=integer("draws", 4, 1, 10_000),
                  held_out_runs=integer("held_out_runs", 1000, 0, 10_000_000),
                  penalty=number("penalty", 100.0, 0.0, 1e9),
                  bench_s=number("bench_s", 20.0, 0.0, 3600.0),
                  bench_rate_Hz=number("bench_rate_Hz", 1000.0, 10.0, 20_000.0),
                  bench_bus_load=number("bench_bus_load", 0.6, 0.0, 0.95),
                  min_delay_margin_s=number("min_delay_margin_s", 0.0, 0.0, 10.0),
                  sigma0=number("sigma0", 0.25, 0.0, 1.0, lo_open=True))
        obj = data.get("objective", "p95_iae")
        if obj not in OBJECTIVES:
            raise TuneError(f"{path}: 'objective' = {obj!r}; allowed: {', '.join(OBJECTIVES)}")
        fixed = data.get("controller_params", {})
        if not isinstance(fixed, dict):
            raise TuneError(f"{path}: 'controller_params' must be a table")
        # tuned parameters
        tp = data["parameters"]
        if not isinstance(tp, dict) or not tp:
            raise TuneError(f"{path}: 'parameters' must name at least one tuned parameter")
        params = []
        for name, spec in tp.items():
            where = f"parameters.{name}"
            if not isinstance(spec, dict):
                raise TuneError(f"{path}: '{where}' must be a table (low, high, scale)")
            bad = sorted(set(spec) - {"low", "high", "scale"})
            if bad:
                raise TuneError(f"{path}: '{where}': unknown keys {bad}")
            if name in fixed:
                raise TuneError(f"{path}: '{name}' is both tuned and in controller_params")
            lo, hi = spec.get("low"), spec.get("high")
            for k, v in (("low", lo), ("high", hi)):
                if not (_is_number(v) and math.isfinite(v) and abs(v) <= 1e12):
                    raise TuneError(f"{path}: '{where}.{k}' must be a finite number, got {v!r}")
            if not lo <= hi:
                raise TuneError(f"{path}: '{where}': low ({lo}) must be <= high ({hi})")
            scale = spec.get("scale", "linear")
            if scale not in ("linear", "log"):
                raise TuneError(f"{path}: '{where}.scale' = {scale!r}; allowed: linear, log")
            if scale == "log" and lo <= 0:
                raise TuneError(f"{path}: '{where}': a log scale needs low > 0")
            params.append(TunedParameter(name, float(lo), float(hi), scale))
        try:  # the parameters must exist for the controller, at both ends of their ranges
            for corner in (0.0, 1.0):
                get_controller(data["controller"], **_assemble(
                    data["controller"], fixed, {p.name: p.value(corner) for p in params}))
        except (MaglevError, ValueError, TypeError, KeyError, IndexError) as exc:
            msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
            raise TuneError(f"{path}: controller {data['controller']!r}: {msg}") from exc
        reqs = cls._requirements(data.get("requirements", {}), path, "requirements",
                                 Requirements())
        cases = data["cases"]
        if not isinstance(cases, list) or not cases:
            raise TuneError(f"{path}: 'cases' must be a non-empty array of tables "
                            f"([[cases]])")
        built = []
        for i, c in enumerate(cases):
            where = f"cases[{i}]"
            if not isinstance(c, dict):
                raise TuneError(f"{path}: '{where}' must be a table")
            bad = sorted(set(c) - _CASE)
            if bad:
                raise TuneError(f"{path}: '{where}': unknown keys {bad}; allowed: "
                                f"{sorted(_CASE)}")
            if "scenario" not in c:
                raise TuneError(f"{path}: '{where}' needs a 'scenario'")
            cname = c.get("name", str(c["scenario"]))
            if not isinstance(cname, str) or not cname:
                raise TuneError(f"{path}: '{where}.name' must be a non-empty string")
            cparams = c.get("params", {})
            if not isinstance(cparams, dict):
                raise TuneError(f"{path}: '{where}.params' must be a table")
            clash = sorted(k for k in cparams if k.startswith("controller."))
            if clash:
                raise TuneError(f"{path}: '{where}.params' draws controller parameters "
                                f"{clash}: the tuner sets those")
            sweep_data = {"name": f"{data['name']}-{cname}", "scenario": c["scenario"],
                          "controller": data["controller"], "runs": 1, "seed": seed,
                          "params": cparams}
            for k in ("duration_s", "record_every"):
                if k in c:
                    sweep_data[k] = c[k]
            try:
                sw = Sweep.from_dict(sweep_data, f"{path} [{where}]")
            except SweepError as exc:
                raise TuneError(str(exc)) from exc
            built.append(TuneCase(cname, sw, cls._requirements(
                c.get("requirements", {}), path, f"{where}.requirements", reqs)))
        names = [c.name for c in built]
        if len(set(names)) != len(names):
            raise TuneError(f"{path}: case names repeat ({names}); give each a 'name'")
        return cls(name=data["name"], controller=data["controller"],
                   parameters=tuple(params), cases=tuple(built), controller_params=dict(fixed),
                   objective=obj, path=path, data=data, **kw)

    @property
    def search_digest(self) -> str:
        """The key of a tuning store: everything that shapes the search and its costs (the
        controller, parameters and ranges, fixed parameters, cases with their resolved
        scenarios and requirements, seed, population, draws, objective, penalty, margin
        requirement, sigma0, the package and cma versions) and nothing that does not
        (the number of generations: a finished run can be extended; the verification
        settings)."""
        try:
            import cma

            cma_version = cma.__version__
        except ImportError:  # pragma: no cover - a dependency
            cma_version = "none"
        key = {"controller": self.controller,
               "parameters": [(p.name, p.low, p.high, p.scale) for p in self.parameters],
               "fixed": self.controller_params,
               "cases": [(c.name, c.sweep.digest, c.requirements.to_dict()) for c in self.cases],
               "seed": self.seed, "population": self.population, "draws": self.draws,
               "objective": self.objective, "penalty": self.penalty,
               "min_delay_margin_s": self.min_delay_margin_s, "sigma0": self.sigma0,
               "version": _version(), "cma": cma_version}
        return hashlib.sha1(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()

    def with_overrides(self, **over: Any) -> TuneSpec:
        """This specification with top-level values replaced, validated again as a file
        would be (the command line's overrides go through here).

        Parameters
        ----------
        **over : Any
            Top-level keys of a specification file and their new values (a table such as
            ``cases`` is replaced whole).

        Returns
        -------
        TuneSpec
            The new, validated specification.

        Raises
        ------
        TuneError
            The result is not a valid specification.
        """
        return TuneSpec.from_dict({**self.data, **over}, self.path)

    @staticmethod
    def _requirements(d: Any, path: str, where: str, base: Requirements) -> Requirements:
        if not isinstance(d, dict):
            raise TuneError(f"{path}: '{where}' must be a table")
        bad = sorted(set(d) - set(_REQ) - _REQ_FLAGS)
        if bad:
            raise TuneError(f"{path}: '{where}': unknown keys {bad}; allowed: "
                            f"{sorted(set(_REQ) | _REQ_FLAGS)}")
        out = base.to_dict()
        for k, (lo, hi) in _REQ.items():
            if k in d:
                v = d[k]
                if not (_is_number(v) and lo < v <= hi) or math.isnan(v):
                    raise TuneError(f"{path}: '{where}.{k}' must be a number in ({lo:g}, "
                                    f"{hi:g}], got {v!r}")
                out[k] = float(v)
        if "no_chattering" in d:
            if not isinstance(d["no_chattering"], bool):
                raise TuneError(f"{path}: '{where}.no_chattering' must be true or false")
            out["no_chattering"] = d["no_chattering"]
        if "settling_about" in d:
            if d["settling_about"] not in ("target", "final"):
                raise TuneError(f"{path}: '{where}.settling_about' must be 'target' or "
                                f"'final', got {d['settling_about']!r}")
            out["settling_about"] = d["settling_about"]
        return Requirements(**out)

    # ---- candidates ----------------------------------------------------------------------
    def values(self, u) -> dict[str, float]:
        """The tuned parameters' values at the unit-cube point ``u``.

        Parameters
        ----------
        u : sequence of float
            One coordinate in [0, 1] per tuned parameter, in the order of ``parameters``.

        Returns
        -------
        dict of str to float
            Each tuned parameter's value, by name.
        """
        return {p.name: p.value(x) for p, x in zip(self.parameters, u, strict=True)}

    def params_of(self, values: dict[str, float]) -> dict[str, Any]:
        """The controller's keyword parameters: the fixed ones with the tuned ``values``
        (an element ``K2[1]`` set inside its vector).

        Parameters
        ----------
        values : dict of str to float
            The tuned parameters' values, by name (as :meth:`values` returns them).

        Returns
        -------
        dict of str to Any
            Keyword parameters for the controller.
        """
        return _assemble(self.controller, self.controller_params, values)

    def controller_of(self, values: dict[str, float]):
        """The controller with the tuned ``values``.

        Parameters
        ----------
        values : dict of str to float
            The tuned parameters' values, by name.

        Returns
        -------
        Controller
            A new controller instance (:meth:`params_of` as its parameters).
        """
        from .controllers import get_controller

        return get_controller(self.controller, **self.params_of(values))

    def start(self) -> list[float]:
        """Unit-cube start: the controller's own defaults where they lie in range.

        Returns
        -------
        list of float
            One coordinate in [0, 1] per tuned parameter; 0.5 where the default is not
            a number in the range.
        """
        from .controllers import get_controller

        defaults = get_controller(self.controller, **self.controller_params).params
        out = []
        for p in self.parameters:
            m = _INDEXED.match(p.name)
            v = defaults.get(p.name) if m is None else \
                list(defaults.get(m.group(1)))[int(m.group(2))]
            ok = _is_number(v) and p.low <= v <= p.high and (p.scale != "log" or v > 0)
            out.append(p.unit(v) if ok else 0.5)
        return out


_SHIPPED = "maglev_control.specs"


def shipped_specs() -> list[str]:
    """Names of the shipped specifications (``maglev tune NAME``).

    Returns
    -------
    list of str
        The names, sorted.
    """
    from .scenario import shipped_in

    return shipped_in(_SHIPPED)


_INDEXED = re.compile(r"^(\w+)\[(\d+)\]$")


def _assemble(controller: str, fixed: dict[str, Any], values: dict[str, float]
              ) -> dict[str, Any]:
    """``fixed`` with ``values``; a name ``P[i]`` sets element ``i`` of the vector ``P``
    (from ``fixed``, else the controller's default)."""
    from .controllers import controller_class

    out = dict(fixed)
    for name, v in values.items():
        m = _INDEXED.match(name)
        if m is None:
            out[name] = v
            continue
        base, i = m.group(1), int(m.group(2))
        vec = out.get(base, controller_class(controller).params_spec.get(base))
        if vec is None or isinstance(vec, (str, bytes)) or not hasattr(vec, "__len__"):
            raise ValueError(f"'{name}': {controller} has no vector parameter {base!r}")
        vec = [float(x) for x in vec]
        if not 0 <= i < len(vec):
            raise ValueError(f"'{name}': {base} has {len(vec)} elements")
        vec[i] = v
        out[base] = vec
    return out


def load_spec(path: str | Path) -> TuneSpec:
    """Read and validate a specification file (a path, or the name of a shipped one:
    :func:`shipped_specs`).

    Parameters
    ----------
    path : str or pathlib.Path
        Path of a specification file (TOML), or the name of a shipped one (when no such
        file exists and the name has no suffix).

    Returns
    -------
    TuneSpec
        The validated specification.

    Raises
    ------
    TuneError
        No such file or shipped specification, or the file is not a valid specification.
    """
    from .scenario import ScenarioError, shipped_path

    p = Path(path)
    if not p.exists() and not p.suffix:
        try:
            p = shipped_path(_SHIPPED, str(path), "tuning specification")
        except ScenarioError as exc:
            raise TuneError(str(exc)) from None
    data = read_toml(p, TuneError, "tuning specification")
    try:
        return TuneSpec.from_dict(data, str(p))
    except RecursionError:
        raise TuneError(f"{p}: nested too deeply") from None


# ---- evaluation ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Evaluation:
    """One candidate over a set of draws.

    Attributes
    ----------
    values : dict of str to float
        The tuned parameters' values, by name.
    cost : float
        The cost that CMA-ES minimises (see the module docs).
    objective : float
        The objective's value ([mm s] for the IAE objectives, [s] for ``p95_settling``).
    violation : float
        Mean summed relative excess of the requirements, plus the margin shortfall.
    delay_margin_s : float
        Exact linear delay margin [s], the smallest over the cases (NaN: a case's loop
        could not be analysed, or the candidate is invalid).
    runs : int
        Number of runs.
    held : int
        Runs that hold every requirement.
    held_by : dict of str to float
        Fraction of the runs that hold each requirement.
    p95_settling_s : float
        95th percentile of the settling time [s], over the cases that require one.
    p95_peak_current_A : float
        95th percentile of the peak current [A].
    p95_iae_mm_s : float
        95th percentile of the IAE [mm s].
    per_case : dict of str to dict
        ``{"runs": ..., "held": ...}`` per case.
    invalid : str
        Why the controller could not be built (then nothing was simulated); ``""``
        otherwise.
    """

    values: dict[str, float]
    cost: float
    objective: float
    violation: float
    delay_margin_s: float
    runs: int
    held: int  # runs holding every requirement
    held_by: dict[str, float]  # requirement -> fraction of runs holding it
    p95_settling_s: float
    p95_peak_current_A: float
    p95_iae_mm_s: float
    per_case: dict[str, dict[str, float]]
    invalid: str = ""  # why the controller could not be built (then nothing was simulated)

    def to_dict(self, *, strict_json: bool = True) -> dict[str, Any]:
        """The fields; ``strict_json``: non-finite floats as null (else kept, for the
        store, which reads them back as they were)."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        return json_safe(d) if strict_json else d


def _margin(spec: TuneSpec, ctrl, case: TuneCase) -> float:
    from .analysis import delay_margin, loop_model
    from .plants import PlantModel

    sc = case.sweep._base()
    plant = sc.plant
    if plant.input not in ("current", "current_lag"):
        plant = PlantModel(params=plant.params)
    period = sc.grid().period_s
    try:
        return float(delay_margin(loop_model(ctrl, plant, period)).tau_s)
    except (MaglevError, ValueError, NotImplementedError):
        return math.nan


def evaluate(spec: TuneSpec, candidates: list[dict[str, float]], draws: range | list[int],
             *, rows: list | None = None) -> list[Evaluation]:
    """Cost and requirement table of each candidate on draws ``draws`` of every case:
    one batch per case holds every candidate's runs (in batches of at most
    :data:`_BATCH` runs).

    Parameters
    ----------
    spec : TuneSpec
        The specification.
    candidates : list of dict of str to float
        The candidates: the tuned parameters' values by name (:meth:`TuneSpec.values`).
    draws : range or list of int
        The draw indices ``k`` of every case to run.
    rows : list, optional
        A list to which each run's ``(candidate, case, k, metrics, checks)`` is
        appended (not for a candidate that cannot be built).

    Returns
    -------
    list of Evaluation
        One per candidate, in order; a candidate whose controller cannot be built for
        some drawn plant costs :data:`INVALID_COST` and says why in ``invalid``.
    """
    from .engine import simulate_batch

    draws = list(draws)
    n_c = len(candidates)
    per_cand: list[list[tuple[dict, dict]]] = [[] for _ in range(n_c)]
    case_stats: list[dict[str, dict[str, float]]] = [{} for _ in range(n_c)]
    # a candidate whose controller cannot be built for every drawn plant (ARC's Riccati
    # design without a solution, say) is not simulated: it gets INVALID_COST and the reason
    built: dict[tuple[int, str, int], Any] = {}
    invalid: dict[int, str] = {}
    for case in spec.cases:
        sw, base, period = case.sweep, case.sweep._base(), case.sweep.grid().period_s
        for i, vals in enumerate(candidates):
            if i in invalid:
                continue
            over = {f"controller.{n}": v for n, v in spec.params_of(vals).items()}
            for k in draws:
                try:
                    rs = sw.build_from({**sw.draw(k), **over}, base, seed=sw.seed + k)
                    for q, c in enumerate(rs.controllers):
                        c.init(rs.plant.point_plant(q), period)
                except (MaglevError, ValueError, ArithmeticError, KeyError) as exc:
                    invalid[i] = f"{case.name}, draw {k}: {exc}"
                    break
                built[(i, case.name, k)] = rs
    for case in spec.cases:
        sw = case.sweep
        grid = sw.grid()
        jobs = [(i, k) for i in range(n_c) if i not in invalid for k in draws]
        res = {}
        for start in range(0, len(jobs), _BATCH):  # batches of bounded size (memory)
            part = jobs[start:start + _BATCH]
            out_part = simulate_batch([built[(i, case.name, k)] for i, k in part], grid)
            res.update(zip(part, out_part, strict=True))
        for i in range(n_c):
            if i in invalid:
                continue
            held = 0
            for k in draws:
                m = metrics.performance_metrics(res[(i, k)])
                ch = case.requirements.checks(m)
                per_cand[i].append((m, ch))
                held += all(h for h, _ in ch.values())
                if rows is not None:
                    rows.append((i, case.name, k, m, ch))
            case_stats[i][case.name] = {"runs": len(draws), "held": held}
    out = []
    for i, vals in enumerate(candidates):
        if i in invalid:
            out.append(Evaluation(
                values=dict(vals), cost=INVALID_COST, objective=math.nan, violation=math.nan,
                delay_margin_s=math.nan, runs=0, held=0, held_by={},
                p95_settling_s=math.nan, p95_peak_current_A=math.nan, p95_iae_mm_s=math.nan,
                per_case={}, invalid=invalid[i]))
            continue
        ctrl = spec.controller_of(vals)
        ms = [_margin(spec, ctrl, c) for c in spec.cases]
        margin = math.nan if any(math.isnan(m) for m in ms) else min(ms, default=math.nan)
        runs = per_cand[i]
        iae = np.array([m["iae_m_s"] * 1e3 if m["status"] == "completed" else LOST_IAE_MM_S
                        for m, _ in runs])
        # settling over the cases that require it (a load step's case never settles in
        # the band about the target: it would make every p95 infinite)
        of_case = [c for c in spec.cases for _ in draws]  # the case of each run
        timed = [(r, c) for r, c in zip(runs, of_case, strict=True)
                 if math.isfinite(c.requirements.settling_s)] or list(zip(runs, of_case,
                                                                          strict=True))
        settle = np.array([(m["settling_time_s"] if c.requirements.settling_about == "target"
                            else m["settling_time_final_value_s"])
                           if m["status"] == "completed" else math.inf
                           for (m, _), c in timed])
        peak = np.array([m["peak_current_A"] for m, _ in runs])
        if spec.objective == "p95_iae":
            obj = _quantile(iae, 0.95)
        elif spec.objective == "mean_iae":
            obj = float(np.mean(iae))
        else:
            s = np.where(np.isfinite(settle), settle, 1e3)
            obj = _quantile(s, 0.95)
        viol = float(np.mean([sum(x for _, x in ch.values()) for _, ch in runs]))
        short = 0.0
        if spec.min_delay_margin_s > 0:
            short = EXCESS_CAP if not math.isfinite(margin) and not margin == math.inf else \
                max(0.0, (spec.min_delay_margin_s - margin) / spec.min_delay_margin_s)
        keys = sorted({k for _, ch in runs for k in ch})
        held_by = {k: float(np.mean([ch[k][0] for _, ch in runs if k in ch])) for k in keys}
        if spec.min_delay_margin_s > 0:
            held_by["delay_margin"] = float(margin >= spec.min_delay_margin_s)
        # the delay margin is a constraint, not a trade: a candidate below it ranks behind
        # every candidate that holds it (MARGIN_INFEASIBLE more), by how far below
        infeasible = MARGIN_INFEASIBLE * (1.0 + short) if short > 0 else 0.0
        out.append(Evaluation(
            values=dict(vals), cost=obj + spec.penalty * (viol + short) + infeasible,
            objective=obj,
            violation=viol + short, delay_margin_s=margin, runs=len(runs),
            held=int(sum(all(h for h, _ in ch.values()) for _, ch in runs)),
            held_by=held_by,
            p95_settling_s=_quantile(settle, 0.95),
            p95_peak_current_A=_quantile(peak, 0.95),
            p95_iae_mm_s=_quantile(iae, 0.95), per_case=case_stats[i]))
    return out


def _quantile(x, q: float) -> float:
    """The ``q`` quantile as an order statistic (the next higher sample: no
    interpolation, so an unsettled run's inf stays inf instead of becoming NaN)."""
    return float(np.quantile(np.asarray(x, dtype=float), q, method="higher"))


def pareto_front(points: list[tuple[float, ...]]) -> list[int]:
    """Indices of the non-dominated points (every coordinate minimised).

    Parameters
    ----------
    points : list of tuple of float
        The points, all of one length.

    Returns
    -------
    list of int
        Indices of the points no other point dominates, in increasing order (equal
        points do not dominate each other).

    Examples
    --------
    >>> pareto_front([(1.0, 3.0), (2.0, 2.0), (2.0, 3.0), (3.0, 1.0)])
    [0, 1, 3]
    """
    pts = [tuple(float(x) for x in p) for p in points]
    front = []
    for i, p in enumerate(pts):
        dominated = any(all(q[d] <= p[d] for d in range(len(p))) and q != p
                        for j, q in enumerate(pts) if j != i)
        if not dominated:
            front.append(i)
    return front


# ---- the store -----------------------------------------------------------------------------
class TuneStore:
    """SQLite store of evaluated candidates, keyed by (generation, index)."""

    def __init__(self, path: Path, spec: TuneSpec, resume: bool) -> None:
        self.path = path
        if path.exists() and not resume:
            raise TuneError(f"{path} exists: pass resume=True (--resume) to continue it, or "
                            f"choose another output directory")
        if resume and path.exists() and path.stat().st_size == 0:
            raise TuneError(f"{path} is empty (0 bytes): nothing to resume; remove it")
        try:
            self.db = sqlite3.connect(path)
            self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
            self.db.execute("CREATE TABLE IF NOT EXISTS evals (gen INTEGER, i INTEGER, "
                            "x TEXT, evaluation TEXT, PRIMARY KEY (gen, i))")
            row = self.db.execute("SELECT value FROM meta WHERE key='digest'").fetchone()
        except sqlite3.DatabaseError as exc:
            raise TuneError(f"{path} is not a readable tuning store ({exc}); remove it to "
                            f"start afresh") from None
        if row is None:
            self.db.execute("INSERT INTO meta VALUES ('digest', ?)", (spec.search_digest,))
            self.db.commit()
        elif row[0] != spec.search_digest:
            self.db.close()
            raise TuneError(f"{path} was made by another specification (or its scenarios or "
                            f"the package changed since): refusing to mix them; use another "
                            f"output directory")

    def get(self, gen: int) -> dict[int, tuple[list[float], dict]]:
        return {i: (json.loads(x), json.loads(e)) for i, x, e in self.db.execute(
            "SELECT i, x, evaluation FROM evals WHERE gen=?", (gen,))}

    def put(self, gen: int, xs, evals: list[Evaluation]) -> None:
        with self.db:
            self.db.executemany("INSERT OR REPLACE INTO evals VALUES (?, ?, ?, ?)",
                                [(gen, i, json.dumps([float(v) for v in x]),
                                  json.dumps(e.to_dict(strict_json=False)))
                                 for i, (x, e) in enumerate(zip(xs, evals, strict=True))])

    def close(self) -> None:
        self.db.close()


def _from_dict(d: dict) -> Evaluation:
    f = {k: d[k] for k in Evaluation.__dataclass_fields__ if k in d}
    for k in ("cost", "objective", "violation", "delay_margin_s", "p95_settling_s",
              "p95_peak_current_A", "p95_iae_mm_s"):
        f[k] = math.nan if f[k] is None else float(f[k])
    return Evaluation(**f)


# ---- the tuner ---------------------------------------------------------------------------
@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` found.

    Parameters
    ----------
    spec : TuneSpec
        The specification.
    best : Evaluation
        The lowest-cost candidate of all generations.
    history : list of dict
        Per generation: ``generation``, ``best_cost`` (so far), ``generation_best_cost``,
        ``best_held``, ``runs``, ``computed`` (candidates evaluated, not read from the
        store) and ``wall_s`` (since the start [s]).
    population : list of Evaluation
        The final generation.
    pareto : list of int
        Indices into ``population`` of its non-dominated buildable candidates (p95
        settling time and p95 peak current minimised, delay margin maximised).
    held_out : dict or None
        The held-out check's results; None when it was not run.
    bench : dict or None
        The bench check's results; None when it was not run.
    out : pathlib.Path or None
        Output directory; None when nothing was written.
    """

    spec: TuneSpec
    best: Evaluation
    history: list[dict[str, Any]]  # per generation: best cost so far, best held, wall
    population: list[Evaluation]  # the final generation
    pareto: list[int]  # indices into population
    held_out: dict[str, Any] | None
    bench: dict[str, Any] | None
    out: Path | None

    def summary(self) -> dict[str, Any]:
        """The result as JSON-safe data (what ``tune.json`` holds).

        Returns
        -------
        dict of str to Any
            The specification, the tuned and fixed parameters, the best candidate, the
            history, the final population with its Pareto front, the held-out and bench
            checks and the requirements.
        """
        return json_safe({
            "name": self.spec.name, "controller": self.spec.controller,
            "label": "our design: tuned by maglev tune to the specification, not the paper's",
            "specification": self.spec.name, "specification_file": self.spec.path,
            "command": f"maglev tune {self.spec.path}", "objective": self.spec.objective,
            "tuned": self.best.values, "fixed": self.spec.controller_params,
            "controller_params": self.spec.params_of(self.best.values),
            "best": self.best.to_dict(), "history": self.history,
            "population": [e.to_dict() for e in self.population], "pareto": self.pareto,
            "held_out": self.held_out, "bench": self.bench,
            "requirements": {c.name: c.requirements.to_dict() for c in self.spec.cases},
            "min_delay_margin_s": self.spec.min_delay_margin_s})


def _cma(spec: TuneSpec):
    try:
        import cma
    except ImportError as exc:  # pragma: no cover - a dependency of the package
        raise ImportError("maglev tune needs the cma package: pip install cma") from exc
    opts = {"seed": spec.seed, "popsize": spec.population, "bounds": [0.0, 1.0],
            "verbose": -9, "maxiter": spec.generations, "tolfun": 0.0, "tolx": 0.0,
            "tolfunhist": 0.0, "tolstagnation": 10**9}
    return cma.CMAEvolutionStrategy(spec.start(), spec.sigma0, opts)


def tune(spec: TuneSpec, out: str | Path | None = None, *, resume: bool = False,
         progress: bool | Callable[[dict], None] = True, verify: bool = True,
         bench: bool = True) -> TuneResult:
    """Tune ``spec`` (see the module docs); with ``out``, store and write the results.

    Parameters
    ----------
    spec : TuneSpec
        The specification.
    out : str or pathlib.Path, optional
        Output directory (created if missing): the store ``tune.sqlite``, ``tune.json``,
        ``tuned.toml``, ``tune.png``, ``report.md`` and ``report.html``; None (default):
        nothing is stored or written.
    resume : bool, optional
        Continue the store in ``out`` (default False: an existing store is an error).
    progress : bool or callable, optional
        True (default): a progress bar and notes on stderr; False: silent; a callable
        is called with each generation's history entry.
    verify : bool, optional
        Run the held-out check (default True; only when ``spec.held_out_runs > 0``).
    bench : bool, optional
        Run the real-time bench check (default True; only when ``spec.bench_s > 0``).

    Returns
    -------
    TuneResult
        The best candidate, the history, the final population and the checks.

    Raises
    ------
    TuneError
        The store in ``out`` exists without ``resume``, or is unreadable or made by
        another specification.
    """
    out_p = Path(out) if out is not None else None
    store = None
    if out_p is not None:
        out_p.mkdir(parents=True, exist_ok=True)
        store = TuneStore(out_p / "tune.sqlite", spec, resume)
    say = progress if callable(progress) else (_printer(spec) if progress else None)
    es = _cma(spec)
    history = []
    best: Evaluation | None = None
    best_u = None
    population: list[Evaluation] = []
    t0 = time.perf_counter()
    draws = range(spec.draws)
    try:
        for gen in range(spec.generations):
            xs = es.ask()
            stored = store.get(gen) if store is not None else {}
            todo = [i for i, x in enumerate(xs)
                    if i not in stored or not np.allclose(stored[i][0], x, rtol=0, atol=1e-12)]
            evals: list[Evaluation | None] = [None] * len(xs)
            for i in set(range(len(xs))) - set(todo):
                evals[i] = _from_dict(stored[i][1])
            if todo:
                fresh = evaluate(spec, [spec.values(xs[i]) for i in todo], draws)
                for i, e in zip(todo, fresh, strict=True):
                    evals[i] = e
                if store is not None:
                    store.put(gen, xs, evals)
            es.tell(xs, [e.cost for e in evals])
            population = list(evals)
            g_best = min(range(len(evals)), key=lambda i: evals[i].cost)
            if best is None or evals[g_best].cost < best.cost:
                best, best_u = evals[g_best], list(xs[g_best])
            history.append({"generation": gen + 1, "best_cost": best.cost,
                            "generation_best_cost": evals[g_best].cost,
                            "best_held": best.held, "runs": best.runs,
                            "computed": len(todo), "wall_s": time.perf_counter() - t0})
            if say:
                say(history[-1])
    finally:
        if store is not None:
            store.close()
    assert best is not None and best_u is not None
    valid = [i for i, e in enumerate(population) if not e.invalid]
    pts = [(e.p95_settling_s, -e.delay_margin_s if not math.isnan(e.delay_margin_s)
            else math.inf, e.p95_peak_current_A) for e in (population[i] for i in valid)]
    front = [valid[j] for j in pareto_front(pts)]
    note = (lambda m: sys.stderr.write(f"  {m}\n")) if progress is True else (lambda m: None)
    held_out = None
    if verify and spec.held_out_runs:
        note(f"held-out check: the best gains on {spec.held_out_runs} fresh draws ...")
        held_out = _held_out(spec, best.values, out_p)
    bench_res = None
    if bench and spec.bench_s > 0:
        note(f"bench: {spec.bench_s:g} s in real time at {spec.bench_rate_Hz:g} Hz, CAN-like "
             f"delay (bus load {spec.bench_bus_load:g}) ...")
        bench_res = _bench(spec, best.values, out_p)
    res = TuneResult(spec, best, history, population, front, held_out, bench_res, out_p)
    if out_p is not None:
        write_outputs(res)
    return res


def _held_out(spec: TuneSpec, values: dict[str, float], out: Path | None) -> dict[str, Any]:
    """The tuned gains on fresh draws: the failure rate (any requirement not held) with
    its Wilson 95 % interval, per case and in all; block-wise so the memory stays small."""
    n_case = max(1, -(-spec.held_out_runs // len(spec.cases)))
    cases: dict[str, Any] = {}
    fails_all = runs_all = 0
    worst: dict[str, Any] = {}
    iae_all = []
    for case in spec.cases:
        sub = TuneSpec(**{**spec.__dict__, "cases": (case,)})
        fails = 0
        by_req: dict[str, int] = {}
        for start in range(0, n_case, 256):
            rows: list = []
            ks = range(HELD_OUT_START + start, HELD_OUT_START + min(n_case, start + 256))
            if evaluate(sub, [values], ks, rows=rows)[0].invalid:
                # the controller cannot be built for some drawn plant: draw by draw, and
                # such a draw is a failed run (requirement "design")
                rows = []
                for k in ks:
                    if evaluate(sub, [values], [k], rows=rows)[0].invalid:
                        fails += 1
                        by_req["design"] = by_req.get("design", 0) + 1
                        iae_all.append(LOST_IAE_MM_S)
                        worst.setdefault(case.name, {"draw": k, "not_held": ["design"],
                                                     "params": case.sweep.draw(k)})
            for _, _, k, m, ch in rows:
                bad = [r for r, (h, _) in ch.items() if not h]
                fails += bool(bad)
                for r in bad:
                    by_req[r] = by_req.get(r, 0) + 1
                iae_all.append(m["iae_m_s"] * 1e3 if m["status"] == "completed"
                               else LOST_IAE_MM_S)
                if bad and case.name not in worst:
                    worst[case.name] = {"draw": k, "not_held": bad,
                                        "params": case.sweep.draw(k)}
        lo, hi = wilson_interval(fails, n_case)
        cases[case.name] = {"runs": n_case, "failures": fails, "failure_rate": fails / n_case,
                            "interval95": [lo, hi], "not_held_by_requirement": by_req}
        fails_all += fails
        runs_all += n_case
    lo, hi = wilson_interval(fails_all, runs_all)
    iae = np.asarray(iae_all)
    edges = np.logspace(math.log10(max(float(iae.min()), 1e-6)),
                        math.log10(max(float(iae.max()), 1e-6) * 1.0001), 41)
    counts = np.histogram(np.clip(iae, edges[0], edges[-1]), bins=edges)[0]
    return {"runs": runs_all, "failures": fails_all, "failure_rate": fails_all / runs_all,
            "iae_histogram": {"edges_mm_s": edges.tolist(), "counts": counts.tolist()},
            "interval95": [lo, hi], "cases": cases, "first_failure": worst,
            "iae_mm_s": {"p50": _quantile(iae, 0.5), "p95": _quantile(iae, 0.95),
                         "max": float(iae.max())},
            "draws_from": HELD_OUT_START}


def _bench(spec: TuneSpec, values: dict[str, float], out: Path | None) -> dict[str, Any]:
    """A run of the tuned controller on the real-time bench with a CAN-like delay."""
    import tempfile

    from .bench import BenchConfig, run_bench

    cfg = BenchConfig(controller=spec.controller, controller_params=spec.params_of(values),
                      duration_s=spec.bench_s, rate_Hz=spec.bench_rate_Hz,
                      bus_load=spec.bench_bus_load, live=False)
    scratch = None if out is not None else tempfile.TemporaryDirectory(prefix="tune-bench-")
    where = out / "bench" if out is not None else Path(scratch.name)
    try:
        r = run_bench(cfg, where)
    except (MaglevError, OSError) as exc:
        return {"ok": False, "error": str(exc)}
    finally:
        if scratch is not None:  # the run's files were asked not to be kept
            scratch.cleanup()
    m = metrics.performance_metrics(r.run)
    return {"ok": r.run.ok, "status": r.run.status, "duration_s": spec.bench_s,
            "rate_Hz": spec.bench_rate_Hz, "bus_load": spec.bench_bus_load,
            "settling_time_s": m["settling_time_s"],
            "steady_state_error_m": m["steady_state_error_m"],
            "peak_current_A": m["peak_current_A"],
            "dir": str(where) if scratch is None else None}


def _printer(spec: TuneSpec):
    """A progress bar (tqdm) over the generations, with the best cost so far and how many
    of the best candidate's runs hold every requirement; one line per generation is kept
    in the result's history (``tune.json``)."""
    from tqdm import tqdm

    n_runs = spec.population * spec.draws * len(spec.cases)
    sys.stderr.write(f"  tuning {spec.controller} ({', '.join(p.name for p in spec.parameters)})"
                     f": {spec.generations} generations of {spec.population} candidates x "
                     f"{spec.draws} draws x {len(spec.cases)} cases = {n_runs} runs each\n")
    bar = tqdm(total=spec.generations, unit="gen", desc="  CMA-ES", file=sys.stderr,
               dynamic_ncols=True, mininterval=0.2)

    def cb(h: dict) -> None:
        bar.set_postfix_str(f"best cost {h['best_cost']:.4g}, requirements held in "
                            f"{h['best_held']}/{h['runs']} runs", refresh=False)
        bar.update(h["generation"] - bar.n)
        if h["generation"] >= spec.generations:
            bar.close()

    return cb


# ---- outputs -------------------------------------------------------------------------------
def tuned_scenario(res: TuneResult) -> dict[str, Any]:
    """The first case's base scenario with the tuned controller: a scenario file that
    ``maglev simulate --scenario`` accepts."""
    sc = res.spec.cases[0].sweep._base()
    data = {k: v for k, v in sc.data.items() if k != "controller"}
    data["name"] = f"{res.spec.name}-tuned"
    data["title"] = (f"{res.spec.controller} tuned to {res.spec.name} (our design, "
                     f"maglev tune; base scenario {sc.name})")
    data["controller"] = {"name": res.spec.controller,
                          "params": res.spec.params_of(res.best.values)}
    return data


def write_outputs(res: TuneResult) -> None:
    from ._toml import dumps

    out = res.out
    assert out is not None
    _atomic_write(out / "tune.json", json.dumps(res.summary(), indent=1))
    _atomic_write(out / "tuned.toml", dumps(tuned_scenario(res)))
    from .plotting import plot_tuning
    from .report import _html

    plot_tuning(res, out / "tune.png")
    md = report_markdown(res)
    _atomic_write(out / "report.md", md)
    _atomic_write(out / "report.html", _html(md, [out / "tune.png"],
                                             title=f"tuning {res.spec.name}"))


def report_markdown(res: TuneResult) -> str:
    """The tuning report: what was tuned and how, the gains, every requirement held or
    not (tuning runs and held-out runs, per case), the delay margin, the bench run, the
    held-out cost distribution and the final population's Pareto front."""
    spec, b, ho, bench = res.spec, res.best, res.held_out, res.bench

    def v(x, nd=4, unit=""):
        return "—" if x is None else ("inf" if isinstance(x, float) and math.isinf(x) else
                                      f"{x:.{nd}g}{unit}")

    md = [f"# Tuning {spec.controller} to {spec.name}", "",
          f"> **Our design**: gains found by `maglev tune` (CMA-ES, {spec.generations} "
          f"generations of {spec.population}, {spec.draws} draws per case and candidate, "
          f"seed {spec.seed}), not the paper's. Specification: `{spec.path}`.", "",
          "## Gains", "", "| parameter | range | scale | tuned |", "|---|---|---|---|"]
    for p in spec.parameters:
        md.append(f"| {p.name} | {v(p.low)} .. {v(p.high)} | {p.scale} | "
                  f"{v(b.values[p.name], 6)} |")
    if spec.controller_params:
        md += ["", "Fixed: " + ", ".join(f"`{k} = {x}`" for k, x in
                                         spec.controller_params.items()) + "."]
    md += ["", f"Cost {v(b.cost)} = {spec.objective} {v(b.objective)} + {v(spec.penalty)} x "
           f"violation {v(b.violation)}; every requirement held in {b.held} of {b.runs} "
           "tuning runs.", "", "## Requirements", "",
           "| case | requirement | limit | tuning runs holding it | held-out runs missing it |",
           "|---|---|---|---|---|"]
    units = {"settling_s": " s", "overshoot_percent": " %", "steady_state_error_m": " m",
             "peak_current_A": " A"}
    for c in spec.cases:
        r = c.requirements
        miss = (ho or {}).get("cases", {}).get(c.name, {}).get("not_held_by_requirement", {})
        n_ho = (ho or {}).get("cases", {}).get(c.name, {}).get("runs")
        limits = {k: getattr(r, k) for k in units if math.isfinite(getattr(r, k))}
        rows = [("levitation", "no contact")] + [(k, v(x, 4, units[k])) for k, x in
                                                  limits.items()]
        if r.no_chattering:
            rows.append(("no_chattering", "metrics.chattering"))
        for k, lim in rows:
            label = f"{k} (about the {r.settling_about})" if k == "settling_s" else k
            held = b.held_by.get(k)
            md.append(f"| {c.name} | {label} | {lim} | "
                      f"{'—' if held is None else f'{held * 100:.0f} % (all cases)'} | "
                      f"{miss.get(k, 0)} of {n_ho if n_ho else '—'} |")
    dm = b.delay_margin_s
    need = spec.min_delay_margin_s
    md += ["", "## Verification", "",
           f"- Exact linear delay margin of the tuned loop: "
           f"{v(dm * 1e3 if math.isfinite(dm) else dm, 4, ' ms')}"
           + (f" (required >= {need * 1e3:g} ms: {'held' if dm >= need else '**not held**'})"
              if need > 0 else "") + "."]
    if ho:
        lo, hi = ho["interval95"]
        md.append(f"- Held-out draws (never used in tuning, from draw {ho['draws_from']}): "
                  f"{ho['failures']} of {ho['runs']} runs miss a requirement, "
                  f"{ho['failure_rate'] * 100:.2f} % (95 % interval {lo * 100:.2f} .. "
                  f"{hi * 100:.2f} %); IAE p50 {v(ho['iae_mm_s']['p50'])}, p95 "
                  f"{v(ho['iae_mm_s']['p95'])}, max {v(ho['iae_mm_s']['max'])} mm s.")
    else:
        md.append("- No held-out check was run.")
    if bench:
        if "status" in bench:
            md.append(f"- Real-time bench ({bench['duration_s']:g} s at {bench['rate_Hz']:g} Hz, "
                      f"CAN-like delay at bus load {bench['bus_load']:g}): {bench['status']}; "
                      f"settling {v(bench['settling_time_s'], 3, ' s')}, error "
                      f"{v(bench['steady_state_error_m'], 3, ' m')}, peak current "
                      f"{v(bench['peak_current_A'], 3, ' A')}. The bench runs at its own rate, "
                      f"not the cases' 10 kHz: a loop with little delay margin can fail "
                      f"there.")
        else:
            md.append(f"- Real-time bench: not run ({bench.get('error')}).")
    md += ["", "## The final population and its Pareto front", "",
           "Settling time (p95 over the cases that require it), exact delay margin and peak "
           "current (p95): the non-dominated candidates are marked.", "",
           "| | cost | p95 settling | delay margin | p95 peak current | held | "
           + " | ".join(p.name for p in spec.parameters) + " |",
           "|---|---|---|---|---|---|" + "---|" * len(spec.parameters)]
    for i, e in sorted(enumerate(res.population), key=lambda ie: ie[1].cost):
        mark = "Pareto" if i in res.pareto else ""
        md.append(f"| {mark} | {v(e.cost)} | {v(e.p95_settling_s, 3, ' s')} | "
                  f"{v(e.delay_margin_s * 1e3, 3, ' ms')} | {v(e.p95_peak_current_A, 3, ' A')} "
                  f"| {e.held}/{e.runs} | "
                  + " | ".join(v(e.values[p.name], 4) for p in spec.parameters) + " |")
    md += ["", "![Convergence, the final population, the held-out check and the held-out "
           "cost distribution](tune.png)", ""]
    return "\n".join(md)


def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file (never half-written)."""
    import os

    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
