"""The plant-kernel table: every registered :class:`~._base.PlantKernel` gets the next
integer id; the engine generates its plant dispatch from this table and seals it at
its first compiled run (as the controller registry does for laws)."""

from __future__ import annotations

from typing import Any

from ..errors import ConfigurationError, ParameterError
from ._base import HOOKS, OPTIONAL_HOOKS, PlantKernel

__all__ = ["register_plant_kernel", "plant_id", "plant_kernels", "seal_plants"]

_KERNELS: list[PlantKernel] = []
_SEALED = False


def register_plant_kernel(kernel: PlantKernel) -> PlantKernel:
    """Add a plant model's compiled half to the dispatch (before the first compiled run).

    Registering a kernel again is harmless (it keeps its id).

    Parameters
    ----------
    kernel : PlantKernel
        The compiled half; every hook must be a numba ``njit`` function.

    Returns
    -------
    PlantKernel
        ``kernel`` itself (so a module can write ``K = register_plant_kernel(...)``).

    Raises
    ------
    ParameterError
        When ``kernel`` is not a :class:`PlantKernel` or a hook is not compiled.
    ConfigurationError
        When a new kernel arrives after the first compiled run sealed the table.
    """
    plant_id(kernel)
    return kernel


def plant_id(kernel: Any) -> int:
    """The id of a plant kernel, assigning the next one to a new kernel.

    Kernels are looked up by identity; a new one is validated and registered as by
    :func:`register_plant_kernel`.

    Parameters
    ----------
    kernel : PlantKernel
        The compiled half of a plant model.

    Returns
    -------
    int
        Its id, the index in :func:`plant_kernels`.

    Raises
    ------
    ParameterError
        When a new ``kernel`` is not a :class:`PlantKernel` or a hook is not compiled.
    ConfigurationError
        When a new kernel arrives after the table was sealed.
    """
    for k, known in enumerate(_KERNELS):
        if known is kernel:
            return k
    if not isinstance(kernel, PlantKernel):
        raise ParameterError(f"a plant kernel must be a PlantKernel, got {type(kernel).__name__}")
    for hook in HOOKS:
        fn = getattr(kernel, hook)
        if fn is None and hook in OPTIONAL_HOOKS:
            continue  # the engine's default (see engine._dispatch)
        if not hasattr(fn, "py_func"):
            raise ParameterError(f"plant kernel {kernel.name!r}: hook {hook!r} must be a numba "
                                 f"njit function" + (" or None" if hook in OPTIONAL_HOOKS
                                                     else ""))
    if _SEALED:
        raise ConfigurationError(
            f"plant kernel {kernel.name!r} arrives after this process's compiled engine was "
            f"sealed by its first compiled run; import its module before that run, or start "
            f"a new process")
    _KERNELS.append(kernel)
    return len(_KERNELS) - 1


def plant_kernels() -> tuple[PlantKernel, ...]:
    """The registered plant kernels in id order.

    Returns
    -------
    tuple of PlantKernel
        Every registered kernel; entry ``k`` has id ``k``.
    """
    return tuple(_KERNELS)


def seal_plants() -> tuple[PlantKernel, ...]:
    """Close the table (the engine's first compiled run)."""
    global _SEALED
    _SEALED = True
    return tuple(_KERNELS)
