"""The loop in the frequency domain, with the exact delay: Bode, Nyquist, margins, Ms,
and the bridge to python-control.

The linearised loop of :func:`~maglev_control.analysis.linear.loop_model` has the
characteristic quasi-polynomial ``P(s) + Q(s) e^(-s tau)``; its open loop (negative
feedback) is

    ``L(s) = Q(s) / P(s) · e^(-s tau)``,   ``Q = N_p N_c``, ``P = D_p D_c``,

so ``1 + L = 0`` is the characteristic equation. In the frequency domain the delay is
exact: ``e^(-j w tau)`` is a unit phasor, no Padé approximation is needed (and none is
used here). From ``L(j w)``:

* **gain crossovers** ``|L(j w_c)| = 1``: the phase margin ``PM = 180° + arg L`` at each
  (wrapped into [-180°, 180°)), and the **delay margin**: the extra delay the loop takes
  before a root crosses at ``w_c`` is the lag that brings ``L`` onto ``-1``,
  ``((180° + arg L) mod 360°) / w_c`` (a crossover whose wrapped PM is negative in a
  stable loop needs ``360° + PM``), the smallest over the crossovers. For a stable loop
  it equals the exact margin of :func:`~maglev_control.analysis.linear.delay_margin`
  less the loop's own delay (tested);
* **gain margins**: where ``L(j w)`` crosses the negative real axis, a gain factor
  ``k = 1/|L|`` puts ``-1`` on the locus. The levitation plant is open-loop unstable, so
  the loop is stable for factors in an interval ``(k_low, k_high)`` around 1: lowering
  the gain loses the static stiffness (``w = 0``), raising it a dynamic mode; both ends
  are reported (``k_low = 0``, ``k_high = inf`` where there is no such crossing);
* **sensitivity peak** ``Ms = max |1 / (1 + L(j w))|`` (``1/Ms`` is the distance of the
  Nyquist curve from ``-1``).

:func:`to_control` returns the plant, the controller and the open loop as
python-control objects (``control.TransferFunction``), with the delay as a separate
factor: exactly as ``control``'s own ``pade`` of a chosen order, or left out — the
returned object says which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..controllers import Controller
from ..errors import ParameterError
from ..plants import PlantModel
from .linear import LoopModel, delay_margin, loop_model, plant_polynomials

__all__ = ["LoopMargins", "open_loop", "loop_margins", "frequency_grid", "ControlLoop",
           "to_control"]


def frequency_grid(loop: LoopModel, n: int = 4000) -> np.ndarray:
    """A log grid [rad/s] wide enough for the loop: three decades around its roots'
    magnitudes (plant and controller), at least 1e-2 .. 1e5 rad/s.

    Parameters
    ----------
    loop : LoopModel
        The loop whose polynomials ``P`` and ``Q`` set the range.
    n : int, optional
        Number of frequencies; default 4000.

    Returns
    -------
    numpy.ndarray
        ``n`` logarithmically spaced frequencies [rad/s], ascending.
    """
    mags = [abs(r) for c in (loop.P, loop.Q) if len(c) > 1 for r in np.roots(c) if abs(r) > 0]
    lo = min([1e-2] + [m / 1e3 for m in mags])
    hi = max([1e5] + [m * 1e3 for m in mags])
    return np.logspace(math.log10(lo), math.log10(hi), n)


def open_loop(loop: LoopModel, w, delay_s: float = 0.0) -> np.ndarray:
    """``L(j w) = Q(j w) / P(j w) e^(-j w delay)`` (see the module docs).

    Parameters
    ----------
    loop : LoopModel
        A loop ``P + Q e^(-s tau)`` (``R = 0``; not the state-delay form).
    w : array_like
        Frequencies [rad/s].
    delay_s : float, optional
        The loop's delay [s]; default 0.

    Returns
    -------
    numpy.ndarray of complex
        ``L(j w)``, shaped like ``w``.

    Raises
    ------
    ParameterError
        When the loop has a second delay term (``R != 0``).
    """
    if loop.R != 0.0:
        raise ParameterError("the open loop is defined for P + Q e^(-s tau); this loop has a "
                             "second delay term (R, the 2x2 state-delay form)")
    s = 1j * np.asarray(w, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.polyval(loop.Q, s) / np.polyval(loop.P, s) * np.exp(-s * delay_s)


@dataclass(frozen=True)
class LoopMargins:
    """Result of :func:`loop_margins` (angles in degrees, frequencies in rad/s).

    Attributes
    ----------
    delay_s : float
        The loop's own delay the margins are measured from [s].
    stable : bool
        Whether the closed loop is stable at that delay (see :func:`loop_margins`).
    crossovers_rad_s : tuple of float
        Gain crossover frequencies, ``|L(j w)| = 1`` [rad/s].
    phase_margins_deg : tuple of float
        Phase margin ``180° + arg L`` at each crossover [deg], in [-180, 180).
    phase_margin_deg : float
        The smallest phase margin [deg] (inf without a crossover).
    delay_margin_s : float
        Extra delay the loop takes before a root crosses [s]: the smallest lag that
        puts ``L`` onto ``-1``, over the crossovers (inf without a crossover).
    delay_margin_frequency_rad_s : float
        The crossover of ``delay_margin_s`` [rad/s] (NaN without a crossover).
    gain_margin_low : float
        Largest gain factor below 1 that puts ``-1`` on the locus (0: none).
    gain_margin_high : float
        Smallest gain factor above 1 that puts ``-1`` on the locus (inf: none).
    gain_crossings : tuple of (float, float)
        ``(w [rad/s], gain factor)`` of each crossing of the negative real axis, the
        static one (``w = 0``) first.
    ms : float
        Sensitivity peak ``max |1 / (1 + L(j w))|`` over the frequency grid.
    ms_frequency_rad_s : float
        Grid frequency of the peak [rad/s].
    """

    delay_s: float  # the loop's own delay the margins are measured from
    stable: bool  # closed loop stable at that delay (see loop_margins)
    crossovers_rad_s: tuple[float, ...]  # gain crossovers |L| = 1
    phase_margins_deg: tuple[float, ...]  # at each crossover
    phase_margin_deg: float  # the smallest
    delay_margin_s: float  # extra delay the loop takes: min PM / w_c
    delay_margin_frequency_rad_s: float
    gain_margin_low: float  # gain factor below 1 that destabilises (0: none)
    gain_margin_high: float  # above 1 (inf: none)
    gain_crossings: tuple[tuple[float, float], ...] = field(default=())  # (w, factor)
    ms: float = math.nan  # sensitivity peak
    ms_frequency_rad_s: float = math.nan

    @property
    def gain_margin_low_dB(self) -> float:
        """``gain_margin_low`` [dB] (-inf when it is 0)."""
        return 20 * math.log10(self.gain_margin_low) if self.gain_margin_low > 0 else -math.inf

    @property
    def gain_margin_high_dB(self) -> float:
        """``gain_margin_high`` [dB] (inf when it is inf)."""
        return 20 * math.log10(self.gain_margin_high) if math.isfinite(
            self.gain_margin_high) else math.inf


def _roots_of(f, w: np.ndarray) -> list[float]:
    """Sign changes of ``f`` on the grid, refined by Brent's method."""
    from scipy.optimize import brentq

    v = f(w)
    out = []
    ok = np.isfinite(v)
    for k in np.nonzero(ok[:-1] & ok[1:] & (np.sign(v[:-1]) != np.sign(v[1:])))[0]:
        a, b = float(w[k]), float(w[k + 1])
        if v[k] == 0.0:
            out.append(a)
            continue
        try:
            out.append(float(brentq(lambda x: float(f(np.array([x]))[0]), a, b, xtol=1e-14,
                                    rtol=1e-14)))
        except ValueError:  # pragma: no cover - a sign change brentq cannot bracket
            continue
    return out


