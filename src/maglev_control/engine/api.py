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
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..controllers import Controller, get_controller
from ..delay import DelayModel, as_delay_model
from ..errors import (
    ConfigurationError,
    NumericsWarning,
    ParameterError,
    check_nonnegative,
    check_positive,
)
from ..plants import PlantModel, PlantPlug, plant_id
from ..sensors import SensorModel
from . import _layout as EL
from ._compile_lock import ensure_compiled
from ._kernel import Grid, Inputs, Outputs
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
        """Controller tick times [s].

        Returns
        -------
        numpy.ndarray
            The ``n_ticks`` tick times [s], from 0 in steps of the controller period.
        """
        return np.arange(self.n_ticks) * (self.steps_per_tick * self.dt_s)

    def describe(self) -> dict[str, Any]:
        """The grid's settings, JSON-serialisable (as recorded in a result's ``meta``).

        Returns
        -------
        dict
            ``duration_s`` [s], ``dt_s`` [s], ``controller_rate_Hz`` [Hz],
            ``actuation_delay_s`` [s] and ``record_every``.
        """
        return {"duration_s": self.duration_s, "dt_s": self.dt_s,
                "controller_rate_Hz": self.controller_rate_Hz,
                "actuation_delay_s": self.actuation_delay_s, "record_every": self.record_every}


def _per_point(value: Any, P: int, what: str) -> tuple:
    """``value`` for every point: a sequence of P entries, or one entry repeated."""
    if isinstance(value, (list, tuple)):
        if len(value) != P:
            raise ParameterError(f"{what}: {len(value)} entries given for {P} levitation "
                                 f"point(s); give one, or one per point")
        return tuple(value)
    return (value,) * P


