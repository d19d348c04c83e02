"""Track irregularity: the German vertical spectrum and seeded random-phase profiles.

The spectrum of the vertical profile (the "German" track spectrum, as used for maglev
guideways)::

    S(Omega) = A_v Omega_c^2 / ((Omega^2 + Omega_r^2)(Omega^2 + Omega_c^2))  [m^2/(rad/m)]

with ``Omega_c = 0.8246 rad/m``, ``Omega_r = 0.0206 rad/m`` and ``A_v = 4.032e-7 m rad``
(low interference) or ``1.080e-6 m rad`` (high). The corner ``Omega_r`` sets the
low-wavenumber plateau ``S(0) = A_v / Omega_r^2``; public implementations that swap
the two corners or the two classes are caught by this module's tests.

A profile is a sum of cosines ``r(x) = sum_k a_k cos(Omega_k x + phi_k)`` over a band,
the phases drawn from a seed. Two amplitude rules, a named choice:

* ``"bin-integral"`` (default): ``a_k = sqrt(2 int_bin S dOmega)``, the spectrum's
  closed-form integral over the component's bin: the band's power is the spectrum's
  exactly;
* ``"point"``: ``a_k = sqrt(2 S(Omega_k) dOmega)`` at the bin's lower edge — what
  common implementations do on the record's harmonics; it overweights the steep low
  end (by 1.2 % in r.m.s. for the 1-80 Hz band at 500 km/h, see :func:`for_speed`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, check_positive

__all__ = ["OMEGA_C", "OMEGA_R", "A_V", "german_psd", "german_band_power", "Profile",
           "synthesize", "for_speed"]

OMEGA_C = 0.8246  # rad/m
OMEGA_R = 0.0206  # rad/m
#: roughness coefficient A_v [m rad] of the two interference classes
A_V = {"low": 4.032e-7, "high": 1.080e-6}


def _level(level) -> float:
    if isinstance(level, str):
        if level not in A_V:
            raise ParameterError(f"level = {level!r} must be 'low', 'high' or A_v in m rad")
        return A_V[level]
    return check_positive("level (A_v)", level, "m rad")


def german_psd(omega_rad_m, level="low") -> np.ndarray:
    """``S(Omega)`` [m^2/(rad/m)] at wavenumbers ``omega_rad_m`` (one-sided).

    Parameters
    ----------
    omega_rad_m : float or array_like
        Wavenumbers ``Omega`` [rad/m].
    level : {"low", "high"} or float
        The interference class, or ``A_v`` itself [m rad], > 0 (default ``"low"``).

    Returns
    -------
    ndarray
        The spectral density [m^2/(rad/m)], shaped as ``omega_rad_m``.
    """
    a = _level(level)
    w2 = np.asarray(omega_rad_m, float) ** 2
    return a * OMEGA_C ** 2 / ((w2 + OMEGA_R ** 2) * (w2 + OMEGA_C ** 2))


def _antiderivative(w, a):
    k = a * OMEGA_C ** 2 / (OMEGA_C ** 2 - OMEGA_R ** 2)
    return k * (np.arctan(w / OMEGA_R) / OMEGA_R - np.arctan(w / OMEGA_C) / OMEGA_C)


def german_band_power(lo_rad_m, hi_rad_m, level="low") -> np.ndarray:
    """``int_lo^hi S dOmega`` [m^2] in closed form (partial fractions).

    Parameters
    ----------
    lo_rad_m : float or array_like
        Lower band edge [rad/m].
    hi_rad_m : float or array_like
        Upper band edge [rad/m] (broadcast against ``lo_rad_m``).
    level : {"low", "high"} or float
        The interference class, or ``A_v`` itself [m rad], > 0 (default ``"low"``).

    Returns
    -------
    ndarray
        The band's power, the profile's variance from that band [m^2].
    """
    a = _level(level)
    return _antiderivative(np.asarray(hi_rad_m, float), a) - _antiderivative(
        np.asarray(lo_rad_m, float), a)


@dataclass(frozen=True)
class Profile:
    """A synthesised profile ``r(x) = sum_k a_k cos(Omega_k x + phi_k)`` [m]: evaluate
    it with :meth:`at`, its slope with :meth:`slope` (``r'(x)``; ``dr/dt = v r'``).

    Parameters
    ----------
    wavenumbers_rad_m : ndarray
        The components' wavenumbers ``Omega_k`` [rad/m].
    amplitudes_m : ndarray
        Their amplitudes ``a_k`` [m], one per wavenumber.
    phases_rad : ndarray
        Their phases ``phi_k`` [rad], one per wavenumber.
    description : str
        What the profile is (default ``""``).
    """

    wavenumbers_rad_m: np.ndarray
    amplitudes_m: np.ndarray
    phases_rad: np.ndarray
    description: str = ""

    def at(self, x_m) -> np.ndarray:
        """The profile ``r(x)`` at positions ``x_m``.

        Parameters
        ----------
        x_m : float or array_like
            Positions along the track [m].

        Returns
        -------
        ndarray
            The profile [m], shaped as ``x_m``.
        """
        x = np.asarray(x_m, float)
        out = np.zeros(x.shape)
        for w, a, p in zip(self.wavenumbers_rad_m, self.amplitudes_m, self.phases_rad,
                           strict=True):
            out += a * np.cos(w * x + p)
        return out

    def slope(self, x_m) -> np.ndarray:
        """The profile's slope ``r'(x)`` at positions ``x_m``.

        Parameters
        ----------
        x_m : float or array_like
            Positions along the track [m].

        Returns
        -------
        ndarray
            The slope ``dr/dx`` [m/m], shaped as ``x_m``.
        """
        x = np.asarray(x_m, float)
        out = np.zeros(x.shape)
        for w, a, p in zip(self.wavenumbers_rad_m, self.amplitudes_m, self.phases_rad,
                           strict=True):
            out -= a * w * np.sin(w * x + p)
        return out

    @property
    def rms_m(self) -> float:
        """The r.m.s. [m] over a record on which every component is periodic (the sum of
        the components' mean squares)."""
        return float(math.sqrt(0.5 * np.sum(self.amplitudes_m ** 2)))


def synthesize(lo_rad_m: float, hi_rad_m: float, d_omega_rad_m: float, *, level="low",
               scale: float = 1.0, seed: int = 0, amplitudes: str = "bin-integral"
               ) -> Profile:
    """A seeded profile with components at ``lo, lo + dOmega, ...`` up to ``hi``
    (inclusive within rounding), each standing for the bin ``[Omega_k, Omega_k +
    dOmega)``.

    Parameters
    ----------
    lo_rad_m : float
        Lowest wavenumber [rad/m], > 0.
    hi_rad_m : float
        Highest wavenumber [rad/m], > ``lo_rad_m``.
    d_omega_rad_m : float
        Spacing of the components ``dOmega`` [rad/m], > 0 (at most 200000 components).
    level : {"low", "high"} or float
        The interference class, or ``A_v`` itself [m rad], > 0 (default ``"low"``).
    scale : float
        Multiplies the amplitudes, > 0 (default 1; 0.62: 0.62 of the spectrum's
        amplitude, i.e. 0.384 of its power).
    seed : int
        Seed of the random phases (uniform in ``[0, 2 pi)``), an integer >= 0 (default 0).
    amplitudes : {"bin-integral", "point"}
        The amplitude rule (module docs; default ``"bin-integral"``).

    Returns
    -------
    Profile
        The components, with a description of how they were drawn.

    Raises
    ------
    ParameterError
        For a value out of its range or too many components.
    """
    check_positive("lo_rad_m", lo_rad_m, "rad/m")
    check_positive("d_omega_rad_m", d_omega_rad_m, "rad/m")
    if not hi_rad_m > lo_rad_m:
        raise ParameterError(f"hi_rad_m = {hi_rad_m!r} must exceed lo_rad_m = {lo_rad_m!r}")
    check_positive("scale", scale)
    if amplitudes not in ("bin-integral", "point"):
        raise ParameterError(f"amplitudes = {amplitudes!r} must be 'bin-integral' or 'point'")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ParameterError(f"seed must be an integer >= 0, got {seed!r}")
    n = int(math.floor((hi_rad_m - lo_rad_m) / d_omega_rad_m * (1 + 1e-12))) + 1
    if n > 200_000:
        raise ParameterError(f"{n} components: widen d_omega_rad_m (at most 200000)")
    w = lo_rad_m + d_omega_rad_m * np.arange(n)
    if amplitudes == "bin-integral":
        power = german_band_power(w, w + d_omega_rad_m, level)
    else:
        power = german_psd(w, level) * d_omega_rad_m
    a = scale * np.sqrt(2.0 * power)
    phases = np.random.default_rng([int(seed), 13]).uniform(0.0, 2.0 * math.pi, n)
    return Profile(w, a, phases, description=(
        f"German vertical spectrum, A_v = {_level(level):g} m rad, x{scale:g} amplitude, "
        f"{n} components {lo_rad_m:.4g}..{w[-1]:.4g} rad/m, amplitudes {amplitudes!r}, "
        f"seed {seed}"))


def for_speed(speed_m_s: float, duration_s: float, band_Hz=(1.0, 80.0), **kw) -> Profile:
    """The profile a point moving at ``speed_m_s`` sees over ``duration_s`` in the
    temporal band ``band_Hz``: components on the record's harmonics (spacing
    ``1 / duration_s`` Hz, so every component is periodic on the record).

    For 20 s at 500 km/h, 1-80 Hz, ``scale=0.62`` of the low spectrum: 1.73286 mm r.m.s.
    with ``amplitudes="point"`` (a public implementation's figure, reproduced), and
    1.71205 mm with the default ``"bin-integral"`` — the spectrum's own integral over
    the band (the last component stands for its bin, so the band ends at 80.05 Hz); the
    1.2 % is the point rule's overweight of the 1/Omega^2 low end.

    Parameters
    ----------
    speed_m_s : float
        The point's speed [m/s], > 0.
    duration_s : float
        The record's length [s], > 0.
    band_Hz : tuple of float
        The temporal band ``(f_lo, f_hi)`` [Hz], ``0 < f_lo < f_hi`` (default
        ``(1.0, 80.0)``).
    **kw
        Passed on to :func:`synthesize`: ``level``, ``scale``, ``seed``, ``amplitudes``.

    Returns
    -------
    Profile
        Components at wavenumbers ``2 pi f / speed_m_s`` [rad/m].
    """
    check_positive("speed_m_s", speed_m_s, "m/s")
    check_positive("duration_s", duration_s, "s")
    f_lo, f_hi = band_Hz
    check_positive("band_Hz[0]", f_lo, "Hz")
    to_w = 2.0 * math.pi / speed_m_s
    return synthesize(f_lo * to_w, f_hi * to_w, to_w / duration_s, **kw)
