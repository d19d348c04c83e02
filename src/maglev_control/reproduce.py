"""Reproduce the paper's simulation study (Section 5, Figures 4-9, Table 2) and go beyond.

:func:`reproduce` runs PID, SMC and the adaptive robust controller (both the
careful ``arc`` and the literal ``arc-paper``) on the shipped Case 1 and Case 2
scenarios (and Case 2's documented variants), writes the figures, Table 2 next to
the paper's values with a verdict per claim, delay and noise sweeps, and a
report (``report.md`` and a self-contained ``report.html``). Every number in the
table is a metric of a run made here; nothing is copied from the paper but the
paper's own column.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import metrics, report
from .canbus.delaymodel import DEFAULT_DRIFT_PPM, DEFAULT_JITTER_FRACTION
from .engine import TimeGrid, simulate_batch
from .engine.result import SimulationResult
from .engine.result import json_safe as _json_safe
from .report import fmt_or_na, fmt_value
from .scenario import Scenario, load_scenario

__all__ = ["PAPER_TABLE2", "CONTROLLERS", "CASES", "reproduce", "verdict", "StudyResult",
           "Table2Row", "TunedRun", "TUNED_CONTROLLERS", "shipped_tuning", "Sweeps",
           "SweepPoint", "NoisePoint", "BenchStudy", "BenchRun"]

#: The paper's Table 2. Tuples are bounds ("<", x) / (">", x); "unstable" a failure.
PAPER_TABLE2: dict[str, dict[str, dict[str, Any]]] = {
    "case1": {
        "pid": {"time_s": 2.10, "error_mm": 0.248, "overshoot_percent": 29.4,
                "chattering": False},
        "smc": {"time_s": 1.05, "error_mm": 0.07, "overshoot_percent": 0.0, "chattering": True},
        "proposed": {"time_s": 0.82, "error_mm": ("<", 0.01), "overshoot_percent": 0.0,
                     "chattering": False},
    },
    "case2": {
        "pid": {"time_s": 2.18, "max_error_mm": "unstable", "fluctuation_percent": "unstable",
                "chattering": None},
        "smc": {"time_s": 1.12, "max_error_mm": 0.3, "fluctuation_percent": (">", 3.5),
                "chattering": True},
        "proposed": {"time_s": 0.91, "max_error_mm": ("<", 0.1),
                     "fluctuation_percent": ("<", 1.0), "chattering": False},
    },
}

#: Controllers of the study and the paper column each is compared with.
CONTROLLERS = (("pid", "pid"), ("smc", "smc"), ("arc", "proposed"), ("arc-paper", "proposed"))
#: Cases: (scenario, which paper case its table rows compare with, role).
CASES = (("case1", "case1", "paper"), ("case2", "case2", "paper"),
         ("case2-scaled", "case2", "variant"), ("case2-boarding", "case2", "variant"))

INTERPRETATIONS = [
    ("Units of the ARC gains", "K2 = [35.4, 8.12] in N/mm and N s/mm, the state in mm",
     "only then does A1 - B K2 have the stable, well-damped poles -4.62 and -76.58 1/s "
     "(2 % settling 0.85 s, close to Table 2's 0.82 s); in SI the poles are -0.04 +- 0.59j and "
     "Eq. 21 has no stabilising solution for most of the paper's A2 (`maglev design --units si`)"),
    ("B", "B = [0, 1/m]^T (scaled to mm)", "Eq. 16 prints [1, 1/m]^T, which contradicts Eq. 15"),
    ("K3", "the second 'K2 = [0.065 0.0971]' is K3; K1 = 0, sigma = [0.6, 0]^T",
     "K2 is printed twice with different values; K3 is otherwise missing"),
    ("Q and J", "Q = J = I (in mm units)", "not given in the paper"),
    ("arc-paper", "Eq. 24 and Eq. 25 exactly, sgn, eta_hat(0) = 0, F >= 0, current by Eq. 12",
     "the literal law"),
    ("arc", "nominal m g feed-forward + K2 E + eta_hat sat(s/phi), phi = 1, leaky bounded "
     "adaptation (lambda = 0.2 1/s, eta <= 500 N)",
     "as printed, Eq. 24 leaves the 680 N the linear part does not supply to eta_hat sgn(s), "
     "which must first grow from 0 (the magnet waits seconds on its skids) and chatters"),
    ("PID structure", "the PID drives the force (error in m) with m g feed-forward; current by "
     "Eq. 12; filtered derivative (1 ms), conditional-integration anti-windup",
     "with these gains the force/SI reading is stable with realistic damping (poles -9.65, "
     "-1.76, -0.088 1/s); the current/mm reading saturates onto the rail; all four are options"),
    ("SMC surface", "s = c1 e + c2 de/dt (e in m), reaching law ds/dt = -k sgn(s) - xi s",
     "on s = 0 the error decays at c1/c2 = 4 1/s: about 1 s settling, the paper's 1.05 s; the "
     "integral surface (the other option) would settle in about 16 s"),
    ("Initial gap", "X0 = [0.0016, 0] read as 16 mm: the magnet rests on its skids",
     "1.6 mm is closer to the rail than the target; a levitation start lifts from the skids"),
    ("Disturbance", "Case 2 is n_u = exp(-0.5 t) sin(t) in N, literally (peak 0.51 N); "
     "variants: the same shape at 10 % of the weight (case2-scaled) and a 30 kg boarding step "
     "(case2-boarding)", "literally it is 0.05 % of the weight and cannot make a stabilising "
     "controller fail, as the paper reports for PID"),
    ("CAN settings", "500 kbit/s, 60 % load of periodic background traffic, the gap-sensor frame "
     "(8 bytes, DBC) at the lowest priority every 1 ms, overwrite-latest mailbox, 20 us software "
     "latency per hop; the background nodes' clocks drift within +-"
     f"{DEFAULT_DRIFT_PPM:g} ppm and their frames are released with a jitter of "
     f"{DEFAULT_JITTER_FRACTION:g} of the period, from the traffic seed = the scenario's seed; "
     "the controller runs at 10 kHz on the newest received sample",
     "the paper gives no numbers for its SimEvents CAN model; with neither drift nor jitter the "
     "sensor frame's phase against the background would stay frozen for a whole run, and its "
     "delays would depend on the drawn phases"),
    ("A2 and tau", "A2 = diag(0.03 randi(10), 0.001 randi(20)) drawn from the scenario seed, "
     "acting on X(t - tau) - X_d with tau = 1 ms, once the magnet has lifted",
     "the paper gives no tau; the deviation form keeps the target an equilibrium"),
    ("Plant", "ideal current source (Eq. 11), current limit 30 A, skids at 16 mm, L(x) of Eq. 6",
     "Remark 1; the limits are physics the paper leaves out"),
    ("Metrics", "settling: last exit from the 2 % band of the 7.5 mm step; error: mean |e| over "
     "the last 0.5 s; max error and air-gap fluctuation (max |e| in % of 8.5 mm) and chattering "
     "(RMS of the current above 200 Hz, > 0.05 A counts) over the second half of the run",
     "Table 2 does not define its measures"),
]


def verdict(paper: Any, measured: float | bool | None, *, lost: bool = False) -> str:
    """Compare one claim: "yes" (reproduced), "partly", "no", or "n/a".

    Numbers: within 20 % -> yes, within 50 % -> partly (zero targets: < 1 / < 5 absolute).
    Bounds ("<", x): measured < x -> yes, < 2x -> partly. (">", x): > x -> yes, > x/2 -> partly.
    "unstable": levitation lost -> yes. Booleans: equal -> yes.

    Parameters
    ----------
    paper : float, bool, tuple, str or None
        The paper's value: a number, a bound ``("<", x)`` or ``(">", x)``, a boolean
        (chattering), ``"unstable"``, or None (no claim: ``"n/a"``).
    measured : float, bool or None
        Our value in the paper's unit; None or a non-finite number gives ``"no"``
        against a number or bound (``"n/a"`` against a boolean).
    lost : bool, default False
        Whether levitation was lost (read only against ``"unstable"``).

    Returns
    -------
    str
        ``"yes"``, ``"partly"``, ``"no"`` or ``"n/a"``.

    Examples
    --------
    >>> verdict(0.82, 0.85)
    'yes'
    >>> verdict(("<", 0.01), 0.015)
    'partly'
    >>> verdict("unstable", None, lost=True)
    'yes'
    """
    if paper is None:
        return "n/a"
    if paper == "unstable":
        return "yes" if lost else "no"
    if isinstance(paper, bool):
        return "n/a" if measured is None else ("yes" if bool(measured) == paper else "no")
    if measured is None or (isinstance(measured, float) and not math.isfinite(measured)):
        return "no"
    m = float(measured)
    if isinstance(paper, tuple):
        op, x = paper
        if op == "<":
            return "yes" if m < x else ("partly" if m < 2 * x else "no")
        return "yes" if m > x else ("partly" if m > x / 2 else "no")
    v = float(paper)
    if v == 0.0:
        return "yes" if abs(m) < 1.0 else ("partly" if abs(m) < 5.0 else "no")
    rel = abs(m - v) / abs(v)
    return "yes" if rel <= 0.2 else ("partly" if rel <= 0.5 else "no")


def _row_verdict(cells: list[str]) -> str:
    cells = [c for c in cells if c != "n/a"]
    if cells and all(c == "yes" for c in cells):
        return "reproduced"
    if any(c in ("yes", "partly") for c in cells):
        return "partly"
    return "not reproduced"


def _fmt_paper(v: Any, unit: str = "") -> str:
    if v is None:
        return "/"
    if v == "unstable":
        return "unstable"
    if isinstance(v, bool):
        return "yes" if v else "none"
    if isinstance(v, tuple):
        return f"{v[0]}{v[1]:g}{unit}"
    return f"{v:g}{unit}"


@dataclass(frozen=True)
class Table2Row:
    """One row of Table 2 reproduced: our figures, the paper's (as printed) and a verdict.

    A verdict per cell is "yes", "partly", "no" or "n/a" (see :func:`verdict`). Case 1
    rows fill the error and overshoot cells, Case 2 rows the max-error and fluctuation
    cells; the others stay None. The ``paper_*`` fields are the paper's values as
    printed (e.g. ``"<0.01 mm"``, ``"unstable"``, ``"/"`` where it gives none).

    Attributes
    ----------
    case : str
        Scenario of the run (e.g. ``"case1"``, ``"case2-boarding"``).
    role : str
        ``"paper"`` (compared with the paper) or ``"variant"`` (a documented variant).
    controller : str
        Controller name (e.g. ``"pid"``, ``"arc-paper"``).
    paper_column : str
        The paper's column it is compared with (``"pid"``, ``"smc"``, ``"proposed"``).
    status : str
        The run's status, or ``"never lifted"`` when the magnet stayed on its skids.
    lost_at_s : float or None
        When levitation was lost [s]; None if it was not.
    time_s : float or None
        Settling time about the target (2 % band) [s]; inf when not settled.
    paper_time_s : str
        The paper's settling time.
    v_time : str
        Verdict on the settling time.
    chattering : bool
        Whether the coil current chatters (:func:`maglev_control.metrics.chattering`).
    chattering_hf_rms_A : float
        RMS of the coil current above 200 Hz [A].
    paper_chattering : str
        The paper's chattering claim (``"yes"``, ``"none"``, ``"/"``).
    v_chattering : str
        Verdict on chattering.
    verdict : str
        The row's verdict: ``"reproduced"``, ``"partly"`` or ``"not reproduced"``.
    error_mm : float or None
        Steady-state error, mean ``|e|`` over the last 0.5 s [mm] (Case 1).
    paper_error_mm : str or None
        The paper's steady-state error (Case 1).
    v_error : str or None
        Verdict on the steady-state error (Case 1).
    overshoot_percent : float or None
        Overshoot [%] (Case 1).
    paper_overshoot_percent : str or None
        The paper's overshoot (Case 1).
    v_overshoot : str or None
        Verdict on the overshoot (Case 1).
    max_error_mm : float or None
        Largest ``|e|`` over the second half of the run [mm]; inf if levitation was
        lost (Case 2).
    paper_max_error_mm : str or None
        The paper's max error (Case 2).
    v_max_error : str or None
        Verdict on the max error (Case 2).
    fluctuation_percent : float or None
        Air-gap fluctuation, the max error in % of the target gap [%] (Case 2).
    paper_fluctuation_percent : str or None
        The paper's air-gap fluctuation (Case 2).
    v_fluctuation : str or None
        Verdict on the fluctuation (Case 2).
    time_final_s : float or None
        Settling time about the final value (python-control's ``step_info``) [s].
    time_convention : str
        The settling convention ``v_time`` uses: ``"target"`` (default) or ``"final"``
        (see :func:`settling_convention`).
    tuned : dict or None
        The same case with this controller tuned to the paper's specification (our
        design, ``maglev tune table2-<controller>``): a :class:`TunedRun`'s fields;
        None without a shipped tuning.
    """

    case: str
    role: str  # "paper" (compared with the paper) or "variant" (a documented variant)
    controller: str
    paper_column: str
    status: str
    lost_at_s: float | None
    time_s: float | None
    paper_time_s: str
    v_time: str
    chattering: bool
    chattering_hf_rms_A: float
    paper_chattering: str
    v_chattering: str
    verdict: str
    error_mm: float | None = None
    paper_error_mm: str | None = None
    v_error: str | None = None
    overshoot_percent: float | None = None
    paper_overshoot_percent: str | None = None
    v_overshoot: str | None = None
    max_error_mm: float | None = None
    paper_max_error_mm: str | None = None
    v_max_error: str | None = None
    fluctuation_percent: float | None = None
    paper_fluctuation_percent: str | None = None
    v_fluctuation: str | None = None
    #: settling time about the final value (python-control's step_info) [s]
    time_final_s: float | None = None
    #: the settling convention the time verdict uses: "target" or "final" (see
    #: :func:`settling_convention`)
    time_convention: str = "target"
    #: the same case with this controller tuned to the paper's specification (our
    #: design, ``maglev tune table2-<controller>``; None: no shipped tuning): a
    #: :class:`TunedRun`'s fields
    tuned: dict[str, Any] | None = None

    @property
    def is_case1(self) -> bool:
        """True for a row with Case 1's cells (error, overshoot)."""
        return self.v_error is not None

    def as_dict(self) -> dict[str, Any]:
        """The row as a plain dict (``dataclasses.asdict``).

        Returns
        -------
        dict
            Field name -> value.
        """
        return asdict(self)


