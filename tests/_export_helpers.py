"""A helper module for tests/test_export_c.py: its own ``sat``, called by ``useb``, shares
its Python name with a different ``sat`` of the test module (the C must keep them apart)."""

from numba import njit


@njit(inline="always")
def sat(x):
    return min(max(x * 100.0, -1.0), 1.0)


@njit(inline="always")
def useb(x):
    return 3.0 * sat(x)
