"""Vehicle–guideway interaction under time delay (issue 13): levitation units on
flexible girders.

Three vehicle levels on a modal girder (:mod:`.params`): V1 one magnet under a car-body
share (:class:`SingleMagnetCarrier`), V2 the two-point levitation unit
(:class:`TwoPointUnit`, with the current-loop controller of Li et al. 2015 as the
published set) and V3 a four-point bogie (:class:`FourPointBogie`); their loaded
equilibrium, linearisation,
the rigid-guideway comparison, the girder's energy audit and the exact delay margins
of the multi-point loop (:func:`delay_margins`, over the generic state-space method
of :mod:`maglev_control.analysis.delay_ss`). ``maglev guideway`` prints and draws them.

Nonlinear runs go through the compiled engine: :class:`GirderPlant` is the
vehicle as a plant plug (a controller and any delay model per point, batches), at rest or
moving over several spans on a track profile (:mod:`.irregularity`); :mod:`.comfort`
rates the ride.

Guideway runs as data: scenario files (:mod:`.scenario`), with the current-loop law
``current-pd`` or the observer-based industrial law ``current-observer`` per point.
"""

from .model import EnergyFlow, Equilibrium, GirderModel, static_deflection_exact
from .params import (
    CASES,
    FOUR_POINT_BOGIE,
    LI2015_TWO_POINT,
    SEED_ONE_POINT,
    CurrentLoopPD,
    FourPointBogie,
    Girder,
    GuidewayCase,
    Mechanics,
    SingleMagnetCarrier,
    TwoPointUnit,
)
from .plug import GirderPlant, current_pd_for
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

__all__ = ["CASES", "FOUR_POINT_BOGIE", "LI2015_TWO_POINT", "SEED_ONE_POINT", "CurrentLoopPD",
           "FourPointBogie", "Girder", "GuidewayCase", "Mechanics", "SingleMagnetCarrier",
           "TwoPointUnit",
           "EnergyFlow", "Equilibrium", "GirderModel", "static_deflection_exact",
           "Dominant", "MarginPair", "critical_gain", "delay_margins", "dominant",
           "envelope_fit", "moving_force_amplification", "rigid_and_flexible",
           "stability_map", "GirderPlant", "current_pd_for"]
