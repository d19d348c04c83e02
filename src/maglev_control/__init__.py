"""maglev-control: levitation control of EMS maglev vehicles under delay and disturbances.

The public API, by module:

* plant — :class:`ElectromagnetParams` (Table 1), :class:`PlantModel`,
  :class:`StateDelayTerm` (Eq. 17), :class:`Disturbance`
* delay — :class:`ConstantDelay`, :class:`UniformDelay`, :func:`ages_from_arrivals`
* sensors — :class:`SensorModel`
* controllers — :func:`get_controller`, :class:`Controller` and the built-ins
* engine — :func:`simulate`, :func:`simulate_batch`, :class:`TimeGrid`, :class:`RunSpec`
* result — :class:`SimulationResult`, :class:`BatchResult`
* metrics — pure functions over results
"""

from . import engine  # noqa: F401, I001 - first: points numba's cache before any compile
from . import metrics  # noqa: E402
from .controllers import (  # noqa: E402
    ConstantCurrent,
    Controller,
    ControllerState,
    Measurement,
    PDController,
    controller_names,
    get_controller,
    register_controller,
)
from .delay import (  # noqa: E402
    ConstantDelay,
    DelayModel,
    TraceDelay,
    UniformDelay,
    ages_from_arrivals,
)
from .disturbance import Disturbance  # noqa: E402
from .engine import RunSpec, TimeGrid, simulate, simulate_batch  # noqa: E402
from .errors import (  # noqa: E402
    ConfigurationError,
    MaglevError,
    NumericsWarning,
    ParameterError,
    RiccatiError,
    UnknownNameError,
)
from .plants import ElectromagnetParams, PlantModel, StateDelayTerm  # noqa: E402
from .engine.result import BatchResult, SimulationResult  # noqa: E402
from .sensors import SensorModel  # noqa: E402
from .export import export_c  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "metrics",
    "export_c",
    "ConstantCurrent",
    "Controller",
    "ControllerState",
    "Measurement",
    "PDController",
    "controller_names",
    "get_controller",
    "register_controller",
    "ConstantDelay",
    "DelayModel",
    "UniformDelay",
    "TraceDelay",
    "ages_from_arrivals",
    "Disturbance",
    "RunSpec",
    "TimeGrid",
    "simulate",
    "simulate_batch",
    "ConfigurationError",
    "MaglevError",
    "NumericsWarning",
    "ParameterError",
    "RiccatiError",
    "UnknownNameError",
    "ElectromagnetParams",
    "PlantModel",
    "StateDelayTerm",
    "BatchResult",
    "SimulationResult",
    "SensorModel",
]
