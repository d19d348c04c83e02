"""The simulation engine: sampled-data control of the continuous plant.

The plant is integrated with fixed-step RK4 at ``dt_s`` (default 10 us); the
controller runs at ``controller_rate_Hz`` (default 10 kHz, as on a dSPACE test
bed) under zero-order hold; ``dt_s`` must divide the controller period. The
measurement each tick uses comes from a delay model (its age), the command
takes effect after ``actuation_delay_s`` (a multiple of ``dt_s``).

Two implementations of the same loop:

* ``engine="compiled"``: the numba kernel in ``_kernel`` (built-in controllers);
* ``engine="python"``: the plain-Python reference in ``_reference`` (any
  controller, including a user's Python subclass; about 100x slower).

``engine="auto"`` picks the compiled one whenever the controller has a kernel.
:func:`simulate_batch` runs many runs that share the time grid in one call, in
parallel across cores.
"""

from __future__ import annotations

import math
import os
import time as _time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..controllers import Controller, get_controller
from ..delay import DelayModel, as_delay_model
from ..errors import ConfigurationError, ParameterError, check_nonnegative, check_positive
from ..plant import PlantModel
from ..sensors import SensorModel
from . import _layout as L
from ._rng import run_seeds
from .result import BatchResult, SimulationResult

__all__ = ["TimeGrid", "RunSpec", "simulate", "simulate_batch"]

EngineName = Literal["auto", "compiled", "python"]


def _integer_ratio(num: float, den: float, what: str, hint: str) -> int:
    q = num / den
    k = round(q)
    if k < 1 and num > 0:
        raise ConfigurationError(f"{what}: ratio {q:.6g} must be a whole number >= 1; {hint}")
    if abs(q - k) > 1e-9 * max(1.0, abs(q)):
        raise ConfigurationError(f"{what}: ratio {q:.9g} is not a whole number; {hint}")
    return int(k)


@dataclass(frozen=True)
class TimeGrid:
    """Time settings shared by every run of a batch.

    Parameters
    ----------
    duration_s : float
        Simulated time [s], a whole number of controller periods.
    dt_s : float
        RK4 step [s]; must divide the controller period.
    controller_rate_Hz : float
        Controller sample rate [Hz].
    actuation_delay_s : float
        Delay from command computation to its effect on the plant [s], a whole
        number of ``dt_s``.
    record_every : int
        Record one tick in ``record_every`` (1: every tick).
    """

    duration_s: float = 5.0
    dt_s: float = 1e-5
    controller_rate_Hz: float = 1e4
    actuation_delay_s: float = 0.0
    record_every: int = 1

    def __post_init__(self) -> None:
        check_positive("duration_s", self.duration_s, "s")
        check_positive("dt_s", self.dt_s, "s")
        check_positive("controller_rate_Hz", self.controller_rate_Hz, "Hz")
        check_nonnegative("actuation_delay_s", self.actuation_delay_s, "s")
        if not isinstance(self.record_every, (int, np.integer)) or self.record_every < 1:
            raise ParameterError(f"record_every must be an integer >= 1, got {self.record_every!r}")
        if self.dt_s > self.period_s * (1 + 1e-12):
            raise ConfigurationError(
                f"dt_s={self.dt_s:g} s exceeds the controller period {self.period_s:g} s; "
                f"choose dt_s = period / k for a whole k"
            )
        self.steps_per_tick  # noqa: B018 - validates divisibility
        self.n_ticks  # noqa: B018
        self.actuation_steps  # noqa: B018

    @property
    def period_s(self) -> float:
        """Controller period [s]."""
        return 1.0 / self.controller_rate_Hz

    @property
    def steps_per_tick(self) -> int:
        """RK4 steps per controller period."""
        return _integer_ratio(
            self.period_s, self.dt_s, f"dt_s={self.dt_s:g} s must divide the controller period "
            f"{self.period_s:g} s", f"for example dt_s = {self.period_s / 10:g} s")

    @property
    def n_ticks(self) -> int:
        """Controller ticks in the run."""
        return _integer_ratio(
            self.duration_s, self.period_s, f"duration_s={self.duration_s:g} s must be a whole "
            f"number of controller periods ({self.period_s:g} s)",
            f"for example duration_s = {round(self.duration_s / self.period_s) * self.period_s:g}")

    @property
    def actuation_steps(self) -> int:
        """Actuation delay in RK4 steps."""
        if self.actuation_delay_s == 0.0:
            return 0
        return _integer_ratio(
            self.actuation_delay_s, self.dt_s, f"actuation_delay_s={self.actuation_delay_s:g} s "
            f"must be a whole number of steps dt_s={self.dt_s:g} s",
            f"for example {round(self.actuation_delay_s / self.dt_s) * self.dt_s:g} s")

    def tick_times(self) -> np.ndarray:
        """Controller tick times [s]."""
        return np.arange(self.n_ticks) * (self.steps_per_tick * self.dt_s)

    def describe(self) -> dict[str, Any]:
        return {"duration_s": self.duration_s, "dt_s": self.dt_s,
                "controller_rate_Hz": self.controller_rate_Hz,
                "actuation_delay_s": self.actuation_delay_s, "record_every": self.record_every}


