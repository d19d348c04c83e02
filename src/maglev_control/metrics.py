"""Performance metrics: pure functions over a :class:`SimulationResult`.

Thresholds are keywords. A metric that does not exist for a run (a settling
time of a run that never settles) is ``math.inf``; JSON output writes it as null.

Settling time comes in two conventions, and every table names the one it shows:
``settling_time_s`` about the target (a steady offset above the band never settles)
and ``settling_time_final_value_s`` about the final value (python-control's
``step_info``, MATLAB's ``stepinfo``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .engine.result import SimulationResult
from .errors import check_positive

__all__ = [
    "performance_metrics",
    "step_info",
    "max_error_after_settling",
    "gap_fluctuation_percent",
    "iae",
    "ise",
    "rms_current",
    "control_effort",
    "levitation_lost",
    "chattering",
    "settling_time",
    "final_value",
    "SETTLING_CONVENTIONS",
    "overshoot_percent",
    "steady_state_error",
    "peak_current",
    "step_metrics",
]


def _step(result: SimulationResult) -> float:
    return float(result.gap[0] - result.reference)


#: the two settling-time conventions (see :func:`settling_time`)
SETTLING_CONVENTIONS = ("target", "final")


def final_value(result: SimulationResult, *, final_window_s: float = 0.5) -> float:
    """The gap's final value [m]: its mean over the last ``final_window_s`` of the run.

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).
    final_window_s : float, optional
        Length of the final window [s]; default 0.5.

    Returns
    -------
    float
        Mean gap over the final window [m].
    """
    t = result.time
    return float(np.mean(result.gap[t >= t[-1] - final_window_s]))


def settling_time(result: SimulationResult, *, band: float = 0.02, about: str = "target",
                  final_window_s: float = 0.5) -> float:
    """Time [s] after which the gap stays within a band of ``band`` x |step|.

    ``about="target"`` (the default, the paper's reading of a regulator): the band is
    about the target gap and the step is ``x(0) - x_ref``; a run with a steady offset
    above the band never settles. ``about="final"`` (python-control's ``step_info`` and
    MATLAB's ``stepinfo`` convention): the band is about the final value ``y_f``
    (:func:`final_value`, the mean over the last ``final_window_s``) and the step is
    ``x(0) - y_f``, so an offset does not keep the run from settling. Returns ``inf``
    when the run ended early (contact, divergence) or the gap is outside the band at the
    end.

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).
    band : float, optional
        Half-width of the band as a fraction of the step size; default 0.02 (2 %).
    about : {"target", "final"}, optional
        The centre of the band: the target gap (default) or the final value.
    final_window_s : float, optional
        Window of the final value [s] (``about="final"`` only); default 0.5.

    Returns
    -------
    float
        Time of the first record after the last one outside the band [s] (the first
        record's time when the gap never leaves the band, 0 for a zero step); ``inf``
        when the run does not settle.

    Raises
    ------
    ParameterError
        When ``about`` is neither ``"target"`` nor ``"final"``.
    """
    if about not in SETTLING_CONVENTIONS:
        from .errors import ParameterError

        raise ParameterError(f"settling_time: about must be one of {SETTLING_CONVENTIONS}, "
                             f"got {about!r}")
    if not result.ok:
        return math.inf
    centre = result.reference if about == "target" else final_value(
        result, final_window_s=final_window_s)
    step = abs(float(result.gap[0]) - centre)
    if step == 0.0:
        return 0.0
    err = np.abs(result.gap - centre)
    outside = np.nonzero(err > band * step)[0]
    if outside.size == 0:
        return float(result.time[0])
    last = outside[-1]
    if last == len(err) - 1:
        return math.inf
    return float(result.time[last + 1])


def step_info(result: SimulationResult, *, about: str = "target", band: float = 0.02,
              rise: tuple[float, float] = (0.1, 0.9), final_window_s: float = 0.5
              ) -> dict[str, float]:
    """MATLAB's ``stepinfo`` / python-control's ``step_info`` for the gap's step from
    ``x(0)`` towards the target (``about="target"``) or to the final value
    (``about="final"``, :func:`final_value`), with the same definitions on the
    deviation ``y = x - x(0)`` and ``y_f`` its end value:

    ``rise_time_s`` (from ``rise[0]`` to ``rise[1]`` of ``y_f``), ``settling_time_s``
    (:func:`settling_time` in the same convention), ``settling_min_m`` /
    ``settling_max_m`` (the gap's extremes after the rise, including the end value),
    ``overshoot_percent`` (beyond ``y_f``), ``undershoot_percent`` (the wrong way at
    first), ``peak_m`` (the largest ``|y|``), ``peak_time_s`` and
    ``steady_state_value_m`` (the gap at ``y_f``). Gaps are absolute, not deviations.
    A run that ended early (or a zero step) has NaN for everything but the peak and the
    steady-state value.

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).
    about : {"target", "final"}, optional
        The end value ``y_f``: the target gap (default) or the final value.
    band : float, optional
        Settling band as a fraction of the step (:func:`settling_time`); default 0.02.
    rise : tuple of (float, float), optional
        Fractions of ``y_f`` between which the rise time is measured; default
        ``(0.1, 0.9)``.
    final_window_s : float, optional
        Window of the final value [s] (``about="final"``); default 0.5.

    Returns
    -------
    dict of str to float
        The keys above; times [s], gaps [m], percentages [%].

    Raises
    ------
    ParameterError
        When ``about`` is neither ``"target"`` nor ``"final"``.
    """
    if about not in SETTLING_CONVENTIONS:
        from .errors import ParameterError

        raise ParameterError(f"step_info: about must be one of {SETTLING_CONVENTIONS}, "
                             f"got {about!r}")
    t = np.asarray(result.time, dtype=float)
    x0 = float(result.gap[0])
    y = np.asarray(result.gap, dtype=float) - x0
    end = float(result.reference) if about == "target" else final_value(
        result, final_window_s=final_window_s)
    yf = end - x0
    peak_i = int(np.argmax(np.abs(y)))
    out = {"rise_time_s": math.nan, "settling_time_s": math.nan, "settling_min_m": math.nan,
           "settling_max_m": math.nan, "overshoot_percent": math.nan,
           "undershoot_percent": math.nan, "peak_m": float(abs(y[peak_i])),
           "peak_time_s": float(t[peak_i]), "steady_state_value_m": end}
    if not result.ok or yf == 0.0:
        return out
    sg = math.copysign(1.0, yf)
    lo_i = np.nonzero(sg * (y - rise[0] * yf) >= 0)[0]
    hi_i = np.nonzero(sg * (y - rise[1] * yf) >= 0)[0]
    if lo_i.size and hi_i.size:
        out["rise_time_s"] = float(t[hi_i[0]] - t[lo_i[0]])
        after = y[hi_i[0]:]
        out["settling_min_m"] = x0 + min(float(after.min()), yf)
        out["settling_max_m"] = x0 + max(float(after.max()), yf)
    out["settling_time_s"] = settling_time(result, band=band, about=about,
                                           final_window_s=final_window_s)
    over = float((sg * y).max()) - abs(yf)
    out["overshoot_percent"] = abs(100.0 * over / yf) if over > 0 else 0.0
    y_us = float(y[int(np.argmin(sg * y))])
    out["undershoot_percent"] = -100.0 * y_us / yf if sg * y_us < 0 else 0.0
    return out


def overshoot_percent(result: SimulationResult) -> float:
    """Largest excursion past the target, in % of the step size (0 if none).

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).

    Returns
    -------
    float
        Overshoot [%] of ``|x(0) - x_ref|``; 0 for a zero step.
    """
    step = _step(result)
    if step == 0.0:
        return 0.0
    # moving towards the target from above (step > 0) overshoots below it, and vice versa
    past = -np.sign(step) * (result.gap - result.reference)
    return float(max(0.0, past.max()) / abs(step) * 100.0)


def steady_state_error(result: SimulationResult, *, final_window_s: float = 0.5) -> float:
    """Mean |x - x_ref| [m] over the last ``final_window_s`` of the run (inf if it ended early).

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).
    final_window_s : float, optional
        Length of the final window [s]; default 0.5.

    Returns
    -------
    float
        Mean absolute gap error over the final window [m]; ``inf`` if the run ended early.
    """
    if not result.ok:
        return math.inf
    t = result.time
    sel = t >= t[-1] - final_window_s
    return float(np.mean(np.abs(result.gap[sel] - result.reference)))


def peak_current(result: SimulationResult) -> float:
    """Largest coil current [A].

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).

    Returns
    -------
    float
        The largest recorded coil current [A].
    """
    return float(np.max(result.current))


def step_metrics(result: SimulationResult, *, band: float = 0.02,
                 final_window_s: float = 0.5) -> dict[str, Any]:
    """The basic step metrics in one dict (SI units in the keys).

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).
    band : float, optional
        Settling band as a fraction of the step (:func:`settling_time`); default 0.02.
    final_window_s : float, optional
        Final window [s] of the final-value settling time and the steady-state error;
        default 0.5.

    Returns
    -------
    dict of str to Any
        ``settling_time_s``, ``settling_time_final_value_s``, ``overshoot_percent``,
        ``steady_state_error_m``, ``peak_current_A``, and the settings
        ``settling_band``, ``final_window_s``.
    """
    return {
        "settling_time_s": settling_time(result, band=band),
        "settling_time_final_value_s": settling_time(result, band=band, about="final",
                                                     final_window_s=final_window_s),
        "overshoot_percent": overshoot_percent(result),
        "steady_state_error_m": steady_state_error(result, final_window_s=final_window_s),
        "peak_current_A": peak_current(result),
        "settling_band": band,
        "final_window_s": final_window_s,
    }


#: Default threshold of :func:`chattering`: RMS of the coil current above the cut-off.
CHATTER_THRESHOLD_A = 0.05


def chattering(result: SimulationResult, *, cutoff_Hz: float = 200.0,
               start_s: float | None = None,
               threshold_A: float = CHATTER_THRESHOLD_A) -> dict[str, Any]:
    """How much the coil current chatters, and whether it counts as chattering.

    Over the window ``t >= start_s`` (default: the second half of the run, after
    the transient) the current is split by FFT into the part below and above
    ``cutoff_Hz`` (after removing the linear trend of the window):

    * ``hf_rms_A`` — RMS of the part above the cut-off [A];
    * ``hf_power_share`` — its share of the current's variance (0..1);
    * ``total_variation_A_per_s`` — sum of |i(t_k+1) - i(t_k)| per second [A/s].

    ``chattering`` is True when ``hf_rms_A > threshold_A`` (default 0.05 A, 0.5 % of
    the 10 A operating current: far above what sensor-free smooth laws produce,
    far below the +-1 A of a sign-switching law at 10 kHz). The figure needs
    records at the controller rate (``record_every=1``) to see the switching.

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).
    cutoff_Hz : float, optional
        Cut-off frequency between the low and the high part [Hz]; default 200.
    start_s : float, optional
        Start of the window [s]; default the middle of the run.
    threshold_A : float, optional
        RMS of the high part above which the current chatters [A]; default 0.05.

    Returns
    -------
    dict of str to Any
        ``hf_rms_A``, ``hf_power_share``, ``total_variation_A_per_s``, ``chattering``
        (bool), and the settings ``cutoff_Hz``, ``threshold_A``, ``window_start_s``; the
        figures are NaN (and ``chattering`` False) when the window has fewer than 8
        records.
    """
    t, i = result.time, result.current
    if start_s is None:
        start_s = t[0] + 0.5 * (t[-1] - t[0])
    sel = t >= start_s
    tw, iw = t[sel], i[sel]
    out = {"cutoff_Hz": cutoff_Hz, "threshold_A": threshold_A, "window_start_s": float(start_s)}
    if tw.size < 8:
        out.update(hf_rms_A=math.nan, hf_power_share=math.nan,
                   total_variation_A_per_s=math.nan, chattering=False)
        return out
    dtr = float(np.median(np.diff(tw)))
    # remove the linear trend: a slow drift across a non-periodic window would leak
    # into the high frequencies of the FFT
    x = iw - np.polyval(np.polyfit(tw - tw[0], iw, 1), tw - tw[0])
    spec = np.fft.rfft(x)
    freq = np.fft.rfftfreq(x.size, dtr)
    hf = np.fft.irfft(np.where(freq > cutoff_Hz, spec, 0.0), n=x.size)
    hf_rms = float(np.sqrt(np.mean(hf**2)))
    var = float(np.mean(x**2))
    span = float(tw[-1] - tw[0]) or dtr
    out.update(hf_rms_A=hf_rms, hf_power_share=(hf_rms**2 / var) if var > 0 else 0.0,
               total_variation_A_per_s=float(np.sum(np.abs(np.diff(iw))) / span),
               chattering=bool(hf_rms > threshold_A))
    return out


def _window(result: SimulationResult, start_s: float | None) -> np.ndarray:
    t = result.time
    if start_s is None:
        start_s = t[0] + 0.5 * (t[-1] - t[0])
    return t >= start_s


def max_error_after_settling(result: SimulationResult, *, start_s: float | None = None) -> float:
    """Largest |x - x_ref| [m] once the transient is over: from ``start_s`` (default the
    second half of the run, the window of :func:`chattering`); inf if levitation was lost.

    (Measured from the settling time it would be bounded by the settling band itself.)

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).
    start_s : float, optional
        Start of the window [s]; default the middle of the run.

    Returns
    -------
    float
        Largest absolute gap error in the window [m]; ``inf`` if levitation was lost.
    """
    if not result.ok:
        return math.inf
    sel = _window(result, start_s)
    return float(np.max(np.abs(result.gap[sel] - result.reference)))


def gap_fluctuation_percent(result: SimulationResult, *, start_s: float | None = None) -> float:
    """Air-gap fluctuation: :func:`max_error_after_settling` in % of the target gap.

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).
    start_s : float, optional
        Start of the window [s]; default the middle of the run.

    Returns
    -------
    float
        Largest gap error in the window [%] of the target gap; ``inf`` if levitation
        was lost.
    """
    return max_error_after_settling(result, start_s=start_s) / result.reference * 100.0


def _integral(t: np.ndarray, y: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if t.size > 1 else 0.0


def iae(result: SimulationResult) -> float:
    """Integral of |x - x_ref| dt [m s] over the run (up to its end or event).

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).

    Returns
    -------
    float
        Integral of the absolute gap error (trapezoidal rule) [m s].
    """
    return _integral(result.time, np.abs(result.gap - result.reference))


def ise(result: SimulationResult) -> float:
    """Integral of (x - x_ref)^2 dt [m^2 s].

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).

    Returns
    -------
    float
        Integral of the squared gap error (trapezoidal rule) [m^2 s].
    """
    return _integral(result.time, (result.gap - result.reference) ** 2)


def rms_current(result: SimulationResult) -> float:
    """RMS coil current [A] over the run.

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).

    Returns
    -------
    float
        Root mean square of the coil current over the run's span [A] (0 for a run of
        zero length).
    """
    span = result.time[-1] - result.time[0]
    return math.sqrt(_integral(result.time, result.current**2) / span) if span > 0 else 0.0


#: the coil resistance [ohm] of Table 1: :func:`control_effort`'s when a run's metadata
#: does not name its plant's
TABLE1_RESISTANCE_OHM = 0.420


def control_effort(result: SimulationResult, resistance_ohm: float | None = None) -> float:
    """Energy dissipated in the coil, integral of R i^2 dt [J].

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).
    resistance_ohm : float, optional
        Coil resistance [ohm] (> 0). Default: the run's plant's
        (``meta["plant"]["params"]["coil_resistance_ohm"]``), or Table 1's 0.420 where
        the metadata has none (a result saved before plants recorded it, a plant
        without that parameter).

    Returns
    -------
    float
        Dissipated energy [J].

    Raises
    ------
    ParameterError
        For a resistance that is not a positive finite number.
    """
    if resistance_ohm is None:
        plant = result.meta.get("plant")
        params = plant.get("params") if isinstance(plant, dict) else None
        resistance_ohm = params.get("coil_resistance_ohm", TABLE1_RESISTANCE_OHM) \
            if isinstance(params, dict) else TABLE1_RESISTANCE_OHM
    resistance_ohm = check_positive("resistance_ohm", resistance_ohm, "ohm")
    return resistance_ohm * _integral(result.time, result.current**2)


def levitation_lost(result: SimulationResult) -> dict[str, Any]:
    """Whether levitation was lost, how and when.

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).

    Returns
    -------
    dict of str to Any
        ``lost`` (bool), ``status`` (str) and ``time_s``, when the run ended [s] (None
        when levitation was not lost).
    """
    return {"lost": not result.ok, "status": result.status,
            "time_s": None if result.ok else result.t_end}


def performance_metrics(result: SimulationResult, *, band: float = 0.02,
                        final_window_s: float = 0.5, cutoff_Hz: float = 200.0,
                        window_start_s: float | None = None) -> dict[str, Any]:
    """Every metric of a run in one flat dict (SI units in the keys).

    Parameters
    ----------
    result : SimulationResult
        One run (a single levitation point, see :meth:`SimulationResult.point`).
    band : float, optional
        Settling band as a fraction of the step (:func:`settling_time`); default 0.02.
    final_window_s : float, optional
        Final window [s] of the final-value settling time and the steady-state error;
        default 0.5.
    cutoff_Hz : float, optional
        Cut-off frequency of :func:`chattering` [Hz]; default 200.
    window_start_s : float, optional
        Start of the window [s] of :func:`chattering`, :func:`max_error_after_settling`
        and :func:`gap_fluctuation_percent`; default the middle of the run.

    Returns
    -------
    dict of str to Any
        The status, whether the magnet lifted, the loss of levitation, every metric of
        this module (unit in the key) and the settings ``settling_band``,
        ``final_window_s``.
    """
    ch = chattering(result, cutoff_Hz=cutoff_Hz, start_s=window_start_s)
    lost = levitation_lost(result)
    g = result.gap
    return {
        "status": result.status,
        "lifted": bool(np.min(g) < g[0] - 1e-4 or g[0] < result.meta.get("skid_gap_m", np.inf)),
        "levitation_lost": lost["lost"],
        "lost_at_s": lost["time_s"],
        "settling_time_s": settling_time(result, band=band),
        "settling_time_final_value_s": settling_time(result, band=band, about="final",
                                                     final_window_s=final_window_s),
        "overshoot_percent": overshoot_percent(result),
        "steady_state_error_m": steady_state_error(result, final_window_s=final_window_s),
        "max_error_after_settling_m": max_error_after_settling(result, start_s=window_start_s),
        "gap_fluctuation_percent": gap_fluctuation_percent(result, start_s=window_start_s),
        "iae_m_s": iae(result),
        "ise_m2_s": ise(result),
        "rms_current_A": rms_current(result),
        "peak_current_A": peak_current(result),
        "control_effort_J": control_effort(result),
        "chattering_hf_rms_A": ch["hf_rms_A"],
        "chattering_tv_A_per_s": ch["total_variation_A_per_s"],
        "chattering": ch["chattering"],
        "settling_band": band,
        "final_window_s": final_window_s,
    }
