"""``arc-paper``: Eq. 24 and Eq. 25 exactly as printed (see :mod:`._arc`)."""

from __future__ import annotations

import numpy as np

from ..plants import PlantModel
from ._arc import COMMON_SPEC, ArcBase
from ._common import SWITCH_CODES
from ._registry import register_controller

__all__ = ["ARCPaper"]


@register_controller
class ARCPaper(ArcBase):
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
    params_spec = dict(COMMON_SPEC)
    absolute_state = 1.0

    def _pack(self, plant: PlantModel, period_s: float) -> np.ndarray:
        return self._pack_common(plant, period_s, bias=self._reference_bias(plant), leak=0.0,
                                 eta_max=1e300, phi=1.0, kind=SWITCH_CODES["sgn"])