@dataclass(frozen=True)
class RunSpec:
    """Everything that defines one run besides the time grid.

    Parameters
    ----------
    controller : Controller
    plant : PlantModel
    initial_state : ndarray, shape (3,)
        ``(gap_m, velocity_m_s, current_A)``.
    target_gap_m : float
    delay : DelayModel
        Measurement-path delay.
    sensor : SensorModel
    seed : int
        Seeds the sensor noise and any random delay of this run.
    """

    controller: Controller
    plant: PlantModel = field(default_factory=PlantModel)
    initial_state: np.ndarray | None = None
    target_gap_m: float | None = None
    delay: DelayModel | float | None = None
    sensor: SensorModel = field(default_factory=SensorModel)
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.controller, Controller):
            object.__setattr__(self, "controller", get_controller(self.controller))
        if not isinstance(self.plant, PlantModel):
            raise ParameterError(f"plant must be a PlantModel, got {type(self.plant).__name__}")
        x0 = self.plant.initial_state("skids") if self.initial_state is None else self.initial_state
        object.__setattr__(self, "initial_state", self.plant.check_initial_state(x0))
        tg = self.plant.params.target_gap_m if self.target_gap_m is None else self.target_gap_m
        tg = check_positive("target_gap_m", tg, "m")
        if not (self.plant.rail_gap_m < tg < self.plant.skid_gap_m):
            raise ParameterError(f"target_gap_m must lie in ({self.plant.rail_gap_m}, "
                                 f"{self.plant.skid_gap_m}) m, got {tg} m")
        object.__setattr__(self, "target_gap_m", tg)
        object.__setattr__(self, "delay", as_delay_model(self.delay))
        if not isinstance(self.sensor, SensorModel):
            raise ParameterError(f"sensor must be a SensorModel, got {type(self.sensor).__name__}")
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ParameterError(f"seed must be an integer >= 0, got {self.seed!r}")


@dataclass
class _Packed:
    """Arrays of one run, ready for a kernel."""

    pp: np.ndarray
    x0: np.ndarray
    ref: float
    cp: np.ndarray
    cs: np.ndarray
    ages: np.ndarray
    sens: np.ndarray
    seed: np.uint64


def _pack_run(spec: RunSpec, grid: TimeGrid) -> _Packed:
    ctrl_state = spec.controller.init(spec.plant, grid.period_s)
    rng = np.random.default_rng([spec.seed, 1])
    const = spec.delay.constant_value
    if const is not None:
        ages = np.array([const])
    else:
        ages = spec.delay.ages(grid.tick_times(), rng)
    tau = spec.plant.state_delay.tau_s if spec.plant.state_delay.is_active else 0.0
    if tau and tau < grid.dt_s * (1 - 1e-9):
        raise ConfigurationError(
            f"state_delay.tau_s={tau:g} s must be at least one step dt_s={grid.dt_s:g} s (or 0)")
    return _Packed(pp=spec.plant.pack(), x0=spec.initial_state.copy(), ref=spec.target_gap_m,
                   cp=ctrl_state.params, cs=ctrl_state.values.copy(), ages=ages,
                   sens=spec.sensor.pack(), seed=run_seeds(spec.seed, 1)[0])


def _ring_size(packed: Sequence[_Packed], grid: TimeGrid) -> int:
    max_age = max(float(p.ages.max()) for p in packed)
    max_tau = max(float(p.pp[L.A2_TAU]) for p in packed)
    return int(math.ceil(max(max_age, max_tau) / grid.dt_s)) + 3