@dataclass(frozen=True)
class RunSpec:
    """Everything that defines one run besides the time grid.

    A run has the plant's ``P`` levitation points (1 for the single magnet); the
    per-point settings (controller, delay, sensor, target) take one value for every
    point or a sequence of ``P``.

    Parameters
    ----------
    controller : Controller, name, or sequence of P (one class)
    plant : PlantModel or another plant plug (:mod:`maglev_control.plants`)
    initial_state : ndarray
        The plant's state vector, for the magnet ``(gap_m, velocity_m_s, current_A)``
        (every point) or ``(3 P,)``; default: the plant's ``default_start`` (the
        magnet: resting on the skids).
    target_gap_m : float or sequence of P
        Default: the plant's target gap.
    delay : DelayModel, seconds, None, or sequence of P
        Measurement-path delay of each point.
    sensor : SensorModel or sequence of P
    seed : int
        Seeds the sensor noise and any random delay of this run.
    """

    controller: Controller | Sequence[Controller]
    plant: PlantPlug = field(default_factory=PlantModel)
    initial_state: np.ndarray | None = None
    target_gap_m: float | Sequence[float] | None = None
    delay: DelayModel | float | None | Sequence[Any] = None
    sensor: SensorModel | Sequence[SensorModel] = field(default_factory=SensorModel)
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.plant, PlantPlug):
            raise ParameterError(f"plant must be a PlantModel or another plant plug, got "
                                 f"{type(self.plant).__name__}")
        P = self.plant.n_points
        ctrls = tuple(c if isinstance(c, Controller) else get_controller(c)
                      for c in _per_point(self.controller, P, "controller"))
        if len({type(c) for c in ctrls}) > 1:
            raise ConfigurationError("every point of a run needs the same controller class "
                                     "(one compiled law); parameters may differ")
        object.__setattr__(self, "controller", ctrls[0] if P == 1 and not isinstance(
            self.controller, (list, tuple)) else ctrls)
        object.__setattr__(self, "_controllers", ctrls)
        need = ctrls[0].second_channel
        if need is not None and need != self.plant.second_channel:
            raise ConfigurationError(
                f"controller {ctrls[0].name!r} reads the {need} on the second measured "
                f"channel, but {type(self.plant).__name__} supplies its "
                f"{self.plant.second_channel} there (the girder plant: "
                f"second_channel='acceleration'; or choose the law's other velocity source)")
        x0 = (self.plant.initial_state(self.plant.default_start) if self.initial_state is None
              else self.initial_state)
        object.__setattr__(self, "initial_state", self.plant.check_initial_state(x0))
        targets = []
        for p, tg in enumerate(_per_point(self.target_gap_m, P, "target_gap_m")):
            pp = self.plant.point_plant(p)
            tg = pp.params.target_gap_m if tg is None else tg
            tg = check_positive("target_gap_m", tg, "m")
            if not (pp.rail_gap_m < tg < pp.skid_gap_m):
                raise ParameterError(f"target_gap_m must lie in ({pp.rail_gap_m}, "
                                     f"{pp.skid_gap_m}) m, got {tg} m")
            targets.append(tg)
        object.__setattr__(self, "_targets", tuple(targets))
        if not isinstance(self.target_gap_m, (list, tuple)):
            object.__setattr__(self, "target_gap_m", targets[0])
        delays = tuple(as_delay_model(d) for d in _per_point(self.delay, P, "delay"))
        object.__setattr__(self, "_delays", delays)
        if not isinstance(self.delay, (list, tuple)):
            object.__setattr__(self, "delay", delays[0])
        sensors = _per_point(self.sensor, P, "sensor")
        for sn in sensors:
            if not isinstance(sn, SensorModel):
                raise ParameterError(f"sensor must be a SensorModel, got {type(sn).__name__}")
        object.__setattr__(self, "_sensors", sensors)
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) \
                or self.seed < 0:
            raise ParameterError(f"seed must be an integer >= 0, got {self.seed!r}")

    @property
    def n_points(self) -> int:
        """Levitation points of the run."""
        return self.plant.n_points

    @property
    def controllers(self) -> tuple[Controller, ...]:
        """The controller of each point."""
        return self._controllers  # type: ignore[attr-defined]

    @property
    def delays(self) -> tuple[DelayModel, ...]:
        """The measurement delay of each point."""
        return self._delays  # type: ignore[attr-defined]

    @property
    def sensors(self) -> tuple[SensorModel, ...]:
        """The sensors of each point."""
        return self._sensors  # type: ignore[attr-defined]

    @property
    def targets(self) -> tuple[float, ...]:
        """The target gap of each point [m]."""
        return self._targets  # type: ignore[attr-defined]


@dataclass
class _Packed:
    """Arrays of one run, ready for a kernel (P points)."""

    pp: np.ndarray  # (NPP,)
    x0: np.ndarray  # (N,)
    ref: np.ndarray  # (P,)
    cp: np.ndarray  # (P, NC)
    cs: np.ndarray  # (P, NS)
    ages: np.ndarray  # (P, Ta)
    sens: np.ndarray  # (P, 6)
    seeds: np.ndarray  # (P,) uint64
    delay_stats: tuple[dict[str, Any], ...] = ()  # (P,) what each point's draw measured