def loop_margins(loop: LoopModel, delay_s: float = 0.0, w: np.ndarray | None = None
                 ) -> LoopMargins:
    """Gain, phase and delay margins and Ms of the loop with its delay ``delay_s``
    (module docs). ``stable``: the loop is stable without delay and ``delay_s`` is below
    its exact delay margin (the first crossing; stability regained at larger delays is
    not looked for).

    Parameters
    ----------
    loop : LoopModel
        A loop ``P + Q e^(-s tau)`` (``R = 0``), e.g. from
        :func:`~maglev_control.analysis.loop_model`.
    delay_s : float, optional
        The loop's own delay [s], finite and >= 0; default 0.
    w : array_like, optional
        Frequency grid [rad/s] on which crossings are located (then refined) and ``Ms``
        is taken; default :func:`frequency_grid`.

    Returns
    -------
    LoopMargins
        Crossovers, phase, delay and gain margins, and the sensitivity peak.

    Raises
    ------
    ParameterError
        When ``delay_s`` is negative or not finite, or the loop has ``R != 0``.
    """
    if not (math.isfinite(delay_s) and delay_s >= 0):
        raise ParameterError(f"delay_s must be a finite number >= 0, got {delay_s!r}")
    w = frequency_grid(loop) if w is None else np.asarray(w, dtype=float)
    dm = delay_margin(loop)
    stable = bool(dm.stable_without_delay and delay_s < dm.tau_s)

    def mag_minus_1(x):
        return np.abs(open_loop(loop, x, delay_s)) - 1.0

    wc = _roots_of(mag_minus_1, w)
    pms, lags = [], []
    for x in wc:
        ph = math.degrees(float(np.angle(open_loop(loop, [x], delay_s)[0])))
        pms.append((ph + 180.0 + 180.0) % 360.0 - 180.0)  # 180 + arg L, in [-180, 180)
        # the lag a delay must add at this crossover to put L on -1: in [0, 360) (a
        # crossover whose wrapped margin reads negative still needs 360 + PM of lag)
        lags.append((ph + 180.0) % 360.0)
    dms = [math.radians(lag) / x for lag, x in zip(lags, wc, strict=True)]
    if dms:
        k = int(np.argmin(dms))
        d_m, d_w = dms[k], wc[k]
    else:
        d_m, d_w = math.inf, math.nan

    def imag_norm(x):
        L = open_loop(loop, x, delay_s)
        return L.imag / np.abs(L)

    crossings = []
    for x in _roots_of(imag_norm, w):
        L = open_loop(loop, [x], delay_s)[0]
        if L.real < 0:
            crossings.append((x, 1.0 / abs(L)))
    L0 = open_loop(loop, [0.0], delay_s)[0] if np.polyval(loop.P, 0.0) != 0 else math.inf
    if np.isfinite(L0) and np.real(L0) < 0:  # the static crossing (w = 0)
        crossings.insert(0, (0.0, 1.0 / abs(L0)))
    low = max((k for _, k in crossings if k < 1.0), default=0.0)
    high = min((k for _, k in crossings if k > 1.0), default=math.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        S = np.abs(1.0 / (1.0 + open_loop(loop, w, delay_s)))
    j = int(np.nanargmax(S)) if np.any(np.isfinite(S)) else 0
    return LoopMargins(delay_s=delay_s, stable=stable, crossovers_rad_s=tuple(wc),
                       phase_margins_deg=tuple(pms),
                       phase_margin_deg=min(pms, default=math.inf),
                       delay_margin_s=d_m, delay_margin_frequency_rad_s=d_w,
                       gain_margin_low=low, gain_margin_high=high,
                       gain_crossings=tuple(crossings), ms=float(S[j]),
                       ms_frequency_rad_s=float(w[j]))


# ---- python-control ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ControlLoop:
    """The linearised loop as python-control objects (see :func:`to_control`).

    Attributes
    ----------
    plant : control.TransferFunction
        ``N_p / D_p`` from the current command [A] to the gap deviation [m] (the sign
        convention of :mod:`.linear`: the loop is ``L = plant · controller · delay`` with
        negative feedback).
    controller : control.TransferFunction
        ``N_c / D_c`` from the measured gap deviation [m] to the current command [A].
    open_loop : control.TransferFunction
        ``plant · controller`` without the delay.
    delay : control.TransferFunction or None
        The delay as ``control.pade(delay_s, pade_order)``, or None with
        ``pade_order=None`` (then multiply by ``e^(-s tau)`` yourself: the frequency
        response is exact, :func:`open_loop`).
    loop : control.TransferFunction
        ``open_loop · delay`` (= ``open_loop`` without a Padé factor).
    closed : control.TransferFunction
        ``loop`` closed with unit negative feedback.
    delay_s : float
        The loop's delay [s].
    pade_order : int or None
        Order of the Padé approximation of the delay (None: left out).
    note : str
        Which delay representation was chosen (and the controller's linearisation).
    """

    plant: object
    controller: object
    open_loop: object
    delay: object | None
    loop: object
    closed: object
    delay_s: float
    pade_order: int | None
    note: str


def to_control(controller: Controller, plant: PlantModel | None = None, *,
               period_s: float = 1e-4, delay_s: float = 0.0,
               pade_order: int | None = None) -> ControlLoop:
    """The plant, controller and loop as python-control transfer functions (needs the
    ``control`` package). The delay ``delay_s`` is a separate factor: python-control's
    ``pade(delay_s, pade_order)`` when ``pade_order`` is given, else left out (stated in
    ``note``).

    Parameters
    ----------
    controller : Controller
        A controller with a linearisation
        (:meth:`~maglev_control.controllers.Controller.linearise`).
    plant : PlantModel, optional
        The plant, with the ``"current"`` or ``"current_lag"`` input; default
        ``PlantModel()``.
    period_s : float, optional
        Controller period [s] the controller is linearised at; default 1e-4.
    delay_s : float, optional
        The loop's delay [s], finite and >= 0; default 0.
    pade_order : int, optional
        Order of the Padé approximation of the delay, an integer in [1, 20]; default
        None (the delay is left out of the objects).

    Returns
    -------
    ControlLoop
        Plant, controller, open and closed loop as ``control.TransferFunction``.

    Raises
    ------
    ImportError
        When python-control is not installed.
    ParameterError
        When ``delay_s`` or ``pade_order`` is out of range, or the plant's input model
        is not supported.
    ConfigurationError
        When the controller has no linearisation.
    """
    try:
        import control as ct
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("to_control needs python-control: pip install control") from exc
    plant = PlantModel() if plant is None else plant
    loop = loop_model(controller, plant, period_s)  # validates the plant's input model
    Np, Dp = plant_polynomials(plant)  # the same plant the loop model is made of
    Nc, Dc, _ = controller.linearise(plant, period_s)
    P = ct.tf(Np, Dp)
    C = ct.tf(np.trim_zeros(np.atleast_1d(np.asarray(Nc, float)), "f") if np.any(Nc) else [0.0],
              np.trim_zeros(np.atleast_1d(np.asarray(Dc, float)), "f"))
    L0 = P * C
    if not (math.isfinite(delay_s) and delay_s >= 0):
        raise ParameterError(f"delay_s must be a finite number >= 0, got {delay_s!r}")
    if pade_order is not None:
        if isinstance(pade_order, bool) or not isinstance(pade_order, int) or not \
                1 <= pade_order <= 20:
            raise ParameterError(f"pade_order must be an integer in [1, 20] or None, got "
                                 f"{pade_order!r}")
        num, den = ct.pade(delay_s, pade_order)
        D = ct.tf(num, den)
        note = (f"the delay {delay_s:g} s as python-control's Pade approximation of order "
                f"{pade_order}")
    else:
        D = None
        note = (f"the delay {delay_s:g} s is not in these objects: multiply by e^(-s tau) "
                f"(exact in the frequency domain: maglev_control.analysis.open_loop)"
                if delay_s > 0 else "no delay")
    Lt = L0 * D if D is not None else L0
    if loop.controller:
        note += f"; controller {loop.controller}, linearised at T = {period_s:g} s"
    return ControlLoop(plant=P, controller=C, open_loop=L0, delay=D, loop=Lt,
                       closed=ct.feedback(Lt, 1), delay_s=delay_s, pade_order=pade_order,
                       note=note)