@dataclass(frozen=True)
class TunedRun:
    """One case run with a controller tuned to the paper's specification (our design).

    The metrics Table 2 reports and whether the specification's requirements hold.

    Attributes
    ----------
    case : str
        Scenario of the run.
    controller : str
        Name of the tuned controller.
    status : str
        The run's status.
    time_s : float
        Settling time about the target (2 % band) [s]; inf when not settled.
    time_final_s : float
        Settling time about the final value [s].
    error_mm : float
        Steady-state error [mm].
    overshoot_percent : float
        Overshoot [%].
    max_error_mm : float
        Largest ``|e|`` over the second half of the run [mm].
    fluctuation_percent : float
        Air-gap fluctuation, the max error in % of the target gap [%].
    chattering : bool
        Whether the coil current chatters.
    chattering_hf_rms_A : float
        RMS of the coil current above 200 Hz [A].
    held : bool
        True when every requirement of the specification's case holds.
    not_held : tuple of str
        Names of the requirements that do not hold.
    """

    case: str
    controller: str
    status: str
    time_s: float
    time_final_s: float
    error_mm: float
    overshoot_percent: float
    max_error_mm: float
    fluctuation_percent: float
    chattering: bool
    chattering_hf_rms_A: float
    held: bool
    not_held: tuple[str, ...]

    def as_dict(self) -> dict[str, Any]:
        """The run as a plain dict (``dataclasses.asdict``).

        Returns
        -------
        dict
            Field name -> value.
        """
        return asdict(self)


