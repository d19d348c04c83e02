"""Linear delay analysis of a levitation loop: exact delay margin, roots, stability chart.

About the target gap the ideal current-driven plant (Eq. 11) is
``(s^2 - a) X = -b I`` with ``a = 2 g / x0`` and ``b = 2 g / i0`` (``T s + 1`` more
for the lagged current loop). A controller linearises to ``I = C(s) E_m`` from the
measured gap deviation (its velocity measurement is ``s E_m``); force laws go
through Eq. 12 linearised, ``dI = (i0/x0) dx_m + i0/(2 m g) dF``
(:meth:`~maglev_control.controllers.Controller.linearise`). A delay ``tau`` in the
loop — on the measurement or on the actuation: in a single loop both give the same
characteristic equation — makes it the quasi-polynomial

    ``Delta(s) = P(s) + Q(s) e^(-s tau)``,  ``P = D_p D_c``, ``Q = N_p N_c``.

The delay margin is exact (no Padé approximation): a root reaches ``s = j w`` only
where ``|P(j w)| = |Q(j w)|``, a polynomial equation in ``w^2``; at each such crossing
frequency the delays are ``tau_k = (arg(-Q(jw)/P(jw)) mod 2 pi + 2 pi k) / w``, and
the smallest over all crossings, for a loop stable at ``tau = 0``, is the margin. The
sampled controller adds about half a period of effective delay (``T/2``), which is
not part of this continuous-time margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..controllers import Controller
from ..errors import ParameterError
from ..plants import PlantModel

__all__ = ["LoopModel", "DelayMargin", "loop_model", "state_delay_loop", "delay_margin",
           "rightmost_roots", "quasi_polynomial_root", "stability_chart"]


@dataclass(frozen=True)
class LoopModel:
    """``Delta(s) = P(s) + Q(s) e^(-s tau) + R e^(-2 s tau)``; coefficients highest power
    first. ``R`` (a constant, ``det A2``) appears only for the 2x2 state-delay term.

    Attributes
    ----------
    P : numpy.ndarray
        Coefficients of ``P(s)``, the undelayed part (``D_p D_c``), highest power first.
    Q : numpy.ndarray
        Coefficients of ``Q(s)``, the part with ``e^(-s tau)`` (``N_p N_c``).
    controller : str
        Name of the linearised controller ("" if not given).
    notes : tuple of str
        What the linearisation froze or left out.
    R : float
        Coefficient of ``e^(-2 s tau)`` (``det A2`` of the state-delay form; default 0).
    location : {"measurement", "state"}
        Where the delay acts: on the measurement (:func:`loop_model`) or on the state
        (:func:`state_delay_loop`).
    """

    P: np.ndarray
    Q: np.ndarray
    controller: str = ""
    notes: tuple[str, ...] = ()
    R: float = 0.0
    location: str = "measurement"

    def delta(self, s: complex, tau: float) -> complex:
        """The characteristic quasi-polynomial ``Delta(s)`` at delay ``tau``.

        Parameters
        ----------
        s : complex
            Point of the complex plane [1/s].
        tau : float
            The delay [s].

        Returns
        -------
        complex
            ``P(s) + Q(s) e^(-s tau) + R e^(-2 s tau)``.
        """
        z = np.exp(-s * tau)
        return np.polyval(self.P, s) + np.polyval(self.Q, s) * z + self.R * z * z

    def roots_without_delay(self) -> np.ndarray:
        """Roots of ``Delta(s)`` at ``tau = 0``, i.e. of ``P + Q + R``.

        Returns
        -------
        numpy.ndarray of complex
            The closed-loop poles without delay [1/s].
        """
        return np.roots(np.polyadd(np.polyadd(self.P, self.Q), [self.R]))


@dataclass(frozen=True)
class DelayMargin:
    """Result of :func:`delay_margin`.

    Attributes
    ----------
    tau_s : float
        The exact delay margin [s]; inf: stable for every delay; 0: unstable without
        delay.
    omega_rad_s : float
        Frequency of the oscillation born at the margin [rad/s] (NaN if none).
    stable_without_delay : bool
        Whether every root of ``P + Q + R`` has a negative real part.
    crossings : tuple of (float, float)
        ``(omega [rad/s], smallest delay [s])`` of every crossing frequency, sorted by
        delay.
    """

    tau_s: float  # inf: delay-independent stability; 0: unstable without delay
    omega_rad_s: float  # frequency of the oscillation born at the margin (nan if none)
    stable_without_delay: bool
    crossings: tuple[tuple[float, float], ...] = field(default=())  # (omega, first tau)

    @property
    def frequency_Hz(self) -> float:
        """``omega_rad_s`` in [Hz]."""
        return self.omega_rad_s / (2 * math.pi)


def plant_polynomials(plant: PlantModel) -> tuple[np.ndarray, np.ndarray]:
    """``(N_p, D_p)`` of the linearised plant about the target gap, from the current
    command to the gap deviation (with the sign convention ``I = C E_m``:
    ``(s^2 - a) X = -b I``; ``T s + 1`` more for the lagged current loop)."""
    if plant.input not in ("current", "current_lag"):
        raise ParameterError(f"linear delay analysis supports the 'current' and 'current_lag' "
                             f"plant inputs, got {plant.input!r}")
    ep = plant.params
    a = 2 * ep.gravity_m_per_s2 / ep.target_gap_m
    b = 2 * ep.gravity_m_per_s2 / ep.equilibrium_current()
    Dp = np.array([1.0, 0.0, -a])
    if plant.input == "current_lag":
        Dp = np.polymul(Dp, [plant.current_lag_s, 1.0])
    return np.array([b]), Dp


def loop_model(controller: Controller, plant: PlantModel | None = None,
               period_s: float = 1e-4) -> LoopModel:
    """The closed loop of ``controller`` on ``plant`` about the target gap.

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

    Returns
    -------
    LoopModel
        ``P = D_p D_c``, ``Q = N_p N_c``, with the controller's name and notes.

    Raises
    ------
    ParameterError
        When the plant's input is neither ``"current"`` nor ``"current_lag"``.
    ConfigurationError
        When the controller has no linearisation.
    """
    plant = PlantModel() if plant is None else plant
    Np, Dp = plant_polynomials(plant)
    Nc, Dc, notes = controller.linearise(plant, period_s)
    P = np.polymul(Dp, Dc)
    Q = np.polymul(Np, Nc)
    return LoopModel(P=np.trim_zeros(P, "f"), Q=np.trim_zeros(Q, "f") if np.any(Q) else
                     np.zeros(1), controller=controller.name, notes=tuple(notes))


def _quadratic_moduli(a: float, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``|z|`` of the two roots of ``a z^2 + b z + c`` (``a != 0``) for every ``b, c``
    at once, the smaller first: shape ``(2, len(b))``. The stable form of the formula
    (``q = -(b + sign sqrt(b^2 - 4 a c)) / 2``, the sign that adds; roots ``q / a`` and
    ``c / q``): agrees with ``numpy.roots`` to rounding (tested), without its
    companion-matrix eigenproblem per frequency (a stability chart of the delayed-state
    term solved 2.3 million of them: 141 s; measured here)."""
    d = np.sqrt(b * b - 4.0 * a * c)
    sign = np.where((np.conj(b) * d).real >= 0.0, 1.0, -1.0)
    q = -0.5 * (b + sign * d)
    z1 = np.abs(q / a)
    # q = 0 only where b = 0 and d = 0, so c = 0: a double root at 0
    z2 = np.abs(np.divide(c, q, out=np.zeros_like(q), where=q != 0))
    return np.stack([np.minimum(z1, z2), np.maximum(z1, z2)])


