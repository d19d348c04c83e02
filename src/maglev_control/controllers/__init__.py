"""Levitation controllers and their registry.

``get_controller("pd", kp_N_per_m=...)`` builds a registered controller by name;
it also accepts ``"package.module:Class"`` (the user's own, imported and
registered on first use), a :class:`Controller` subclass or an instance.

Each built-in is one file that registers one class with ``@register_controller``;
the import line below is all the package needs to know of it. The interface and
the rules for writing a controller are in :mod:`._base`; the registry, the kernel
ids and the entry-point group in :mod:`._registry`.
"""

from __future__ import annotations

from ._base import (
    Controller,
    ControllerState,
    Measurement,
    current_from_force,
    force_law_tf,
    force_to_current,
)
from ._registry import (
    ENTRY_POINT_GROUP,
    controller_class,
    controller_names,
    get_controller,
    register_controller,
    registered_classes,
)
from ._runner import LawRunner

# the built-ins, one file each; importing a file registers its class
from .arc import ARC as ARC
from .arc_paper import ARCPaper as ARCPaper
from .arc_yt import ArcYT as ArcYT
from .current_observer import CurrentObserver as CurrentObserver
from .current_pd import CurrentPD as CurrentPD
from .lqr import LQRController as LQRController
from .openloop import ConstantCurrent as ConstantCurrent
from .pd import PDController as PDController
from .pid import PIDController as PIDController
from .smc import SMCController as SMCController

__all__ = [
    "Controller", "ControllerState", "Measurement", "LawRunner", "current_from_force",
    "force_law_tf", "force_to_current", "register_controller", "get_controller",
    "controller_names", "controller_class", "registered_classes", "ENTRY_POINT_GROUP",
    *(c.__name__ for c in registered_classes()),
]