#: controllers tuned to the paper's specification (``specs/table2-<name>.toml``) and the
#: Table 2 row each sits beside (None: no such row; reported in its own table)
TUNED_CONTROLLERS = (("pid", "pid"), ("smc", "smc"), ("lqr", None), ("arc", "arc"))


def shipped_tuning() -> dict[str, dict[str, Any]]:
    """The shipped results of ``maglev tune table2-<controller>``. Our design.

    Read from ``maglev_control/specs/tuned/table2-<controller>.json`` (the ``tune.json``
    of each tuning run) for the controllers of :data:`TUNED_CONTROLLERS`.

    Returns
    -------
    dict of str to dict
        Controller name -> its tuning summary (among others ``controller_params``,
        ``tuned``, ``best``, ``held_out``); controllers without a shipped file are left
        out.
    """
    from importlib import resources

    root = resources.files("maglev_control.specs").joinpath("tuned")
    out = {}
    for ctrl, _ in TUNED_CONTROLLERS:
        f = root.joinpath(f"table2-{ctrl}.json")
        if f.is_file():
            out[ctrl] = json.loads(f.read_text(encoding="utf-8"))
    return out


def _tuned_run(case: str, ctrl: str, m: dict[str, Any], req) -> TunedRun:
    checks = req.checks(m)
    bad = tuple(k for k, (h, _) in checks.items() if not h)
    return TunedRun(case=case, controller=ctrl, status=m["status"],
                    time_s=m["settling_time_s"], time_final_s=m["settling_time_final_value_s"],
                    error_mm=m["steady_state_error_m"] * 1e3,
                    overshoot_percent=m["overshoot_percent"],
                    max_error_mm=m["max_error_after_settling_m"] * 1e3,
                    fluctuation_percent=m["gap_fluctuation_percent"],
                    chattering=bool(m["chattering"]),
                    chattering_hf_rms_A=m["chattering_hf_rms_A"], held=not bad, not_held=bad)