def _margin_quadratic(loop: LoopModel) -> DelayMargin:
    """Crossings of ``P + Q z + R z^2`` with ``z = e^(-j w tau)`` on the unit circle.

    For each frequency the two roots ``z(w)`` of the quadratic are computed exactly; a
    crossing is where one has ``|z| = 1`` (found by sign changes of ``|z| - 1`` on a
    fine logarithmic grid, refined by bisection); there ``tau = -arg(z) / w``. The grid
    takes the roots' moduli from :func:`_quadratic_moduli` at every frequency at once;
    the bisection and the crossing's ``z`` take ``numpy.roots`` (where the two disagree
    on the sign of ``|z| - 1`` at an end of a bracket, ``|z| = 1`` there to rounding:
    that end is the crossing).
    """
    from scipy.optimize import brentq

    def zroots(w):
        s = 1j * w
        r = np.roots([loop.R, np.polyval(loop.Q, s), np.polyval(loop.P, s)])
        return r[np.argsort(np.abs(r))]

    ws = np.logspace(-4, 6, 20001)
    s = 1j * ws
    moduli = _quadratic_moduli(loop.R, np.polyval(loop.Q, s), np.polyval(loop.P, s))
    crossings = []
    for k in range(2):
        f = moduli[k] - 1.0
        for i in np.nonzero(np.sign(f[:-1]) * np.sign(f[1:]) < 0)[0]:
            def g(x, k=k):
                return abs(zroots(x)[k]) - 1.0

            ga, gb = g(ws[i]), g(ws[i + 1])
            if ga * gb < 0.0:
                w = brentq(g, ws[i], ws[i + 1], xtol=1e-14)
            else:  # |z| = 1 to rounding at an end (the two ways' signs differ there)
                w = ws[i] if abs(ga) <= abs(gb) else ws[i + 1]
            z = zroots(w)[k]
            crossings.append((float(w), float(((-np.angle(z)) % (2 * math.pi)) / w)))
    if not crossings:
        return DelayMargin(math.inf, math.nan, True)
    crossings.sort(key=lambda c: c[1])
    return DelayMargin(crossings[0][1], crossings[0][0], True, tuple(crossings))


