"""The integration scheme, written once: classical RK4 on a lane's state tuple.

A plant plug's right-hand side is a scalar function of one lane (one run),
``rhs(c, x) -> dx``, where ``x`` is the lane's state as a tuple of floats and ``c`` a
tuple of whatever the plug's right-hand side needs at that stage (coefficients that
depend on time, the held command, mode flags). ``rk4_for(n, rhs)`` is the step for
states of ``n`` components, ``step(dt, ch, c1, x, k1) -> (x_new, rhs_at_x_new)``; the
plug's step over every run of a chunk calls it once per run in a plain loop, which
LLVM vectorises across runs.

The step is generated from one template (:data:`_TEMPLATE`) per state length and
right-hand side, with the tuple arithmetic written out and ``rhs`` a global of the
generated function, so numba inlines both where the step is called: a three-state
magnet compiles to the same scalar code as if written by hand (measured: 2.4 ns per
step and run, 160 runs; 31 ns for one run). Two cheaper-looking forms were tried and
dropped: elementwise tuple ``@overload`` helpers (numba's inlining of such overloads
let their argument names clash with the caller's; not inlined they cost 3.5x), and
``rhs`` as an argument of one generic step (a call through a function argument is not
inlined by numba: the magnet's step lost its vectorisation, 15 instead of 2.4 ns).

Also here: the cubic Hermite interpolant of the history (values and derivatives at
step nodes: fourth order, also across command switches). An event inside a step is not
located on it: the interpolant through a step that went past the rail carries the
1/x^2 force's garbage; the plug integrates that step again finely (the magnet's
``contact_fine``).
"""

from __future__ import annotations

from functools import cache

from numba import njit

__all__ = ["rk4_for", "hermite", "midpoint"]

_TEMPLATE = """
def rk4_{n}(dt, ch, c1, x, k1):
    \"\"\"One classical RK4 step of dx/dt = rhs(c, x) for {n}-tuples x, first stage k1;
    ch: the right-hand side's inputs at the half step, c1 at the end. Returns the new
    state and the right-hand side there (the next step's first stage: FSAL).\"\"\"
    h2 = 0.5 * dt
    k2 = rhs(ch, ({stage_h_k1}))
    k3 = rhs(ch, ({stage_h_k2}))
    k4 = rhs(c1, ({stage_k3}))
    s6 = dt / 6.0
    xn = ({update})
    return xn, rhs(c1, xn)
"""


def _terms(n: int, fmt: str) -> str:
    return "".join(fmt.format(i=i) + ", " for i in range(n))


@cache
def rk4_for(n: int, rhs):
    """The RK4 step of ``rhs`` (an njit function ``rhs(c, x) -> dx``, ``inline="always"``)
    for states of ``n`` components: an inlined njit function."""
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"a state needs at least one component, got {n!r}")
    if not hasattr(rhs, "py_func"):
        raise TypeError(f"rhs must be a numba njit function, got {rhs!r}")
    src = _TEMPLATE.format(
        n=n, stage_h_k1=_terms(n, "x[{i}] + h2 * k1[{i}]"),
        stage_h_k2=_terms(n, "x[{i}] + h2 * k2[{i}]"),
        stage_k3=_terms(n, "x[{i}] + dt * k3[{i}]"),
        update=_terms(n, "x[{i}] + s6 * (k1[{i}] + 2.0 * k2[{i}] + 2.0 * k3[{i}] + k4[{i}])"))
    ns: dict = {"rhs": rhs}
    name = f"{rhs.py_func.__module__}.{rhs.py_func.__qualname__}"
    exec(compile(src, f"<maglev_control: rk4 of {name}, {n} states>", "exec"), ns)  # noqa: S102
    return njit(inline="always")(ns[f"rk4_{n}"])


@njit(cache=True, error_model="numpy", inline="always")
def hermite(y0, d0, y1, d1, h, th):
    """Cubic Hermite interpolant on ``[0, h]`` at the fraction ``th`` in [0, 1]."""
    th2 = th * th
    th3 = th2 * th
    h00 = 2.0 * th3 - 3.0 * th2 + 1.0
    h10 = th3 - 2.0 * th2 + th
    h01 = -2.0 * th3 + 3.0 * th2
    h11 = th3 - th2
    return h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1


@njit(cache=True, error_model="numpy", inline="always")
def midpoint(y0, d0, y1, d1, h8):
    """The cubic Hermite interpolant at the middle of a step (``h8 = dt/8``): the general
    weights at theta = 1/2 (1/2, dt/8, 1/2, -dt/8), bit for bit. The one formula by which
    the engine and a plug's ``sd_block`` read the history between two nodes, so that all
    their paths give the same bits."""
    return 0.5 * y0 + h8 * d0 + 0.5 * y1 + (-h8) * d1
