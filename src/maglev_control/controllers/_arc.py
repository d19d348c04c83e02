"""The paper's adaptive robust controller (ARC), Eq. 24-25: the law both variants share.

The variants are one file each: :mod:`.arc_paper` (``arc-paper``) and :mod:`.arc` (``arc``).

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
Exposed signals: ``eta_hat_N``, ``sliding_variable`` (s), ``force_cmd_N``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ..design import PAPER_K2, PAPER_K3, PAPER_SIGMA, PAPER_XI, ArcDesign, design_arc
from ..errors import ParameterError, check_nonnegative, check_positive
from ..plants import PlantModel
from ..plants._magnet import force_to_current
from ._base import Controller, row_indices
from ._common import switch_fn

__all__ = ["arc_kernel", "ArcBase", "COMMON_SPEC"]

# packed parameter rows: the table, then the constants the law reads
PACKED_ROWS = (("length_unit_m", "m", "the design's length unit l"),
               ("pb0", "1/unit", "(B^T P)_1: s = pb0 e + pb1 de/dt"),
               ("pb1", "s/unit", "(B^T P)_2"),
               ("k2_gap", "N/unit", "K2 on the gap"), ("k2_velocity", "N s/unit", "K2 on the"
                                                                              " velocity"),
               ("bias_N", "N", "m g (feed-forward) or -K1 X_d - K3 sigma"),
               ("xi", "N/(unit s)", "adaptation gain"),
               ("leakage_per_s", "1/s", "leakage lambda of the adaptive law"),
               ("eta_max_N", "N", "upper bound of eta_hat"),
               ("boundary_layer", "", "phi of sat/tanh"),
               ("switching_kind", "", "0 sgn, 1 sat, 2 tanh"),
               ("force_constant", "N m^2/A^2", "k_F of Eq. 12"),
               ("period_s", "s", "controller period (explicit Euler of eta_hat)"),
               ("absolute_state", "", "1: K2 acts on the absolute state X (arc-paper)"))
(_L, _PB0, _PB1, _K20, _K21, _BIAS, _XI, _LEAK, _ETAMAX, _PHI, _KIND, _KF, _T, _ABS) = row_indices(
    PACKED_ROWS, "length_unit_m", "pb0", "pb1", "k2_gap", "k2_velocity", "bias_N", "xi",
    "leakage_per_s", "eta_max_N", "boundary_layer", "switching_kind", "force_constant",
    "period_s", "absolute_state")
_NP = len(PACKED_ROWS)


@njit(cache=True, error_model="numpy", inline="always")
def arc_kernel(p, s, sig, t, y, ref, cmd):
    """Rows of p: see ``_L`` ...; state row 0: eta_hat [N]."""
    for r in range(cmd.shape[0]):
        inv_l = 1.0 / p[_L, r]
        e = (y[0, r] - ref[r]) * inv_l
        ed = y[1, r] * inv_l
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
        cmd[r] = force_to_current(force, y[0, r], p[_KF, r])


class ArcBase(Controller):
    """What ``arc`` and ``arc-paper`` share: the law, the design, the packing."""

    signal_names = ("eta_hat_N", "sliding_variable", "force_cmd_N")
    n_state = 1
    kernel = staticmethod(arc_kernel)
    packed_rows = PACKED_ROWS
    state_rows = (("eta_hat_N", "N", "the adaptive gain"),)
    absolute_state = 0.0

    def parameter_units(self) -> dict[str, str]:
        """Units under ``units`` (the design's length unit l, 1 mm by default): the
        gains act on the normalised state ``E = (x - x_d, v) / l``.

        Returns
        -------
        dict of str to str
            Parameter name to unit (the adaptive law's ``xi`` per unit of s).
        """
        l = "mm" if self.params["units"] == "mm" else "m"
        out = {"K2": f"N/{l}, N s/{l}", "K3": "N", "sigma": "1", "xi": "N/(s unit of s)",
               "Q": "1", "J": "1", "A2": "1/s", "eta0_N": "N"}
        extra = {"boundary_layer": "unit of s", "leakage_per_s": "1/s", "eta_max_N": "N"}
        out.update({k: u for k, u in extra.items() if k in self.params_spec})
        return out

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


COMMON_SPEC = {"K2": PAPER_K2, "K3": PAPER_K3, "sigma": PAPER_SIGMA, "xi": PAPER_XI,
                "Q": None, "J": None, "A2": "plant", "units": "mm", "eta0_N": 0.0}
