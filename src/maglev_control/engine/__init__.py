"""The simulation engine: sampled-data control of a continuous plant, compiled.

Which file does what:

=================  =============================================================
``api.py``         the public face: :class:`TimeGrid`, :class:`RunSpec`,
                   :func:`simulate`, :func:`simulate_batch` (validation, packing,
                   chunking across cores, results)
``_kernel.py``     the compiled loop (numba): many runs in lockstep
``_reference.py``  an independent plain-Python implementation of the same loop
                   (the oracle of the tests; runs Python-only controllers)
``result.py``      :class:`SimulationResult`, :class:`BatchResult`
``_layout.py``     index layout of the packed vectors, status codes
``_physics.py``    the single magnet's scalar physics
``_rng.py``        counter-based Gaussian noise (same bits compiled and in Python)
``_cache.py``      where numba keeps the compiled kernels (keyed by the sources)
=================  =============================================================
"""

from . import _cache

_cache.configure()  # before any compiled module is imported

from .api import RunSpec, TimeGrid, simulate, simulate_batch  # noqa: E402
from .result import BatchResult, SimulationResult  # noqa: E402

__all__ = ["RunSpec", "TimeGrid", "simulate", "simulate_batch", "BatchResult",
           "SimulationResult"]