@dataclass(frozen=True)
class SweepPoint:
    """One run of a delay sweep (bus load or constant delay ``x``).

    Attributes
    ----------
    x : float
        The swept value: CAN bus load (fraction, 0..1) or constant delay [s].
    status : str
        The run's status.
    lost : bool
        True when levitation was lost (the run did not complete).
    settling_time_s : float
        Settling time about the target [s]; inf when not settled.
    steady_state_error_m : float
        Steady-state error [m].
    mean_delay_s : float
        Mean age of the measurements used [s].
    """

    x: float
    status: str
    lost: bool
    settling_time_s: float
    steady_state_error_m: float
    mean_delay_s: float


@dataclass(frozen=True)
class NoisePoint:
    """One run of the sensor-noise sweep (gap noise std ``x`` [m]).

    Attributes
    ----------
    x : float
        Standard deviation of the gap-sensor noise [m] (the velocity noise is
        ``200 x`` [m/s]).
    hf_rms_A : float
        RMS of the coil current above 200 Hz [A].
    chattering : bool
        Whether that counts as chattering (above 0.05 A).
    status : str
        The run's status.
    tv_A_per_s : float
        Total variation of the coil current per second [A/s].
    """

    x: float
    hf_rms_A: float
    chattering: bool
    status: str
    tv_A_per_s: float


@dataclass(frozen=True)
class Sweeps:
    """The study's sweeps beyond the paper, per controller.

    Attributes
    ----------
    controllers : tuple of str
        Controllers of the bus-load and constant-delay sweeps.
    loads : tuple of float
        CAN bus loads swept (fractions, 0..1).
    delays_s : tuple of float
        Constant measurement delays swept [s].
    noise_m : tuple of float
        Gap-sensor noise levels swept (standard deviations) [m].
    duration_s : float
        Length of each sweep run [s].
    load : dict of str to tuple of SweepPoint
        Controller -> one point per bus load.
    delay : dict of str to tuple of SweepPoint
        Controller -> one point per constant delay.
    noise : dict of str to tuple of NoisePoint
        Controller (its own set, e.g. ``"smc-sat"``) -> one point per noise level.
    critical_delay_s : dict of str to float or None
        Controller -> the smallest constant delay at which levitation was lost [s]
        (None: never, among those tried).
    """

    controllers: tuple[str, ...]
    loads: tuple[float, ...]
    delays_s: tuple[float, ...]
    noise_m: tuple[float, ...]
    duration_s: float
    load: dict[str, tuple[SweepPoint, ...]]
    delay: dict[str, tuple[SweepPoint, ...]]
    noise: dict[str, tuple[NoisePoint, ...]]
    #: the smallest constant delay at which levitation was lost (None: never)
    critical_delay_s: dict[str, float | None]

    def as_dict(self) -> dict[str, Any]:
        """The sweeps as plain nested dicts (``dataclasses.asdict``).

        Returns
        -------
        dict
            Field name -> value, the points as dicts.
        """
        return asdict(self)


@dataclass(frozen=True)
class BenchRun:
    """One controller on the real-time bench.

    Attributes
    ----------
    summary : dict
        The bench run's summary (status, ``t_end_s`` [s], tick jitter, missed deadlines,
        warnings).
    compare : dict
        The comparison with its offline replay (e.g. ``gap_rms_diff_um`` [µm]).
    metrics : dict
        :func:`maglev_control.metrics.performance_metrics` of the run, JSON-safe.
    timing : dict
        The nodes' timing (e.g. ``loop_latency`` statistics [s]), JSON-safe.
    """

    summary: dict[str, Any]
    compare: dict[str, Any]
    metrics: dict[str, Any]
    timing: dict[str, Any]


@dataclass(frozen=True)
class BenchStudy:
    """The bench comparison of the report (:data:`BENCH_SETTINGS`).

    Attributes
    ----------
    settings : dict
        The bench settings used (a copy of :data:`BENCH_SETTINGS`).
    duration_s : float
        Wall-clock length of each controller's real-time run [s].
    runs : dict of str to BenchRun
        Controller name -> its bench run.
    figures : tuple of str
        Paths of the figures written (one per controller).
    """

    settings: dict[str, Any]
    duration_s: float
    runs: dict[str, BenchRun]
    figures: tuple[str, ...]


