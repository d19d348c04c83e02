"""The paper's adaptive robust controller (ARC), Eq. 24-25, in two named variants.

Both work in the gain units of the design (:mod:`maglev_control.design`; mm by
default): ``E = (x - x_d, v) / l`` with ``l`` = 1 mm, the sliding variable
``s = B^T P E`` from the delay-Riccati solution ``P`` of Eq. 21, and the adaptive
gain ``eta_hat`` [N].

``arc-paper`` — Eq. 24 and Eq. 25 as printed::

    F = K2 X - K1 X_d - K3 sigma + eta_hat sgn(s)         [N]
    d eta_hat / dt = xi |s|,  eta_hat(0) = eta0 (default 0)

with the physical constraint ``F >= 0`` and the current from Eq. 12 with the
measured gap. ``X`` is the absolute state in the design units, so at the target
``K2 X_d = 301 N`` and the rest of the weight (680 N) is left to ``eta_hat sgn(s)``.

``arc`` — the same idea built the way a careful engineer would (each deviation a
parameter):

* ``feedforward=True``: nominal weight ``m_hat g`` instead of ``K2 X_d``
  (``F = m_hat g + K2 E + ...``), so the switching term only has to cover the
  uncertainty, as the adaptive-robust argument intends;
* ``switching="sat"`` with ``boundary_layer`` phi: ``sat(s/phi)`` instead of sgn
  (no chattering); ``"tanh"`` and ``"sgn"`` reachable;
* ``leakage_per_s`` lambda and ``eta_max_N``: ``d eta_hat/dt = xi |s| - lambda eta_hat``
  projected onto ``[0, eta_max]``, so noise cannot make the gain drift without bound;
* the reference terms ``K1 X_d + K3 sigma`` (0.039 N with the paper's values) are
  kept only with ``reference_terms=True``.

The adaptive law is integrated with explicit Euler at the controller rate.
Exposed signals: ``eta_hat_N``, ``s``, ``force_cmd_N``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ..design import PAPER_K2, PAPER_K3, PAPER_SIGMA, PAPER_XI, ArcDesign, design_arc
from ..errors import ParameterError, check_nonnegative, check_positive
from ..plant import PlantModel
from ._common import SWITCH_CODES, force_to_current, switch_fn
from .base import Controller, force_law_tf

__all__ = ["ARC", "ARCPaper"]

# packed parameter rows
_L, _PB0, _PB1, _K20, _K21, _BIAS, _XI, _LEAK, _ETAMAX, _PHI, _KIND, _KF, _T, _ABS = range(14)
_NP = 14


@njit(cache=True, error_model="numpy", inline="always")
def arc_kernel(p, s, sig, t, y_gap, y_vel, y_cur, ref, cmd):
    """Rows of p: see ``_L`` ...; state row 0: eta_hat [N]."""
    for r in range(cmd.shape[0]):
        inv_l = 1.0 / p[_L, r]
        e = (y_gap[r] - ref[r]) * inv_l
        ed = y_vel[r] * inv_l
        sv = p[_PB0, r] * e + p[_PB1, r] * ed
        eta = s[0, r]
        # K2 X (absolute, paper) or K2 E (error, arc): X = E + X_d
        xk = e + p[_ABS, r] * ref[r] * inv_l
        force = p[_BIAS, r] + p[_K20, r] * xk + p[_K21, r] * ed \
            + eta * switch_fn(int(p[_KIND, r]), sv, p[_PHI, r])
        eta_new = eta + p[_T, r] * (p[_XI, r] * abs(sv) - p[_LEAK, r] * eta)
        s[0, r] = min(max(eta_new, 0.0), p[_ETAMAX, r])
        sig[0, r] = eta
        sig[1, r] = sv
        sig[2, r] = force
        cmd[r] = force_to_current(force, y_gap[r], p[_KF, r])


class _ArcBase(Controller):
    signal_names = ("eta_hat_N", "s", "force_cmd_N")
    n_state = 1
    kernel_id = 2
    kernel = staticmethod(arc_kernel)
    absolute_state = 0.0

    def _validate(self, params: dict[str, Any]) -> dict[str, Any]:
        out = dict(params)
        for k in ("K2", "K3", "sigma"):
            a = np.asarray(out[k], dtype=float).reshape(-1)
            if a.shape != (2,) or not np.all(np.isfinite(a)):
                raise ParameterError(f"{self.name}.{k} must be 2 finite numbers, got {out[k]!r}")
            out[k] = tuple(a.tolist())
        if out["K2"][0] <= 0 or out["K2"][1] <= 0:
            raise ParameterError(f"{self.name}.K2 must be positive, got {out['K2']}")
        for k in ("Q", "J"):
            if out[k] is not None:
                m = np.asarray(out[k], dtype=float)
                if m.shape != (2, 2):
                    raise ParameterError(f"{self.name}.{k} must be 2x2, got shape {m.shape}")
                out[k] = tuple(tuple(row) for row in m.tolist())
        if out["A2"] is not None and out["A2"] != "plant":
            m = np.asarray(out["A2"], dtype=float)
            if m.shape != (2, 2):
                raise ParameterError(f"{self.name}.A2 must be 2x2 or 'plant', got {out['A2']!r}")
            out["A2"] = tuple(tuple(row) for row in m.tolist())
        out["xi"] = check_positive(f"{self.name}.xi", out["xi"])
        out["eta0_N"] = check_nonnegative(f"{self.name}.eta0_N", out["eta0_N"], "N")
        if out["units"] not in ("mm", "si"):
            raise ParameterError(f"{self.name}.units must be 'mm' or 'si', got {out['units']!r}")
        return out

    def design(self, plant: PlantModel | None = None) -> ArcDesign:
        """The Riccati design (Eq. 21) for ``plant`` (nominal mass; A2 from the plant
        when ``A2="plant"``)."""
        plant = PlantModel() if plant is None else plant
        a2 = self.params["A2"]
        if a2 == "plant":
            a2 = plant.state_delay.matrix if plant.state_delay.is_active else None
        return design_arc(mass_kg=plant.params.mass_kg, K2=self.params["K2"], A2=a2,
                          Q=self.params["Q"], J=self.params["J"], units=self.params["units"],
                          K3=self.params["K3"], sigma=self.params["sigma"])

    def _pack_common(self, plant: PlantModel, period_s: float, bias: float, leak: float,
                     eta_max: float, phi: float, kind: int) -> np.ndarray:
        d = self.design(plant)
        p = np.zeros(_NP)
        p[_L] = d.length_scale
        p[_PB0], p[_PB1] = d.pb
        p[_K20], p[_K21] = d.K2
        p[_BIAS] = bias
        p[_XI] = self.params["xi"]
        p[_LEAK] = leak
        p[_ETAMAX] = eta_max
        p[_PHI] = phi
        p[_KIND] = kind
        p[_KF] = plant.params.force_constant
        p[_T] = period_s
        p[_ABS] = self.absolute_state
        return p

    def _init_values(self, plant, period_s, p):
        return np.array([self.params["eta0_N"]])

    def _reference_bias(self, plant: PlantModel) -> float:
        d = self.design(plant)
        l = d.length_scale
        xd = np.array([plant.params.target_gap_m / l, 0.0])
        return float(-(d.K1 @ xd) - (d.K3 @ d.sigma))


_COMMON_SPEC = {"K2": PAPER_K2, "K3": PAPER_K3, "sigma": PAPER_SIGMA, "xi": PAPER_XI,
                "Q": None, "J": None, "A2": "plant", "units": "mm", "eta0_N": 0.0}


class ARCPaper(_ArcBase):
    """Eq. 24 with sgn and the adaptive law Eq. 25 exactly as printed (plus F >= 0).

    Parameters
    ----------
    K2 : (2,)
        Linear gains, default the paper's [35.4, 8.12] (N/mm, N s/mm with units="mm").
    K3, sigma : (2,)
        Reference-model gain [0.065, 0.0971] and signal [0.6, 0]; K1 = 0.
    xi : float
        Adaptive factor, default 66.72.
    Q, J : 2x2 or None
        Riccati weights (not given in the paper; default identity).
    A2 : 2x2, "plant" or None
        Delayed-state matrix used in Eq. 21 (default: the plant's, else zero).
    units : {"mm", "si"}
        Gain units (see :mod:`maglev_control.design`).
    eta0_N : float
        Initial adaptive gain [N] (default 0).
    """

    name = "arc-paper"
    description = "the paper's adaptive robust controller, Eq. 24-25 as printed (sgn)"
    params_spec = dict(_COMMON_SPEC)
    absolute_state = 1.0

    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        return self._pack_common(plant, period_s, bias=self._reference_bias(plant), leak=0.0,
                                 eta_max=1e300, phi=1.0, kind=SWITCH_CODES["sgn"])


class ARC(_ArcBase):
    """The adaptive robust controller as a careful engineer builds it (default ``arc``).

    Parameters (beyond those of :class:`ARCPaper`)
    ----------
    feedforward : bool
        Nominal weight m_hat g as feed-forward, linear part on the error (default True).
    switching : {"sat", "tanh", "sgn"}
        Switching function (default "sat").
    boundary_layer : float
        phi > 0 of sat(s/phi) / tanh(s/phi), in units of s (default 1.0: the
        switching term stays a small correction of the linear part).
    leakage_per_s : float
        lambda >= 0 of the leaky adaptive law [1/s] (default 0.2).
    eta_max_N : float
        Projection bound of eta_hat [N] (default 500).
    reference_terms : bool
        Keep -K1 X_d - K3 sigma (default False).
    """

    name = "arc"
    description = ("adaptive robust controller: feed-forward, boundary layer, leaky bounded "
                   "adaptation (deviations from Eq. 24-25 are parameters)")
    params_spec = dict(_COMMON_SPEC, feedforward=True, switching="sat", boundary_layer=1.0,
                       leakage_per_s=0.2, eta_max_N=500.0, reference_terms=False)

    def _validate(self, params):
        out = super()._validate(params)
        if out["switching"] not in SWITCH_CODES:
            raise ParameterError(f"arc.switching must be one of {tuple(SWITCH_CODES)}, "
                                 f"got {out['switching']!r}")
        out["boundary_layer"] = check_positive("arc.boundary_layer", out["boundary_layer"])
        out["leakage_per_s"] = check_nonnegative("arc.leakage_per_s", out["leakage_per_s"],
                                                 "1/s")
        out["eta_max_N"] = check_positive("arc.eta_max_N", out["eta_max_N"], "N")
        out["feedforward"] = bool(out["feedforward"])
        out["reference_terms"] = bool(out["reference_terms"])
        if out["eta0_N"] > out["eta_max_N"]:
            raise ParameterError(f"arc.eta0_N ({out['eta0_N']}) must be <= eta_max_N "
                                 f"({out['eta_max_N']})")
        return out

    @property
    def absolute_state(self) -> float:  # type: ignore[override]
        return 0.0 if self.params["feedforward"] else 1.0

    def linearise(self, plant, period_s=1e-4, eta_hat_N: float | None = None):
        """Linear part about the target with the adaptive gain frozen at ``eta_hat_N``
        (default its equilibrium 0: with leakage and no disturbance it decays to 0)."""
        from ..errors import ConfigurationError

        if not self.params["feedforward"]:
            raise ConfigurationError("arc without feed-forward holds the weight with its "
                                     "switching term: no linearisation about the target")
        d = self.design(plant)
        ell = d.length_scale
        eta = 0.0 if eta_hat_N is None else float(eta_hat_N)
        sw = self.params["switching"]
        slope = 0.0 if sw == "sgn" else 1.0 / self.params["boundary_layer"]
        gain = eta * slope
        Fn = np.array([d.K2[1] + gain * d.pb[1], d.K2[0] + gain * d.pb[0]]) / ell
        notes = [f"adaptive gain frozen at eta_hat = {eta:g} N"]
        if sw == "sgn":
            notes.append("sgn switching term left out (not linearisable)")
        num, den = force_law_tf(Fn, [1.0], plant)
        return num, den, notes

    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        bias = plant.params.weight_N if self.params["feedforward"] else 0.0
        if self.params["reference_terms"]:
            bias += self._reference_bias(plant)
        return self._pack_common(plant, period_s, bias=bias, leak=self.params["leakage_per_s"],
                                 eta_max=self.params["eta_max_N"],
                                 phi=self.params["boundary_layer"],
                                 kind=SWITCH_CODES[self.params["switching"]])