def delay_margin(loop: LoopModel) -> DelayMargin:
    """Exact delay margin of ``P(s) + Q(s) e^(-s tau) [+ R e^(-2 s tau)]`` (module docs).

    With ``R != 0`` the crossings are searched on a logarithmic grid from 1e-4 to
    1e6 rad/s and refined.

    Parameters
    ----------
    loop : LoopModel
        The loop, from :func:`loop_model` or :func:`state_delay_loop`.

    Returns
    -------
    DelayMargin
        The margin, the frequency of its crossing and every crossing.
    """
    P, Q = loop.P, loop.Q
    stable0 = bool(np.all(loop.roots_without_delay().real < 0))
    if not stable0:
        return DelayMargin(0.0, math.nan, False)
    if loop.R != 0.0:
        return _margin_quadratic(loop)
    # |P(jw)|^2 - |Q(jw)|^2 as a polynomial in w: P(jw) P(-jw) - Q(jw) Q(-jw)
    def mag2(c):
        c = np.asarray(c, dtype=complex)
        n = len(c) - 1
        cj = c * (1j) ** np.arange(n, -1, -1)  # coefficients of c(j w) in w
        cmj = c * (-1j) ** np.arange(n, -1, -1)
        return np.polymul(cj, cmj)
    W = np.polysub(mag2(P), mag2(Q)).real
    W = np.trim_zeros(W, "f")
    crossings = []
    if W.size > 1:
        for w in np.roots(W):
            if abs(w.imag) > 1e-7 * max(1.0, abs(w)) or w.real <= 0:
                continue
            w = float(w.real)
            # polish on |P|^2 - |Q|^2
            for _ in range(3):
                f = np.polyval(W, w)
                df = np.polyval(np.polyder(W), w)
                if df == 0:
                    break
                w -= f / df
            ratio = -np.polyval(P, 1j * w) / np.polyval(Q, 1j * w)  # = e^{-j w tau}
            phase = (-np.angle(ratio)) % (2 * math.pi)
            crossings.append((w, phase / w))
    if not crossings:
        return DelayMargin(math.inf, math.nan, True)
    crossings.sort(key=lambda c: c[1])
    w, tau = crossings[0]
    return DelayMargin(float(tau), float(w), True, tuple(crossings))


