"""
The platform wrench from the drives' residual: three equations, a contact model for the rest.

The residual r = G W (:mod:`~rps_force_monitor.core.observer`) has three components;
the wrench has six. The other three are carried by the joints' constraint forces and
never reach the drives, so a model of the contact must fix them (docs/method.md,
section 9, Eq. E6): W = B x with x three unknowns, and ``(G B) x = r``.

- ``tool_force``: a pure force f at the tool point p (platform frame, m):
  ``W = (f; p x f)``, x = f.
- ``heave_tilt``: a force along the platform normal and the two moments about its
  in-plane axes, at c: ``W = (0, 0, f_z; m_x, m_y, 0)``, x = (f_z, m_x / r, m_y / r)
  with r the platform radius, so that the condition number compares like with like.

Whether the drives see x at all is a number: the 1-norm condition number of G B (the
solver's own measure, Eq. (8)).
Above the limit the estimate is refused, never guessed: a tool point in the platform's
plane at the home pose, say, puts horizontal forces where only the constraints feel them.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.screws import FloatArray

__all__ = ['ContactModel', 'WrenchEstimate', 'contact_basis', 'estimate_wrench',
           'solve_contact']


class ContactModel(enum.Enum):
    """The contact model that closes the estimate (parameter ``effort_model``)."""

    TOOL_FORCE = 'tool_force'
    HEAVE_TILT = 'heave_tilt'


class WrenchEstimate(NamedTuple):
    """A platform wrench from the drives (platform frame, torque about c), or why not."""

    wrench: FloatArray  # (6,), NaN when not observable
    unknowns: FloatArray  # (3,) x of the model
    condition_number: float
    observable: bool


def contact_basis(model: ContactModel, tool_point: ArrayLike,
                  platform_radius: float) -> FloatArray:
    """Return B (6, 3): the platform wrench (platform frame, torque about c) per unit x."""
    basis = np.zeros((6, 3))
    if model is ContactModel.TOOL_FORCE:
        p = np.asarray(tool_point, dtype=float)
        basis[:3] = np.eye(3)
        # p x f = [p]x f
        basis[3:] = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
    else:
        basis[2, 0] = 1.0
        basis[3, 1] = basis[4, 2] = platform_radius
    return basis


@kernel
def _column_norm(a: FloatArray) -> float:
    """Return the 1-norm of a 3 x 3 matrix: its largest column sum of magnitudes."""
    return max(abs(a[0, 0]) + abs(a[1, 0]) + abs(a[2, 0]), abs(a[0, 1]) + abs(a[1, 1])
               + abs(a[2, 1]), abs(a[0, 2]) + abs(a[1, 2]) + abs(a[2, 2]))


@kernel
def solve_contact(wrench_map: FloatArray, residual: FloatArray, basis: FloatArray,
                  condition_limit: float, matrix: FloatArray, inverse: FloatArray,
                  wrench: FloatArray, unknowns: FloatArray) -> float:
    """
    Solve ``(G B) x = r`` (Eq. E6) into ``unknowns`` (3,) and W = B x into ``wrench`` (6,).

    ``matrix`` and ``inverse`` (3, 3) are scratch. Returns the 1-norm condition number
    of G B (the inverse by its adjugate: infinite when it is exactly singular); above
    ``condition_limit`` (or not finite) ``wrench`` and ``unknowns`` are NaN.
    """
    for i in range(3):
        for j in range(3):
            value = 0.0
            for k in range(6):
                value += wrench_map[i, k] * basis[k, j]
            matrix[i, j] = value
    a = matrix
    inverse[0, 0] = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    inverse[0, 1] = a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]
    inverse[0, 2] = a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    inverse[1, 0] = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    inverse[1, 1] = a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]
    inverse[1, 2] = a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    inverse[2, 0] = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    inverse[2, 1] = a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]
    inverse[2, 2] = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    det = a[0, 0] * inverse[0, 0] + a[0, 1] * inverse[1, 0] + a[0, 2] * inverse[2, 0]
    condition = math.inf
    if det != 0.0:
        for i in range(3):
            for j in range(3):
                inverse[i, j] /= det
        condition = _column_norm(a) * _column_norm(inverse)
    if not condition <= condition_limit:
        for k in range(6):
            wrench[k] = math.nan
        for i in range(3):
            unknowns[i] = math.nan
        return condition
    for i in range(3):
        unknowns[i] = (inverse[i, 0] * residual[0] + inverse[i, 1] * residual[1]
                       + inverse[i, 2] * residual[2])
    for k in range(6):
        wrench[k] = (basis[k, 0] * unknowns[0] + basis[k, 1] * unknowns[1]
                     + basis[k, 2] * unknowns[2])
    return condition


def estimate_wrench(wrench_map: FloatArray, residual: ArrayLike, basis: FloatArray,
                    condition_limit: float) -> WrenchEstimate:
    """
    Solve ``(G B) x = r`` for the model's unknowns (Eq. E6), and W = B x.

    ``wrench_map`` G (3, 6), ``residual`` r (3,), ``basis`` B of :func:`contact_basis`.
    Refused (``observable`` False, NaN wrench) when the 1-norm condition number of G B
    exceeds ``condition_limit`` or is not finite: :func:`solve_contact` on arrays.
    """
    wrench, unknowns = np.empty(6), np.empty(3)
    condition = solve_contact(np.ascontiguousarray(wrench_map, dtype=float),
                              np.asarray(residual, dtype=float), basis, condition_limit,
                              np.empty((3, 3)), np.empty((3, 3)), wrench, unknowns)
    return WrenchEstimate(wrench, unknowns, float(condition), bool(condition <= condition_limit))
