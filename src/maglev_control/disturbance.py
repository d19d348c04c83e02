"""External disturbances acting on the levitated magnet.

The family covers the paper's lumped disturbance ``n_u = e^(-0.5 t) sin(t)``
(Section 5), a step force and a step in the levitated mass (passengers boarding),
which is the physically meaningful form of the paper's mass uncertainty ``dm``
(Eq. 13).

A disturbance force is positive *downwards*, i.e. in the direction that opens
the air gap, like gravity in Eq. 9.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .errors import check_finite, check_nonnegative

__all__ = ["Disturbance"]


@dataclass(frozen=True)
class Disturbance:
    """Disturbance ``f_d(t)`` and mass step acting on the magnet.

    ``f_d(t) = A e^(-a t) sin(w t + phi) + F_step [t >= t_step]`` in newtons, and the
    levitated mass grows by ``mass_step_kg`` at ``mass_step_time_s``.

    Parameters
    ----------
    amplitude_N : float
        ``A``, amplitude of the damped sine [N].
    decay_per_s : float
        ``a`` >= 0, its decay rate [1/s].
    angular_frequency_rad_s : float
        ``w``, its angular frequency [rad/s].
    phase_rad : float
        ``phi``, its phase [rad].
    step_force_N : float
        ``F_step``, a step force [N] (positive opens the gap).
    step_time_s : float
        Time of the step force [s], >= 0.
    mass_step_kg : float
        Extra levitated mass added at ``mass_step_time_s`` [kg]; may be negative
        (unloading) but the total mass must stay positive (checked by the plant).
    mass_step_time_s : float
        Time of the mass step [s], >= 0.

    Examples
    --------
    >>> d = Disturbance.paper()
    >>> round(float(d.force(np.pi / 2)), 4)
    0.4559
    """

    amplitude_N: float = 0.0
    decay_per_s: float = 0.0
    angular_frequency_rad_s: float = 0.0
    phase_rad: float = 0.0
    step_force_N: float = 0.0
    step_time_s: float = 0.0
    mass_step_kg: float = 0.0
    mass_step_time_s: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            check_finite(f"Disturbance.{f.name}", getattr(self, f.name))
        for name in ("decay_per_s", "step_time_s", "mass_step_time_s"):
            check_nonnegative(f"Disturbance.{name}", getattr(self, name))

    @classmethod
    def none(cls) -> Disturbance:
        """No disturbance.

        Returns
        -------
        Disturbance
            A disturbance with every part zero.
        """
        return cls()

    @classmethod
    def paper(cls, scale: float = 1.0) -> Disturbance:
        """The paper's ``n_u = scale * e^(-0.5 t) sin(t)`` [N] (Section 5).

        Taken literally (``scale = 1``) it peaks at 0.514 N (at ``t = atan 2``), i.e.
        0.05 % of the 981 N weight of the 100 kg magnet.

        Parameters
        ----------
        scale : float, optional
            Amplitude ``A`` of the damped sine [N]; default 1 (the paper's).

        Returns
        -------
        Disturbance
            The damped sine with ``a = 0.5`` 1/s and ``w = 1`` rad/s.
        """
        return cls(amplitude_N=float(scale), decay_per_s=0.5, angular_frequency_rad_s=1.0)

    @property
    def is_active(self) -> bool:
        """True when any part of the disturbance is non-zero."""
        return self.amplitude_N != 0.0 or self.step_force_N != 0.0 or self.mass_step_kg != 0.0

    def force(self, t: np.ndarray | float) -> np.ndarray:
        """Disturbance force ``f_d(t)`` [N] at times ``t`` [s].

        Parameters
        ----------
        t : float or numpy.ndarray
            Time(s) [s].

        Returns
        -------
        numpy.ndarray
            Force [N], positive downwards (opening the gap), shaped like ``t``.
        """
        t = np.asarray(t, dtype=float)
        out = self.amplitude_N * np.exp(-self.decay_per_s * t) * np.sin(
            self.angular_frequency_rad_s * t + self.phase_rad
        )
        return out + np.where(t >= self.step_time_s, self.step_force_N, 0.0)

    def mass_change(self, t: np.ndarray | float) -> np.ndarray:
        """Extra levitated mass [kg] at times ``t`` [s].

        Parameters
        ----------
        t : float or numpy.ndarray
            Time(s) [s].

        Returns
        -------
        numpy.ndarray
            ``mass_step_kg`` from ``mass_step_time_s`` on, else 0 [kg], shaped like ``t``.
        """
        t = np.asarray(t, dtype=float)
        return np.where(t >= self.mass_step_time_s, self.mass_step_kg, 0.0)
