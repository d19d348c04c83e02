"""Plant models: the plugs the engine integrates.

Each plant model is a plug (the contract: :mod:`._base`): a Python half (a frozen
dataclass that validates, packs, and names its states and levitation points) and a
compiled half (a :class:`PlantKernel` of numba hooks, registered here). The single
electromagnet of the paper (:class:`PlantModel`, :mod:`.magnet`, compiled in
:mod:`._magnet`) has three input models: the ideal current source, the
first-order current loop and the coil behind a chopper: one plug, one kernel. The
two-point levitation unit on a modal girder is compiled in :mod:`._girder` (its Python
half is :class:`maglev_control.guideway.GirderPlant`).
"""

from __future__ import annotations

from . import _girder as G
from . import _magnet as M
from ._base import HOOKS, PlantKernel, PlantPlug
from ._registry import plant_id, plant_kernels, register_plant_kernel

# the magnet: one kernel for its three input models (the model is in its parameters)
MAGNET_KERNEL = register_plant_kernel(PlantKernel("magnet", 0,
                                                  *(getattr(M, hook) for hook in HOOKS)))
# the two-point levitation unit on a modal girder (its Python half:
# maglev_control.guideway.GirderPlant)
GIRDER_KERNEL = register_plant_kernel(PlantKernel("girder-two-point", 0, **{
    hook: getattr(G, hook) for hook in HOOKS if hook != "steps_one"}))  # the engine's loop

from .magnet import (  # noqa: E402 - the Python half reads MAGNET_KERNEL
    FORCE_GAP_FLOOR_M,
    PLANT_INPUTS,
    ElectromagnetParams,
    PlantModel,
    StateDelayTerm,
)

__all__ = ["PlantKernel", "PlantPlug", "HOOKS", "register_plant_kernel", "plant_id",
           "plant_kernels", "MAGNET_KERNEL", "GIRDER_KERNEL", "ElectromagnetParams", "PlantModel",
           "StateDelayTerm", "PLANT_INPUTS", "FORCE_GAP_FLOOR_M"]
