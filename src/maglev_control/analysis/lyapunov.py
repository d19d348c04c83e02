"""The Lyapunov–Krasovskii function of Theorem 2 (Eq. 28) along a trajectory."""

from __future__ import annotations

import numpy as np

from ..design import ArcDesign
from ..engine.result import SimulationResult

__all__ = ["lyapunov_krasovskii"]


def lyapunov_krasovskii(result: SimulationResult, design: ArcDesign, tau_s: float, xi: float,
                        eta: float | None = None) -> dict[str, np.ndarray]:
    """Evaluate Eq. 28 along a run of an adaptive robust controller.

    ``V = 1/2 E^T P E + 1/2 int_{t - tau}^{t} E^T J E + 1/(2 xi) (eta - eta_hat)^2``

    (the paper prints the integral from ``t`` to ``t - tau``, which would make the
    term negative; the Krasovskii functional integrates over the last ``tau``). ``E``
    is taken in the design's units; ``eta_hat`` from the result's ``eta_hat_N``
    signal. ``eta`` is the bound of Theorem 2 that ``eta_hat`` never exceeds; by
    default the largest ``eta_hat`` of the run.

    Parameters
    ----------
    result : SimulationResult
        A run of an ``arc`` or ``arc-paper`` controller (with the ``eta_hat_N`` signal).
    design : ArcDesign
        The controller's design (:func:`~maglev_control.design.design_arc`): ``P``,
        ``J`` and the length unit of ``E``.
    tau_s : float
        The delay of the integral term [s] (0: no delay term).
    xi : float
        Adaptation gain ``xi`` of the adaptive law (the controller's ``xi``), in the design's units.
    eta : float, optional
        Bound ``eta`` of Theorem 2 [N]; default the largest ``eta_hat`` of the run.

    Returns
    -------
    dict of str to numpy.ndarray
        ``time`` [s], ``V`` and its three terms ``V_state``, ``V_delay``, ``V_adapt``.

    Raises
    ------
    ValueError
        When the result has no ``eta_hat_N`` signal.
    """
    if "eta_hat_N" not in result.signals:
        raise ValueError("the result has no 'eta_hat_N' signal: run an arc or arc-paper "
                         "controller")
    l = design.length_scale
    E = np.column_stack([(result.gap - result.reference) / l, result.velocity / l])
    t = result.time
    v_state = 0.5 * np.einsum("ti,ij,tj->t", E, design.P, E)
    q = np.einsum("ti,ij,tj->t", E, design.J, E)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (q[1:] + q[:-1]) * np.diff(t))])
    if tau_s > 0.0:
        lagged = np.interp(t - tau_s, t, cum, left=0.0)
        # before t = tau the history is the initial state (constant E)
        pre = np.clip(tau_s - (t - t[0]), 0.0, None) * q[0]
        v_delay = 0.5 * (cum - lagged + pre)
    else:
        v_delay = np.zeros_like(t)
    eta_hat = result.signals["eta_hat_N"]
    eta_bound = float(np.max(eta_hat)) if eta is None else float(eta)
    v_adapt = (eta_bound - eta_hat) ** 2 / (2.0 * xi)
    return {"time": t, "V": v_state + v_delay + v_adapt, "V_state": v_state,
            "V_delay": v_delay, "V_adapt": v_adapt}
