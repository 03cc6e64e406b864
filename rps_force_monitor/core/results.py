"""Result records of the public API (docs/interfaces.md)."""

from __future__ import annotations

import dataclasses
import enum

from rps_force_monitor.core.screws import FloatArray

__all__ = ['BatchSolution', 'SampleStatus', 'Solution']


class SampleStatus(enum.IntEnum):
    """Why a sample of :meth:`Mechanism.solve_batch` did or did not solve."""

    OK = 0
    NON_FINITE_INPUT = 1
    UNREACHABLE = 2
    OTHER_ASSEMBLY_MODE = 3
    SINGULAR = 4
    BEYOND_STROKE = 5


@dataclasses.dataclass(frozen=True, eq=False)
class Solution:
    """
    One solved pose: actuator forces, joint reactions and the pose they hold at.

    Frames follow docs/conventions.md: ``spherical`` (3, 3) forces in
    ``limb{i}_leg_top`` axes; ``prismatic`` and ``revolute`` (3, 6) as (force;
    torque about A_i) in ``limb{i}_leg_base`` axes. ``position`` (3,) and
    ``orientation_xyzw`` (4,) place the platform in the base frame.
    """

    lengths: FloatArray
    actuator_forces: FloatArray
    spherical: FloatArray
    prismatic: FloatArray
    revolute: FloatArray
    position: FloatArray
    orientation_xyzw: FloatArray
    condition_number: float
    residual: float
    leg_angles: FloatArray


@dataclasses.dataclass(frozen=True, eq=False)
class BatchSolution:
    """
    N solved poses: the fields of :class:`Solution` with a leading N.

    ``ok`` (N,) marks the samples that solved; ``status`` (N,) says why the others
    did not (:class:`SampleStatus`). A failed sample's numbers are all NaN.
    """

    lengths: FloatArray
    actuator_forces: FloatArray
    spherical: FloatArray
    prismatic: FloatArray
    revolute: FloatArray
    position: FloatArray
    orientation_xyzw: FloatArray
    condition_number: FloatArray
    residual: FloatArray
    leg_angles: FloatArray
    ok: FloatArray
    status: FloatArray

    def __len__(self) -> int:
        return int(self.ok.shape[0])