def _pack_run(spec: RunSpec, grid: TimeGrid, ticks: np.ndarray | None = None) -> _Packed:
    """One run's inputs (``ticks``: the grid's tick times, computed once for a batch)."""
    P = spec.n_points
    if ticks is None:
        ticks = grid.tick_times()
    cps, css, ages, stats = [], [], [], []
    shared = None
    d0 = spec.delays[0]
    if P > 1 and getattr(d0, "shared_bus", False):
        if any(d is not d0 for d in spec.delays):
            raise ConfigurationError("a shared bus (shared_bus=True) carries every point's "
                                     "frame: give the run one delay model instance for all "
                                     "its points")
        shared = d0.draw_points(ticks, np.random.default_rng([spec.seed, 1]), P)
    for p in range(P):
        st = spec.controllers[p].init(spec.plant.point_plant(p), grid.period_s)
        cps.append(st.params)
        css.append(st.values.copy())
        d = spec.delays[p]
        rng = np.random.default_rng([spec.seed, 1] if p == 0 else [spec.seed, 1, p])
        const = d.constant_value
        if shared is not None:
            drawn = shared[p]
        else:
            drawn = d.draw(ticks, rng) if const is None else None
        ages.append(np.array([const]) if drawn is None else drawn.ages)
        stats.append({} if drawn is None else drawn.stats)
    tau = spec.plant.state_delay_s
    if tau and tau < grid.dt_s * (1 - 1e-9):
        raise ConfigurationError(
            f"state_delay.tau_s={tau:g} s must be at least one step dt_s={grid.dt_s:g} s (or 0)")
    width = max(a.shape[0] for a in ages)
    return _Packed(pp=spec.plant.pack(), x0=spec.initial_state.copy(),
                   ref=np.array(spec.targets, dtype=float), cp=np.stack(cps),
                   cs=np.stack(css) if css[0].size else np.zeros((P, 1)),
                   ages=np.stack([np.broadcast_to(a, (width,)) for a in ages]),
                   sens=np.stack([sn.pack() for sn in spec.sensors]),
                   seeds=run_seeds(spec.seed, P), delay_stats=tuple(stats))


def _pack_all(specs: Sequence[RunSpec], grid: TimeGrid) -> list[_Packed]:
    """Every run's inputs; runs whose delay draws let go of the GIL (a CAN bus, drawn
    compiled) are drawn in parallel threads, one per engine thread (each run's draw has
    its own generator, so the result does not depend on the order)."""
    threaded = len(specs) > 1 and any(getattr(d, "draws_in_threads", False)
                                      for s in specs for d in s.delays)
    ticks = grid.tick_times()  # once (a 5 s grid at 10 kHz: 400 kB, fresh pages each time)
    ticks.flags.writeable = False  # shared by every run's draw
    if not threaded:
        return [_pack_run(s, grid, ticks) for s in specs]
    import numba

    with ThreadPoolExecutor(max(1, numba.get_num_threads())) as pool:
        return list(pool.map(lambda s: _pack_run(s, grid, ticks), specs))


def _ring_size(packed: Sequence[_Packed], specs: Sequence[RunSpec], grid: TimeGrid) -> int:
    max_age = max(float(p.ages.max()) for p in packed)
    max_tau = max(s.plant.state_delay_s for s in specs)
    return int(math.ceil(max(max_age, max_tau) / grid.dt_s)) + 3


def _one_or_list(items: Sequence[Any]) -> Any:
    return items[0] if len(items) == 1 else list(items)


def _meta(spec: RunSpec, grid: TimeGrid, engine: str, packed: _Packed,
          law_impl: str = "numba") -> dict[str, Any]:
    delays = [{**d.describe(), **st} for d, st in zip(spec.delays, packed.delay_stats,
                                                      strict=True)]
    return {
        "controller": _one_or_list([c.describe() for c in spec.controllers]),
        "plant": spec.plant.describe(),
        "skid_gap_m": spec.plant.point_plant(0).skid_gap_m,
        "initial_state": spec.initial_state.tolist(),
        "target_gap_m": _one_or_list(spec.targets),
        "delay": _one_or_list(delays),
        "sensor": _one_or_list([vars(sn).copy() for sn in spec.sensors]),
        "grid": grid.describe(),
        "seed": spec.seed,
        "engine": engine,
        "controller_impl": law_impl,
    }


#: how the controller's law runs: ``auto`` — the engine's own (the compiled law in the
#: compiled engine, its Python source in the plain-Python one); ``numba`` — the compiled
#: law; ``python`` — its Python source; ``c`` / ``c-float32`` — the law exported to C
#: (:mod:`maglev_control.export`), compiled by the system compiler and called from the
#: plain-Python engine's loop
CONTROLLER_IMPLS = ("auto", "numba", "python", "c", "c-float32")


