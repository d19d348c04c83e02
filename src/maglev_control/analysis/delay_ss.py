"""Exact delay margins of state-space delay systems ``x' = A0 x + A1 x(t - tau)``.

The single magnet's loop is a scalar quasi-polynomial (:mod:`.linear`); a plant of
several points (two magnets on a girder, a bogie) is a matrix one,
``det(sI - A0 - A1 e^{-s tau}) = 0``, with the same delay on every point's
measurement. No Padé approximation is made.

**Frequency sweep** (:func:`delay_margin_ss`). A root crosses the imaginary axis at
``s = j w`` for some delay exactly when ``z = e^{-j w tau}`` solves
``det(j w I - A0 - z A1) = 0`` with ``|z| = 1``: for each ``w`` the finite generalised
eigenvalues ``z`` of the pencil ``(j w I - A0, A1)`` are computed, each order
statistic of ``log|z|`` is followed over a frequency grid, every sign change is
refined by Brent's method (the pencil is reduced through ``A1 = U V``: the finite ``z``
are the reciprocals of the eigenvalues of ``V (j w I - A0)^-1 U``, a matrix of the size
of ``A1``'s rank — the loop's return ratio), and the crossing's delays are
``tau = ((-arg z) mod 2 pi) / w + 2 pi k / w``. The grid ends where no crossing can
be: ``|z| > 1`` for every eigenvalue once ``w > ||A0|| + ||A1||`` (then
``sigma_min(j w I - A0) > ||A1||``). The delay margin of a loop stable without delay
is the smallest crossing delay. Limits: two crossings in opposite directions inside
one grid cell (about 0.1 % apart in frequency at the default grid) cancel and are
missed; an undamped mode the delayed feedback cannot reach makes ``A0 + A1`` not
Hurwitz, and the margin is then reported as 0.

**Independent check** (:func:`spectral_abscissa`). The rightmost roots at a given
delay from a Chebyshev collocation of the delay system's infinitesimal generator
(Breda, Maset & Vermiglio's spectral method): the state is the function on
``[-tau, 0]``, sampled at ``N + 1`` Chebyshev points; the generator is ``d/dtheta``
there and ``A0 u(0) + A1 u(-tau)`` at ``theta = 0``. Its eigenvalues converge to the
delay system's rightmost roots exponentially in ``N``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..errors import ParameterError

__all__ = ["Crossing", "StateDelayMargin", "delay_margin_ss", "spectral_abscissa",
           "rightmost_roots_ss"]


@dataclass(frozen=True)
class Crossing:
    """A root on the imaginary axis at ``s = j 2 pi frequency_Hz`` for delay ``tau_s``
    (the smallest of ``tau_s + k / frequency_Hz``, k = 0, 1, ...).

    Attributes
    ----------
    tau_s : float
        Smallest delay of the crossing [s], in ``[0, 1 / frequency_Hz)``.
    frequency_Hz : float
        Frequency of the root on the imaginary axis [Hz].
    """

    tau_s: float
    frequency_Hz: float


@dataclass(frozen=True)
class StateDelayMargin:
    """The delay margin of ``x' = A0 x + A1 x(t - tau)``.

    Attributes
    ----------
    tau_s : float
        Smallest delay at which a root reaches the imaginary axis [s] (0 when the loop
        is unstable without delay; ``inf`` when no delay destabilises it).
    frequency_Hz : float
        That root's frequency [Hz] (NaN when ``tau_s`` is 0 or ``inf``).
    stable_without_delay : bool
        Whether ``A0 + A1`` is Hurwitz.
    crossings : tuple of Crossing
        Every crossing found, sorted by delay (empty when ``tau_s`` is ``inf``).
    """

    tau_s: float
    frequency_Hz: float
    stable_without_delay: bool
    crossings: tuple[Crossing, ...]


def _check_pair(A0, A1) -> tuple[np.ndarray, np.ndarray]:
    A0 = np.asarray(A0, float)
    A1 = np.asarray(A1, float)
    if A0.ndim != 2 or A0.shape[0] != A0.shape[1] or A1.shape != A0.shape:
        raise ParameterError(f"A0 and A1 must be square and of one shape, got {A0.shape} "
                             f"and {A1.shape}")
    if not (np.all(np.isfinite(A0)) and np.all(np.isfinite(A1))):
        raise ParameterError("A0 and A1 must be finite")
    return A0, A1


def _factor(A1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A1 = U V`` with ``U (n, r)``, ``V (r, n)``, r the numerical rank."""
    U, sv, Vt = np.linalg.svd(A1)
    r = int(np.sum(sv > sv[0] * 1e-12)) if sv.size and sv[0] > 0.0 else 0
    return U[:, :r] * sv[:r], Vt[:r]