def state_delay_loop(controller: Controller, plant: PlantModel | None = None,
                     A2=None, period_s: float = 1e-4) -> LoopModel:
    """The paper's delayed-state term: ``dX/dt = A_cl X + A2 X(t - tau)`` (Eq. 17).

    ``A_cl`` is the loop closed by a static law ``I = (c0 + c1 s) E`` (pd, smc with the
    pd surface, lqr without integral, arc) without measurement delay; ``A2`` defaults
    to the plant's. ``det(sI - A_cl - A2 z) = P(s) + Q(s) z + det(A2) z^2``.

    Parameters
    ----------
    controller : Controller
        A controller whose linearisation is a static law ``c0 + c1 s``.
    plant : PlantModel, optional
        The plant, with the ``"current"`` input; default ``PlantModel()``.
    A2 : array_like, shape (2, 2), optional
        Delayed-state matrix acting on ``X = (gap deviation, velocity)``; default
        ``plant.state_delay.matrix``.
    period_s : float, optional
        Controller period [s] the controller is linearised at; default 1e-4.

    Returns
    -------
    LoopModel
        The loop with ``R = det(A2)`` and ``location="state"``.

    Raises
    ------
    ParameterError
        When the plant's input is not ``"current"``, ``A2`` is not 2x2, or the
        controller has dynamics of its own.
    """
    plant = PlantModel() if plant is None else plant
    if plant.input != "current":
        raise ParameterError("the state-delay analysis supports the 'current' plant input")
    A2 = plant.state_delay.matrix if A2 is None else np.asarray(A2, dtype=float)
    if A2.shape != (2, 2):
        raise ParameterError(f"A2 must be 2x2, got shape {A2.shape}")
    num, den, notes = controller.linearise(plant, period_s)
    num, den = np.trim_zeros(np.atleast_1d(num), "f"), np.trim_zeros(np.atleast_1d(den), "f")
    if den.size != 1 or num.size > 2:
        raise ParameterError(f"controller {controller.name!r} has dynamics of its own: the "
                             f"state-delay analysis needs a static law (c0 + c1 s)")
    c = np.concatenate([np.zeros(2 - num.size), num]) / den[0]
    c1, c0 = c
    ep = plant.params
    a = 2 * ep.gravity_m_per_s2 / ep.target_gap_m
    b = 2 * ep.gravity_m_per_s2 / ep.equilibrium_current()
    Acl = np.array([[0.0, 1.0], [a - b * c0, -b * c1]])
    m11, m12 = np.array([1.0, -Acl[0, 0]]), np.array([-Acl[0, 1]])
    m21, m22 = np.array([-Acl[1, 0]]), np.array([1.0, -Acl[1, 1]])
    P = np.polysub(np.polymul(m11, m22), np.polymul(m12, m21))
    Q = np.polyadd(-np.polyadd(A2[0, 0] * m22, A2[1, 1] * m11),
                   np.polyadd(A2[0, 1] * m21, A2[1, 0] * m12))
    R = float(A2[0, 0] * A2[1, 1] - A2[0, 1] * A2[1, 0])
    Q = np.trim_zeros(Q, "f")
    return LoopModel(P=P, Q=Q if Q.size else np.zeros(1), controller=controller.name,
                     notes=tuple(notes) + (f"A2 = {A2.tolist()}",), R=R, location="state")


def quasi_polynomial_root(loop: LoopModel, tau: float, s0: complex, tol: float = 1e-12,
                          max_iter: int = 100) -> complex:
    """A root of ``Delta(s)`` near ``s0`` by Newton's method.

    The Newton step is limited to half of ``max(1, |s|)``.

    Parameters
    ----------
    loop : LoopModel
        The loop.
    tau : float
        The delay [s].
    s0 : complex
        Starting point [1/s].
    tol : float, optional
        Convergence when the step is at most ``tol * max(1, |s|)``; default 1e-12.
    max_iter : int, optional
        Most Newton iterations; default 100.

    Returns
    -------
    complex
        The root [1/s].

    Raises
    ------
    ArithmeticError
        When Newton's method does not converge in ``max_iter`` iterations.
    """
    P, Q = loop.P, loop.Q
    dP, dQ = np.polyder(P), np.polyder(Q) if len(Q) > 1 else np.zeros(1)
    s = complex(s0)
    R = loop.R
    for _ in range(max_iter):
        z = np.exp(-s * tau)
        f = np.polyval(P, s) + np.polyval(Q, s) * z + R * z * z
        df = (np.polyval(dP, s) + (np.polyval(dQ, s) - tau * np.polyval(Q, s)) * z
              - 2.0 * tau * R * z * z)
        step = f / df
        if abs(step) > 0.5 * max(1.0, abs(s)):  # damped: never jump across the plane
            step *= 0.5 * max(1.0, abs(s)) / abs(step)
        s -= step
        if abs(step) <= tol * max(1.0, abs(s)):
            return s
    raise ArithmeticError(f"Newton did not converge near {s0} (tau = {tau})")


