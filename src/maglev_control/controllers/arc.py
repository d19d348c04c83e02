"""``arc``: the adaptive robust controller as a careful engineer builds it (see
:mod:`._arc`; each deviation from Eq. 24-25 is a parameter)."""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError, check_nonnegative, check_positive
from ..plants import PlantModel
from ._arc import COMMON_SPEC, ArcBase
from ._base import force_law_tf
from ._common import SWITCH_CODES
from ._registry import register_controller

__all__ = ["ARC"]


@register_controller
class ARC(ArcBase):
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
    params_spec = dict(COMMON_SPEC, feedforward=True, switching="sat", boundary_layer=1.0,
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
        (default its equilibrium 0: with leakage and no disturbance it decays to 0).

        Parameters
        ----------
        plant : PlantModel
            The plant whose equilibrium the law is linearised about.
        period_s : float
            Controller period [s] (unused: the linear model is continuous).
        eta_hat_N : float, optional
            The frozen adaptive gain [N] (default 0).

        Returns
        -------
        num, den : numpy.ndarray
            ``C(s)`` from the measured gap deviation [m] to the current command [A].
        notes : list of str
            What the linearisation left out (the frozen gain).
        """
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