def _meta(spec: RunSpec, grid: TimeGrid, engine: str) -> dict[str, Any]:
    pl = spec.plant
    return {
        "controller": spec.controller.describe(),
        "plant": {"input": pl.input, "mass_kg": pl.params.mass_kg,
                  "mass_offset_kg": pl.mass_offset_kg, "current_limit_A": pl.current_limit_A,
                  "rail_gap_m": pl.rail_gap_m,
                  "inductance_model": "L(x) = mu0 N^2 A / (2 x), Eq. 6",
                  "disturbance": vars(pl.disturbance).copy(),
                  "state_delay": {"a2": pl.state_delay.a2, "tau_s": pl.state_delay.tau_s,
                                  "form": pl.state_delay.form}},
        "skid_gap_m": pl.skid_gap_m,
        "initial_state": spec.initial_state.tolist(),
        "target_gap_m": spec.target_gap_m,
        "delay": spec.delay.describe(),
        "sensor": vars(spec.sensor).copy(),
        "grid": grid.describe(),
        "seed": spec.seed,
        "engine": engine,
    }


def _choose_engine(controller: Controller, engine: str) -> str:
    if engine not in ("auto", "compiled", "python"):
        raise ParameterError(f"engine must be 'auto', 'compiled' or 'python', got {engine!r}")
    if engine == "compiled" and not controller.compiled:
        raise ConfigurationError(
            f"controller {controller.name!r} has no compiled kernel (it is written only in "
            f"Python, as _update_impl); use engine='python', or give it a compiled law "
            f"(see maglev_control.controllers._base)")
    if engine == "auto":
        return "compiled" if controller.compiled else "python"
    return engine


def _n_records(grid: TimeGrid) -> int:
    return (grid.n_ticks - 1) // grid.record_every + 2


def _alloc(R: int, grid: TimeGrid, nsig: int) -> dict[str, np.ndarray]:
    n = _n_records(grid)
    return {
        "out_time": np.zeros((R, n)), "out_state": np.zeros((R, n, 3)),
        "out_meas": np.zeros((R, n, 3)), "out_cmd": np.zeros((R, n)),
        "out_age": np.zeros((R, n)), "out_sig": np.zeros((R, n, nsig)),
        "status": np.zeros(R, dtype=np.int64), "t_end": np.zeros(R),
        "n_valid": np.zeros(R, dtype=np.int64),
    }


def _stack(packed: Sequence[_Packed]) -> dict[str, np.ndarray]:
    ages_all = [p.ages for p in packed]
    first = ages_all[0]
    if all(a.shape == first.shape and np.array_equal(a, first) for a in ages_all[1:]):
        # one shared row: the kernel then stores only the history nodes it will read
        ages = first.reshape(1, -1)
    else:
        width = max(a.shape[0] for a in ages_all)
        ages = np.stack([np.broadcast_to(a, (width,)) for a in ages_all])
    return {
        "pp": np.ascontiguousarray(np.stack([p.pp for p in packed])),
        "x0": np.stack([p.x0 for p in packed]),
        "ref": np.array([p.ref for p in packed]),
        "cp": np.stack([p.cp for p in packed]) if packed[0].cp.size else np.zeros((len(packed), 1)),
        "cs": np.stack([p.cs for p in packed]) if packed[0].cs.size else np.zeros((len(packed), 1)),
        "ages": np.ascontiguousarray(ages),
        "sens": np.stack([p.sens for p in packed]),
        "seeds": np.array([p.seed for p in packed], dtype=np.uint64),
    }


def _results(specs: Sequence[RunSpec], grid: TimeGrid, out: dict[str, np.ndarray],
             engine: str) -> list[SimulationResult]:
    res = []
    for r, spec in enumerate(specs):
        n = int(out["n_valid"][r])
        st = out["out_state"][r, :n]
        ms = out["out_meas"][r, :n]
        names = spec.controller.signal_names
        res.append(SimulationResult(
            time=out["out_time"][r, :n], gap=st[:, 0], velocity=st[:, 1], current=st[:, 2],
            command=out["out_cmd"][r, :n],
            measured={"gap": ms[:, 0], "velocity": ms[:, 1], "current": ms[:, 2]},
            delay=out["out_age"][r, :n],
            signals={k: out["out_sig"][r, :n, c] for c, k in enumerate(names)},
            status=L.STATUS_NAMES[int(out["status"][r])], t_end=float(out["t_end"][r]),
            reason=L.STATUS_REASONS[int(out["status"][r])],
            reference=spec.target_gap_m, force_constant=spec.plant.params.force_constant,
            meta=_meta(spec, grid, engine)))
    return res