def _choose_impl(controller: Controller, engine: str, impl: str) -> tuple[str, str]:
    """``(engine, law_impl)`` for an engine choice and a controller implementation."""
    if impl not in CONTROLLER_IMPLS:
        raise ParameterError(f"controller_impl must be one of {CONTROLLER_IMPLS}, got {impl!r}")
    if impl == "auto" or (impl == "numba" and engine in ("auto", "compiled")):
        eng = _choose_engine(controller, engine)
        return eng, ("numba" if eng == "compiled" else "python")
    if engine == "compiled":
        raise ConfigurationError(
            f"controller_impl={impl!r} runs the law from the plain-Python engine's loop "
            f"(the compiled kernel inlines the numba law): use engine='python' or 'auto'")
    if not controller.compiled:
        raise ConfigurationError(
            f"controller_impl={impl!r} needs a compiled law; controller {controller.name!r} "
            f"is written only in Python (_update_impl)")
    return "python", impl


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


def _alloc(R: int, grid: TimeGrid, nsig: int, N: int, P: int) -> Outputs:
    n = _n_records(grid)
    return Outputs(time=np.zeros((R, n)), state=np.zeros((R, n, N)),
                   meas=np.zeros((R, n, P, 3)), cmd=np.zeros((R, n, P)),
                   age=np.zeros((R, n, P)), sig=np.zeros((R, n, P, nsig)),
                   status=np.zeros(R, dtype=np.int64), t_end=np.zeros(R),
                   n_valid=np.zeros(R, dtype=np.int64), where=np.zeros(R, dtype=np.int64))


def _stack(packed: Sequence[_Packed], orow: np.ndarray) -> Inputs:
    ages_all = [p.ages for p in packed]
    first = ages_all[0]
    if all(a.shape == first.shape and np.array_equal(a, first) for a in ages_all[1:]):
        # one shared row: the kernel then stores only the history nodes it will read
        ages = first[np.newaxis]
    else:
        width = max(a.shape[1] for a in ages_all)
        ages = np.stack([np.broadcast_to(a, (a.shape[0], width)) for a in ages_all])
    return Inputs(pp=np.ascontiguousarray(np.stack([p.pp for p in packed])),
                  x0=np.ascontiguousarray(np.stack([p.x0 for p in packed])),
                  cp=np.ascontiguousarray(np.stack([p.cp for p in packed])),
                  cs=np.ascontiguousarray(np.stack([p.cs for p in packed])),
                  ref=np.ascontiguousarray(np.stack([p.ref for p in packed])),
                  ages=np.ascontiguousarray(ages, dtype=float),
                  sens=np.ascontiguousarray(np.stack([p.sens for p in packed])),
                  seeds=np.ascontiguousarray(np.stack([p.seeds for p in packed]),
                                             dtype=np.uint64),
                  orow=np.ascontiguousarray(orow, dtype=np.int64))


def _squeeze(a: np.ndarray, P: int) -> np.ndarray:
    return a[:, 0] if P == 1 else a


def _results(specs: Sequence[RunSpec], grid: TimeGrid, out: Outputs, engine: str,
             packed: Sequence[_Packed], law_impl: str = "numba") -> list[SimulationResult]:
    res = []
    for r, spec in enumerate(specs):
        n = int(out.n_valid[r])
        P = spec.n_points
        states = out.state[r, :n]
        outs = spec.plant.outputs_from_states(states)
        ms = out.meas[r, :n]
        names = spec.controllers[0].signal_names
        code = int(out.status[r])
        where = int(out.where[r])
        res.append(SimulationResult(
            time=out.time[r, :n], gap=_squeeze(outs["gap"], P),
            velocity=_squeeze(outs["velocity"], P), current=_squeeze(outs["current"], P),
            command=_squeeze(out.cmd[r, :n], P),
            measured={k: _squeeze(ms[:, :, c], P)
                      for c, k in enumerate(("gap", "velocity", "current"))},
            delay=_squeeze(out.age[r, :n], P),
            signals={k: _squeeze(out.sig[r, :n, :, c], P) for c, k in enumerate(names)},
            status=EL.STATUS_NAMES[code], t_end=float(out.t_end[r]),
            reference=spec.targets[0] if P == 1 else np.array(spec.targets),
            force_constant=spec.plant.point_plant(0).params.force_constant,
            meta=_meta(spec, grid, engine, packed[r], law_impl), reason=EL.STATUS_REASONS[code],
            states=states, state_names=spec.plant.state_names,
            event_point=where if where >= 0 else None))
    return res


