"""Design of the paper's adaptive robust controller: the delay-Riccati equation.

Eq. 21 of the paper (Assumption 1)::

    (A1 - B K2)^T P + P (A1 - B K2) + P A2 J^-1 A2^T P + Q + J = 0

Note the **plus** sign of the quadratic term: this is not the LQR Riccati
equation (whose quadratic term is subtracted) but the bounded-real type that the
Lyapunov–Krasovskii argument of Theorem 2 needs. With ``A = A1 - B K2``,
``R = A2 J^-1 A2^T >= 0`` and ``C = Q + J`` it reads ``A^T P + P A + P R P + C = 0``.
Its stabilising solution (``A + R P`` Hurwitz) comes from the stable invariant
subspace of the Hamiltonian ``[[A, R], [-C, -A^T]]``; when that matrix has
eigenvalues on the imaginary axis there is none: A2 is too large for the
stability margin of ``A1 - B K2`` (or Q + J too large).

Units (an interpretation, see :data:`GAIN_UNITS`). The paper's gains
``K2 = [35.4, 8.12]`` only make sense with the state in millimetres and the
force in newtons (N/mm, N s/mm): the linear part then has poles -4.62 and -76.58
1/s. In SI units the same numbers give -0.04 +- 0.59j and Eq. 21 has no
stabilising solution for Q = J = I. The design works in the chosen units
throughout: ``E`` (mm or m), ``B = [0, scale/m]`` with ``scale = 1000`` for mm,
``s = B^T P E`` and the adaptive law.

The state-space matrix ``B``: Eq. 16 prints ``B = [1, 1/m]^T``, a typo against
Eq. 15 (a double integrator in the force): ``B = [0, 1/m]^T`` here.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.linalg as sla

from .errors import ParameterError, RiccatiError

__all__ = ["GAIN_UNITS", "ArcDesign", "solve_delay_riccati", "reference_model_gains",
           "design_arc"]

#: Length unit of the state for each gain interpretation (metres per unit).
GAIN_UNITS = {"mm": 1e-3, "si": 1.0}

#: The paper's Section 5 values.
PAPER_K2 = (35.4, 8.12)
PAPER_K3 = (0.065, 0.0971)
PAPER_SIGMA = (0.6, 0.0)
PAPER_XI = 66.72


def _as_matrix(name: str, a, shape: tuple[int, int]) -> np.ndarray:
    m = np.asarray(a, dtype=float)
    if m.shape != shape:
        raise ParameterError(f"{name} must have shape {shape}, got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ParameterError(f"{name} must be finite, got {m.tolist()}")
    return m


def solve_delay_riccati(A: np.ndarray, A2: np.ndarray, Q: np.ndarray, J: np.ndarray,
                        ) -> tuple[np.ndarray, float]:
    """Stabilising solution of ``A^T P + P A + P A2 J^-1 A2^T P + Q + J = 0``.

    Parameters
    ----------
    A : (n, n) array
        ``A1 - B K2``.
    A2 : (n, n) array
        The delayed-state matrix.
    Q, J : (n, n) arrays
        Symmetric positive definite weights.

    Returns
    -------
    P : (n, n) array
        Symmetric positive definite, with ``A + A2 J^-1 A2^T P`` Hurwitz.
    residual : float
        ``||lhs||_F / (||A^T P||_F + ||P A||_F + ||P R P||_F + ||Q + J||_F)``.

    Raises
    ------
    RiccatiError
        When no stabilising symmetric positive definite solution exists.

    Notes
    -----
    Solutions are kept (up to :data:`_SOLVED_MAX`, keyed by the inputs' bytes): a batch
    designs the controller of every run, mostly for the same matrices (a sweep over the
    mass, the bus load or the paper's 200 drawn A2), and a solve costs about 1 ms.
    """
    n = np.shape(A)[0]
    A = _as_matrix("A", A, (n, n))
    A2 = _as_matrix("A2", A2, (n, n))
    Q = _as_matrix("Q", Q, (n, n))
    J = _as_matrix("J", J, (n, n))
    key = (n, A.tobytes(), A2.tobytes(), Q.tobytes(), J.tobytes())
    with _SOLVED_LOCK:
        got = _SOLVED.get(key)
    if got is None:
        got = _solve(A, A2, Q, J)
        got[0].setflags(write=False)  # the kept solution; callers get copies
        with _SOLVED_LOCK:
            if len(_SOLVED) >= _SOLVED_MAX:
                _SOLVED.pop(next(iter(_SOLVED)))
            _SOLVED[key] = got
    return got[0].copy(), got[1]


#: the most Riccati solutions :func:`solve_delay_riccati` keeps (the oldest goes first)
_SOLVED_MAX = 1024
_SOLVED: dict[tuple, tuple[np.ndarray, float]] = {}
_SOLVED_LOCK = threading.Lock()  # a batch designs its runs' controllers in threads


def _solve(A: np.ndarray, A2: np.ndarray, Q: np.ndarray, J: np.ndarray,
           ) -> tuple[np.ndarray, float]:
    """:func:`solve_delay_riccati` on matrices of the right shape, finite (not kept)."""
    n = A.shape[0]
    for name, m in (("Q", Q), ("J", J)):
        if not np.allclose(m, m.T, rtol=0, atol=1e-12 * max(1.0, np.abs(m).max())):
            raise ParameterError(f"{name} must be symmetric, got {m.tolist()}")
        if np.linalg.eigvalsh(m).min() <= 0.0:
            raise ParameterError(f"{name} must be positive definite, eigenvalues "
                                 f"{np.linalg.eigvalsh(m).tolist()}")
    if np.any(np.linalg.eigvals(A).real >= 0.0):
        raise RiccatiError(
            f"A1 - B K2 is not Hurwitz (eigenvalues {np.linalg.eigvals(A).tolist()}): Eq. 21 "
            f"needs a stabilising K2; check the gain units (the paper's K2 works in mm)")
    R = A2 @ np.linalg.solve(J, A2.T)
    C = Q + J
    H = np.block([[A, R], [-C, -A.T]])
    ev = np.linalg.eigvals(H)
    scale = max(1.0, np.abs(ev).max())
    if np.any(np.abs(ev.real) <= 1e-10 * scale):
        raise RiccatiError(
            "the Hamiltonian of Eq. 21 has eigenvalues on the imaginary axis "
            f"({np.sort_complex(ev).tolist()}): no stabilising solution. A2 is too large for "
            "the stability margin of A1 - B K2, or Q + J too large: reduce A2, Q or J, or "
            "move the poles of A1 - B K2 further left")
    T, Z, sdim = sla.schur(H, output="real", sort="lhp")
    if sdim != n:
        raise RiccatiError(f"the Hamiltonian of Eq. 21 has {sdim} stable eigenvalues, expected "
                           f"{n}: no stabilising solution")
    X1, X2 = Z[:n, :n], Z[n:, :n]
    if np.linalg.cond(X1) > 1e12:
        raise RiccatiError("the stable subspace of Eq. 21's Hamiltonian is not a graph "
                           "(X1 singular): no stabilising solution")
    P = np.linalg.solve(X1.T, X2.T).T
    P = 0.5 * (P + P.T)
    # one Newton (Kleinman-type) refinement: (A + R P)^T dP + dP (A + R P) = -res
    for _ in range(3):
        res = A.T @ P + P @ A + P @ R @ P + C
        Acl = A + R @ P
        dP = sla.solve_continuous_lyapunov(Acl.T, -res)
        P = P + 0.5 * (dP + dP.T)
    res = A.T @ P + P @ A + P @ R @ P + C
    denom = (np.linalg.norm(A.T @ P) + np.linalg.norm(P @ A) + np.linalg.norm(P @ R @ P)
             + np.linalg.norm(C))
    rel = float(np.linalg.norm(res) / denom)
    eig = np.linalg.eigvalsh(P)
    if eig.min() <= 0.0:
        raise RiccatiError(f"the stabilising solution of Eq. 21 is not positive definite "
                           f"(eigenvalues {eig.tolist()})")
    if np.any(np.linalg.eigvals(A + R @ P).real >= 0.0):
        raise RiccatiError("the solution of Eq. 21 is not stabilising")
    return P, rel


def reference_model_gains(A1: np.ndarray, B: np.ndarray, K2: np.ndarray, phi_m: np.ndarray,
                          varphi_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """K1 and K3 from the reference model, Eq. 23 (least squares on ``B``).

    ``K1 = (B^T B)^-1 B^T (phi_m - A1 + B K2)``, ``K3 = (B^T B)^-1 B^T varphi_m``.

    Parameters
    ----------
    A1 : array_like, shape (n, n)
        State matrix of the nominal plant (``[[0, 1], [0, 0]]`` in :func:`design_arc`).
    B : array_like, shape (n,)
        Input vector from the force [N] to the state's derivative.
    K2 : array_like, shape (n,)
        State-feedback gains (N per state unit).
    phi_m : array_like, shape (n, n)
        State matrix of the reference model (Eq. 22).
    varphi_m : array_like, shape (n, k)
        Input matrix of the reference model (Eq. 22).

    Returns
    -------
    K1 : numpy.ndarray, shape (n,)
        Gains on the desired state ``X_d``.
    K3 : numpy.ndarray, shape (k,)
        Gains on the reference input ``sigma`` [N].
    """
    B = np.asarray(B, float).reshape(-1, 1)
    pinv = np.linalg.solve(B.T @ B, B.T)
    K1 = pinv @ (np.asarray(phi_m, float) - A1 + B @ np.asarray(K2, float).reshape(1, -1))
    K3 = pinv @ np.asarray(varphi_m, float)
    return K1.reshape(-1), K3.reshape(-1)


@dataclass(frozen=True)
class ArcDesign:
    """Result of :func:`design_arc`: matrices in the chosen gain units.

    Attributes
    ----------
    units : {"mm", "si"}
        Length unit of the state (see :data:`GAIN_UNITS`).
    A1, B : arrays
        ``A1 = [[0, 1], [0, 0]]``, ``B = [0, scale/m]`` (state in mm or m, force in N).
    K1, K2, K3 : arrays, shape (2,)
        Gains on the desired state ``X_d`` (N per state unit), on the state (N/unit,
        N s/unit) and on the reference input ``sigma`` [N].
    A2, Q, J, P : (2, 2) arrays
        Delayed-state matrix, the weights of Eq. 21 and its stabilising solution.
    residual : float
        Relative residual of Eq. 21.
    sigma : array, shape (2,)
        Reference input ``sigma`` of the term ``K3 sigma`` (dimensionless; default the
        paper's ``(0.6, 0)``).
    """

    units: str
    A1: np.ndarray
    B: np.ndarray
    K1: np.ndarray
    K2: np.ndarray
    K3: np.ndarray
    A2: np.ndarray
    Q: np.ndarray
    J: np.ndarray
    P: np.ndarray
    residual: float
    sigma: np.ndarray = field(default_factory=lambda: np.array(PAPER_SIGMA))

    @property
    def length_scale(self) -> float:
        """Metres per state unit."""
        return GAIN_UNITS[self.units]

    @property
    def closed_loop_poles(self) -> np.ndarray:
        """Eigenvalues of ``A1 - B K2`` [1/s]."""
        return np.linalg.eigvals(self.A1 - np.outer(self.B, self.K2))

    @property
    def pb(self) -> np.ndarray:
        """``B^T P`` (row), so that ``s = B^T P E``."""
        return self.B @ self.P


def design_arc(mass_kg: float = 100.0, K2=PAPER_K2, A2=None, Q=None, J=None,
               units: Literal["mm", "si"] = "mm", K1=None, K3=PAPER_K3, phi_m=None,
               varphi_m=None, sigma=PAPER_SIGMA) -> ArcDesign:
    """Solve the paper's design for the given gains (defaults: Section 5, Q = J = I).

    ``A2`` defaults to zero (no delayed-state term). When ``phi_m`` and ``varphi_m``
    (the reference model of Eq. 22) are given, K1 and K3 follow from Eq. 23 and must
    not be given as well.

    Parameters
    ----------
    mass_kg : float, optional
        Levitated mass ``m`` [kg]; default 100.
    K2 : array_like, shape (2,), optional
        State-feedback gains on (gap, velocity) [N/unit, N s/unit]; default the paper's
        ``(35.4, 8.12)``.
    A2 : array_like, shape (2, 2), optional
        Delayed-state matrix; default zero.
    Q, J : array_like, shape (2, 2), optional
        Symmetric positive definite weights of Eq. 21; default the identity.
    units : {"mm", "si"}, optional
        Length unit of the state the gains act on; default ``"mm"``.
    K1 : array_like, shape (2,), optional
        Gains on the desired state (N per state unit); default zero. Not together with
        ``phi_m``.
    K3 : array_like, shape (2,), optional
        Gains on ``sigma`` [N]; default the paper's ``(0.065, 0.0971)``. Replaced by
        Eq. 23 when ``phi_m`` is given.
    phi_m, varphi_m : array_like, shape (2, 2), optional
        State and input matrices of the reference model (Eq. 22); both or neither.
    sigma : array_like, shape (2,), optional
        Reference input ``sigma`` (dimensionless); default the paper's ``(0.6, 0)``.

    Returns
    -------
    ArcDesign
        The gains, matrices and the solution ``P`` of Eq. 21.

    Raises
    ------
    ParameterError
        When an argument has the wrong shape or is not finite, ``units`` is unknown,
        only one of ``phi_m`` and ``varphi_m`` is given, or ``K1`` is given with them.
    RiccatiError
        When Eq. 21 has no stabilising solution.
    """
    if units not in GAIN_UNITS:
        raise ParameterError(f"units must be one of {tuple(GAIN_UNITS)}, got {units!r}")
    scale = 1.0 / GAIN_UNITS[units]  # state units per metre: 1000 for mm
    A1 = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([0.0, scale / mass_kg])
    K2 = _as_matrix("K2", np.reshape(K2, (1, 2)), (1, 2)).reshape(-1)
    A2 = np.zeros((2, 2)) if A2 is None else _as_matrix("A2", A2, (2, 2))
    Q = np.eye(2) if Q is None else _as_matrix("Q", Q, (2, 2))
    J = np.eye(2) if J is None else _as_matrix("J", J, (2, 2))
    if (phi_m is None) != (varphi_m is None):
        raise ParameterError("give both phi_m and varphi_m (Eq. 22) or neither")
    if phi_m is not None:
        if K1 is not None:
            raise ParameterError("K1 follows from phi_m (Eq. 23); do not give both")
        K1, K3 = reference_model_gains(A1, B, K2, _as_matrix("phi_m", phi_m, (2, 2)),
                                       _as_matrix("varphi_m", varphi_m, (2, 2)))
    K1 = np.zeros(2) if K1 is None else np.asarray(K1, float).reshape(-1)
    K3 = np.asarray(K3, float).reshape(-1)
    P, res = solve_delay_riccati(A1 - np.outer(B, K2), A2, Q, J)
    return ArcDesign(units=units, A1=A1, B=B, K1=K1, K2=K2, K3=K3, A2=A2, Q=Q, J=J, P=P,
                     residual=res, sigma=np.asarray(sigma, float).reshape(-1))
