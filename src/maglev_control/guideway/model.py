"""A vehicle on a flexible girder: equations, loaded equilibrium, linearisation, the
delayed-measurement split and the energy audit.

The vehicle is any level of :mod:`.params` (V1 one magnet under a car body, V2 the
two-point unit, V3 the four-point bogie) through its :class:`~.params.Mechanics`:
``D`` degrees of freedom ``y``, the first ``P`` the magnets. State (down-positive
increments about the **loaded** static equilibrium; currents absolute)::

    x = [y_1 .. y_D, v_1 .. v_D, q1 .. qJ, p1 .. pJ, i_1 .. i_P]

(V2: ``y = [z1, z2, zc]``), ``q_n`` the girder's modal increments (``Q_n = Q_n* +
q_n``), ``p_n = dq_n/dt``, ``i_j`` the coil currents. With ``w_j = sum_n phi_n(x_j) q_n``
the girder under point j::

    delta_j  = delta_0 + y_j - w_j                      (the gap)
    dF_j     = C_e i_j^2 / delta_j^2 - F_j*
    m dv     = -K y - C v - S^T dF                      (diag(m); S picks the magnets)
    dp_n     = -2 zeta w_n p_n - w_n^2 q_n + (1 / M_n) sum_j phi_n(x_j) (dF_j + P_j)
    di_j     = (k_I / L_e(delta_j)) (i_ref_j - i_j) + (i_j / delta_j)(v_j - dw_j)
    i_ref_j  = i_0j + k_p (delta_j - delta_0) + k_d v_j       (v_j: see CurrentLoopPD)

``P_j`` is an external force on the girder at point j (down-positive). Zero
increments with ``i = i_0`` are an exact fixed point: the girder's static deflection
``Q_n* = sum_j phi_n(x_j) F_j* / (M_n w_n^2)`` is in the reference, not in the state.

The **rigid guideway** is the same vehicle with the girder states removed (``w = 0``):
:meth:`GirderModel.rigid`.

**Delay.** With the same delay ``tau`` on every point's measurement, ``i_ref`` reads
the state at ``t - tau``; the linearisation splits into ``A0`` (everything else: the
mechanics, the girder, the current loop's own ``-k_I/L_0 i`` and the back-EMF) and
``A1`` (the ``i_ref`` feedback, ``(k_I / L_0)(k_p d(delta) + k_d dv)``), so that
``x' = A0 x + A1 x(t - tau)``: :meth:`GirderModel.delay_split`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .params import LI2015_TWO_POINT, GuidewayCase

__all__ = ["GirderModel", "Equilibrium", "EnergyFlow", "static_deflection_exact"]


@dataclass(frozen=True)
class Equilibrium:
    """The loaded static equilibrium: per point the load ``F_j*`` [N], the current
    ``i_0j`` [A] and the girder's deflection under it [m] (from the kept modes), and
    the modal coordinates ``Q_n*`` [m].

    Attributes
    ----------
    load_N : ndarray
        Static load ``F_j*`` of each point [N], shape ``(n_points,)``.
    current_A : ndarray
        Equilibrium current ``i_0j`` of each point [A], shape ``(n_points,)``.
    deflection_m : ndarray
        The girder's static deflection under each point [m] (down-positive, from the
        kept modes), shape ``(n_points,)``.
    modal_m : ndarray
        Static modal coordinates ``Q_n*`` [m], shape ``(n_modes,)``.
    """

    load_N: np.ndarray
    current_A: np.ndarray
    deflection_m: np.ndarray
    modal_m: np.ndarray


@dataclass(frozen=True)
class EnergyFlow:
    """The girder's energy balance at given states (arrays over the states):
    ``dE_b/dt = input_W + external_W - damping_W`` with ``input_W = sum_j dF_j dw_j``
    (the electromagnetic power into the girder), ``external_W = sum_j P_j dw_j`` and
    ``damping_W = sum_n 2 zeta w_n M_n p_n^2``; ``girder_J`` is ``E_b``.

    Attributes
    ----------
    girder_J : ndarray
        The girder's energy ``E_b = sum_n M_n (p_n^2 + w_n^2 q_n^2) / 2`` [J] (kinetic and
        strain energy of the modal increments), one per state.
    input_W : ndarray
        Electromagnetic power into the girder ``sum_j dF_j dw_j`` [W], one per state.
    external_W : ndarray
        Power of the external forces ``sum_j P_j dw_j`` [W], one per state.
    damping_W : ndarray
        Power dissipated by the modal damping [W] (>= 0), one per state.
    """

    girder_J: np.ndarray
    input_W: np.ndarray
    external_W: np.ndarray
    damping_W: np.ndarray

    @property
    def rate_W(self) -> np.ndarray:
        """``dE_b/dt = input_W + external_W - damping_W`` [W]."""
        return self.input_W + self.external_W - self.damping_W


def static_deflection_exact(span_m: float, EI_Nm2: float, loads_N, at_m, x_m) -> np.ndarray:
    """The exact (all modes) static deflection of a simply supported beam under point
    loads ``loads_N`` at ``at_m``, evaluated at ``x_m`` (the closed form of the
    elastic line, superposed).

    Parameters
    ----------
    span_m : float
        Span length ``L`` [m].
    EI_Nm2 : float
        Bending stiffness ``EI`` [N m^2].
    loads_N : float or array_like
        Point loads [N], down-positive.
    at_m : float or array_like
        Positions of the loads from the left support [m], within the span; one per load.
    x_m : float or array_like
        Positions at which to evaluate the deflection [m], within the span.

    Returns
    -------
    ndarray
        Deflection at ``x_m`` [m], down-positive, shaped as ``np.atleast_1d(x_m)``.

    Examples
    --------
    A load at mid-span deflects it by ``F L^3 / (48 EI)``:

    >>> w = static_deflection_exact(24.0, 1.68e9, 1e5, 12.0, 12.0)
    >>> round(float(w[0]), 9), round(1e5 * 24.0**3 / (48 * 1.68e9), 9)
    (0.017142857, 0.017142857)
    """
    L = float(span_m)
    x = np.atleast_1d(np.asarray(x_m, float))
    out = np.zeros_like(x)
    for P, a in zip(np.atleast_1d(loads_N), np.atleast_1d(at_m), strict=True):
        b = L - a
        left = x <= a
        out += np.where(left, P * b * x * (L * L - b * b - x * x),
                        P * a * (L - x) * (L * L - a * a - (L - x) ** 2)) / (6.0 * EI_Nm2 * L)
    return out


class GirderModel:
    """The vehicle of a :class:`~.params.GuidewayCase` on its girder (``flexible=True``)
    or on a rigid guideway (``flexible=False``: the girder states are not in the state
    vector).

    Parameters
    ----------
    case : GuidewayCase
        The vehicle, girder and controller (default ``LI2015_TWO_POINT``).
    flexible : bool
        True (default): the girder's modes are in the state; False: a rigid guideway.
    """

    def __init__(self, case: GuidewayCase = LI2015_TWO_POINT, *, flexible: bool = True):
        if not isinstance(case, GuidewayCase):
            raise ParameterError(f"case must be a GuidewayCase, got {type(case).__name__}")
        self.case = case
        self.flexible = bool(flexible)
        u, g = case.unit, case.girder
        mech = u.mechanics()
        self.mechanics = mech
        self._J = g.n_modes
        self._D = mech.n_dof
        self._P = mech.n_points
        self._phi = g.shapes(u.positions_m)  # (P, J)
        self._w = g.omegas
        self._Mn = g.modal_mass_kg
        self._Ce = u.force_coefficient
        self._i0 = u.equilibrium_currents_A
        # the loads as the force law below gives them at (i0, delta0): zero increments are
        # then an exact fixed point (the static balance's loads round-trip through i0)
        d0 = u.nominal_gap_m
        self._Fs = self._Ce * self._i0 * self._i0 / (d0 * d0)
        self._m = np.asarray(mech.mass, float)
        self._K = np.asarray(mech.K, float)
        self._C = np.asarray(mech.C, float)

    # ---- layout ---------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        """Number of levitation points ``P``."""
        return self._P

    @property
    def n_dof(self) -> int:
        """Number of the vehicle's mechanical degrees of freedom ``D``."""
        return self._D

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the state vector's entries (module docs), units in the names."""
        J = self._J
        girder = (tuple(f"q{n}_m" for n in range(1, J + 1))
                  + tuple(f"p{n}_m_s" for n in range(1, J + 1))) if self.flexible else ()
        cur = tuple(f"i{j}_A" for j in range(1, self._P + 1))
        return (*self.mechanics.dof_names, *self.mechanics.rate_names, *girder, *cur)

    @property
    def n_state(self) -> int:
        """Length of the state vector."""
        return len(self.state_names)

    def rigid(self) -> GirderModel:
        """The same case on a rigid guideway.

        Returns
        -------
        GirderModel
            The model with ``flexible=False``.
        """
        return GirderModel(self.case, flexible=False)

    @property
    def point_shapes(self) -> np.ndarray:
        """``phi_n(x_j)``, shape ``(n_points, n_modes)``."""
        return self._phi.copy()

    def force_increments(self, x) -> np.ndarray:
        """``dF_j = C_e i_j^2 / delta_j^2 - F_j*`` [N] at state ``x``.

        Parameters
        ----------
        x : array_like
            State vector, shape ``(n_state,)`` (module docs).

        Returns
        -------
        ndarray
            Magnet force increments ``dF_j`` [N] (up on the magnet), shape ``(n_points,)``.
        """
        y, _, _, _, i, w, _ = self._parts(np.asarray(x))
        delta = self.case.unit.nominal_gap_m + y[:self._P] - w
        return self._Ce * i * i / (delta * delta) - self._Fs

    def equilibrium(self) -> Equilibrium:
        """The loaded static equilibrium.

        Returns
        -------
        Equilibrium
            Loads, currents, the girder's deflection under the points and ``Q_n*``.
        """
        Q = self._phi.T @ self._Fs / (self._Mn * self._w ** 2)
        return Equilibrium(load_N=self._Fs.copy(), current_A=self._i0.copy(),
                           deflection_m=self._phi @ Q, modal_m=Q)

    def equilibrium_state(self) -> np.ndarray:
        """The state at the loaded equilibrium.

        Returns
        -------
        ndarray
            Shape ``(n_state,)``: zero increments, the currents at ``i_0j`` [A].
        """
        x = np.zeros(self.n_state)
        x[-self._P:] = self._i0
        return x

    def _parts(self, x):
        D, P = self._D, self._P
        J = self._J if self.flexible else 0
        y, v = x[0:D], x[D:2 * D]
        q, p = x[2 * D:2 * D + J], x[2 * D + J:2 * D + 2 * J]
        i = x[2 * D + 2 * J:2 * D + 2 * J + P]
        if self.flexible:
            w, wd = self._phi @ q, self._phi @ p
        else:
            w = wd = np.zeros(P)
        return y, v, q, p, i, w, wd

    # ---- dynamics -------------------------------------------------------------------
    def rhs(self, x, forces_N=None, measured=None, i_ref=None) -> np.ndarray:
        """``dx/dt`` at state ``x`` with external girder forces ``forces_N`` (``P_j``, one
        per point; default none); the controller reads ``measured`` (default ``x``; the
        state ``tau`` ago for a delayed measurement), or the current commands are given as
        ``i_ref`` (a sampled controller's held commands). Complex states pass through
        (complex-step derivatives).

        Parameters
        ----------
        x : array_like
            State vector, shape ``(n_state,)`` (module docs), real or complex.
        forces_N : array_like, optional
            External forces ``P_j`` on the girder at the points [N], down-positive, one
            per point (default none); not used on a rigid guideway.
        measured : array_like, optional
            The state the controller reads, shape ``(n_state,)`` (default ``x``); not used
            when ``i_ref`` is given.
        i_ref : array_like, optional
            Current commands [A], one per point, in place of the controller's law.

        Returns
        -------
        ndarray
            ``dx/dt``, shape ``(n_state,)``.

        Raises
        ------
        ParameterError
            When ``x`` or ``forces_N`` has the wrong shape.
        """
        x = np.asarray(x)
        if x.shape != (self.n_state,):
            raise ParameterError(f"state must have shape ({self.n_state},), got {x.shape}")
        ctl, u = self.case.controller, self.case.unit
        P = self._P
        y, v, q, p, i, w, wd = self._parts(x)
        delta = u.nominal_gap_m + y[:P] - w
        dF = self._Ce * i * i / (delta * delta) - self._Fs
        acc = -(self._K @ y + self._C @ v)
        acc[:P] = acc[:P] - dF
        dv = acc / self._m
        if i_ref is None:
            xm = x if measured is None else np.asarray(measured)
            ym, vm, _, _, _, wm, wdm = self._parts(xm)
            rate = vm[:P] if ctl.velocity == "magnet" else vm[:P] - wdm
            i_ref = self._i0 + ctl.k_p_A_m * (ym[:P] - wm) + ctl.k_d_As_m * rate
        else:
            i_ref = np.asarray(i_ref)
        L_e = 2.0 * self._Ce / delta
        di = ctl.k_I_V_A / L_e * (i_ref - i) + i / delta * (v[:P] - wd)
        out = [v, dv]
        if self.flexible:
            Pf = np.zeros(P) if forces_N is None else np.asarray(forces_N, float)
            if Pf.shape != (P,):
                raise ParameterError(f"forces_N must hold {P} forces, got {Pf.shape}")
            out += [p, self.case.girder.modal_acceleration(q, p, self._phi.T @ (dF + Pf))]
        out.append(di)
        return np.concatenate([np.asarray(o).ravel() for o in out])

    def jacobian(self, x=None, *, method: str = "complex-step") -> np.ndarray:
        """``d rhs / dx`` at ``x`` (default the equilibrium): ``"complex-step"`` (exact to
        rounding) or ``"central"`` finite differences (the check).

        Parameters
        ----------
        x : array_like, optional
            State at which to linearise, shape ``(n_state,)`` (default: the equilibrium,
            :meth:`equilibrium_state`).
        method : {"complex-step", "central"}
            How to differentiate (default ``"complex-step"``).

        Returns
        -------
        ndarray
            The Jacobian, shape ``(n_state, n_state)``.
        """
        x0 = self.equilibrium_state() if x is None else np.asarray(x, float)
        n = self.n_state
        A = np.zeros((n, n))
        if method == "complex-step":
            h = 1e-30
            for a in range(n):
                e = x0.astype(complex)
                e[a] += 1j * h
                A[:, a] = self.rhs(e).imag / h
        elif method == "central":
            scale = np.where(np.arange(n) >= n - self._P, 1e-4, 1e-8)
            for a in range(n):
                e = np.zeros(n)
                e[a] = scale[a]
                A[:, a] = (self.rhs(x0 + e) - self.rhs(x0 - e)) / (2.0 * scale[a])
        else:
            raise ParameterError(f"method = {method!r} must be 'complex-step' or 'central'")
        return A

    def delay_split(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A0, A1)`` of ``x' = A0 x + A1 x(t - tau)``: the linearisation at the
        equilibrium with the controller's measurement delayed (module docs).

        Returns
        -------
        A0, A1 : ndarray
            The undelayed and the delayed part of the Jacobian, each of shape
            ``(n_state, n_state)``; ``A0 + A1`` is :meth:`jacobian`.
        """
        x0 = self.equilibrium_state()
        n = self.n_state
        A1 = np.zeros((n, n))
        h = 1e-30
        for a in range(n):
            e = x0.astype(complex)
            e[a] += 1j * h
            # only i_ref reads `measured`: its derivative is the delayed part
            A1[:, a] = self.rhs(x0.astype(complex), measured=e).imag / h
        return self.jacobian() - A1, A1

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of the linearisation without delay, rightmost first.

        Returns
        -------
        ndarray
            Complex eigenvalues [1/s], shape ``(n_state,)``, by decreasing real part (at
            equal real parts, larger ``|imag|`` first).
        """
        ev = np.linalg.eigvals(self.jacobian())
        return ev[np.lexsort((-np.abs(ev.imag), -ev.real))]

    def body_acceleration(self, states) -> np.ndarray:
        """The car body's acceleration at its comfort point [m/s^2, down-positive] at
        states ``(n, N)`` (V2: the common mass), from the dynamics (the suspension
        forces), not by differencing.

        Parameters
        ----------
        states : array_like
            States, shape ``(n, n_state)`` or ``(n_state,)``.

        Returns
        -------
        ndarray
            Acceleration [m/s^2], down-positive, shape ``(n,)``.
        """
        X = np.atleast_2d(np.asarray(states))
        D = self._D
        row = self.mechanics.body_row
        acc = -(X[:, 0:D] @ self._K.T + X[:, D:2 * D] @ self._C.T) / self._m
        return acc @ row

    # ---- energy ---------------------------------------------------------------------
    def energy_flow(self, states, forces_N=None, *, linear: bool = False) -> EnergyFlow:
        """The girder's energy audit (:class:`EnergyFlow`) at ``states`` ``(n, N)`` or
        ``(N,)``. ``linear``: the force increments from the linearisation
        (``2 F*/i0 di - 2 F*/delta_0 d(delta)``), for eigenmodes.

        Parameters
        ----------
        states : array_like
            States of this (flexible) model, shape ``(n, n_state)`` or ``(n_state,)``.
        forces_N : array_like, optional
            External forces ``P_j`` on the girder at the points [N], down-positive, shape
            ``(n_points,)`` or ``(n, n_points)`` (default none).
        linear : bool
            False (default): the nonlinear force law; True: the linearised increments.

        Returns
        -------
        EnergyFlow
            The energy and powers, arrays of shape ``(n,)``.

        Raises
        ------
        ParameterError
            On a rigid-guideway model (``flexible=False``).
        """
        if not self.flexible:
            raise ParameterError("the energy audit is the girder's: use the flexible model")
        X = np.atleast_2d(np.asarray(states))
        g, u = self.case.girder, self.case.unit
        J, D, P = self._J, self._D, self._P
        q, p = X[:, 2 * D:2 * D + J], X[:, 2 * D + J:2 * D + 2 * J]
        z, i = X[:, 0:P], X[:, 2 * D + 2 * J:2 * D + 2 * J + P]
        w = q @ self._phi.T
        wd = p @ self._phi.T
        delta = u.nominal_gap_m + z - w
        if linear:
            dF = 2.0 * self._Fs / self._i0 * (i - self._i0) - 2.0 * self._Fs / u.nominal_gap_m \
                * (delta - u.nominal_gap_m)
        else:
            dF = self._Ce * i * i / (delta * delta) - self._Fs
        Pf = np.zeros(P) if forces_N is None else np.asarray(forces_N, float)
        Pf = np.broadcast_to(Pf, dF.shape)
        Mn, om = self._Mn, self._w
        return EnergyFlow(girder_J=0.5 * Mn * np.sum(p * p + om ** 2 * q * q, axis=1),
                          input_W=np.sum(dF * wd, axis=1),
                          external_W=np.sum(Pf * wd, axis=1),
                          damping_W=np.sum(2.0 * g.damping_ratio * om * Mn * p * p, axis=1))

    def describe(self) -> dict:
        """The model's settings, for the CLI and result metadata.

        Returns
        -------
        dict
            JSON-serialisable: the model kind, ``n_points``, the gains (``k_I_V_A``,
            ``k_p_A_m``, ``k_d_As_m``), ``velocity``, ``girder_f1_Hz``, ``n_modes``,
            ``equilibrium_current_A``, ``source``, ``delta0_m`` and ``span_m``.
        """
        eq = self.equilibrium()
        c = self.case
        kind = {1: "one-magnet carrier (V1)", 2: "two-point unit (V2)",
                4: "four-point bogie (V3)"}.get(self._P, f"{self._P}-point vehicle")
        return {"model": f"{kind} on a girder" if self.flexible else
                f"{kind} on a rigid guideway", "n_points": self._P,
                "k_I_V_A": c.controller.k_I_V_A, "k_p_A_m": c.controller.k_p_A_m,
                "k_d_As_m": c.controller.k_d_As_m, "velocity": c.controller.velocity,
                "girder_f1_Hz": float(c.girder.frequencies_Hz[0]), "n_modes": self._J,
                "equilibrium_current_A": eq.current_A.tolist(), "source": c.source,
                "delta0_m": c.unit.nominal_gap_m, "span_m": c.girder.span_m}