def _run_compiled(specs: Sequence[RunSpec], grid: TimeGrid, packed: Sequence[_Packed],
                  progress: Callable[[int, int], None] | None, chunk: int) -> dict:
    from ._dispatch import sealed_kernel

    run_chunk, run_parallel = sealed_kernel()
    R = len(specs)
    nsig = len(specs[0].controller.signal_names)
    out = _alloc(R, grid, nsig)
    arr = _stack(packed)
    model = specs[0].plant.model_code
    cid = specs[0].controller.kernel_id
    common = (model, grid.n_ticks, grid.steps_per_tick, grid.dt_s, grid.actuation_steps,
              grid.record_every, _ring_size(packed, grid))
    per_run_ages = arr["ages"].shape[0] > 1
    if R == 1:
        run_chunk(*common, arr["pp"], arr["x0"], arr["ref"], cid, arr["cp"], arr["cs"],
                  arr["ages"], arr["sens"], arr["seeds"], *out.values())
        return out
    # blocks of chunks so that long batches can report progress
    block = max(chunk * (os.cpu_count() or 1) * 2, chunk)
    done = 0
    for a in range(0, R, block):
        b = min(R, a + block)
        bounds = np.arange(0, b - a + chunk, chunk, dtype=np.int64)
        bounds[-1] = b - a
        bounds = np.unique(bounds)
        sl = slice(a, b)
        blk = {k: v[sl] for k, v in out.items()}
        run_parallel(*common, bounds, arr["pp"][sl], arr["x0"][sl], arr["ref"][sl], cid,
                     arr["cp"][sl], arr["cs"][sl], arr["ages"][sl] if per_run_ages else arr["ages"],
                     arr["sens"][sl], arr["seeds"][sl], *blk.values())
        done = b
        if progress is not None:
            progress(done, R)
    return out


def _run_python(specs: Sequence[RunSpec], grid: TimeGrid, packed: Sequence[_Packed],
                progress: Callable[[int, int], None] | None) -> dict:
    from ._reference import run_reference

    R = len(specs)
    nsig = len(specs[0].controller.signal_names)
    out = _alloc(R, grid, nsig)
    for r, (spec, pk) in enumerate(zip(specs, packed, strict=True)):
        run_reference(spec.controller, spec.plant.model_code, grid, pk, out, r)
        if progress is not None:
            progress(r + 1, R)
    return out


def simulate_batch(
    specs: Sequence[RunSpec], grid: TimeGrid | None = None, *, engine: EngineName = "auto",
    progress: bool | Callable[[int, int], None] = False, chunk: int | str = "auto",
) -> BatchResult:
    """Simulate many runs that share a time grid, in parallel across cores.

    Parameters
    ----------
    specs : sequence of RunSpec
        The runs. They must share the controller class and the plant input model;
        everything else (parameters, gains, initial state, delays, noise, seeds) may
        differ. Run ``k``'s result is identical to simulating ``specs[k]`` alone.
    grid : TimeGrid
        Shared time settings (default ``TimeGrid()``).
    engine : {"auto", "compiled", "python"}
    progress : bool or callable
        ``True`` prints a progress line to stderr; a callable gets ``(done, total)``.
    chunk : int or "auto"
        Runs advanced in lockstep by one worker. ``"auto"`` (default) splits the batch
        evenly over the cores in chunks of at most about 160 runs: the vectorised step
        needs about a hundred runs to hide its dependency chain, and much larger
        chunks fall out of the L2 cache (measured on one core, PD at 10 kHz recording
        every 10th tick: 11.4, 6.4, 6.2, 7.1, 6.8 ns per step and run at 32, 64, 128,
        256, 512 runs).

    Returns
    -------
    BatchResult
    """
    grid = TimeGrid() if grid is None else grid
    specs = list(specs)
    if not specs:
        raise ParameterError("simulate_batch needs at least one RunSpec")
    if chunk == "auto":
        import numba

        threads = max(1, numba.get_num_threads())
        per_thread = math.ceil(len(specs) / threads)
        chunk = max(1, math.ceil(per_thread / math.ceil(per_thread / 160)))
    if not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ParameterError(f"chunk must be an integer >= 1 or 'auto', got {chunk!r}")
    first = specs[0]
    for k, s in enumerate(specs):
        if not isinstance(s, RunSpec):
            raise ParameterError(f"specs[{k}] must be a RunSpec, got {type(s).__name__}")
        if type(s.controller) is not type(first.controller):
            raise ConfigurationError(
                f"specs[{k}] uses controller {s.controller.name!r} but specs[0] uses "
                f"{first.controller.name!r}; run one batch per controller")
        if s.plant.input != first.plant.input:
            raise ConfigurationError(
                f"specs[{k}] uses plant input {s.plant.input!r} but specs[0] uses "
                f"{first.plant.input!r}; run one batch per input model")
    eng = _choose_engine(first.controller, engine)
    cb = _progress_printer() if progress is True else (progress or None)
    t0 = _time.perf_counter()
    packed = [_pack_run(s, grid) for s in specs]
    if eng == "compiled":
        out = _run_compiled(specs, grid, packed, cb, int(chunk))
    else:
        if len(specs) > 1 or grid.n_ticks > 20000:
            warnings.warn("the plain-Python engine is about 100x slower than the compiled one; "
                          "give the controller a kernel to use engine='compiled'", stacklevel=2)
        out = _run_python(specs, grid, packed, cb)
    res = _results(specs, grid, out, eng)
    return BatchResult(runs=res, wall_time_s=_time.perf_counter() - t0)


