"""
3-vector arithmetic on component tuples, for one sample or a batch with the same code.

A component is a Python float (one sample: no NumPy call overhead, which dominates
a 1 kHz cycle) or an (N,) array (a batch: NumPy speed). The solver and the
kinematics are written once over these tuples and run with either, which is how
the single-sample and batched paths agree to rounding.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Union

import numpy as np

from rps_force_monitor.core.screws import FloatArray

__all__ = ['ARRAY', 'FLOAT', 'Backend', 'Scalar', 'Vec', 'add', 'cross', 'largest_abs',
           'pack', 'scale', 'sub', 'unpack']

Scalar = Union[float, FloatArray]
Vec = tuple[Any, Any, Any]


def _clip_float(x: float, bound: float) -> float:
    return bound if x > bound else -bound if x < -bound else x


def _clip_array(x: FloatArray, bound: float) -> FloatArray:
    return np.clip(x, -bound, bound)


class Backend(NamedTuple):
    """Elementary functions for one kind of component."""

    cos: Any
    sin: Any
    sqrt: Any
    clip: Any
    batched: bool


FLOAT = Backend(math.cos, math.sin, math.sqrt, _clip_float, batched=False)
ARRAY = Backend(np.cos, np.sin, np.sqrt, _clip_array, batched=True)


def add(a: Vec, b: Vec) -> Vec:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(k: Scalar, a: Vec) -> Vec:
    return (k * a[0], k * a[1], k * a[2])


def cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def pack(nested: Any, backend: Backend) -> FloatArray:
    """
    Nested lists of components as one array; a batch's N becomes the leading axis.

    In a batch, float leaves (constants) broadcast against the (N,) arrays.
    """
    if not backend.batched:
        return np.array(nested, dtype=float)
    shape, leaves = _shape_and_leaves(nested)
    size = next((np.shape(leaf)[0] for leaf in leaves if np.ndim(leaf)), 1)
    columns = [np.broadcast_to(leaf, (size,)) for leaf in leaves]
    return np.stack(columns, axis=-1).reshape((size,) + shape)


def _shape_and_leaves(nested: Any) -> tuple[tuple[int, ...], list[Any]]:
    if isinstance(nested, (list, tuple)):
        parts = [_shape_and_leaves(item) for item in nested]
        return (len(nested),) + parts[0][0], [leaf for _, leaves in parts for leaf in leaves]
    return (), [nested]


def unpack(array: FloatArray, backend: Backend) -> list[Any]:
    """Invert :func:`pack` for an array (..., k): k components, (N,) arrays or floats."""
    if backend.batched:
        return list(np.ascontiguousarray(np.moveaxis(array, -1, 0)))
    return array.tolist()  # type: ignore[no-any-return]


def largest_abs(values: list[Any], backend: Backend) -> Any:
    """Largest absolute value over a list of components, sample by sample."""
    if not backend.batched:
        return max(map(abs, values))
    size = next(np.shape(x)[0] for x in values if np.ndim(x))
    largest = np.zeros(size)
    for x in values:
        np.maximum(largest, np.abs(x), out=largest)
    return largest