def _grid(specs: Sequence[RunSpec], grid: TimeGrid, packed: Sequence[_Packed]) -> Grid:
    plant = specs[0].plant
    return Grid(n_ticks=int(grid.n_ticks), spt=int(grid.steps_per_tick), dt=float(grid.dt_s),
                k_act=int(grid.actuation_steps), rec_every=int(grid.record_every),
                ring=int(_ring_size(packed, specs, grid)), n_points=int(plant.n_points),
                n_state=int(plant.n_state), n_srows=int(plant.n_srows), n_q=int(plant.n_q))


def _run_compiled(specs: Sequence[RunSpec], grid: TimeGrid, packed: Sequence[_Packed],
                  progress: Callable[[int, int], None] | None, chunk: int) -> Outputs:
    import numba

    from ._dispatch import sealed_kernel

    kern = sealed_kernel()
    R = len(specs)
    first = specs[0]
    nsig = len(first.controllers[0].signal_names)
    out = _alloc(R, grid, nsig, first.plant.n_state, first.n_points)
    I = _stack(packed, first.plant.output_rows())
    G = _grid(specs, grid, packed)
    mid = plant_id(first.plant.kernel)
    cid = first.controllers[0].kernel_id
    if R == 1:
        # (a cold cache: one process compiles, the others wait for it, then load)
        ensure_compiled(kern.run_chunk, mid, cid, G, I, out)
        kern.run_chunk(mid, cid, G, I, out)
        return out
    # the chunks of a block run on numba's thread count of threads (the kernel lets go of
    # the GIL): a prange over the chunks in the kernel cost the first compile a minute
    # (its gufunc's lowering re-optimised the whole kernel), and the kernel is compiled for
    # one set of argument types, a chunk's and a single run's alike
    per_run_ages = I.ages.shape[0] > 1
    # blocks of chunks so that long batches can report progress
    block = max(chunk * (os.cpu_count() or 1) * 2, chunk)
    threads = max(1, min(numba.get_num_threads(), math.ceil(R / chunk)))

    def args(a: int, b: int) -> tuple:
        Ic = I._replace(**{k: getattr(I, k)[a:b] for k in I._fields
                           if k not in ("orow", "ages")},
                        ages=I.ages[a:b] if per_run_ages else I.ages)
        return mid, cid, G, Ic, Outputs(*(v[a:b] for v in out))

    def run(a: int, b: int) -> None:
        kern.run_chunk(*args(a, b))

    # the kernel is compiled or loaded here, in the calling thread, which a Ctrl-C can
    # interrupt (in a pool thread the interpreter would wait for a cold compile, minutes,
    # before it exits); on a cold cache one process compiles, the others wait, then load
    ensure_compiled(kern.run_chunk, *args(0, min(R, chunk)))
    with ThreadPoolExecutor(threads) if threads > 1 else nullcontext() as pool:
        for a in range(0, R, block):
            b = min(R, a + block)
            starts = range(a, b, chunk)
            ends = [min(b, c + chunk) for c in starts]
            if pool is None:
                for c, e in zip(starts, ends, strict=True):
                    run(c, e)
            else:
                list(pool.map(run, starts, ends))
            if progress is not None:
                progress(b, R)
    return out


def _run_python(specs: Sequence[RunSpec], grid: TimeGrid, packed: Sequence[_Packed],
                progress: Callable[[int, int], None] | None, law_impl: str = "python"
                ) -> Outputs:
    from ._reference import run_reference

    R = len(specs)
    first = specs[0]
    out = _alloc(R, grid, len(first.controllers[0].signal_names), first.plant.n_state,
                 first.n_points)
    for r, (spec, pk) in enumerate(zip(specs, packed, strict=True)):
        run_reference(spec, grid, pk, out, r, law_impl)
        if progress is not None:
            progress(r + 1, R)
    return out


