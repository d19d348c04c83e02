"""The simulation engine: sampled-data control of a continuous plant, compiled.

Which file does what:

==================== =============================================================
``api.py``           the public face: :class:`TimeGrid`, :class:`RunSpec`,
                     :func:`simulate`, :func:`simulate_batch` (validation, packing,
                     chunking across cores, results)
``_kernel.py``       the compiled loop (numba): many runs in lockstep
``_reference.py``    an independent plain-Python implementation of the same loop
                     (the oracle of the tests; runs Python-only controllers)
``_dispatch.py``     the compiled dispatch to every registered controller law and
                     plant kernel, generated from the registries; seals the kernel
``_rk4.py``          the integration scheme (RK4 on a lane's state tuple, written
                     once for every plant plug), Hermite interpolation, event bisection
``result.py``        :class:`SimulationResult`, :class:`BatchResult`
``_layout.py``       status codes and the lane matrix's live row (the conventions every
                     plant plug shares)
``_rng.py``          counter-based Gaussian noise (same bits compiled and in Python)
``_cache.py``        where numba keeps the compiled kernels (keyed by the sources)
``_inline_copy.py``  numba's inliner without its quadratic copies (the first compile
                     in half the time, the same machine code)
``_compile_lock.py`` an entry point's first compile one process at a time: those that
                     start together on a cold cache wait for the one compiling it,
                     then load what it stored
==================== =============================================================

What a plug author touches: a controller is a class with a compiled law
(:mod:`maglev_control.controllers._base`), a plant model a Python half and a
:class:`~maglev_control.plants.PlantKernel` of hooks
(:mod:`maglev_control.plants._base`); both are registered, and the compiled engine
needs no change for either. Three parts still know only the magnet: the plain-Python
reference (``engine="python"``, hence Python-only controllers), the bench emulator and
the status codes of ``_layout.py`` (a new kind of event is a new code there).
"""

from . import _cache, _inline_copy

_cache.configure()  # before any compiled module is imported
_inline_copy.install()  # before anything compiles

from .api import RunSpec, TimeGrid, simulate, simulate_batch  # noqa: E402
from .result import BatchResult, SimulationResult  # noqa: E402

__all__ = ["RunSpec", "TimeGrid", "simulate", "simulate_batch", "BatchResult",
           "SimulationResult"]
