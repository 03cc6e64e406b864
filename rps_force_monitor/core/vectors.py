"""
3-vector arithmetic on tuples of floats, for the compiled kernels.

Tuples, not arrays: in nopython code they live in registers, and as plain Python
(``NUMBA_DISABLE_JIT=1``) they cost a fraction of a small NumPy array's overhead.
"""

from __future__ import annotations

from rps_force_monitor.core.compiled import kernel

__all__ = ['Vec', 'add', 'cross', 'scale', 'sub']

Vec = tuple[float, float, float]


@kernel
def add(a: Vec, b: Vec) -> Vec:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@kernel
def sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@kernel
def scale(k: float, a: Vec) -> Vec:
    return (k * a[0], k * a[1], k * a[2])


@kernel
def cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
