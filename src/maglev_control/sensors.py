"""The measurement path's sensors: Gaussian noise and quantisation.

The gap comes from an eddy-current sensor, the velocity from the sensor
electronics (differentiation/observer), the current from a Hall sensor. Each
channel gets zero-mean Gaussian noise of the given standard deviation and is
then quantised to the given step (0: off). The noise is a pure function of the
run's seed and the tick index (see ``_rng``), so equal seeds give identical runs.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .errors import check_nonnegative

__all__ = ["SensorModel"]


@dataclass(frozen=True)
class SensorModel:
    """Noise standard deviations and quantisation steps of the three channels.

    Parameters
    ----------
    gap_noise_m, velocity_noise_m_s, current_noise_A : float
        Standard deviation of the noise [m], [m/s], [A]; >= 0.
    gap_step_m, velocity_step_m_s, current_step_A : float
        Quantisation step [m], [m/s], [A]; >= 0 (0: no quantisation).

    Examples
    --------
    >>> SensorModel(gap_noise_m=1e-5).is_ideal
    False
    """

    gap_noise_m: float = 0.0
    velocity_noise_m_s: float = 0.0
    current_noise_A: float = 0.0
    gap_step_m: float = 0.0
    velocity_step_m_s: float = 0.0
    current_step_A: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            check_nonnegative(f"SensorModel.{f.name}", getattr(self, f.name))

    @property
    def is_ideal(self) -> bool:
        """True when no channel has noise or quantisation."""
        return all(getattr(self, f.name) == 0.0 for f in fields(self))

    def pack(self) -> np.ndarray:
        """``(sd_gap, sd_vel, sd_cur, q_gap, q_vel, q_cur)`` for the kernel.

        Returns
        -------
        numpy.ndarray, shape (6,)
            Noise standard deviations and quantisation steps, in the order of the
            fields ([m], [m/s], [A]).
        """
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=float)
