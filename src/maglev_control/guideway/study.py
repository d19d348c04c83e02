"""Studies of a vehicle on a girder: rigid against flexible, the critical current-loop
gain, stability maps (over gains, the girder's frequency and the delay, with how
stability is lost) and the delay margins a rigid rig promises and a girder leaves.

Every function takes a :class:`~.params.GuidewayCase` and returns plain data (the CLI
writes it; :mod:`maglev_control.plotting` draws it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..analysis.delay_ss import StateDelayMargin, delay_margin_ss, rightmost_roots_ss
from ..errors import ParameterError
from .model import GirderModel
from .params import LI2015_TWO_POINT, GuidewayCase

__all__ = ["Dominant", "dominant", "envelope_fit", "moving_force_amplification",
           "rigid_and_flexible", "critical_gain", "stability_map", "parameter_map",
           "MAP_AXES", "LOSS_KINDS", "delay_margins", "MarginPair"]


@dataclass(frozen=True)
class Dominant:
    """The rightmost eigenvalue: growth rate and frequency.

    Attributes
    ----------
    alpha_1_s : float
        Growth rate, the eigenvalue's real part [1/s] (> 0: unstable).
    frequency_Hz : float
        Frequency ``|imag| / (2 pi)`` [Hz] (0: a real root, a divergent loss).
    """

    alpha_1_s: float
    frequency_Hz: float

    @property
    def stable(self) -> bool:
        """Whether the growth rate is negative."""
        return self.alpha_1_s < 0.0

    @property
    def kind(self) -> str:
        """``"stable"``, ``"oscillatory (Hopf)"`` (a complex pair, unstable) or
        ``"divergent"`` (a real root, unstable)."""
        if self.stable:
            return "stable"
        return "oscillatory (Hopf)" if self.frequency_Hz > 0.0 else "divergent"


def dominant(model: GirderModel) -> Dominant:
    """The rightmost eigenvalue of a model's linearisation without delay.

    Parameters
    ----------
    model : GirderModel
        The model, linearised at its equilibrium (:meth:`GirderModel.eigenvalues`).

    Returns
    -------
    Dominant
        Its growth rate [1/s] and frequency [Hz].
    """
    ev = model.eigenvalues()[0]
    return Dominant(float(ev.real), float(abs(ev.imag) / (2.0 * np.pi)))


def rigid_and_flexible(case: GuidewayCase = LI2015_TWO_POINT) -> dict[str, Dominant]:
    """The dominant eigenvalue on a rigid guideway and on the case's girder.

    Parameters
    ----------
    case : GuidewayCase
        The vehicle, girder and controller (default ``LI2015_TWO_POINT``).

    Returns
    -------
    dict of str to Dominant
        ``"rigid"`` and ``"flexible"``.
    """
    flex = GirderModel(case)
    return {"rigid": dominant(flex.rigid()), "flexible": dominant(flex)}


def critical_gain(case: GuidewayCase = LI2015_TWO_POINT, *, lo: float = 20.0,
                  hi: float = 400.0, flexible: bool = True) -> float:
    """The current-loop gain ``k_I`` [V/A] at which the dominant growth rate crosses 0
    between ``lo`` and ``hi`` (unstable below, stable above on the §2 girder); NaN when
    the sign does not change there.

    Parameters
    ----------
    case : GuidewayCase
        The vehicle, girder and controller (default ``LI2015_TWO_POINT``); its ``k_I`` is
        replaced.
    lo, hi : float
        The bracket searched [V/A], ``0 < lo < hi`` (default 20 and 400 V/A).
    flexible : bool
        True (default): on the case's girder; False: on a rigid guideway.

    Returns
    -------
    float
        The critical ``k_I`` [V/A] (root found to 1e-9 V/A), or NaN.

    Raises
    ------
    ParameterError
        Unless ``0 < lo < hi``.
    """
    if not 0.0 < lo < hi:
        raise ParameterError(f"need 0 < lo < hi, got lo = {lo!r}, hi = {hi!r}")

    def alpha(kI: float) -> float:
        return dominant(GirderModel(case.with_(k_I_V_A=kI), flexible=flexible)).alpha_1_s

    a, b = alpha(lo), alpha(hi)
    if np.sign(a) == np.sign(b):
        return float("nan")
    return float(brentq(alpha, lo, hi, xtol=1e-9))


def stability_map(case: GuidewayCase, k_I_V_A, f1_Hz) -> dict[str, np.ndarray]:
    """Dominant growth rate and frequency over ``k_I`` (rows) × girder first frequency
    ``f1`` (columns, EI adjusted, span and mass kept).

    Parameters
    ----------
    case : GuidewayCase
        The vehicle, girder and controller (on the girder, not a rigid guideway).
    k_I_V_A : array_like
        Current-loop gains ``k_I`` [V/A], a scalar or 1-D (the rows).
    f1_Hz : array_like
        The girder's first frequencies [Hz], a scalar or 1-D (the columns).

    Returns
    -------
    dict of str to ndarray
        ``k_I_V_A`` and ``f1_Hz`` (the axes), ``alpha_1_s`` (growth rate [1/s]) and
        ``frequency_Hz`` (the dominant root's frequency [Hz]), each of the last two of
        shape ``(len(k_I_V_A), len(f1_Hz))``.
    """
    kI = np.atleast_1d(np.asarray(k_I_V_A, float))
    f1 = np.atleast_1d(np.asarray(f1_Hz, float))
    alpha = np.empty((kI.size, f1.size))
    freq = np.empty_like(alpha)
    for b, f in enumerate(f1):
        base = case.with_(f1_Hz=float(f))
        for a, k in enumerate(kI):
            d = dominant(GirderModel(base.with_(k_I_V_A=float(k))))
            alpha[a, b], freq[a, b] = d.alpha_1_s, d.frequency_Hz
    return {"k_I_V_A": kI, "f1_Hz": f1, "alpha_1_s": alpha, "frequency_Hz": freq}


#: the axes a :func:`parameter_map` spans: case fields, the girder's first frequency
#: and the measurement delay (the same on every point)
MAP_AXES = ("k_I_V_A", "k_p_A_m", "k_d_As_m", "f1_Hz", "delay_s")
#: the codes of a map's ``kind``: how the dominant root sits
LOSS_KINDS = ("stable", "oscillatory (Hopf)", "divergent")


def parameter_map(case: GuidewayCase, x: tuple[str, object], y: tuple[str, object], *,
                  flexible: bool = True, n_nodes: int = 24) -> dict[str, np.ndarray]:
    """The dominant root over two parameters ``x = (name, values)`` (columns) and ``y``
    (rows), each of :data:`MAP_AXES`: its growth rate ``alpha_1_s``, frequency
    ``frequency_Hz`` and ``kind`` (codes of :data:`LOSS_KINDS`: 0 stable, 1 lost through
    a complex pair — a Hopf crossing, self-excited oscillation — 2 through a real root,
    divergence). With a delay axis the root is the delay system's rightmost (spectral
    method, ``n_nodes`` intervals; 0 s: the eigenvalues).

    Parameters
    ----------
    case : GuidewayCase
        The vehicle, girder and controller the map starts from.
    x : tuple of (str, array_like)
        The column axis ``(name, values)``: a name of :data:`MAP_AXES` and finite values
        in that name's unit ([V/A], [A/m], [A s/m], [Hz] or [s]); ``k_I_V_A`` and
        ``f1_Hz`` > 0, ``delay_s`` >= 0.
    y : tuple of (str, array_like)
        The row axis, likewise; its name must differ from ``x``'s.
    flexible : bool
        True (default): on the case's girder; False: on a rigid guideway.
    n_nodes : int
        Intervals of the spectral method for a delay > 0 (default 24).

    Returns
    -------
    dict
        ``x_name``, ``x``, ``y_name``, ``y`` (the axes), ``alpha_1_s`` (growth rate
        [1/s]), ``frequency_Hz`` ([Hz]) and ``kind`` (int8 codes), each of the last three
        of shape ``(len(y), len(x))``, and ``flexible``.

    Raises
    ------
    ParameterError
        For an unknown or repeated axis name, or values out of range.
    """
    (xn, xv), (yn, yv) = x, y
    for name in (xn, yn):
        if name not in MAP_AXES:
            raise ParameterError(f"map axis {name!r} must be one of {MAP_AXES}")
    if xn == yn:
        raise ParameterError(f"the two map axes must differ, both are {xn!r}")
    xv = np.atleast_1d(np.asarray(xv, float))
    yv = np.atleast_1d(np.asarray(yv, float))
    for name, v in ((xn, xv), (yn, yv)):
        if not np.all(np.isfinite(v)) or (np.any(v < 0.0) if name == "delay_s" else
                                          name in ("k_I_V_A", "f1_Hz") and np.any(v <= 0.0)):
            raise ParameterError(f"map axis {name} values {v.tolist()} out of range")
    alpha = np.empty((yv.size, xv.size))
    freq = np.empty_like(alpha)
    kind = np.zeros(alpha.shape, dtype=np.int8)
    for a, yy in enumerate(yv):
        for b, xx in enumerate(xv):
            vals = {xn: float(xx), yn: float(yy)}
            tau = vals.pop("delay_s", 0.0)
            m = GirderModel(case.with_(**vals), flexible=flexible)
            if tau > 0.0:
                root = rightmost_roots_ss(*m.delay_split(), tau, n_nodes=n_nodes, k=1)[0]
            else:
                root = m.eigenvalues()[0]
            alpha[a, b] = root.real
            freq[a, b] = abs(root.imag) / (2.0 * np.pi)
            if root.real >= 0.0:
                kind[a, b] = 1 if freq[a, b] > 1e-9 * max(1.0, abs(root.real)) else 2
    return {"x_name": xn, "x": xv, "y_name": yn, "y": yv, "alpha_1_s": alpha,
            "frequency_Hz": freq, "kind": kind, "flexible": flexible}


@dataclass(frozen=True)
class MarginPair:
    """The exact delay margin (same delay on every point's measurement) at one gain,
    on a rigid guideway and on the girder.

    Attributes
    ----------
    k_I_V_A : float
        The current-loop gain ``k_I`` [V/A].
    rigid : StateDelayMargin
        The delay margin on a rigid guideway.
    flexible : StateDelayMargin
        The delay margin on the case's girder.
    """

    k_I_V_A: float
    rigid: StateDelayMargin
    flexible: StateDelayMargin


def delay_margins(case: GuidewayCase, k_I_V_A) -> list[MarginPair]:
    """:class:`MarginPair` for each gain.

    Parameters
    ----------
    case : GuidewayCase
        The vehicle, girder and controller; its ``k_I`` is replaced by each gain.
    k_I_V_A : float or array_like
        Current-loop gains ``k_I`` [V/A].

    Returns
    -------
    list of MarginPair
        One per gain, in the order given.
    """
    out = []
    for k in np.atleast_1d(np.asarray(k_I_V_A, float)):
        m = GirderModel(case.with_(k_I_V_A=float(k)))
        out.append(MarginPair(float(k), delay_margin_ss(*m.rigid().delay_split()),
                              delay_margin_ss(*m.delay_split())))
    return out


def envelope_fit(t, y, *, after_s: float = 0.0) -> tuple[float, float]:
    """Growth rate [1/s] and frequency [Hz] of an oscillation from its peaks after
    ``after_s``: a straight line through log(peak) against time, the mean peak spacing.
    NaN when fewer than three positive peaks are there.

    Parameters
    ----------
    t : array_like
        Sample times [s], 1-D, increasing.
    y : array_like
        The signal (any unit), of the length of ``t``.
    after_s : float
        Only peaks later than this time count [s] (default 0).

    Returns
    -------
    growth_1_s : float
        Growth rate of the envelope [1/s] (< 0: decaying), or NaN.
    frequency_Hz : float
        Frequency [Hz], the inverse of the mean peak spacing, or NaN.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    late = t[1:-1] > after_s
    pk = np.nonzero((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:]) & late & (y[1:-1] > 0))[0] + 1
    if pk.size < 3:
        return float("nan"), float("nan")
    return (float(np.polyfit(t[pk], np.log(y[pk]), 1)[0]),
            float(1.0 / np.mean(np.diff(t[pk]))))