def rightmost_roots(loop: LoopModel, taus: np.ndarray, n: int = 4) -> np.ndarray:
    """The ``n`` rightmost roots continued from ``tau = 0`` along ``taus`` (ascending).

    Each root of ``P + Q + R`` at ``tau = 0`` is followed by Newton's method in small steps
    of ``tau`` (roots of a retarded system that appear from ``Re s = -inf`` as ``tau``
    grows stay far left over the delays of interest and are not followed).

    Parameters
    ----------
    loop : LoopModel
        The loop.
    taus : array_like
        Delays [s], ascending and >= 0.
    n : int, optional
        Number of roots followed: the ``n`` rightmost at ``tau = 0``; default 4.

    Returns
    -------
    numpy.ndarray of complex, shape (len(taus), n)
        Row ``i``: the followed roots at ``taus[i]`` [1/s] (fewer than ``n`` columns
        when the loop has fewer roots without delay).

    Raises
    ------
    ParameterError
        When ``taus`` is not ascending or has a negative delay.
    ArithmeticError
        When Newton's method does not converge for a root (after one retry).
    """
    taus = np.asarray(taus, dtype=float)
    if np.any(np.diff(taus) < 0) or taus[0] < 0:
        raise ParameterError("taus must be ascending and >= 0")
    r0 = loop.roots_without_delay()
    r0 = r0[np.argsort(-r0.real)][:n]
    out = np.empty((taus.size, r0.size), dtype=complex)
    cur = r0.astype(complex)
    t_prev = 0.0

    def follow(tk, k, s):
        # real roots may meet and split into a complex pair: seed them off the axis,
        # alternately up and down
        if abs(s.imag) < 1e-9 * max(1.0, abs(s)):
            s = s + (1 if k % 2 == 0 else -1) * 1e-4j * max(1.0, abs(s))
        try:
            return quasi_polynomial_root(loop, tk, s)
        except ArithmeticError:
            return quasi_polynomial_root(loop, tk, s.conjugate() + 1e-3 * max(1.0, abs(s)))

    for i, t in enumerate(taus):
        steps = max(1, int(math.ceil((t - t_prev) / max(t_prev, 1e-6) * 20)))
        for k in range(1, steps + 1):
            tk = t_prev + (t - t_prev) * k / steps
            cur = np.array([follow(tk, j, s) for j, s in enumerate(cur)])
        out[i] = cur
        t_prev = t
    return out


def stability_chart(loop: LoopModel, gains: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """Stable (True) / unstable grid over (loop-gain factor, delay).

    Row ``i`` is the loop ``P + g_i Q e^(-s tau)`` (the controller's linear part scaled by
    ``g_i``): stable where it is stable without delay and ``tau`` is below its margin.

    Parameters
    ----------
    loop : LoopModel
        The loop at gain factor 1.
    gains : array_like
        Loop-gain factors ``g_i`` (dimensionless) multiplying ``Q``.
    taus : array_like
        Delays [s].

    Returns
    -------
    numpy.ndarray of bool, shape (len(gains), len(taus))
        True where the loop with gain ``gains[i]`` is stable at delay ``taus[j]``.
    """
    grid = np.zeros((len(gains), len(taus)), dtype=bool)
    for i, g in enumerate(gains):
        dm = delay_margin(LoopModel(P=loop.P, Q=float(g) * loop.Q, controller=loop.controller,
                                    R=loop.R))
        grid[i] = dm.stable_without_delay & (np.asarray(taus) < dm.tau_s)
    return grid
