"""Levitation controllers and their registry.

``get_controller("pd", kp_N_per_m=...)`` builds a registered controller by name;
it also accepts a :class:`Controller` subclass (the user's own) or an instance.
"""

from __future__ import annotations

from typing import Any

from ..errors import UnknownNameError
from .arc import ARC, ARCPaper
from .base import Controller, ControllerState, Measurement, current_from_force
from .lqr import LQRController
from .openloop import ConstantCurrent
from .pd import PDController
from .pid import PIDController
from .smc import SMCController

__all__ = [
    "Controller",
    "ControllerState",
    "Measurement",
    "current_from_force",
    "ConstantCurrent",
    "PDController",
    "PIDController",
    "SMCController",
    "LQRController",
    "ARC",
    "ARCPaper",
    "register_controller",
    "get_controller",
    "controller_names",
]

_REGISTRY: dict[str, type[Controller]] = {}


def register_controller(cls: type[Controller]) -> type[Controller]:
    """Register a controller class under ``cls.name`` (usable as a decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise TypeError(f"register_controller needs a Controller subclass, got {cls!r}")
    if not cls.name:
        raise ValueError(f"{cls.__name__}.name must be a non-empty string")
    _REGISTRY[cls.name] = cls
    return cls


def controller_names() -> tuple[str, ...]:
    """Names of the registered controllers."""
    return tuple(sorted(_REGISTRY))


def get_controller(spec: str | type[Controller] | Controller, **params: Any) -> Controller:
    """A controller from a registered name, a Controller subclass or an instance."""
    if isinstance(spec, Controller):
        if params:
            raise TypeError("parameters cannot be given together with a controller instance")
        return spec
    if isinstance(spec, type) and issubclass(spec, Controller):
        return spec(**params)
    if isinstance(spec, str):
        try:
            cls = _REGISTRY[spec]
        except KeyError:
            raise UnknownNameError(
                f"unknown controller {spec!r}; registered: {', '.join(controller_names())}"
            ) from None
        return cls(**params)
    raise TypeError(f"controller must be a name, a Controller subclass or instance, got {spec!r}")


for _cls in (ConstantCurrent, PDController, PIDController, SMCController, LQRController, ARC,
             ARCPaper):
    register_controller(_cls)