def moving_force_amplification(girder, force_N: float, alpha: float) -> float:
    """Fryba's moving force: the peak mid-span deflection over the static one
    (``F L^3 / (48 EI)``) while a constant force crosses the span at
    ``V = alpha 2 f1 L``, from the closed-form damped modal solution of the kept modes
    (zero initial state).

    Parameters
    ----------
    girder : Girder
        The span (its kept modes and damping).
    force_N : float
        The moving constant force [N], nonzero (the ratio does not depend on it).
    alpha : float
        Speed parameter ``alpha = V / (2 f1 L)`` [-], > 0.

    Returns
    -------
    float
        Peak mid-span deflection while the force is on the span, over the static
        mid-span deflection ``F L^3 / (48 EI)`` [-].
    """
    L = girder.span_m
    V = alpha * 2.0 * girder.frequencies_Hz[0] * L
    t = np.linspace(0.0, L / V, 4001)
    w = np.zeros_like(t)
    for n in range(1, girder.n_modes + 1):
        om, z = girder.omegas[n - 1], girder.damping_ratio
        Om = n * np.pi * V / L
        f0 = 2.0 * force_N / (girder.mass_per_length_kg_m * L)
        A, B = np.linalg.solve([[om * om - Om * Om, -2 * z * om * Om],
                                [2 * z * om * Om, om * om - Om * Om]], [f0, 0.0])
        wd = om * np.sqrt(1 - z * z)
        D = (-z * om * B - A * Om) / wd
        q = A * np.sin(Om * t) + B * np.cos(Om * t) + np.exp(-z * om * t) * (
            -B * np.cos(wd * t) + D * np.sin(wd * t))
        w += np.sin(n * np.pi / 2) * q
    return float(np.max(w) / (force_N * L ** 3 / (48.0 * girder.bending_stiffness_Nm2)))
