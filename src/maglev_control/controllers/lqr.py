"""LQR on the linearised current-driven plant (after MacLeod & Goodall, 1996).

About the target gap, ``d/dt [e, v] = A [e, v] + B di`` with
``A = [[0, 1], [2g/x0, 0]]``, ``B = [0, -2g/i0]`` (Eq. 11 linearised); optionally an
integral state ``int e``. ``K`` minimises ``int (z^T Q z + r di^2) dt`` (scipy's
continuous ARE) and the law is ``i = i0 - K z`` with the measured state. Default
weights by Bryson's rule: 1 mm of gap error, 50 mm/s of velocity and 2 A of
current deviation cost the same; no integral action. Signals: ``delta_i_A``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from numba import njit

from ..errors import ParameterError, check_nonnegative, check_positive
from ..plants import PlantModel
from ._base import Controller
from ._registry import register_controller

__all__ = ["LQRController", "lqr_gain"]


@njit(cache=True, error_model="numpy", inline="always")
def lqr_kernel(p, s, sig, t, y, ref, cmd):
    """Rows of p: K_e, K_v, K_int, i0, T. State row 0: integral of e."""
    for r in range(cmd.shape[0]):
        e = y[0, r] - ref[r]
        di = -(p[0, r] * e + p[1, r] * y[1, r] + p[2, r] * s[0, r])
        s[0, r] += p[4, r] * e
        sig[0, r] = di
        cmd[r] = p[3, r] + di


def lqr_gain(plant: PlantModel, q_gap: float, q_vel: float, q_int: float, r: float,
             ) -> np.ndarray:
    """LQR gain ``[K_e, K_v, K_int]`` (``K_int = 0`` when ``q_int == 0``).

    Parameters
    ----------
    plant : PlantModel
        The plant whose current-driven linearisation ``(A, B)`` is used.
    q_gap : float
        Weight of the gap error [1/m^2].
    q_vel : float
        Weight of the velocity [s^2/m^2].
    q_int : float
        Weight of the error's integral [1/(m^2 s^2)]; 0 leaves the integrator out.
    r : float
        Weight of the current deviation [1/A^2], > 0.

    Returns
    -------
    numpy.ndarray
        ``[K_e, K_v, K_int]`` [A/m, A s/m, A/(m s)] of ``dI = -(K_e e + K_v v + K_int int e)``.
    """
    A, B = plant.params.linearise()
    if q_int > 0.0:
        A = np.block([[A, np.zeros((2, 1))], [np.array([[1.0, 0.0, 0.0]])]])
        B = np.vstack([B, [[0.0]]])
        Q = np.diag([q_gap, q_vel, q_int])
    else:
        Q = np.diag([q_gap, q_vel])
    X = sla.solve_continuous_are(A, B, Q, np.array([[r]]))
    K = (B.T @ X / r).reshape(-1)
    return np.append(K, 0.0) if K.size == 2 else K


@register_controller
class LQRController(Controller):
    """LQR current law about the target gap.

    Parameters
    ----------
    q_gap_per_m2, q_vel_per_m2_s2, q_int_per_m2_s2 : float
        State weights (>= 0; q_gap > 0). Default 1/(1 mm)^2, 1/(50 mm/s)^2, 0.
    r_per_A2 : float
        Input weight (> 0), default 1/(2 A)^2.
    """

    name = "lqr"
    description = "LQR on the linearised current-driven plant (current law about i0)"
    signal_names = ("delta_i_A",)
    n_state = 1
    params_spec = {"q_gap_per_m2": 1e6, "q_vel_per_m2_s2": 400.0, "q_int_per_m2_s2": 0.0,
                   "r_per_A2": 0.25}
    param_units = {"q_gap_per_m2": "1/m^2", "q_vel_per_m2_s2": "s^2/m^2",
                   "q_int_per_m2_s2": "1/(m^2 s^2)", "r_per_A2": "1/A^2"}
    kernel = staticmethod(lqr_kernel)
    packed_rows = (("k_e_A_per_m", "A/m", "LQR gain on the gap error"),
                   ("k_v_A_s_per_m", "A s/m", "LQR gain on the velocity"),
                   ("k_int_A_per_m_s", "A/(m s)", "LQR gain on the error's integral"),
                   ("i0_A", "A", "equilibrium current at the target gap"),
                   ("period_s", "s", "controller period"))
    state_rows = (("integral_e_m_s", "m s", "integral of the gap error"),)

    def _validate(self, params):
        out = dict(params)
        out["q_gap_per_m2"] = check_positive("lqr.q_gap_per_m2", out["q_gap_per_m2"])
        out["q_vel_per_m2_s2"] = check_nonnegative("lqr.q_vel_per_m2_s2", out["q_vel_per_m2_s2"])
        out["q_int_per_m2_s2"] = check_nonnegative("lqr.q_int_per_m2_s2", out["q_int_per_m2_s2"])
        out["r_per_A2"] = check_positive("lqr.r_per_A2", out["r_per_A2"])
        return out

    def gain(self, plant: PlantModel | None = None) -> np.ndarray:
        """``[K_e, K_v, K_int]`` for ``plant`` [A/m, A s/m, A/(m s)].

        Parameters
        ----------
        plant : PlantModel, optional
            The plant (default: the paper's Table 1 magnet).

        Returns
        -------
        numpy.ndarray
            The gains, as :func:`lqr_gain` gives them.
        """
        plant = PlantModel() if plant is None else plant
        try:
            return lqr_gain(plant, self.params["q_gap_per_m2"], self.params["q_vel_per_m2_s2"],
                            self.params["q_int_per_m2_s2"], self.params["r_per_A2"])
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ParameterError(f"lqr: the Riccati equation has no solution ({exc})") from exc

    def linearise(self, plant, period_s=1e-4):
        K = self.gain(plant)
        # dI = -(K_e e + K_v s e + K_int e / s) = -(K_v s^2 + K_e s + K_int) / s
        if K[2] == 0.0:
            return -np.array([K[1], K[0]]), np.array([1.0]), []
        return -np.array([K[1], K[0], K[2]]), np.array([1.0, 0.0]), []

    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        K = self.gain(plant)
        return np.array([K[0], K[1], K[2], plant.params.equilibrium_current(), period_s])
