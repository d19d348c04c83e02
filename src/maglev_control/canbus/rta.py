"""Worst-case response times of fixed-priority CAN (Davis, Burns, Bril & Lukkien 2007).

For message ``m`` with worst-case frame time ``C_m``, period ``T_m``, release
jitter ``J_m`` and deadline ``D_m`` (default ``T_m``), with ``hp(m)`` the messages
of higher priority (lower identifier) and ``lp(m)`` those of lower priority:

* blocking ``B_m = max(C_k, k in lp(m))`` (0 for the lowest priority);
* the priority level-m busy period ``t_m = B_m + sum_{k in hp(m) + m}
  ceil((t_m + J_k) / T_k) C_k`` (fixed point);
* ``Q_m = ceil((t_m + J_m) / T_m)`` instances in it; for ``q = 0 .. Q_m - 1`` the
  queuing delay ``w_m(q) = B_m + q C_m + sum_{k in hp(m)} ceil((w_m(q) + J_k +
  tau_bit) / T_k) C_k`` and ``R_m(q) = J_m + w_m(q) - q T_m + C_m``;
* ``R_m = max_q R_m(q)``; the set is schedulable when every ``R_m <= D_m``.

``R_m`` is measured from the activation (the sample) to the end of the frame's
interframe space, so a simulated reception time never exceeds it. Error frames
are not included (the bound holds for ``bit_error_rate = 0``). Sporadic messages
enter with their mean inter-arrival time as the period, which is not a bound.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace

from ..errors import ParameterError
from .bus import Message

__all__ = ["ResponseTime", "response_times"]


@dataclass(frozen=True)
class ResponseTime:
    """Worst-case response time of one message.

    Attributes
    ----------
    name : str
        Message name.
    can_id : int
        Its identifier (its priority: lower wins).
    C_s : float
        Worst-case frame time ``C_m`` [s], interframe space included.
    blocking_s : float
        Blocking ``B_m`` by a lower-priority frame already on the bus [s].
    busy_period_s : float
        Length of the priority level-m busy period ``t_m`` [s] (inf: unbounded).
    instances : int
        Instances ``Q_m`` in the busy period (0 when it is unbounded).
    R_s : float
        Worst-case response time ``R_m`` [s], activation to the end of the frame's
        interframe space (inf: unbounded).
    deadline_s : float
        Deadline ``D_m`` [s] (default: the period).
    """

    name: str
    can_id: int
    C_s: float
    blocking_s: float
    busy_period_s: float
    instances: int
    R_s: float
    deadline_s: float

    @property
    def schedulable(self) -> bool:
        """True when ``R_s <= deadline_s``."""
        return self.R_s <= self.deadline_s


def response_times(messages: list[Message], bitrate: int,
                   deadlines: dict[str, float] | None = None,
                   max_iterations: int = 100_000,
                   names: Iterable[str] | None = None) -> dict[str, ResponseTime]:
    """Davis et al.'s revised analysis for every message (or those ``names``); ``inf``
    where it diverges.

    A set whose utilisation reaches 1 has unbounded busy periods: those messages
    get ``R_s = inf`` and are unschedulable.

    Parameters
    ----------
    messages : list of Message
        The message set (priorities from the identifiers; periodic messages at the
        period their clock drift gives, sporadic ones at their mean inter-arrival time).
    bitrate : int
        Bit rate [bit/s].
    deadlines : dict of str to float or None
        Deadline per message name [s]; a message not named gets its period.
    max_iterations : int
        Cap on each fixed-point iteration (default 100 000); an iteration that does not
        converge within it proves no bound, and the message gets ``inf``.
    names : iterable of str or None
        Analyse only these messages (default: all). Each message's analysis depends on
        the whole set, not on the others' analyses, so a subset gives the same values
        (a CAN delay model asks for its sensor frame's bound once per planned bus).

    Returns
    -------
    dict of str to ResponseTime
        Each analysed message's analysis, by name.

    Raises
    ------
    ParameterError
        When ``names`` holds a name that is not in ``messages``.
    """
    tau_bit = 1.0 / bitrate
    # a fast clock (negative drift) shortens the period: use the period the bus sees
    msgs = [replace(m, period_s=m.period_s * (1.0 + 1e-6 * m.drift_ppm), drift_ppm=0.0)
            if m.kind == "periodic" and m.drift_ppm else m
            for m in sorted(messages, key=lambda m: m.can_id)]
    wanted = None if names is None else set(names)
    if wanted is not None and not wanted <= {m.name for m in msgs}:
        raise ParameterError(f"names {sorted(wanted - {m.name for m in msgs})} are not "
                             f"messages of the set")
    C = {m.name: m.worst_case_time(bitrate) for m in msgs}
    out: dict[str, ResponseTime] = {}
    for idx, m in enumerate(msgs):
        if wanted is not None and m.name not in wanted:
            continue
        hp = msgs[:idx]
        lp = msgs[idx + 1:]
        B = max((C[k.name] for k in lp), default=0.0)
        D = (deadlines or {}).get(m.name, m.period_s)
        util = sum(C[k.name] / k.period_s for k in hp + [m])
        unbounded = ResponseTime(m.name, m.can_id, C[m.name], B, math.inf, 0, math.inf, D)
        if util >= 1.0:
            out[m.name] = unbounded
            continue
        # busy period
        t = C[m.name] + B
        for _ in range(max_iterations):
            nt = B + sum(math.ceil((t + k.jitter_s) / k.period_s) * C[k.name] for k in hp + [m])
            if nt <= t + 1e-15:
                break
            t = nt
        else:  # not converged within max_iterations: no bound is proven
            out[m.name] = unbounded
            continue
        Q = math.ceil((t + m.jitter_s) / m.period_s)
        R = 0.0
        for q in range(Q):
            w = B + q * C[m.name]
            for _ in range(max_iterations):
                nw = B + q * C[m.name] + sum(
                    math.ceil((w + k.jitter_s + tau_bit) / k.period_s) * C[k.name] for k in hp)
                if nw <= w + 1e-15:
                    break
                w = nw
            else:  # not converged: no bound is proven
                R = math.inf
                break
            R = max(R, m.jitter_s + w - q * m.period_s + C[m.name])
        out[m.name] = ResponseTime(m.name, m.can_id, C[m.name], B, t, Q, R, D)
    return out
