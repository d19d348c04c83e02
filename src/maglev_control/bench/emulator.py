"""The plant emulator: the compiled plant model advanced in real time.

The bench's plant node calls :meth:`PlantEmulator.advance_to` with the wall-clock
time; the emulator integrates the same right-hand side as the offline engine
(``_physics.rhs``, RK4 at ``dt_s``) with the coil-current command held constant
between calls, so a command that arrives takes effect at the next step boundary.
What the offline engine's history ring does (delayed reads, the ``A2 X(t - tau)``
term) has no place here: delays on the bench come from the message path.

Contacts end the run as offline (rail at ``rail_gap_m``; once lifted, the skids),
with the event time taken at the end of the step that crossed (at most ``dt_s``
late; the offline engine bisects inside the step). Before lift-off a touch of the
skids is an inelastic landing, as offline.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..engine import _layout as L
from ..engine._physics import rhs, skid_accel, stage_coeffs
from ..errors import ConfigurationError
from ..plant import PlantModel

__all__ = ["PlantEmulator"]

# emulator state vector slots
_T, _X, _V, _I, _FREE, _GMIN, _STATUS = range(7)


@njit(cache=True, error_model="numpy")
def _advance(model, p, st, icmd, n, dt):
    """``n`` RK4 steps of ``dt`` under the (clipped) command ``icmd``; updates ``st``.

    Returns the run status code (``_layout.ST_*``); a run that has ended stays put.
    """
    if st[_STATUS] != L.ST_COMPLETED:
        return int(st[_STATUS])
    xmin = p[L.XMIN]
    inv_t = 1.0 / p[L.TLAG]
    res = p[L.RES]
    kc = p[L.KC]
    umax = p[L.UMAX]
    inv_lc = 1.0 / p[L.LC]
    u = min(max(icmd, 0.0), p[L.IMAX])
    t, x, v, i, free, gmin = st[_T], st[_X], st[_V], st[_I], st[_FREE], st[_GMIN]
    if model == L.MODEL_CURRENT:
        i = u
    status = L.ST_COMPLETED
    h2 = 0.5 * dt
    s6 = dt / 6.0
    for _ in range(n):
        ge0, km0 = stage_coeffs(p, t)
        geh, kmh = stage_coeffs(p, t + h2)
        ge1, km1 = stage_coeffs(p, t + dt)
        if free == 0.0 and skid_accel(ge0, km0, xmin, x, i) < 0.0:
            free = 1.0
        a1, b1, c1 = rhs(model, ge0, km0, xmin, inv_t, res, kc, umax, inv_lc,
                         x, v, i, u, 0.0, 0.0, free, 1.0)
        a2, b2, c2 = rhs(model, geh, kmh, xmin, inv_t, res, kc, umax, inv_lc,
                         x + h2 * a1, v + h2 * b1, i + h2 * c1, u, 0.0, 0.0, free, 1.0)
        a3, b3, c3 = rhs(model, geh, kmh, xmin, inv_t, res, kc, umax, inv_lc,
                         x + h2 * a2, v + h2 * b2, i + h2 * c2, u, 0.0, 0.0, free, 1.0)
        a4, b4, c4 = rhs(model, ge1, km1, xmin, inv_t, res, kc, umax, inv_lc,
                         x + dt * a3, v + dt * b3, i + dt * c3, u, 0.0, 0.0, free, 1.0)
        xn = x + s6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        vn = v + s6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        inn = i + s6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
        t += dt
        if not (math.isfinite(xn) and math.isfinite(vn) and math.isfinite(inn)):
            status = L.ST_DIVERGED
            break
        gmin = min(gmin, xn)
        if free == 1.0 and xn >= p[L.SKID] and gmin >= p[L.LIFT] and xn > p[L.RAIL]:
            x, v, i, free = p[L.SKID], 0.0, inn, 0.0  # not lifted yet: rests again
            continue
        if xn <= p[L.RAIL]:
            x, v, i = p[L.RAIL], vn, inn
            status = L.ST_RAIL
            break
        if free == 1.0 and xn >= p[L.SKID]:
            x, v, i = p[L.SKID], vn, inn
            status = L.ST_SKID
            break
        x, v, i = xn, vn, inn
    st[_T], st[_X], st[_V], st[_I], st[_FREE], st[_GMIN] = t, x, v, i, free, gmin
    st[_STATUS] = status
    return status


class PlantEmulator:
    """One magnet advanced step by step (see module docs).

    Parameters
    ----------
    plant : PlantModel
        Any input model; the bench default is the chopper's first-order current
        loop (``input="current_lag"``). The ``A2 X(t - tau)`` term is rejected.
    dt_s : float
        RK4 step [s] (default 10 us, as offline).
    initial_state : (gap_m, velocity_m_s, current_A) or None
        Default: resting on the skids.
    """

    def __init__(self, plant: PlantModel, dt_s: float = 1e-5,
                 initial_state: np.ndarray | None = None) -> None:
        if plant.state_delay.is_active:
            raise ConfigurationError(
                "the bench plant has no A2 X(t - tau) term: on the bench the delay comes from "
                "the message path; use a plant without state_delay")
        if not (0.0 < dt_s <= 1e-3):
            raise ConfigurationError(f"bench dt_s must lie in (0, 1e-3] s, got {dt_s}")
        self.plant = plant
        self.dt_s = float(dt_s)
        self._p = plant.pack()
        self._model = plant.model_code
        x0 = plant.initial_state("skids") if initial_state is None else initial_state
        x0 = plant.check_initial_state(x0)
        free = 0.0 if (x0[0] >= plant.skid_gap_m and x0[1] == 0.0) else 1.0
        self._st = np.array([0.0, x0[0], x0[1], x0[2], free, x0[0], float(L.ST_COMPLETED)])
        self.command_A = 0.0
        self.steps = 0
        _advance(self._model, self._p, self._st.copy(), 0.0, 1, self.dt_s)  # compile/load

    @property
    def t(self) -> float:
        """Emulated time [s]."""
        return float(self._st[_T])

    @property
    def state(self) -> tuple[float, float, float]:
        """``(gap_m, velocity_m_s, current_A)``."""
        return float(self._st[_X]), float(self._st[_V]), float(self._st[_I])

    @property
    def status(self) -> str:
        return L.STATUS_NAMES[int(self._st[_STATUS])]

    @property
    def lifted(self) -> bool:
        """True once the gap went below the lift-off threshold."""
        return bool(self._st[_GMIN] < self._p[L.LIFT])

    def advance_to(self, t_s: float) -> str:
        """Integrate up to the last whole step at or before ``t_s``; return the status."""
        n = int(math.floor((t_s - self._st[_T]) / self.dt_s + 1e-9))
        if n > 0:
            _advance(self._model, self._p, self._st, self.command_A, n, self.dt_s)
            self.steps += n
        return self.status
