"""``arc-yt``: an adaptive robust controller in the sense of Yao & Tomizuka (our design,
issue 15 — not the paper's controller; ``arc`` and ``arc-paper`` stay as they are).

The paper proposes an adaptive robust controller but its switching gain ``eta_hat``
carries the whole weight (``arc-paper``) or a boundary-layer term that slows the lift
and has no integral action (``arc``: the 30 kg boarding step puts it on the skids).
This law follows the adaptive robust control (ARC) design of Yao & Tomizuka (1997):
an on-line estimate of the uncertain parameter with projection onto known bounds
takes over what a switching term would have to cover, and a robust feedback keeps a
guaranteed transient. Our choices (each a parameter):

* **The uncertain parameter is the levitated mass** ``m`` (passengers boarding, the
  paper's dm of Eq. 13), ``m in [m_min, m_max]``; optionally also a constant force
  ``d`` in ``[-d_max, d_max]`` (``gamma_d > 0``; off by default: at rest a force and a
  mass are the same weight, and only the mass is identifiable from one regressor).
* **A planned lift.** The target is approached along a quintic from the gap measured at
  the first tick, reached after ``lift_time_s`` with zero velocity and acceleration:
  no overshoot by construction of the reference, and the settling time is set by the
  specification, not by the feedback gains (which are chosen for delay robustness).

The law (SI; gap ``x`` down-positive, ``x'' = g - F/m + d/m``)::

    e = y - x_r(t),  e' = y' - x_r'(t),  p = e' + k1 e          (sliding variable)
    a_r = x_r''(t) - k1 e'
    F = m_hat (g - a_r) + d_hat + k_s p                          [N]
    m_hat' = Proj[m_min, m_max](gamma_m (g - a_r) p)
    d_hat' = Proj[-d_max, d_max](gamma_d p)
    i = Eq. 12 of F at the measured gap

**Lyapunov argument.** With ``theta = (m, d)``, ``phi = (g - a_r, 1)`` and the error
``theta_t = theta - theta_hat``, the closed loop is ``m p' = phi^T theta_t + Delta - k_s p``
(``Delta`` the part of the disturbance that is not constant). Take
``V = m p^2 / 2 + theta_t^T Gamma^-1 theta_t / 2`` (``Gamma = diag(gamma_m, gamma_d)``).
Then ``V' = -k_s p^2 + p Delta + theta_t^T (phi p - Gamma^-1 theta_hat')``; the
projection makes the last term <= 0 (it only removes the part of ``Gamma phi p`` that
would leave the bounds, where ``theta_t`` and that part have opposite signs). So

1. *guaranteed transient* (robust part): the projection keeps ``|theta_t| <= |theta_max -
   theta_min|``, hence ``m p' <= -k_s p + h`` with ``h = |theta_max - theta_min| |phi| +
   |Delta|_max``: ``|p(t)| <= e^(-k_s t / m) |p(0)| + h / k_s`` whatever the estimates do,
   and ``e`` follows ``p`` through ``e' = -k1 e + p``;
2. *asymptotic tracking* (adaptive part): with ``Delta = 0``, ``V' <= -k_s p^2``: ``p`` is
   square integrable, bounded, with a bounded derivative, so ``p -> 0`` (Barbalat) and
   ``e -> 0``: no steady-state error after a load step (the adaptation is the integral
   action), and no switching term, hence no chattering. With persistent excitation
   (``g - a_r != 0`` always holds for the mass alone) ``m_hat -> m``.

**Linear part** (projection inactive, the lift finished, ``m_hat = m``): ``dF = (m k1 +
k_s) v + k_s k1 e + K_I (v + k1 e) / s`` with ``K_I = gamma_m g^2 + gamma_d``; on the
nominal magnet the closed loop is ``(s + k1)(m s^2 + k_s s + K_I)``. The defaults
(``k1 = 8``, ``k_s = 5500``, ``gamma_m = 400``: ``K_I = 38.5 kN/(m s)``) put the poles at
``-8``, ``-8.2`` and ``-46.8`` 1/s, chosen against the specification of issue 15 on the
Table 1 magnet: the exact delay margin of this linearisation is 16.4 ms (``maglev margin
--controller arc-yt``; it must be >= 15 ms), and the 30 kg boarding step is back within
0.1 mm in under a second. More integral gain rejects the scaled disturbance better but
costs delay margin (at ``k1 = 12, k_s = 6000, K_I = 90 kN/(m s)``: 13.8 ms).

Discretisation: explicit Euler of the estimates at the controller rate, then the
projection (a clip); the planned reference from the tick time. Signals: ``m_hat_kg``,
``d_hat_N``, ``p_m_s`` (the sliding variable), ``x_ref_m`` (the planned gap), ``force_cmd_N``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import ParameterError, check_nonnegative, check_positive
from ..plants import PlantModel
from ..plants._magnet import force_to_current
from ._base import Controller, force_law_tf, row_indices
from ._registry import register_controller

__all__ = ["ArcYT"]

# packed parameter rows: the table, then the constants the law reads
PACKED_ROWS = (("gravity_m_s2", "m/s^2", "g"),
               ("m_min_kg", "kg", "projection: lower mass bound"),
               ("m_max_kg", "kg", "projection: upper mass bound"),
               ("d_max_N", "N", "projection: |d_hat| bound"),
               ("gamma_m", "kg s^2/m^2", "mass adaptation gain"),
               ("gamma_d", "N/m", "force adaptation gain"),
               ("k1_per_s", "1/s", "sliding variable p = e' + k1 e"),
               ("ks_N_s_per_m", "N s/m", "robust feedback gain"),
               ("lift_time_s", "s", "duration of the planned lift"),
               ("force_constant", "N m^2/A^2", "k_F of Eq. 12"),
               ("period_s", "s", "controller period (Euler step of the estimates)"))
(_G, _MMIN, _MMAX, _DMAX, _GM, _GD, _K1, _KS, _TLIFT, _KF, _T) = row_indices(
    PACKED_ROWS, "gravity_m_s2", "m_min_kg", "m_max_kg", "d_max_N", "gamma_m", "gamma_d",
    "k1_per_s", "ks_N_s_per_m", "lift_time_s", "force_constant", "period_s")
_NP = len(PACKED_ROWS)


@njit(cache=True, error_model="numpy", inline="always")
def arc_yt_kernel(p, s, sig, t, y, ref, cmd):
    """State rows: m_hat [kg], d_hat [N], start time [s], start gap [m], started (0/1)."""
    for r in range(cmd.shape[0]):
        if s[4, r] == 0.0:
            s[2, r] = t
            s[3, r] = y[0, r]
            s[4, r] = 1.0
        # the planned lift: a quintic from the first measured gap to the target
        tl = p[_TLIFT, r]
        dx = ref[r] - s[3, r]
        sg = (t - s[2, r]) / tl
        if sg >= 1.0:
            xr = ref[r]
            vr = 0.0
            ar = 0.0
        else:
            sg2 = sg * sg
            xr = s[3, r] + dx * (sg * sg2 * (10.0 - 15.0 * sg + 6.0 * sg2))
            vr = dx * (30.0 * sg2 * (1.0 - 2.0 * sg + sg2)) / tl
            ar = dx * (60.0 * sg * (1.0 - 3.0 * sg + 2.0 * sg2)) / (tl * tl)
        e = y[0, r] - xr
        ed = y[1, r] - vr
        k1 = p[_K1, r]
        pv = ed + k1 * e
        acc_r = ar - k1 * ed
        phi = p[_G, r] - acc_r
        mh = s[0, r]
        dh = s[1, r]
        force = mh * phi + dh + p[_KS, r] * pv
        T = p[_T, r]
        s[0, r] = min(max(mh + T * p[_GM, r] * phi * pv, p[_MMIN, r]), p[_MMAX, r])
        s[1, r] = min(max(dh + T * p[_GD, r] * pv, -p[_DMAX, r]), p[_DMAX, r])
        sig[0, r] = mh
        sig[1, r] = dh
        sig[2, r] = pv
        sig[3, r] = xr
        sig[4, r] = force
        cmd[r] = force_to_current(force, y[0, r], p[_KF, r])


@register_controller
class ArcYT(Controller):
    """Adaptive robust control after Yao & Tomizuka: mass estimate with projection, linear
    robust feedback, a planned lift (our design; module docs for the law and its proof).

    Parameters
    ----------
    k1_per_s : float
        Sliding-variable corner ``k1`` > 0 [1/s] (8).
    ks_N_s_per_m : float
        Robust feedback gain ``k_s`` > 0 [N s/m] (5500).
    gamma_m : float
        Mass adaptation gain >= 0 [kg s^2/m^2] (400); None: ``k_s^2 / (4 m g^2)`` for the
        plant's nominal mass (a double pole at ``-k_s/(2m)``).
    gamma_d : float
        Constant-force adaptation gain >= 0 [N/m] (0: off).
    mass_bounds_kg : (float, float)
        Projection bounds of ``m_hat`` (default 0.5 and 2 times the nominal mass).
    d_max_N : float
        Bound of ``|d_hat|`` [N] (default 300).
    lift_time_s : float
        Duration of the planned lift > 0 [s] (0.6).
    """

    name = "arc-yt"
    description = ("adaptive robust control (Yao & Tomizuka): mass estimate with projection, "
                   "linear robust feedback, planned lift — our design, not the paper's")
    signal_names = ("m_hat_kg", "d_hat_N", "p_m_s", "x_ref_m", "force_cmd_N")
    n_state = 5
    params_spec = {"k1_per_s": 8.0, "ks_N_s_per_m": 5500.0, "gamma_m": 400.0, "gamma_d": 0.0,
                   "mass_bounds_kg": None, "d_max_N": 300.0, "lift_time_s": 0.6}
    param_units = {"k1_per_s": "1/s", "ks_N_s_per_m": "N s/m", "gamma_m": "kg s^2/m^2",
                   "gamma_d": "N/m", "mass_bounds_kg": "kg", "d_max_N": "N", "lift_time_s": "s"}
    kernel = staticmethod(arc_yt_kernel)
    packed_rows = PACKED_ROWS
    state_rows = (("m_hat_kg", "kg", "mass estimate"), ("d_hat_N", "N", "force estimate"),
                  ("t_start_s", "s", "time of the first tick"),
                  ("x_start_m", "m", "gap at the first tick"),
                  ("started", "", "0 before the first tick, then 1"))

    def _validate(self, params):
        out = dict(params)
        out["k1_per_s"] = check_positive("arc-yt.k1_per_s", out["k1_per_s"], "1/s")
        out["ks_N_s_per_m"] = check_positive("arc-yt.ks_N_s_per_m", out["ks_N_s_per_m"],
                                             "N s/m")
        if out["gamma_m"] is not None:
            out["gamma_m"] = check_nonnegative("arc-yt.gamma_m", out["gamma_m"])
        out["gamma_d"] = check_nonnegative("arc-yt.gamma_d", out["gamma_d"], "N/m")
        out["d_max_N"] = check_nonnegative("arc-yt.d_max_N", out["d_max_N"], "N")
        out["lift_time_s"] = check_positive("arc-yt.lift_time_s", out["lift_time_s"], "s")
        b = out["mass_bounds_kg"]
        if b is not None:
            try:
                lo, hi = (float(v) for v in b)
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"arc-yt.mass_bounds_kg must be (low, high) in kg, got "
                                     f"{b!r}") from exc
            if not (0.0 < lo < hi < float("inf")):
                raise ParameterError(f"arc-yt.mass_bounds_kg must satisfy 0 < low < high "
                                     f"(finite), got {b!r}")
            out["mass_bounds_kg"] = (lo, hi)
        return out

    def gains(self, plant: PlantModel) -> dict[str, float]:
        """The gains for ``plant``: k1, k_s, gamma_m (its default resolved), gamma_d,
        K_I and the mass bounds.

        Parameters
        ----------
        plant : PlantModel
            The nominal plant (its mass resolves the defaults of ``gamma_m`` and the
            mass bounds).

        Returns
        -------
        dict of str to float
            ``k1`` [1/s], ``ks`` [N s/m], ``gamma_m`` [kg s^2/m^2], ``gamma_d`` [N/m],
            ``K_I`` [N/(m s)], ``m_min`` and ``m_max`` [kg].
        """
        ep = plant.params
        m, g = ep.mass_kg, ep.gravity_m_per_s2
        ks = self.params["ks_N_s_per_m"]
        gm = self.params["gamma_m"]
        gm = ks * ks / (4.0 * m * g * g) if gm is None else gm
        lo, hi = self.params["mass_bounds_kg"] or (0.5 * m, 2.0 * m)
        return {"k1": self.params["k1_per_s"], "ks": ks, "gamma_m": gm,
                "gamma_d": self.params["gamma_d"], "K_I": gm * g * g + self.params["gamma_d"],
                "m_min": lo, "m_max": hi}

    def linearise(self, plant, period_s=1e-4):
        ep = plant.params
        k = self.gains(plant)
        m = ep.mass_kg
        a, b, c = m * k["k1"] + k["ks"], k["ks"] * k["k1"] + k["K_I"], k["K_I"] * k["k1"]
        num, den = force_law_tf([a, b, c], [1.0, 0.0], plant)
        return num, den, ["estimates inside their bounds (projection inactive), m_hat at the "
                          "nominal mass, the planned lift finished"]

    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        ep = plant.params
        k = self.gains(plant)
        p = np.zeros(_NP)
        p[_G] = ep.gravity_m_per_s2
        p[_MMIN], p[_MMAX] = k["m_min"], k["m_max"]
        p[_DMAX] = self.params["d_max_N"]
        p[_GM], p[_GD] = k["gamma_m"], k["gamma_d"]
        p[_K1], p[_KS] = k["k1"], k["ks"]
        p[_TLIFT] = self.params["lift_time_s"]
        p[_KF] = ep.force_constant
        p[_T] = period_s
        return p

    def _init_values(self, plant, period_s, p):
        m = plant.params.mass_kg
        if not p[_MMIN] <= m <= p[_MMAX]:
            raise ParameterError(f"arc-yt.mass_bounds_kg ({p[_MMIN]:g}, {p[_MMAX]:g}) must hold "
                                 f"the nominal mass {m:g} kg")
        return np.array([m, 0.0, 0.0, 0.0, 0.0])
