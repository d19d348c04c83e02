"""PID with the paper's gains kp = 1800, ki = 150, kd = 1150 ("Root Locus method").

The paper does not say what the PID drives, nor the unit of its error. The
interpretations (``structure``) reachable here:

=================  =========================================================  ======
structure          law (e = x - x_ref)                                         stable
=================  =========================================================  ======
``force-si``       F = m_hat g + kp e + ki int e + kd de/dt  [N, e in m];      yes
                   current from F by Eq. 12 (default)
``force-mm``       the same with e in mm                                       yes*
``current-si``     i = i0 + kp e + ki int e + kd de/dt  [A, e in m]            yes*
``current-mm``     the same with e in mm                                       no
=================  =========================================================  ======

(* see ``maglev design --pid`` / the tests for the closed-loop poles of each on the
linearised plant; the default is the one whose poles are all in the left
half-plane with realistic damping, documented in the closing note of issue 3.)

The derivative acts on the measured gap through a first-order filter
``D(s) = kd s / (1 + T_f s)`` (backward Euler at the controller rate), or on the
measured gap velocity with ``derivative="velocity"``. Anti-windup: the integrator
holds (conditional integration) while the output is saturated and the error would
drive it further into saturation (force < 0 or current beyond the limit).
Exposed signals: ``p_term``, ``i_term``, ``d_term``, ``output``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import ParameterError, check_nonnegative, check_positive
from ..plants import PlantModel
from ..plants._magnet import force_to_current
from ._base import Controller, force_law_tf, row_indices
from ._registry import register_controller

__all__ = ["PIDController", "PID_STRUCTURES"]

PID_STRUCTURES = ("force-si", "force-mm", "current-si", "current-mm")

# packed parameter rows: the table, then the constants the law reads
PACKED_ROWS = (("kp", "", "proportional gain (units per structure)"),
               ("ki", "", "integral gain"), ("kd", "", "derivative gain"),
               ("error_unit_m", "m", "the error's unit: 1 (SI) or 1e-3 (mm)"),
               ("derivative_filter_s", "s", "T_f of the derivative filter"),
               ("period_s", "s", "controller period"),
               ("bias", "N or A", "feed-forward: m g (force) or i0 (current structures)"),
               ("is_force", "", "1: the output is a force (Eq. 12 follows); 0: a current"),
               ("force_constant", "N m^2/A^2", "k_F of Eq. 12"),
               ("current_limit_A", "A", "the driver's current limit (anti-windup)"),
               ("derivative_from_velocity", "", "1: kd acts on the measured velocity"),
               ("anti_windup", "", "1: conditional integration"))
(_KP, _KI, _KD, _L, _TF, _T, _BIAS, _ISFORCE, _KF, _IMAX, _DVEL, _AW) = row_indices(
    PACKED_ROWS, "kp", "ki", "kd", "error_unit_m", "derivative_filter_s", "period_s", "bias",
    "is_force", "force_constant", "current_limit_A", "derivative_from_velocity", "anti_windup")
_NP = len(PACKED_ROWS)


@njit(cache=True, error_model="numpy", inline="always")
def pid_kernel(p, s, sig, t, y, ref, cmd):
    """State rows: 0 integral of e, 1 filtered derivative, 2 previous e, 3 started flag."""
    for r in range(cmd.shape[0]):
        e = (y[0, r] - ref[r]) / p[_L, r]
        T = p[_T, r]
        if p[_DVEL, r] > 0.0:
            d = p[_KD, r] * y[1, r] / p[_L, r]
        else:
            e_prev = e if s[3, r] == 0.0 else s[2, r]
            tf = p[_TF, r]
            d = (tf * s[1, r] + p[_KD, r] * (e - e_prev)) / (tf + T)
        s[1, r] = d
        s[2, r] = e
        s[3, r] = 1.0
        pt = p[_KP, r] * e
        it = p[_KI, r] * s[0, r]
        out = p[_BIAS, r] + pt + it + d
        if p[_ISFORCE, r] > 0.0:
            force = out
            icmd = force_to_current(force, y[0, r], p[_KF, r])
            sat_lo = force <= 0.0
            sat_hi = icmd >= p[_IMAX, r]
        else:
            icmd = out
            sat_lo = out <= 0.0
            sat_hi = out >= p[_IMAX, r]
        # conditional integration: hold while saturated and e pushes further in
        # (e > 0 asks for more force/current)
        hold = p[_AW, r] > 0.0 and ((sat_hi and e > 0.0) or (sat_lo and e < 0.0))
        if not hold:
            s[0, r] += T * e
        sig[0, r] = pt
        sig[1, r] = it
        sig[2, r] = d
        sig[3, r] = out
        cmd[r] = icmd


@register_controller
class PIDController(Controller):
    """PID on the gap error (see the module docs for the structures).

    Parameters
    ----------
    kp, ki, kd : float
        Gains (units per ``structure``: N/m, N/(m s), N s/m for ``force-si``),
        default the paper's 1800, 150, 1150; kp > 0, ki, kd >= 0.
    structure : str
        One of ``force-si`` (default), ``force-mm``, ``current-si``, ``current-mm``.
    feedforward : bool
        Bias m_hat g (force structures) or i0 (current structures); default True.
    derivative : {"filtered", "velocity"}
        Filtered derivative of the measured gap (default) or the measured velocity.
    derivative_filter_s : float
        T_f > 0 of the derivative filter [s] (default 1 ms).
    anti_windup : bool
        Conditional integration (default True).
    """

    name = "pid"
    description = "PID with the paper's gains; structure/units are an interpretation"
    signal_names = ("p_term", "i_term", "d_term", "output")
    n_state = 4
    params_spec = {"kp": 1800.0, "ki": 150.0, "kd": 1150.0, "structure": "force-si",
                   "feedforward": True, "derivative": "filtered", "derivative_filter_s": 1e-3,
                   "anti_windup": True}
    kernel = staticmethod(pid_kernel)

    def parameter_units(self) -> dict[str, str]:
        """Units of ``kp``, ``ki``, ``kd`` under ``structure`` (output N or A, error in m
        or mm) and of ``derivative_filter_s``.

        Returns
        -------
        dict of str to str
            Parameter name to unit.
        """
        out, _, err = self.params["structure"].partition("-")
        y, e = ("N" if out == "force" else "A"), ("m" if err == "si" else "mm")
        return {"kp": f"{y}/{e}", "ki": f"{y}/({e} s)", "kd": f"{y} s/{e}",
                "derivative_filter_s": "s"}
    packed_rows = PACKED_ROWS
    state_rows = (("integral_e", "unit s", "integral of the error"),
                  ("derivative_filtered", "", "filtered derivative term"),
                  ("e_previous", "unit", "previous error"),
                  ("started", "", "0 before the first tick, then 1"))

    def _validate(self, params):
        out = dict(params)
        out["kp"] = check_positive("pid.kp", out["kp"])
        out["ki"] = check_nonnegative("pid.ki", out["ki"])
        out["kd"] = check_nonnegative("pid.kd", out["kd"])
        if out["structure"] not in PID_STRUCTURES:
            raise ParameterError(f"pid.structure must be one of {PID_STRUCTURES}, "
                                 f"got {out['structure']!r}")
        if out["derivative"] not in ("filtered", "velocity"):
            raise ParameterError(f"pid.derivative must be 'filtered' or 'velocity', "
                                 f"got {out['derivative']!r}")
        out["derivative_filter_s"] = check_positive("pid.derivative_filter_s",
                                                    out["derivative_filter_s"], "s")
        out["feedforward"] = bool(out["feedforward"])
        out["anti_windup"] = bool(out["anti_windup"])
        return out

    def linearise(self, plant, period_s=1e-4):
        st = self.params["structure"]
        sc = 1e-3 if st.endswith("mm") else 1.0
        kp, ki, kd = (self.params[k] / sc for k in ("kp", "ki", "kd"))
        if self.params["derivative"] == "velocity":
            num, den = np.array([kd, kp, ki]), np.array([1.0, 0.0])  # (kd s^2 + kp s + ki)/s
        else:
            tf = self.params["derivative_filter_s"]
            # kp + ki/s + kd s/(tf s + 1) over s (tf s + 1)
            num = np.polyadd(np.polyadd(kp * np.array([tf, 1.0, 0.0]), ki * np.array([tf, 1.0])),
                             kd * np.array([1.0, 0.0, 0.0]))
            den = np.array([tf, 1.0, 0.0])
        notes = ["derivative filter as the continuous 1/(1 + T_f s); anti-windup inactive "
                 "near the equilibrium"]
        if st.startswith("force"):
            num, den = force_law_tf(num, den, plant)
        return num, den, notes

    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        st = self.params["structure"]
        is_force = st.startswith("force")
        ep = plant.params
        p = np.zeros(_NP)
        p[_KP], p[_KI], p[_KD] = self.params["kp"], self.params["ki"], self.params["kd"]
        p[_L] = 1e-3 if st.endswith("mm") else 1.0
        p[_TF] = self.params["derivative_filter_s"]
        p[_T] = period_s
        if self.params["feedforward"]:
            p[_BIAS] = ep.weight_N if is_force else ep.equilibrium_current()
        p[_ISFORCE] = 1.0 if is_force else 0.0
        p[_KF] = ep.force_constant
        p[_IMAX] = plant.current_limit_A
        p[_DVEL] = 1.0 if self.params["derivative"] == "velocity" else 0.0
        p[_AW] = 1.0 if self.params["anti_windup"] else 0.0
        return p


def structure_poles(kp: float = 1800.0, ki: float = 150.0, kd: float = 1150.0,
                    params=None) -> dict[str, np.ndarray]:
    """Closed-loop poles [1/s] of each ``structure`` with these gains on the magnet
    linearised at the target gap (ideal current source, no delay, no derivative
    filter): the algebra behind the module's table.

    The force structures close ``m e'' = -(kp e + ki int e + kd e')`` (gains scaled by
    1000 with e in mm); the current structures ``e'' = a e - b (kp e + ki int e + kd e')``
    with ``a = 2 g / x0`` and ``b = 2 g / i0`` (the force law's slopes per unit mass).
    """
    from ..plants import ElectromagnetParams

    ep = ElectromagnetParams() if params is None else params
    a = 2 * ep.gravity_m_per_s2 / ep.target_gap_m
    b = 2 * ep.gravity_m_per_s2 / ep.equilibrium_current()
    m = ep.mass_kg
    out = {}
    for name, sc in (("force-si", 1.0), ("force-mm", 1e3)):
        out[name] = np.roots([m, kd * sc, kp * sc, ki * sc])
    for name, sc in (("current-si", 1.0), ("current-mm", 1e3)):
        out[name] = np.roots([1.0, b * kd * sc, b * kp * sc - a, b * ki * sc])
    return out

