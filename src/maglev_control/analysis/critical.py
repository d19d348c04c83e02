"""The nonlinear critical delay: bisection on a constant delay with the full simulation.

A run is *unstable* when levitation is lost (rail or skid contact) or an oscillation
is sustained: over the last ``window_s`` of the run the error's amplitude (half its
peak-to-peak) is above ``min_amplitude_m`` (1 um) and either at least
``sustain_ratio`` (0.9) of its amplitude in the window before, or larger than the
run's initial offset from the target (a stable loop ends closer to the target than it
started; a limit cycle that follows a larger growth transient may shrink from one
window to the next and still be millimetres wide). The critical delay is the smallest
unstable delay, bracketed to ``tol_s``; the bracketing assumes stability is monotone in
the delay, and the result lists the tested delays that contradict it. Runs start off the target by
``start_offset_m`` (default 0.1 mm, a small-amplitude start, so the result can be
compared with the linear margin), at rest, with the equilibrium current.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..controllers import Controller
from ..delay import ConstantDelay
from ..engine import RunSpec, TimeGrid, simulate_batch
from ..engine.result import SimulationResult
from ..errors import ParameterError
from ..plants import PlantModel

__all__ = ["Outcome", "CriticalDelay", "classify", "nonlinear_critical_delay"]


@dataclass(frozen=True)
class Outcome:
    """Classification of one run (see :func:`classify`).

    Attributes
    ----------
    delay_s : float
        Measurement delay of the run [s] (:func:`classify`: the age of the last tick's
        measurement; :func:`nonlinear_critical_delay`: the tested constant delay).
    kind : {"stable", "lost", "oscillating"}
        The verdict: ``"lost"`` when the run ended early (contact, divergence),
        ``"oscillating"`` for a sustained oscillation, else ``"stable"``.
    status : str
        The run's status (``completed``, ``rail_contact``, ``skid_contact``, ``diverged``).
    amplitude_m : float
        Half the peak-to-peak gap error over the last window [m]; NaN when lost.
    frequency_Hz : float
        Dominant frequency of the error over the last two windows [Hz]; NaN unless
        ``kind`` is ``"oscillating"``.
    current_saturated : bool
        Whether a recorded current reached the current limit [A].
    current_zero : bool
        Whether a recorded current after the first record dropped to zero (<= 1e-9 A).
    """

    delay_s: float
    kind: str  # "stable", "lost", "oscillating"
    status: str
    amplitude_m: float
    frequency_Hz: float
    current_saturated: bool
    current_zero: bool

    @property
    def unstable(self) -> bool:
        """True unless ``kind`` is ``"stable"``."""
        return self.kind != "stable"


@dataclass(frozen=True)
class CriticalDelay:
    """Result of :func:`nonlinear_critical_delay`.

    Attributes
    ----------
    tau_s : float
        Smallest unstable delay found, the upper end of the bracket [s] (0 when the loop
        is unstable without delay).
    lower_s : float
        Largest stable delay found, the lower end of the bracket [s].
    mode : {"lost", "oscillating"}
        How the run at ``tau_s`` is unstable.
    amplitude_m : float
        Error amplitude of the run at ``tau_s`` [m] (NaN when levitation was lost).
    frequency_Hz : float
        Oscillation frequency of the run at ``tau_s`` [Hz] (NaN when levitation was lost).
    outcomes : tuple of Outcome
        Every tested delay, in the order tested.
    """

    tau_s: float  # the smallest unstable delay found (upper end of the bracket)
    lower_s: float  # the largest stable delay found
    mode: str  # "lost" or "oscillating" at tau_s
    amplitude_m: float
    frequency_Hz: float
    outcomes: tuple[Outcome, ...] = field(default=())

    @property
    def violations(self) -> tuple[float, ...]:
        """Tested delays that contradict a monotone answer: unstable below
        ``lower_s`` or stable at or above ``tau_s`` (empty when the bracket is sound)."""
        return tuple(sorted(o.delay_s for o in self.outcomes
                            if (o.unstable and o.delay_s <= self.lower_s)
                            or (not o.unstable and o.delay_s >= self.tau_s)))

    @property
    def monotone(self) -> bool:
        """True when no tested delay contradicts the bracket (``violations`` is empty)."""
        return not self.violations

    @property
    def at(self) -> Outcome:
        """The outcome of the smallest unstable tested delay."""
        return min((o for o in self.outcomes if o.unstable), key=lambda o: o.delay_s)


def classify(result: SimulationResult, *, window_s: float = 1.0,
             sustain_ratio: float = 0.9, min_amplitude_m: float = 1e-6,
             current_limit_A: float = math.inf) -> Outcome:
    """Stable, lost or oscillating (see the module docs).

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point).
    window_s : float, optional
        Length of each of the two windows compared at the end of the run [s]; default
        1.0. Each must hold at least 4 records.
    sustain_ratio : float, optional
        Amplitude of the last window relative to the one before at or above which an
        oscillation counts as sustained; default 0.9.
    min_amplitude_m : float, optional
        Amplitude [m] at or below which the run is stable; default 1e-6 (1 um).
    current_limit_A : float, optional
        Current limit [A] for ``current_saturated``; default inf (never saturated).

    Returns
    -------
    Outcome
        The verdict, with the amplitude and frequency of the last windows.

    Raises
    ------
    ParameterError
        When the run is too short for two windows of ``window_s``.
    """
    cur = result.current
    sat = bool(np.max(cur) >= current_limit_A * (1 - 1e-9))
    zero = bool(np.min(cur[1:]) <= 1e-9) if cur.size > 1 else False
    delay = float(result.delay[-1]) if result.delay.size else 0.0
    if not result.ok:
        return Outcome(delay, "lost", result.status, math.nan, math.nan, sat, zero)
    t, e = result.time, result.gap - result.reference
    last = t >= t[-1] - window_s
    prev = (t >= t[-1] - 2 * window_s) & ~last
    if prev.sum() < 4 or last.sum() < 4:
        raise ParameterError(f"the run ({t[-1]:g} s) is too short for two windows of "
                             f"{window_s:g} s")
    amp_last = 0.5 * float(np.ptp(e[last]))
    amp_prev = 0.5 * float(np.ptp(e[prev]))
    sustained = amp_last > min_amplitude_m and (amp_last >= sustain_ratio * amp_prev
                                                or amp_last > abs(float(e[0])))
    freq = math.nan
    if sustained:
        sel = t >= t[-1] - 2 * window_s
        x = e[sel] - e[sel].mean()
        dtr = float(np.median(np.diff(t[sel])))
        spec = np.abs(np.fft.rfft(x * np.hanning(x.size)))
        f = np.fft.rfftfreq(x.size, dtr)
        freq = float(f[1 + np.argmax(spec[1:])])
    return Outcome(delay, "oscillating" if sustained else "stable", result.status,
                   amp_last, freq, sat, zero)


def _run(controller: Controller, plant: PlantModel, tau: float, start_offset_m: float,
         duration_s: float, grid_kw: dict) -> SimulationResult:
    ep = plant.params
    x0 = ep.target_gap_m + start_offset_m
    spec = RunSpec(controller=controller, plant=plant,
                   initial_state=[x0, 0.0, ep.equilibrium_current(x0)],
                   delay=ConstantDelay(tau))
    grid = TimeGrid(duration_s=duration_s, **grid_kw)
    return simulate_batch([spec], grid)[0]


def nonlinear_critical_delay(controller: Controller, plant: PlantModel | None = None, *,
                             tau_hi_s: float = 0.02, tol_s: float = 5e-5,
                             start_offset_m: float = 1e-4, duration_s: float = 3.0,
                             window_s: float = 1.0, dt_s: float = 1e-5,
                             controller_rate_Hz: float = 1e4,
                             progress: Callable[[Outcome, float, float], None] | None = None
                             ) -> CriticalDelay:
    """Smallest constant measurement delay that loses levitation or sustains an oscillation.

    ``tau_hi_s`` is a first guess of an unstable delay; it doubles (up to 1 s) until a
    run is unstable. The delay grid is the step ``dt_s`` (delays are interpolated
    otherwise, so any value works). ``progress(outcome, lo, hi)`` is called after each
    tested delay with the bracket so far (``hi`` is inf before an unstable run).

    Parameters
    ----------
    controller : Controller
        The controller under test.
    plant : PlantModel, optional
        The plant; default ``PlantModel()``.
    tau_hi_s : float, optional
        First guess of an unstable delay [s], > 0; default 0.02.
    tol_s : float, optional
        Width of the final bracket [s], > 0; default 5e-5 (50 us).
    start_offset_m : float, optional
        Initial offset of the gap from the target [m]; default 1e-4 (0.1 mm).
    duration_s : float, optional
        Simulated time of each run [s]; default 3.0 (at least two windows).
    window_s : float, optional
        Window of :func:`classify` [s]; default 1.0.
    dt_s : float, optional
        Integration (RK4) step [s]; default 1e-5.
    controller_rate_Hz : float, optional
        Controller sample rate [Hz]; default 1e4.
    progress : callable, optional
        ``progress(outcome, lo, hi)``, called after each tested delay with the largest
        stable and smallest unstable delay so far [s].

    Returns
    -------
    CriticalDelay
        The bracket, the mode of instability at its upper end and every outcome.

    Raises
    ------
    ParameterError
        When ``tau_hi_s`` or ``tol_s`` is not > 0, or no delay up to 1 s is unstable.
    """
    plant = PlantModel() if plant is None else plant
    if tol_s <= 0 or tau_hi_s <= 0:
        raise ParameterError("tau_hi_s and tol_s must be > 0")
    kw = dict(dt_s=dt_s, controller_rate_Hz=controller_rate_Hz, record_every=10)
    outcomes = []

    def test(tau: float) -> Outcome:
        r = _run(controller, plant, tau, start_offset_m, duration_s, kw)
        o = classify(r, window_s=window_s, current_limit_A=plant.current_limit_A)
        o = Outcome(tau, o.kind, o.status, o.amplitude_m, o.frequency_Hz,
                    o.current_saturated, o.current_zero)
        outcomes.append(o)
        if progress is not None:
            st = [x.delay_s for x in outcomes if not x.unstable]
            un = [x.delay_s for x in outcomes if x.unstable]
            progress(o, max(st, default=0.0), min(un, default=math.inf))
        return o

    if test(0.0).unstable:
        o = outcomes[-1]
        return CriticalDelay(0.0, 0.0, o.kind, o.amplitude_m, o.frequency_Hz, tuple(outcomes))
    lo, hi = 0.0, float(tau_hi_s)
    while not test(hi).unstable:
        lo = hi
        hi *= 2.0
        if hi > 1.0:
            raise ParameterError("no unstable delay up to 1 s")
    while hi - lo > tol_s:
        mid = 0.5 * (lo + hi)
        if test(mid).unstable:
            hi = mid
        else:
            lo = mid
    at = min((o for o in outcomes if o.unstable and o.delay_s == hi), key=lambda o: o.delay_s)
    return CriticalDelay(hi, lo, at.kind, at.amplitude_m, at.frequency_Hz, tuple(outcomes))


def compare_with_linear(cd: CriticalDelay, linear_tau_s: float, linear_frequency_Hz: float,
                        period_s: float, linear_notes: tuple[str, ...] = ()
                        ) -> tuple[float, str]:
    """The nonlinear critical delay against the exact linear margin less the sampled
    controller's half period: ``(ratio, why)`` with the likely reason for a gap
    (within 5 %: agreement; a much faster oscillation: a switching term's limit cycle;
    current at its limit or zero: saturation; else the force law's nonlinearity).
    ``linear_notes``: what the linear model froze or left out (its ``LoopModel.notes``);
    the simulation has it, so the comparison says so.

    Parameters
    ----------
    cd : CriticalDelay
        The nonlinear result (:func:`nonlinear_critical_delay`); it must hold an
        unstable outcome.
    linear_tau_s : float
        Exact linear delay margin [s] (:func:`~maglev_control.analysis.delay_margin`).
    linear_frequency_Hz : float
        Frequency of the linear margin's crossing [Hz].
    period_s : float
        Controller period [s]; half of it is taken off ``linear_tau_s``.
    linear_notes : tuple of str, optional
        What the linear model froze or left out; default none.

    Returns
    -------
    ratio : float
        ``cd.tau_s / (linear_tau_s - period_s / 2)``.
    why : str
        The likely reason for the difference.
    """
    ratio = cd.tau_s / (linear_tau_s - period_s / 2)
    at = cd.at
    if abs(ratio - 1) <= 0.05:
        why = "agrees with the linear margin (small oscillation, linear regime)"
    elif cd.mode == "oscillating" and cd.frequency_Hz > 3 * linear_frequency_Hz:
        why = ("a fast oscillation the linear model does not have: a switching term's "
               "limit cycle (left out of the linearisation)")
    elif at.current_saturated or at.current_zero:
        why = ("the current hits its limit or zero (F >= 0): saturation changes the loop "
               "before the linear margin")
    else:
        why = "nonlinearity of the force law at the oscillation's amplitude"
    if linear_notes:
        why += ("; not like for like: the simulation includes what the linear model "
                f"freezes or leaves out ({'; '.join(linear_notes)})")
    return ratio, why

