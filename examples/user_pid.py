"""Write your own controller, compiled: a PID on the force with feed-forward.

    python examples/user_pid.py [OUT]          # runs it compiled and in plain Python
    maglev simulate --controller user_pid:UserPID --out out/user-pid   # (PYTHONPATH=examples)

A compiled law is a numba function over lanes (one lane per run of a batch): rows of
``y`` are the measured gap [m], gap rate [m/s] and current [A]; ``p`` holds the packed
parameters (``_pack``), ``s`` the law's state, ``sig`` its named signals; it writes the
current command into ``cmd``. It must allocate nothing. Referenced as
``user_pid:UserPID`` it is imported and registered before the engine is built, so the
engine's compiled loop runs it; the plain-Python engine runs the same law's Python
source, and the two agree to rounding (printed below). The suite runs this file and
uses this law for its own tests of users' controllers.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from numba import njit

from maglev_control import Controller
from maglev_control.controllers import force_to_current


@njit(cache=True, inline="always", error_model="numpy")
def user_pid_law(p, s, sig, t, y, ref, cmd):
    """PID on the force with feed-forward: rows kp, ki, kd, m g, k_F, T; state: integral."""
    for lane in range(cmd.shape[0]):
        e = y[0, lane] - ref[lane]
        force = p[3, lane] + p[0, lane] * e + p[1, lane] * s[0, lane] + p[2, lane] * y[1, lane]
        s[0, lane] += p[5, lane] * e
        sig[0, lane] = force
        cmd[lane] = force_to_current(force, y[0, lane], p[4, lane])


class UserPID(Controller):
    """A user's controller with its own compiled law (see the module docs)."""

    name = "user-pid"
    signal_names = ("force_cmd_N",)
    n_state = 1
    params_spec = {"kp_N_per_m": 9.0e4, "ki_N_per_m_s": 2.0e5, "kd_N_s_per_m": 5.4e3}
    kernel = staticmethod(user_pid_law)

    def _pack(self, plant, period_s):
        ep = plant.params
        return np.array([self.params["kp_N_per_m"], self.params["ki_N_per_m_s"],
                         self.params["kd_N_s_per_m"], ep.weight_N, ep.force_constant, period_s])


def main(out: Path) -> None:
    import maglev_control as mc

    out.mkdir(parents=True, exist_ok=True)
    kw = dict(duration_s=0.3, delay=1.5e-3, start="skids")
    a = mc.simulate("user_pid:UserPID", **kw)  # compiled
    b = mc.simulate("user_pid:UserPID", engine="python", **kw)  # plain Python, same law
    diff = float(np.max(np.abs(a.gap - b.gap)))
    print(f"user-pid: {a.status}, compiled vs plain Python: max gap difference {diff:.3g} m")
    print(repr(a))
    a.plot(out / "user_pid.png", title="user-pid (a user's compiled law), 1.5 ms delay")
    print(f"wrote {out / 'user_pid.png'}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples"))