def _progress_printer() -> Callable[[int, int], None]:
    import sys

    t0 = _time.perf_counter()

    def cb(done: int, total: int) -> None:
        el = _time.perf_counter() - t0
        rate = done / el if el > 0 else float("inf")
        eta = (total - done) / rate if rate > 0 else float("inf")
        end = "\n" if done >= total else "\r"
        sys.stderr.write(f"  {done}/{total} runs  {rate:8.1f} runs/s  ETA {eta:6.1f} s{end}")
        sys.stderr.flush()

    return cb


def simulate(
    controller: str | type[Controller] | Controller = "pd",
    plant: PlantModel | None = None,
    *,
    controller_params: dict[str, Any] | None = None,
    duration_s: float = 5.0,
    dt_s: float = 1e-5,
    controller_rate_Hz: float = 1e4,
    target_gap_m: float | None = None,
    start: str | float = "skids",
    initial_state: Sequence[float] | np.ndarray | None = None,
    delay: DelayModel | float | None = None,
    actuation_delay_s: float = 0.0,
    sensor: SensorModel | None = None,
    seed: int = 0,
    record_every: int = 1,
    engine: EngineName = "auto",
) -> SimulationResult:
    """Simulate one closed-loop run.

    Parameters
    ----------
    controller : str, Controller subclass or instance
        A registered name (``"pd"``, ``"constant"``, ...), a class, or an instance.
    plant : PlantModel
        Default: Table 1 magnet, ideal current source, skids at 16 mm.
    controller_params : dict
        Parameters for the controller when given by name or class.
    duration_s, dt_s, controller_rate_Hz, actuation_delay_s, record_every
        See :class:`TimeGrid`.
    target_gap_m : float
        Target gap [m] (default: the plant's 8.5 mm).
    start : {"skids", "target", "paper-literal"} or float
        Initial gap when ``initial_state`` is not given (see
        :meth:`PlantModel.initial_state`).
    initial_state : (gap_m, velocity_m_s, current_A)
        Explicit initial state.
    delay : DelayModel or float
        Measurement delay model, or a constant delay in seconds (default none).
    sensor : SensorModel
        Noise and quantisation (default ideal).
    seed : int
        Seeds noise and random delays.
    engine : {"auto", "compiled", "python"}

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> r = simulate("pd", duration_s=0.5, delay=1e-3)
    >>> r.status
    'completed'
    >>> abs(r.gap[-1] - 0.0085) < 1e-5
    True
    """
    plant = PlantModel() if plant is None else plant
    ctrl = get_controller(controller, **(controller_params or {}))
    x0 = plant.initial_state(start) if initial_state is None else np.asarray(initial_state, float)
    spec = RunSpec(controller=ctrl, plant=plant, initial_state=x0, target_gap_m=target_gap_m,
                   delay=delay, sensor=SensorModel() if sensor is None else sensor, seed=seed)
    grid = TimeGrid(duration_s=duration_s, dt_s=dt_s, controller_rate_Hz=controller_rate_Hz,
                    actuation_delay_s=actuation_delay_s, record_every=record_every)
    return simulate_batch([spec], grid, engine=engine)[0]