def _caller_level() -> int:
    """The ``stacklevel`` that points a warning at the first frame outside this package
    (the user's call, through ``simulate`` or a study)."""
    import sys

    pkg = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    f, level = sys._getframe(1), 1
    while f is not None and os.path.abspath(f.f_code.co_filename).startswith(pkg):
        f, level = f.f_back, level + 1
    return level


def simulate_batch(
    specs: Sequence[RunSpec], grid: TimeGrid | None = None, *, engine: EngineName = "auto",
    progress: bool | Callable[[int, int], None] = False, chunk: int | str = "auto",
    controller_impl: str = "auto",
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
    controller_impl : {"auto", "numba", "python", "c", "c-float32"}
        How the law runs (:data:`CONTROLLER_IMPLS`): the engine's own (default), or, on
        the plain-Python engine, the numba law, its Python source, or the law exported
        to C (float64 or float32) — the deployment check of ``maglev export-c``.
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
        c0, ck = first.controllers[0], s.controllers[0]
        if type(ck) is not type(c0):
            raise ConfigurationError(
                f"specs[{k}] uses controller {ck.name!r} but specs[0] uses "
                f"{c0.name!r}; run one batch per controller")
        if s.plant.kernel is not first.plant.kernel or s.plant.batch_key != \
                first.plant.batch_key:
            raise ConfigurationError(
                f"specs[{k}] uses plant {s.plant.batch_key!r} but specs[0] uses "
                f"{first.plant.batch_key!r}; run one batch per plant model and input model")
        if (s.plant.n_points, s.plant.n_state) != (first.plant.n_points, first.plant.n_state):
            raise ConfigurationError(
                f"specs[{k}] has {s.plant.n_points} point(s) and {s.plant.n_state} states, "
                f"specs[0] {first.plant.n_points} and {first.plant.n_state}; one batch per "
                f"plant layout")
    said: set[str] = set()
    for s in specs:
        for w in s.plant.step_warnings(grid.dt_s):
            if w not in said:
                said.add(w)
                warnings.warn(w, NumericsWarning, stacklevel=_caller_level())
    eng, law_impl = _choose_impl(first.controllers[0], engine, controller_impl)
    cb = _progress_printer() if progress is True else (progress or None)
    t0 = _time.perf_counter()
    packed = _pack_all(specs, grid)
    if eng == "compiled":
        out = _run_compiled(specs, grid, packed, cb, int(chunk))
    else:
        if len(specs) > 1 or grid.n_ticks > 20000:
            warnings.warn("the plain-Python engine is about 100x slower than the compiled one; "
                          "give the controller a kernel to use engine='compiled'", stacklevel=2)
        out = _run_python(specs, grid, packed, cb, law_impl)
    res = _results(specs, grid, out, eng, packed, law_impl)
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
    controller_impl: str = "auto",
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
    controller_impl : {"auto", "numba", "python", "c", "c-float32"}
        See :func:`simulate_batch` (``"c"``: the law exported to C runs the loop).

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> r = simulate("pd", duration_s=0.5, delay=1e-3)
    >>> r.status
    'completed'
    >>> bool(abs(r.gap[-1] - 0.0085) < 1e-5)
    True
    """
    plant = PlantModel() if plant is None else plant
    ctrl = get_controller(controller, **(controller_params or {}))
    x0 = plant.initial_state(start) if initial_state is None else np.asarray(initial_state, float)
    spec = RunSpec(controller=ctrl, plant=plant, initial_state=x0, target_gap_m=target_gap_m,
                   delay=delay, sensor=SensorModel() if sensor is None else sensor, seed=seed)
    grid = TimeGrid(duration_s=duration_s, dt_s=dt_s, controller_rate_Hz=controller_rate_Hz,
                    actuation_delay_s=actuation_delay_s, record_every=record_every)
    return simulate_batch([spec], grid, engine=engine, controller_impl=controller_impl)[0]
