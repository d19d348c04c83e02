"""The industrial current law with its signal chain: a low-pass filtered gap and the
magnet's velocity from a second-order observer, gains changeable during a run.

Per point, every controller period ``T``::

    g_f   <- a g_f + (1 - a) g_m                   a = exp(-T / tau_f)  (the gap LPF)
    i_ref  = i_0(x_ref) + k_p (g_f - x_ref) + k_d v_hat + k_a a_m
    [z_hat, v_hat] <- Phi [z_hat, v_hat] + Gamma [a_m, g_f]

The observer is the continuous second-order complementary filter ::

    z_hat' = v_hat + 2 zeta w0 (g_f - z_hat)
    v_hat' = a_m   + w0^2     (g_f - z_hat)

discretised exactly for inputs held over each period (``Phi``, ``Gamma`` from the
matrix exponential). With ``velocity_source="acceleration"`` ``a_m`` is the plant's
second measured channel, the magnet's absolute acceleration (an accelerometer:
:class:`maglev_control.guideway.GirderPlant` with ``second_channel="acceleration"``),
so ``v_hat`` is the absolute velocity above the observer's bandwidth and the gap rate
below it — the fusion used on EMS vehicles. With ``"gap"`` (any plant) ``a_m = 0`` and
``v_hat`` is the gap rate through the second-order filter ``w0^2 / (s^2 + 2 zeta w0 s +
w0^2)``.

Defaults: ``w0 = 400 pi`` rad/s, ``zeta = 0.707``, ``tau_f = 80 us`` (issue 13); the
first tick starts the filter and the observer at the measured gap with zero velocity
(no start transient). ``gain_changes``: up to four ``(t_s, k_p, k_d, k_a)``; from each
``t_s`` on those gains act, and no state (filter, observer) is reset.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..errors import ParameterError, check_finite
from ..plants import PlantModel
from ._base import Controller, row_indices
from ._registry import register_controller

__all__ = ["CurrentObserver", "observer_matrices"]

MAX_CHANGES = 4
# rows of p: the table, then the constants the law reads
PACKED_ROWS = (
    ("k_p_A_per_m", "A/m", "gap gain"), ("k_d_A_s_per_m", "A s/m", "velocity gain"),
    ("k_a_A_s2_per_m", "A s^2/m", "acceleration gain"),
    ("i0_per_gap_A_per_m", "A/m", "sqrt(m g / k_F): i_0 = x_ref * this"),
    ("alpha", "", "gap low-pass: exp(-T / tau_f)"),
    ("phi00", "", "observer Phi[0][0]"), ("phi01", "s", "Phi[0][1]"),
    ("phi10", "1/s", "Phi[1][0]"), ("phi11", "", "Phi[1][1]"),
    ("gamma_a0", "s^2", "Gamma[0][0] (acceleration input)"), ("gamma_a1", "s", "Gamma[1][0]"),
    ("gamma_z0", "", "Gamma[0][1] (gap input)"), ("gamma_z1", "1/s", "Gamma[1][1]"),
    ("use_acceleration", "", "1: the second channel is the magnet's acceleration"),
    ("n_changes", "", "number of gain changes in use (0..4)"),
) + tuple((f"change{k}_{q}", u, f"gain change {k}: {q}") for k in range(MAX_CHANGES)
          for q, u in (("t_s", "s"), ("k_p", "A/m"), ("k_d", "A s/m"), ("k_a", "A s^2/m")))
(KP, KD, KA, I0M, ALPHA, F00, F01, F10, F11, GA0, GA1, GZ0, GZ1, USEACC, NCH, CH0) = row_indices(
    PACKED_ROWS, "k_p_A_per_m", "k_d_A_s_per_m", "k_a_A_s2_per_m", "i0_per_gap_A_per_m",
    "alpha", "phi00", "phi01", "phi10", "phi11", "gamma_a0", "gamma_a1", "gamma_z0", "gamma_z1",
    "use_acceleration", "n_changes", "change0_t_s", partial=True)
# CH0: then MAX_CHANGES x (t, k_p, k_d, k_a)
N_PARAMS = len(PACKED_ROWS)
assert N_PARAMS == CH0 + 4 * MAX_CHANGES


@njit(cache=True, error_model="numpy", inline="always")
def current_observer_kernel(p, s, sig, t, y, ref, cmd):
    """State rows: filtered gap, z_hat, v_hat, started (0 / 1). Signals: the filtered
    gap, v_hat, the acting k_p."""
    for r in range(cmd.shape[0]):
        g = y[0, r]
        acc = p[USEACC, r] * y[1, r]
        if s[3, r] == 0.0:
            s[0, r] = g
            s[1, r] = g
            s[2, r] = 0.0
            s[3, r] = 1.0
        else:
            a = p[ALPHA, r]
            s[0, r] = a * s[0, r] + (1.0 - a) * g
        gf = s[0, r]
        kp = p[KP, r]
        kd = p[KD, r]
        ka = p[KA, r]
        for k in range(int(p[NCH, r])):
            if t >= p[CH0 + 4 * k, r]:
                kp = p[CH0 + 4 * k + 1, r]
                kd = p[CH0 + 4 * k + 2, r]
                ka = p[CH0 + 4 * k + 3, r]
        vh = s[2, r]
        cmd[r] = ref[r] * p[I0M, r] + kp * (gf - ref[r]) + kd * vh + ka * acc
        zh = s[1, r]
        s[1, r] = p[F00, r] * zh + p[F01, r] * vh + p[GA0, r] * acc + p[GZ0, r] * gf
        s[2, r] = p[F10, r] * zh + p[F11, r] * vh + p[GA1, r] * acc + p[GZ1, r] * gf
        sig[0, r] = gf
        sig[1, r] = vh
        sig[2, r] = kp


def observer_matrices(omega_rad_s: float, zeta: float, period_s: float):
    """``(Phi, Gamma)`` of the observer discretised for inputs ``[a_m, g_f]`` held over
    ``period_s``: ``x_{k+1} = Phi x_k + Gamma u_k``, ``x = [z_hat, v_hat]``.

    Parameters
    ----------
    omega_rad_s : float
        The observer's natural frequency [rad/s].
    zeta : float
        Its damping ratio [1].
    period_s : float
        Controller period [s] (zero-order hold of the inputs).

    Returns
    -------
    Phi, Gamma : numpy.ndarray
        The 2x2 transition and input matrices (exact, by the matrix exponential).
    """
    from scipy.linalg import expm

    l1, l2 = 2.0 * zeta * omega_rad_s, omega_rad_s ** 2
    M = np.zeros((4, 4))
    M[0:2, 0:2] = [[-l1, 1.0], [-l2, 0.0]]
    M[0:2, 2:4] = [[0.0, l1], [1.0, l2]]
    E = expm(M * period_s)
    return E[0:2, 0:2], E[0:2, 2:4]


@register_controller
class CurrentObserver(Controller):
    """The current law of EMS vehicles with its signal chain (module docs).

    Parameters
    ----------
    k_p_A_per_m, k_d_A_s_per_m : float
        Gap and velocity gains (Li et al. 2015: 5500 A/m, 50 A s/m).
    k_a_A_s2_per_m : float
        Acceleration gain [A s^2/m] (0).
    observer_omega_rad_s : float
        Observer bandwidth ``w0`` > 0 (400 pi).
    observer_zeta : float
        Its damping ratio, > 0 (0.707).
    gap_filter_s : float
        The gap low-pass filter's time constant, >= 0 (80 us; 0: none).
    velocity_source : "acceleration" or "gap"
        What the observer fuses with the gap: the plant's acceleration channel, or
        nothing (a second-order filtered gap rate; any plant). Default "gap": the
        channel every plant supplies; the vehicle–guideway runs name "acceleration".
    gain_changes : sequence of (t_s, k_p, k_d, k_a)
        Up to four gain sets taking over at their times (increasing), no state reset.
    """

    name = "current-observer"
    description = ("current law i0 + kp g_f + kd v_hat (+ ka a): gap LPF, second-order "
                   "velocity observer, gains changeable in a run")
    signal_names = ("gap_filtered_m", "velocity_estimate_m_s", "k_p_A_per_m")
    n_state = 4
    params_spec = {"k_p_A_per_m": 5500.0, "k_d_A_s_per_m": 50.0, "k_a_A_s2_per_m": 0.0,
                   "observer_omega_rad_s": 400.0 * math.pi, "observer_zeta": 0.707,
                   "gap_filter_s": 80e-6, "velocity_source": "gap", "gain_changes": ()}
    param_units = {"k_p_A_per_m": "A/m", "k_d_A_s_per_m": "A s/m", "k_a_A_s2_per_m": "A s^2/m",
                   "observer_omega_rad_s": "rad/s", "observer_zeta": "1", "gap_filter_s": "s",
                   "gain_changes": "(s, A/m, A s/m, A s^2/m) rows"}
    kernel = staticmethod(current_observer_kernel)
    packed_rows = PACKED_ROWS
    state_rows = (("gap_filtered_m", "m", "low-passed gap"), ("z_hat_m", "m", "observer gap"),
                  ("v_hat_m_s", "m/s", "observer velocity"),
                  ("started", "", "0 before the first tick, then 1"))

    def _validate(self, params):
        out = {}
        for k in ("k_p_A_per_m", "k_d_A_s_per_m", "k_a_A_s2_per_m"):
            out[k] = check_finite(f"current-observer.{k}", params[k])
        for k in ("observer_omega_rad_s", "observer_zeta"):
            v = check_finite(f"current-observer.{k}", params[k])
            if v <= 0.0:
                raise ParameterError(f"current-observer.{k} = {v!r} must be > 0")
            out[k] = v
        tf = check_finite("current-observer.gap_filter_s", params["gap_filter_s"])
        if tf < 0.0:
            raise ParameterError(f"current-observer.gap_filter_s = {tf!r} must be >= 0 s")
        out["gap_filter_s"] = tf
        src = params["velocity_source"]
        if src not in ("acceleration", "gap"):
            raise ParameterError(f"current-observer.velocity_source = {src!r} must be "
                                 f"'acceleration' or 'gap'")
        out["velocity_source"] = src
        changes = []
        try:
            raw = [tuple(float(x) for x in row) for row in params["gain_changes"]]
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"current-observer.gain_changes = {params['gain_changes']!r} "
                                 f"must be rows (t_s, k_p, k_d, k_a)") from exc
        if len(raw) > MAX_CHANGES:
            raise ParameterError(f"current-observer.gain_changes holds {len(raw)} rows; at "
                                 f"most {MAX_CHANGES}")
        for row in raw:
            if len(row) != 4 or not all(math.isfinite(x) for x in row) or row[0] < 0.0:
                raise ParameterError(f"current-observer.gain_changes row {row!r} must be "
                                     f"(t_s >= 0, k_p, k_d, k_a), finite")
            changes.append(row)
        if any(b[0] <= a[0] for a, b in zip(changes, changes[1:], strict=False)):
            raise ParameterError(f"current-observer.gain_changes times {[c[0] for c in changes]}"
                                 f" must increase")
        out["gain_changes"] = tuple(changes)
        return out

    @property
    def second_channel(self) -> str | None:
        return "acceleration" if self.params["velocity_source"] == "acceleration" else None

    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        ep = plant.params
        q = self.params
        p = np.zeros(N_PARAMS)
        p[KP], p[KD], p[KA] = q["k_p_A_per_m"], q["k_d_A_s_per_m"], q["k_a_A_s2_per_m"]
        p[I0M] = math.sqrt(ep.mass_kg * ep.gravity_m_per_s2 / ep.force_constant)
        tf = q["gap_filter_s"]
        p[ALPHA] = math.exp(-period_s / tf) if tf > 0.0 else 0.0
        F, Gm = observer_matrices(q["observer_omega_rad_s"], q["observer_zeta"], period_s)
        p[F00], p[F01], p[F10], p[F11] = F.ravel()
        p[GA0], p[GA1] = Gm[:, 0]
        p[GZ0], p[GZ1] = Gm[:, 1]
        p[USEACC] = 1.0 if q["velocity_source"] == "acceleration" else 0.0
        p[NCH] = len(q["gain_changes"])
        for k, row in enumerate(q["gain_changes"]):
            p[CH0 + 4 * k:CH0 + 4 * k + 4] = row
        return p
