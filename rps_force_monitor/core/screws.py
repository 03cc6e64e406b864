"""
Screws in Plücker coordinates: the one ordering used everywhere in the package.

A screw is a length-6 array ``(s; s0)``. A twist is ``(omega; v_O)``, a wrench is
``(force; moment about O)`` -- the paper's order (Sec. 2.2, Eq. (3)). A zero-pitch
screw on a line with unit direction ``s`` through point ``p`` is ``(s; p x s)``:
a revolute joint's twist, or a pure force along that line. A screw of infinite
pitch ``(0; s)`` is a prismatic joint's twist, or a couple.

Every function accepts leading batch dimensions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from rps_force_monitor.errors import InputError

# NumPy's dtype inference is too coarse for float64 annotations to check: arrays of
# the package are float64 by construction (and int8 for status codes).
FloatArray = NDArray[Any]

__all__ = [
    'RANK_TOLERANCE',
    'cross',
    'free_screw',
    'line_screw',
    'reciprocal_product',
    'reciprocal_system',
    'rotation_from_quaternion',
    'shift_moment',
    'transform_wrench',
]


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """
    Cross product over the last axis, faster than ``np.cross`` on small arrays.

    >>> cross(np.array([1.0, 0, 0]), np.array([0.0, 1, 0]))
    array([0., 0., 1.])
    """
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def line_screw(direction: ArrayLike, point: ArrayLike) -> FloatArray:
    """
    Zero-pitch screw ``(s; p x s)`` on the line along ``direction`` through ``point``.

    >>> line_screw([1.0, 0, 0], [0, 0, 1.0])
    array([1., 0., 0., 0., 1., 0.])
    """
    s = np.asarray(direction, dtype=float)
    p = np.asarray(point, dtype=float)
    return np.concatenate((s, cross(p, s)), axis=-1)


def free_screw(direction: ArrayLike) -> FloatArray:
    """
    Screw of infinite pitch ``(0; s)``: a prismatic twist or a couple.

    >>> free_screw([0, 0, 1.0])
    array([0., 0., 0., 0., 0., 1.])
    """
    s = np.asarray(direction, dtype=float)
    return np.concatenate((np.zeros_like(s), s), axis=-1)


def reciprocal_product(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """
    Reciprocal product ``a . b = a_1 . b_2 + a_2 . b_1``: the power of wrench ``a`` on twist ``b``.

    >>> reciprocal_product(line_screw([1.0, 0, 0], [0, 0, 0]), free_screw([1.0, 0, 0]))
    array(1.)
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return np.asarray(
        np.sum(a[..., :3] * b[..., 3:], axis=-1) + np.sum(a[..., 3:] * b[..., :3], axis=-1)
    )


# Singular values of a set of unit screws below this (relative to the largest) count as
# zero: rounding leaves about 1e-15, while screws a real pose makes independent stay far
# above it until the pose is within about 1e-9 rad of a singularity.
RANK_TOLERANCE = 1e-9


def reciprocal_system(screws: ArrayLike, *,
                      rank_tolerance: float = RANK_TOLERANCE) -> FloatArray:
    """
    Orthonormal basis of the screws reciprocal to every screw in ``screws``.

    ``screws`` has shape (k, 6); the result has shape (6 - rank, 6). The basis is
    the null space of ``screws @ Delta`` (``Delta`` swaps the two halves), found by
    SVD; singular values below ``rank_tolerance`` times the largest count as zero.
    This is how the constraint screws of Eqs. (4), (7) and (13) are computed from
    the joint screws of Eqs. (3) and (6) rather than typed in.

    >>> basis = reciprocal_system([line_screw([1.0, 0, 0], [0, 0, 0])] * 1)
    >>> basis.shape
    (5, 6)
    """
    s = np.atleast_2d(np.asarray(screws, dtype=float))
    if s.ndim != 2 or s.shape[1] != 6:
        raise ValueError(f'Expected `screws` to have shape (k, 6), got {s.shape}.')
    swapped = np.concatenate((s[:, 3:], s[:, :3]), axis=1)
    _, sigma, vt = np.linalg.svd(swapped)
    rank = int(np.sum(sigma > rank_tolerance * max(float(sigma[0]), 1.0))) if sigma.size else 0
    return np.asarray(vt[rank:], dtype=float)


def shift_moment(wrench: FloatArray, from_point: FloatArray, to_point: FloatArray) -> FloatArray:
    """
    Re-express a wrench's moment about ``to_point`` instead of ``from_point``.

    ``m_q = m_p + (p - q) x f``: the same wrench, another moment point.

    >>> shift_moment(np.array([0.0, 0, 1, 0, 0, 0]), np.array([1.0, 0, 0]), np.zeros(3))
    array([ 0.,  0.,  1.,  0., -1.,  0.])
    """
    force = wrench[..., :3]
    moment = wrench[..., 3:] + cross(from_point - to_point, force)
    return np.concatenate((force, moment), axis=-1)


def rotation_from_quaternion(quaternion_xyzw: ArrayLike) -> FloatArray:
    """
    Rotation matrix of a quaternion (x, y, z, w), normalised first as SciPy's does.

    Raises :class:`~rps_force_monitor.errors.InputError` for another shape than (4,),
    a non-finite component or a zero quaternion (which is no rotation).

    >>> rotation_from_quaternion([0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]).round(12)
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    q = np.asarray(quaternion_xyzw, dtype=float)
    if q.shape != (4,):
        raise InputError(f'Expected `quaternion_xyzw` to have shape (4,), got {q.shape}.')
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or norm == 0.0:
        raise InputError(f'`quaternion_xyzw` {q.tolist()} is not a rotation: it must be '
                         'finite and non-zero')
    x, y, z, w = (float(c) / norm for c in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def transform_wrench(wrench_b: ArrayLike, rotation_a_b: ArrayLike,
                     origin_b_in_a: ArrayLike) -> FloatArray:
    """
    Express a wrench given in frame B (B axes, moment about B's origin) in frame A.

    ``rotation_a_b`` takes B axes to A axes and ``origin_b_in_a`` is B's origin in A;
    the result has A axes and its moment about A's origin:
    ``f_A = R f_B``, ``m_A = R m_B + o x f_A``.

    >>> transform_wrench([1.0, 0, 0, 0, 0, 0], np.eye(3), [0, 0, 2.0])
    array([1., 0., 0., 0., 2., 0.])
    """
    w = np.asarray(wrench_b, dtype=float)
    rotation = np.asarray(rotation_a_b, dtype=float)
    force = rotation @ w[:3]
    moment = rotation @ w[3:] + np.cross(np.asarray(origin_b_in_a, dtype=float), force)
    return np.concatenate((force, moment))
