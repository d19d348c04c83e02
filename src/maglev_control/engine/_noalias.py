"""A numba pipeline whose compiled functions mark every pointer argument ``noalias``.

Batch loops over runs that write several lane rows vectorise only where LLVM can prove
the rows do not overlap; with many rows it wants more run-time overlap checks than its
limit allows (the girder's fast step: 1638 against a limit of 128), or enters the
vector loop only from many runs. numba sets ``flags.noalias`` for its own gufunc
kernels; this pipeline sets it for any function compiled with it. Sound only where the
memory reached through each pointer argument is reached through no other: pass the
rows as distinct views, and keep the function free of reference counting
(``_nrt=False``: the views' meminfo pointers are their parent's, and nothing may go
through them).
"""

from __future__ import annotations

from numba.core.compiler import Compiler

__all__ = ["NoAliasCompiler", "LANES"]


class NoAliasCompiler(Compiler):
    """numba's own pipeline, with ``flags.noalias`` set (see the module docs)."""

    def define_pipelines(self):
        self.state.flags.noalias = True
        return super().define_pipelines()


#: jit options of a noalias batch loop (for ``numba.jit(**LANES)``)
LANES = dict(nopython=True, cache=True, error_model="numpy", _nrt=False,
             pipeline_class=NoAliasCompiler)