def _mu(A0: np.ndarray, U: np.ndarray, V: np.ndarray, ws: np.ndarray) -> np.ndarray:
    """Eigenvalues ``mu`` of ``G(jw) = V (jw I - A0)^-1 U`` for each ``w``, ``(len(ws), r)``:
    ``det(jw I - A0 - z A1) = det(jw I - A0) det(I - z G)``, so the finite ``z`` are
    ``1 / mu`` (``r x r`` eigenproblems instead of an ``n x n`` pencil for each ``w``)."""
    n = A0.shape[0]
    out = np.empty((ws.size, U.shape[1]), complex)
    for a in range(0, ws.size, 2048):
        w = ws[a:a + 2048]
        M = 1j * w[:, None, None] * np.eye(n) - A0
        G = V @ np.linalg.solve(M, np.broadcast_to(U, (w.size, *U.shape)))
        out[a:a + 2048] = np.linalg.eigvals(G)
    return out


def _log_mu(A0, U, V, ws) -> np.ndarray:
    """Sorted ``log|mu|`` (``= -log|z|``), each column an order statistic (continuous
    in ``w``, so every crossing of ``|z| = 1`` is a sign change of one column)."""
    with np.errstate(divide="ignore"):
        return np.sort(np.log(np.abs(_mu(A0, U, V, np.atleast_1d(ws)))), axis=1)


def delay_margin_ss(A0, A1, *, n_grid: int = 20000, w_min: float = 1e-3) -> StateDelayMargin:
    """The exact delay margin of ``x' = A0 x + A1 x(t - tau)`` (see the module docs).

    ``n_grid`` frequencies, geometrically spaced from ``w_min`` rad/s to the bound
    beyond which no crossing exists, locate the crossings before refinement.

    Parameters
    ----------
    A0 : array_like, shape (n, n)
        State matrix of the undelayed term ``x(t)``.
    A1 : array_like, shape (n, n)
        State matrix of the delayed term ``x(t - tau)``, of the shape of ``A0``.
    n_grid : int, optional
        Number of grid frequencies, >= 100; default 20000.
    w_min : float, optional
        Lowest grid frequency [rad/s], > 0; default 1e-3.

    Returns
    -------
    StateDelayMargin
        The margin, its frequency and every crossing found.

    Raises
    ------
    ParameterError
        When ``A0`` and ``A1`` are not square, finite and of one shape, or ``n_grid`` or
        ``w_min`` is out of range.

    Examples
    --------
    ``x' = -x(t - tau)`` loses stability at ``tau = pi / 2``, oscillating at 1 rad/s:

    >>> m = delay_margin_ss([[0.0]], [[-1.0]])
    >>> round(m.tau_s, 6), round(2 * np.pi * m.frequency_Hz, 6)
    (1.570796, 1.0)
    """
    A0, A1 = _check_pair(A0, A1)
    if n_grid < 100:
        raise ParameterError(f"n_grid = {n_grid} is too coarse; use 100 or more")
    if not (np.isfinite(w_min) and w_min > 0.0):
        raise ParameterError(f"w_min = {w_min!r} must be > 0 rad/s")
    stable0 = bool(np.max(np.linalg.eigvals(A0 + A1).real) < 0.0)
    U, V = _factor(A1)
    crossings: list[Crossing] = []
    if U.shape[1] > 0:
        w_max = 1.01 * (np.linalg.norm(A0, 2) + np.linalg.norm(A1, 2)) + 1.0
        ws = np.geomspace(w_min, w_max, n_grid)
        F = _log_mu(A0, U, V, ws)
        for col in range(F.shape[1]):
            f = F[:, col]
            for i in np.nonzero(np.sign(f[:-1]) * np.sign(f[1:]) < 0)[0]:
                w = brentq(lambda w, c=col: _log_mu(A0, U, V, w)[0, c], ws[i], ws[i + 1],
                           xtol=1e-13 * ws[i], rtol=1e-14)
                mu = _mu(A0, U, V, np.array([w]))[0]
                m = mu[np.argsort(np.abs(mu), kind="stable")[col]]  # the refined column
                tau = float(np.mod(np.angle(m), 2.0 * np.pi) / w)  # z = 1/mu = e^{-jw tau}
                crossings.append(Crossing(tau, float(w / (2.0 * np.pi))))
    crossings.sort(key=lambda c: c.tau_s)
    if not stable0:
        return StateDelayMargin(0.0, float("nan"), False, tuple(crossings))
    if not crossings:
        return StateDelayMargin(float("inf"), float("nan"), True, ())
    first = crossings[0]
    return StateDelayMargin(first.tau_s, first.frequency_Hz, True, tuple(crossings))


