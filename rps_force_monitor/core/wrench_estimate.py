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

Whether the drives see x at all is a number: the condition number of G B (2-norm).
Above the limit the estimate is refused, never guessed: a tool point in the platform's
plane at the home pose, say, puts horizontal forces where only the constraints feel them.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.screws import FloatArray

__all__ = ['ContactModel', 'WrenchEstimate', 'contact_basis', 'estimate_wrench']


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


def estimate_wrench(wrench_map: FloatArray, residual: ArrayLike, basis: FloatArray,
                    condition_limit: float) -> WrenchEstimate:
    """
    Solve ``(G B) x = r`` for the model's unknowns (Eq. E6), and W = B x.

    ``wrench_map`` G (3, 6), ``residual`` r (3,), ``basis`` B of :func:`contact_basis`.
    Refused (``observable`` False, NaN wrench) when the condition number of G B
    exceeds ``condition_limit`` or is not finite.
    """
    matrix = wrench_map @ basis
    singular = np.linalg.svd(matrix, compute_uv=False)
    condition = float(singular[0] / singular[-1]) if singular[-1] > 0.0 else float('inf')
    if not condition <= condition_limit:
        nan = np.full(3, np.nan)
        return WrenchEstimate(np.full(6, np.nan), nan, condition, False)
    unknowns = np.linalg.solve(matrix, np.asarray(residual, dtype=float))
    return WrenchEstimate(basis @ unknowns, unknowns, condition, True)
