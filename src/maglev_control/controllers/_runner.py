"""The law runner: one controller's law, tick by tick, on state it owns.

The one place where a single controller instance is stepped outside the compiled
kernel: :meth:`Controller.update`, the plain-Python reference engine and the bench's
controller node all go through :class:`LawRunner`. It calls the compiled law (or,
with ``compiled=False``, the same law's plain-Python source, ``kernel.py_func``: the
reference engine's choice, so that the compiled kernel is checked against Python
arithmetic) on a lane of one, or the ``_update_impl`` of a controller written only
in Python.
"""

from __future__ import annotations

import numpy as np

from ._base import N_MEASURED, Y_CURRENT, Y_GAP, Y_RATE, Controller, ControllerState, Measurement

__all__ = ["LawRunner"]


class LawRunner:
    """Steps ``controller`` from ``state`` (copied; the original is never touched).

    Parameters
    ----------
    controller : Controller
    state : ControllerState
        From :meth:`Controller.init`.
    compiled : bool
        Call the compiled law (default) or its plain-Python source.
    """

    def __init__(self, controller: Controller, state: ControllerState, *,
                 compiled: bool = True) -> None:
        self.controller = controller
        p = np.asarray(state.params, dtype=float)
        v = np.asarray(state.values, dtype=float)
        self._p = p.reshape(-1, 1).copy() if p.size else np.zeros((1, 1))
        self._s = v.reshape(-1, 1).copy() if v.size else np.zeros((1, 1))
        self._n_state = v.size
        self._nsig = len(controller.signal_names)
        self._sig = np.zeros((max(self._nsig, 1), 1))
        self._y = np.zeros((N_MEASURED, 1))
        self._ref = np.zeros(1)
        self._cmd = np.zeros(1)
        law = type(controller).kernel
        self._law = None if law is None else (law if compiled else law.py_func)

    def step(self, t: float, gap_m: float, velocity_m_s: float, current_A: float,
             reference_m: float) -> float:
        """One tick at time ``t`` [s] on a measurement.

        Parameters
        ----------
        t : float
            Tick time [s].
        gap_m : float
            Measured air gap [m].
        velocity_m_s : float
            The second measured row [m/s]: the gap rate (or the magnet's acceleration
            [m/s^2] for a law whose ``second_channel`` is ``"acceleration"``).
        current_A : float
            Measured coil current [A].
        reference_m : float
            Target gap [m].

        Returns
        -------
        float
            The current command [A] (before the plant's clipping to its limits).
        """
        if self._law is None:
            return float(self.controller._update_impl(
                self._p[:, 0], self._s[:, 0], t, Measurement(gap_m, velocity_m_s, current_A),
                reference_m, self._sig[:, 0]))
        y = self._y
        y[Y_GAP, 0] = gap_m
        y[Y_RATE, 0] = velocity_m_s
        y[Y_CURRENT, 0] = current_A
        self._ref[0] = reference_m
        self._law(self._p, self._s, self._sig, t, y, self._ref, self._cmd)
        return float(self._cmd[0])

    @property
    def values(self) -> np.ndarray:
        """A copy of the state vector now."""
        return self._s[:self._n_state, 0].copy()

    @property
    def signal_values(self) -> np.ndarray:
        """The signals of the last tick, in ``signal_names`` order (a view)."""
        return self._sig[:self._nsig, 0]

    def signals(self) -> dict[str, float]:
        """The signals of the last tick by name.

        Returns
        -------
        dict of str to float
            ``signal_names`` to their values.
        """
        return dict(zip(self.controller.signal_names, self.signal_values.tolist(), strict=True))