def rightmost_roots_ss(A0, A1, tau_s: float, *, n_nodes: int = 40, k: int = 4) -> np.ndarray:
    """The ``k`` rightmost roots of ``det(sI - A0 - A1 e^{-s tau}) = 0`` by the spectral
    (Chebyshev collocation) method with ``n_nodes`` intervals (see the module docs).

    Parameters
    ----------
    A0 : array_like, shape (n, n)
        State matrix of the undelayed term ``x(t)``.
    A1 : array_like, shape (n, n)
        State matrix of the delayed term ``x(t - tau)``, of the shape of ``A0``.
    tau_s : float
        The delay [s], finite and >= 0 (0: the eigenvalues of ``A0 + A1``).
    n_nodes : int, optional
        Number of Chebyshev intervals ``N`` (``N + 1`` points); default 40.
    k : int, optional
        Number of roots returned; default 4.

    Returns
    -------
    numpy.ndarray of complex
        Up to ``k`` roots [1/s], rightmost first (the discretisation's spurious
        eigenvalues, ``|s| >= 0.1 N^2 / tau``, are dropped).

    Raises
    ------
    ParameterError
        When ``A0`` and ``A1`` are not square, finite and of one shape, or ``tau_s`` is
        negative or not finite.
    """
    A0, A1 = _check_pair(A0, A1)
    if not (np.isfinite(tau_s) and tau_s >= 0.0):
        raise ParameterError(f"tau_s = {tau_s!r} must be finite and >= 0")
    if tau_s == 0.0:
        ev = np.linalg.eigvals(A0 + A1)
        return ev[np.argsort(-ev.real)][:k]
    n = A0.shape[0]
    N = int(n_nodes)
    j = np.arange(N + 1)
    x = np.cos(np.pi * j / N)  # 1 .. -1; theta = tau (x - 1) / 2: 0 .. -tau
    c = np.where((j == 0) | (j == N), 2.0, 1.0) * (-1.0) ** j
    dx = x[:, None] - x[None, :]
    D = np.outer(c, 1.0 / c) / (dx + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))
    D *= 2.0 / tau_s
    G = np.kron(D, np.eye(n))
    G[:n, :] = 0.0
    G[:n, :n] = A0
    G[:n, N * n:] = A1
    ev = np.linalg.eigvals(G)
    # the discretisation's spurious eigenvalues lie far out, at |s| ~ N^2 / tau
    ev = ev[np.abs(ev) < 0.1 * N * N / tau_s]
    return ev[np.argsort(-ev.real)][:k]


def spectral_abscissa(A0, A1, tau_s: float, *, n_nodes: int = 40) -> float:
    """The real part of the rightmost root at delay ``tau_s`` (spectral method).

    Parameters
    ----------
    A0 : array_like, shape (n, n)
        State matrix of the undelayed term ``x(t)``.
    A1 : array_like, shape (n, n)
        State matrix of the delayed term ``x(t - tau)``, of the shape of ``A0``.
    tau_s : float
        The delay [s], finite and >= 0.
    n_nodes : int, optional
        Number of Chebyshev intervals (:func:`rightmost_roots_ss`); default 40.

    Returns
    -------
    float
        Real part of the rightmost root [1/s]; negative when the system is stable.

    Examples
    --------
    A scalar loop ``x' = -x(t - tau)`` is stable up to ``tau = pi / 2``:

    >>> spectral_abscissa([[0.0]], [[-1.0]], 1.0) < 0
    True
    >>> spectral_abscissa([[0.0]], [[-1.0]], 2.0) > 0
    True
    """
    return float(rightmost_roots_ss(A0, A1, tau_s, n_nodes=n_nodes, k=1)[0].real)