@dataclass
class StudyResult:
    """Everything :func:`reproduce` produced (also written to disk).

    Attributes
    ----------
    out : pathlib.Path
        The output directory.
    runs : dict of (str, str) to SimulationResult
        ``(case, controller)`` -> the run; tuned runs under ``(case, "<name>-tuned")``.
    metrics : dict of (str, str) to dict
        ``(case, controller)`` -> :func:`maglev_control.metrics.performance_metrics`.
    table : list of Table2Row
        Table 2, reproduced, one row per case and controller.
    sweeps : Sweeps or None
        The delay and noise sweeps.
    files : list of pathlib.Path
        Every file written.
    wall_s : float
        Wall-clock time of the study [s].
    bench : BenchStudy or None
        The real-time bench comparison (None without it).
    tuned : dict of (str, str) to TunedRun
        ``(case, controller)`` -> the run with the controller tuned to the paper's
        specification (our design).
    tuning : dict of str to dict
        The shipped tuning summaries (:func:`shipped_tuning`).
    quick : bool
        True for a ``--quick`` run (shortened runs: the report says its numbers are not
        the study's).
    """

    out: Path
    runs: dict[tuple[str, str], SimulationResult] = field(default_factory=dict)
    metrics: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)
    table: list[Table2Row] = field(default_factory=list)
    sweeps: Sweeps | None = None
    files: list[Path] = field(default_factory=list)
    wall_s: float = 0.0
    bench: BenchStudy | None = None
    #: (case, controller) -> the run with the controller tuned to the paper's
    #: specification (our design); and the shipped tuning summaries
    tuned: dict[tuple[str, str], TunedRun] = field(default_factory=dict)
    tuning: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: a --quick run (shortened runs: the report says its numbers are not the study's)
    quick: bool = False


def _bench_line(ctrl: str, status: str, t_end: float, latency_s: float | None,
                rms_um: float | None) -> str:
    """One bench run's progress line; "n/a" where the run left nothing to measure (a run
    that a stall ended before its first loop has no loop latency and no overlap with its
    replay: the comparison's values are None)."""
    lat = fmt_or_na(None if latency_s is None else latency_s * 1e3, ".2f")
    return (f"bench: {ctrl} {status} at {t_end:.2f} s; loop latency median {lat} ms; "
            f"offline replay gap RMS diff {fmt_or_na(rms_um)} um")


def _bench_study(out: Path, duration: float, say: Callable[[str], None]) -> BenchStudy:
    """PID and ARC on the real-time bench, each replayed offline."""
    from .bench import BenchConfig, compare_offline, replay_offline, run_bench
    from .plotting import plot_bench

    rows: dict[str, BenchRun] = {}
    figures: list[str] = []
    for ctrl in BENCH_CONTROLLERS:
        say(f"bench: {ctrl} for {duration:g} s in real time ({BENCH_SETTINGS['interface']}, "
            f"{BENCH_SETTINGS['rate_Hz']:g} Hz, extra delay 1-3 ms, bus load 0.6) ...")
        res = run_bench(BenchConfig(controller=ctrl, duration_s=duration, **BENCH_SETTINGS),
                        out / ctrl, live=False)
        off = replay_offline(res)
        cmp = compare_offline(res, off)
        fig = out.parent / f"fig_bench_{ctrl}.png"  # beside the other figures
        plot_bench(res, fig, offline=off,
                   title=f"bench, {ctrl}: {res.run.message}; offline replay dotted")
        figures.append(str(fig))
        m = metrics.performance_metrics(res.run)
        rows[ctrl] = BenchRun(summary=res.summary(), compare=cmp, metrics=_json_safe(m),
                              timing=_json_safe(res.timing))
        say(_bench_line(ctrl, res.run.status, res.run.t_end,
                        res.timing["loop_latency"].get("median"), cmp.get("gap_rms_diff_um")))
    (out / "bench_study.json").write_text(json.dumps(_json_safe(
        {"settings": BENCH_SETTINGS, "duration_s": duration,
         "runs": {k: asdict(v) for k, v in rows.items()}}), indent=1))
    return BenchStudy(settings=dict(BENCH_SETTINGS), duration_s=duration, runs=rows,
                      figures=tuple(figures))


def settling_convention(paper: dict[str, Any], step_m: float, band: float = 0.02) -> str:
    """Which settling convention can have produced a printed Table 2 pair: ``"final"``
    (about the final value) where the paper prints a steady-state error larger than the
    settling band (``band`` x the step) beside a finite settling time — about the target
    such a run never settles, so the pair is impossible by construction (PID in Case 1:
    2.1 s with 0.248 mm against a 0.15 mm band) — else ``"target"``. Decided from the
    paper's figures only, never from ours."""
    err = paper.get("error_mm")
    if isinstance(err, (int, float)) and isinstance(paper.get("time_s"), (int, float)) \
            and err * 1e-3 > band * step_m:
        return "final"
    return "target"


def _table_rows(case: str, paper_case: str, role: str, ctrl: str, col: str,
                m: dict[str, Any], step_m: float) -> Table2Row:
    paper = PAPER_TABLE2[paper_case][col]
    lost = bool(m["levitation_lost"])
    row: dict[str, Any] = {"case": case, "role": role, "controller": ctrl, "paper_column": col,
                           "status": m["status"], "lost_at_s": m["lost_at_s"]}
    cells = []
    row["time_s"] = m["settling_time_s"]
    row["time_final_s"] = m["settling_time_final_value_s"]
    row["time_convention"] = conv = settling_convention(paper, step_m, m["settling_band"])
    row["paper_time_s"] = _fmt_paper(paper["time_s"], " s")
    row["v_time"] = verdict(paper["time_s"], row["time_final_s" if conv == "final" else "time_s"])
    cells.append(row["v_time"])
    if paper_case == "case1":
        row["error_mm"] = m["steady_state_error_m"] * 1e3
        row["paper_error_mm"] = _fmt_paper(paper["error_mm"], " mm")
        row["v_error"] = verdict(paper["error_mm"], row["error_mm"], lost=lost)
        row["overshoot_percent"] = m["overshoot_percent"]
        row["paper_overshoot_percent"] = _fmt_paper(paper["overshoot_percent"], " %")
        row["v_overshoot"] = verdict(paper["overshoot_percent"], m["overshoot_percent"])
        cells += [row["v_error"], row["v_overshoot"]]
    else:
        row["max_error_mm"] = m["max_error_after_settling_m"] * 1e3
        row["paper_max_error_mm"] = _fmt_paper(paper["max_error_mm"], " mm")
        row["v_max_error"] = verdict(paper["max_error_mm"], row["max_error_mm"], lost=lost)
        row["fluctuation_percent"] = m["gap_fluctuation_percent"]
        row["paper_fluctuation_percent"] = _fmt_paper(paper["fluctuation_percent"], " %")
        row["v_fluctuation"] = verdict(paper["fluctuation_percent"], m["gap_fluctuation_percent"],
                                       lost=lost)
        cells += [row["v_max_error"], row["v_fluctuation"]]
        if paper["time_s"] is not None and paper["max_error_mm"] == "unstable":
            # the paper reports a time and "unstable" for PID: levitation failure is the claim
            row["v_time"] = "n/a"
            cells[0] = "n/a"
    row["chattering"] = m["chattering"]
    row["chattering_hf_rms_A"] = m["chattering_hf_rms_A"]
    row["paper_chattering"] = _fmt_paper(paper["chattering"])
    row["v_chattering"] = verdict(paper["chattering"], None if lost else m["chattering"])
    cells.append(row["v_chattering"])
    row["verdict"] = _row_verdict(cells)
    if not m["lifted"]:
        # a magnet that never left its skids neither overshoots nor chatters: no claim holds
        row["status"] = "never lifted"
        for k in [k for k in row if k.startswith("v_")]:
            row[k] = "no" if row[k] != "n/a" else "n/a"
        row["verdict"] = "not reproduced"
    return Table2Row(**row)


def _progress(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


#: The bench comparison of the report (section 6 of the paper, in software): the
#: paper gives no delay values for its rig, so the "uncertain delay" is our choice:
#: a uniform 1-3 ms extra sensor-frame delay plus the arbitration delay of a
#: 500 kbit/s CAN bus at 60 % load, over the in-process virtual bus at 1 kHz.
BENCH_SETTINGS = {"interface": "virtual", "rate_Hz": 1000.0, "extra_delay_s": 1e-3,
                  "extra_delay_max_s": 3e-3, "bus_load": 0.6}
BENCH_CONTROLLERS = ("pid", "arc")


def reproduce(out: str | Path = "out", *, quick: bool = False, quiet: bool = False,
              cases: tuple = CASES, controllers: tuple = CONTROLLERS,
              progress: Callable[[str], None] | None = None,
              bench: bool = True, bench_duration_s: float | None = None,
              tuned: bool = True) -> StudyResult:
    """Run the study and write every output under ``out``.

    Writes the figures, ``table2.md``/``.csv``/``.json``, ``metrics.json``,
    ``sweeps.json`` and the report (``report.md``, ``report.html``). Runs a full study
    (minutes of simulation).

    Parameters
    ----------
    out : str or pathlib.Path, default "out"
        Output directory (created if missing).
    quick : bool, default False
        Shorten the runs (1.5 s instead of 5 s) and the sweeps, for tests.
    quiet : bool, default False
        Do not print progress to stderr (ignored when ``progress`` is given).
    cases : tuple, default CASES
        ``(scenario, paper case, role)`` triples, as :data:`CASES`; the sweeps run on the
        first case's scenario.
    controllers : tuple, default CONTROLLERS
        ``(controller, paper column)`` pairs, as :data:`CONTROLLERS`.
    progress : callable, optional
        Called with each progress line; default: print it to stderr unless ``quiet``.
    bench : bool, default True
        Add the real-time bench comparison of PID and ARC (:data:`BENCH_SETTINGS`).
    bench_duration_s : float, optional
        Wall-clock length of each bench run [s]; default 20 s, or 2 s with ``quick``.
    tuned : bool, default True
        Add every case with the controllers tuned to the paper's specification
        (:func:`shipped_tuning`; our design, labelled so).

    Returns
    -------
    StudyResult
        The runs, metrics, table, sweeps, bench and the paths of the files written.
    """

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    study = StudyResult(out=out, quick=quick)
    duration = 1.5 if quick else 5.0
    scenarios: dict[str, Scenario] = {}
    total = len(cases) * len(controllers)
    # one bar over the study's steps (each run, the tuned runs of each case, the
    # figures, the sweeps, the bench, the report); the log lines print above it
    steps = total + (len(cases) if tuned else 0) + 3 + (1 if bench else 0)
    bar = _bar(steps) if progress is None and not quiet else None
    say = progress or ((lambda s: bar.write(s, file=sys.stderr)) if bar is not None
                       else (lambda s: _progress(s, quiet)))
    step = bar.update if bar is not None else (lambda n=1: None)
    try:
        return _study(out, quick, cases, controllers, bench, bench_duration_s, tuned,
                      study, duration, scenarios, total, say, step, t0)
    finally:
        if bar is not None:
            bar.close()


def _bar(steps: int):
    """The study's progress bar (tqdm on stderr: rate and time left from the first step)."""
    from tqdm import tqdm

    return tqdm(total=steps, unit="step", desc="  reproduce", file=sys.stderr,
                dynamic_ncols=True, mininterval=0.5, smoothing=0.1)


def _study(out, quick, cases, controllers, bench, bench_duration_s, tuned, study, duration,
           scenarios, total, say, step, t0) -> StudyResult:
    """The body of :func:`reproduce` (``say`` logs a line, ``step`` advances the bar)."""
    from . import plotting

    for case, _, _ in cases:
        scenarios[case] = load_scenario(case)
    # one batch per controller over the cases that share a grid: a run of a batch equals
    # the run alone, bit for bit (tests/test_engine.py), and a batch keeps both cores busy
    done: dict[tuple[str, str], SimulationResult] = {}
    measured: dict[tuple[str, str], dict] = {}
    k = 0
    for ctrl, _ in controllers:
        t1 = time.perf_counter()
        done.update({(c, ctrl): r for c, r in _over_cases(
            cases, scenarios, duration, lambda sc, ctrl=ctrl: sc.controller(ctrl)).items()})
        for case, _, _ in cases:
            k += 1
            r = done[(case, ctrl)]
            r.meta["scenario"] = scenarios[case].describe()
            m = measured[(case, ctrl)] = metrics.performance_metrics(r)
            say(f"[{k:2d}/{total}] {case:15s} {ctrl:10s} {r.status:13s} settling "
                f"{fmt_value(m['settling_time_s'], 3, ' s'):>12s}  overshoot "
                f"{m['overshoot_percent']:6.2f} %")
            step()
        say(f"        {ctrl}: {len(cases)} cases in {time.perf_counter() - t1:.1f} s")
    for case, paper_case, role in cases:  # the table and the runs in the paper's order
        for ctrl, col in controllers:
            r = study.runs[(case, ctrl)] = done[(case, ctrl)]
            study.metrics[(case, ctrl)] = measured[(case, ctrl)]
            study.table.append(_table_rows(case, paper_case, role, ctrl, col,
                                           measured[(case, ctrl)],
                                           abs(float(r.gap[0]) - float(r.reference))))
    # ---- the controllers tuned to the paper's specification (our design) -------------
    if tuned:
        _tuned_runs(study, cases, scenarios, duration, say, step)
    # ---- figures of the runs --------------------------------------------------------
    jobs = []  # drawn on both cores (plotting.draw_all), the same files as one by one
    for (case, ctrl), r in study.runs.items():
        p = out / f"fig_{case}_{ctrl}.png"
        jobs.append(("plot_result", (r, p),
                     {"title": f"{scenarios[case].title}\n{ctrl}: {r.message}"}))
        study.files.append(p)
    for case, _, _ in cases:
        p = out / f"overlay_{case}.png"
        jobs.append(("plot_overlay", ({c: study.runs[(case, c)] for c, _ in controllers}, p),
                     {"title": scenarios[case].title}))
        study.files.append(p)
        tuned_runs = {f"{c}-tuned": study.runs[(case, f"{c}-tuned")]
                      for c in study.tuning if (case, f"{c}-tuned") in study.runs}
        if tuned_runs:
            p = out / f"overlay_{case}_tuned.png"
            jobs.append(("plot_overlay", (tuned_runs, p),
                         {"title": f"{scenarios[case].title}\ntuned to the paper's "
                                   f"specification (our design, maglev tune)"}))
            study.files.append(p)
    plotting.draw_all(jobs)
    step()
    # ---- beyond the paper -----------------------------------------------------------
    say("sweeps: bus load, constant delay, sensor noise ...")
    study.sweeps = _sweeps(scenarios[cases[0][0]], quick, say)
    for name, fig in (("sweep_bus_load", plotting.plot_sweep_load),
                      ("sweep_delay", plotting.plot_sweep_delay),
                      ("noise_chattering", plotting.plot_noise)):
        p = out / f"{name}.png"
        fig(study.sweeps, p)
        study.files.append(p)
    step()
    if bench:
        study.bench = _bench_study(out / "bench", bench_duration_s or (2.0 if quick else 20.0),
                                   say)
        study.files += [Path(p) for p in study.bench.figures]
        step()
    # ---- tables and report ----------------------------------------------------------
    study.files += _write_tables(study, out)
    study.wall_s = time.perf_counter() - t0
    study.files += report.write_report(study, scenarios, INTERPRETATIONS)
    step()
    say(report.summary_table(study))
    say(f"wrote {len(study.files)} files to {out}/ in {study.wall_s:.1f} s")
    return study


def _over_cases(cases: tuple, scenarios: dict[str, Scenario], duration: float,
                controller) -> dict[str, SimulationResult]:
    """One law on every case: one batch per time grid the cases share (a run of a batch
    equals the run alone, bit for bit), ``controller(scenario)`` giving the law.

    Returns
    -------
    dict of str to SimulationResult
        The run of each case, by case name.
    """
    groups: dict[TimeGrid, list[str]] = {}
    for case, _, _ in cases:
        groups.setdefault(scenarios[case].grid(duration_s=duration), []).append(case)
    out: dict[str, SimulationResult] = {}
    for grid, names in groups.items():
        specs = [scenarios[n].run_spec(controller(scenarios[n])) for n in names]
        out.update(zip(names, simulate_batch(specs, grid), strict=True))
    return out


def _tuned_runs(study: StudyResult, cases: tuple, scenarios: dict[str, Scenario],
                duration: float, say, step=lambda n=1: None) -> None:
    """Every case with each shipped tuned controller (one batch per controller over the
    cases that share a grid: a batch runs one law); the rows of Table 2 get the tuned
    values beside theirs."""
    from dataclasses import replace

    from .controllers import get_controller
    from .tune import Requirements, load_spec

    study.tuning = shipped_tuning()
    if not study.tuning:
        step(len(cases))
        return
    reqs = {}
    for ctrl in study.tuning:
        spec = load_spec(f"table2-{ctrl}")
        reqs[ctrl] = {c.name: c.requirements for c in spec.cases}
    ctrls = list(study.tuning)
    done = {}
    for c in ctrls:  # one batch per tuned controller over the cases that share a grid
        params = study.tuning[c]["controller_params"]
        done.update({(n, c): r for n, r in _over_cases(
            cases, scenarios, duration, lambda sc, c=c, kw=params: get_controller(c, **kw))
            .items()})
    for case, _, _ in cases:
        sc = scenarios[case]
        res = [done[(case, c)] for c in ctrls]
        for c, r in zip(ctrls, res, strict=True):
            r.meta["scenario"] = sc.describe()
            r.meta["tuned"] = {"label": "our design: tuned to the paper's specification",
                               "specification": f"table2-{c}",
                               "params": study.tuning[c]["controller_params"]}
            m = metrics.performance_metrics(r)
            study.runs[(case, f"{c}-tuned")] = r
            study.metrics[(case, f"{c}-tuned")] = m
            study.tuned[(case, c)] = _tuned_run(case, c, m,
                                                reqs[c].get(case, Requirements()))
        say(f"tuned (our design) {case:15s} " + "  ".join(
            f"{c} {study.tuned[(case, c)].status} "
            f"{fmt_value(study.tuned[(case, c)].time_s, 3, ' s')}" for c in ctrls))
        step()
    beside = dict(TUNED_CONTROLLERS)
    for i, row in enumerate(study.table):
        for c, r in beside.items():
            if r == row.controller and (row.case, c) in study.tuned:
                study.table[i] = replace(row, tuned=study.tuned[(row.case, c)].as_dict())


def _sweeps(sc: Scenario, quick: bool, say) -> Sweeps:
    from .canbus import CanBusDelay
    from .delay import ConstantDelay
    from .engine import RunSpec
    from .sensors import SensorModel

    dur = 1.5 if quick else 3.0
    grid = sc.grid(duration_s=dur)
    ctrls = ("pid", "smc", "arc", "lqr") if not quick else ("pid", "arc")
    # the 1 ms gap-sensor frame alone loads a 500 kbit/s bus to 0.23: the sweep starts there
    loads = (0.25, 0.6, 0.9) if quick else (0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95)
    delays = (0.0, 2e-3, 10e-3) if quick else (0.0, 0.5e-3, 1e-3, 2e-3, 3e-3, 5e-3, 7e-3,
                                                 10e-3, 15e-3, 20e-3, 30e-3, 50e-3)
    noises = (0.0, 20e-6) if quick else (0.0, 5e-6, 10e-6, 20e-6, 40e-6)
    by_load: dict[str, tuple[SweepPoint, ...]] = {}
    by_delay: dict[str, tuple[SweepPoint, ...]] = {}
    by_noise: dict[str, tuple[NoisePoint, ...]] = {}
    critical: dict[str, float | None] = {}
    x0 = sc.initial_state()
    # one batch per controller (its bus loads and constant delays together): a batch's
    # run equals the run alone, and the batch keeps both cores busy
    for c in ctrls:
        specs = [RunSpec(controller=sc.controller(c), plant=sc.plant, initial_state=x0,
                         delay=CanBusDelay(load=ld, traffic_seed=sc.seed), seed=sc.seed)
                 for ld in loads]
        specs += [RunSpec(controller=sc.controller(c), plant=sc.plant, initial_state=x0,
                          delay=ConstantDelay(d), seed=sc.seed) for d in delays]
        runs = list(simulate_batch(specs, grid))
        by_load[c] = tuple(_sweep_point(r, ld) for r, ld in zip(runs, loads, strict=False))
        rows = [_sweep_point(r, d) for r, d in zip(runs[len(loads):], delays, strict=True)]
        by_delay[c] = tuple(rows)
        first_loss = next((p.x for p in rows if p.lost), None)
        critical[c] = first_loss
        lost_txt = "none tried" if first_loss is None else f"{first_loss * 1e3:g} ms"
        say(f"  {c:6s} bus load {loads[0]:g}..{loads[-1]:g} done; constant delay: levitation "
            f"lost first at {lost_txt}")
    for c in ("pid", "smc", "arc", "smc-sat") if not quick else ("smc", "arc"):
        rows = []
        name, params = (("smc", {"switching": "sat"}) if c == "smc-sat" else (c, {}))
        specs = [RunSpec(controller=sc.controller(name, **params), plant=sc.plant,
                         initial_state=x0, delay=sc.delay_model(),
                         sensor=SensorModel(gap_noise_m=s, velocity_noise_m_s=200.0 * s),
                         seed=sc.seed) for s in noises]
        for s, r in zip(noises, simulate_batch(specs, grid), strict=True):
            ch = metrics.chattering(r)
            rows.append(NoisePoint(x=s, hf_rms_A=ch["hf_rms_A"], chattering=ch["chattering"],
                                   status=r.status, tv_A_per_s=ch["total_variation_A_per_s"]))
        by_noise[c] = tuple(rows)
    return Sweeps(controllers=tuple(ctrls), loads=tuple(loads), delays_s=tuple(delays),
                  noise_m=tuple(noises), duration_s=dur, load=by_load, delay=by_delay,
                  noise=by_noise, critical_delay_s=critical)


def _sweep_point(r: SimulationResult, x: float) -> SweepPoint:
    return SweepPoint(x=x, status=r.status, lost=not r.ok,
                      settling_time_s=metrics.settling_time(r),
                      steady_state_error_m=metrics.steady_state_error(r),
                      mean_delay_s=float(np.mean(r.delay)))


def _write_tables(study: StudyResult, out: Path) -> list[Path]:
    from .report import table2_markdown

    files = []
    md = out / "table2.md"
    md.write_text(table2_markdown(study.table))
    files.append(md)
    rows = [row.as_dict() for row in study.table]
    cols = sorted({k for row in rows for k in row})
    first = ["case", "role", "controller", "paper_column", "status", "verdict"]
    cols = first + [c for c in cols if c not in first]
    cp = out / "table2.csv"
    with cp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
    files.append(cp)
    jp = out / "table2.json"
    jp.write_text(json.dumps(_json_safe({"paper": {c: {k: {kk: list(vv) if isinstance(vv, tuple)
                                                          else vv for kk, vv in d.items()}
                                                       for k, d in v.items()}
                                                   for c, v in PAPER_TABLE2.items()},
                                         "rows": rows}), indent=2))
    files.append(jp)
    mp = out / "metrics.json"
    mp.write_text(json.dumps(_json_safe({f"{c}/{k}": m for (c, k), m in study.metrics.items()}),
                             indent=2))
    files.append(mp)
    sp = out / "sweeps.json"
    sp.write_text(json.dumps(_json_safe(study.sweeps.as_dict() if study.sweeps else {}),
                             indent=2))
    files.append(sp)
    return files
