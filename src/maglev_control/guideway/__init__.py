"""Vehicle–guideway interaction under time delay (issue 13): levitation units on
flexible girders.

This first part is the two-point levitation unit on a modal girder with the
current-loop controller of Li et al. (2015): its loaded equilibrium, linearisation,
the rigid-guideway comparison, the girder's energy audit and the exact delay margins
of the multi-point loop (:func:`delay_margins`, over the generic state-space method
of :mod:`maglev_control.analysis.delay_ss`). ``maglev guideway`` prints and draws them.

Nonlinear runs go through the compiled engine: :class:`TwoPointGirderPlant` is the
unit as a plant plug (a controller and any delay model per point, batches), at rest or
moving over several spans on a track profile (:mod:`.irregularity`); :mod:`.comfort`
rates the ride.

Not yet here (issue 13's later parts): the one-magnet (V1) and four-point bogie (V3)
vehicles, the observer-based industrial law, scenario files for guideway runs.
"""

from .model import EnergyFlow, Equilibrium, TwoPointGirder, static_deflection_exact
from .params import LI2015_TWO_POINT, CurrentLoopPD, Girder, GuidewayCase, TwoPointUnit
from .plug import TwoPointGirderPlant, current_pd_for
from .study import (
    Dominant,
    MarginPair,
    critical_gain,
    delay_margins,
    dominant,
    envelope_fit,
    moving_force_amplification,
    rigid_and_flexible,
    stability_map,
)

__all__ = ["LI2015_TWO_POINT", "CurrentLoopPD", "Girder", "GuidewayCase", "TwoPointUnit",
           "EnergyFlow", "Equilibrium", "TwoPointGirder", "static_deflection_exact",
           "Dominant", "MarginPair", "critical_gain", "delay_margins", "dominant",
           "envelope_fit", "moving_force_amplification", "rigid_and_flexible",
           "stability_map", "TwoPointGirderPlant", "current_pd_for"]
