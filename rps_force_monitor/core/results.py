"""Result records of the public API (docs/interfaces.md), over the kernels' rows of numbers."""

from __future__ import annotations

import dataclasses
import enum

from rps_force_monitor.core.screws import FloatArray

__all__ = ['ACTUATOR', 'BatchSolution', 'CONDITION', 'LEG_ANGLES', 'NORMAL', 'ORIENTATION',
           'POSITION', 'PRISMATIC', 'RESIDUAL', 'REVOLUTE', 'ROW', 'SPHERICAL', 'SampleStatus',
           'Solution']

# Where a sample's numbers lie in its row of ROW floats, as the kernels write it.
ACTUATOR = slice(0, 3)
SPHERICAL = slice(3, 12)  # (3, 3), limb by limb
PRISMATIC = slice(12, 30)  # (3, 6)
REVOLUTE = slice(30, 48)  # (3, 6)
POSITION = slice(48, 51)
ORIENTATION = slice(51, 55)  # x, y, z, w
CONDITION = 55
RESIDUAL = 56
LEG_ANGLES = slice(57, 60)
NORMAL = slice(60, 63)  # the platform z axis: what solve_pose compares
ROW = 63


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
    ``orientation_xyzw`` (4,) place the platform in the base frame. The arrays are
    views of ``row``, the kernel's numbers (:data:`ROW`,): built in a microsecond,
    where ten arrays of their own would cost several.
    """

    lengths: FloatArray
    row: FloatArray

    @property
    def actuator_forces(self) -> FloatArray:
        return self.row[ACTUATOR]

    @property
    def spherical(self) -> FloatArray:
        return self.row[SPHERICAL].reshape(3, 3)

    @property
    def prismatic(self) -> FloatArray:
        return self.row[PRISMATIC].reshape(3, 6)

    @property
    def revolute(self) -> FloatArray:
        return self.row[REVOLUTE].reshape(3, 6)

    @property
    def position(self) -> FloatArray:
        return self.row[POSITION]

    @property
    def orientation_xyzw(self) -> FloatArray:
        return self.row[ORIENTATION]

    @property
    def condition_number(self) -> float:
        return float(self.row[CONDITION])

    @property
    def residual(self) -> float:
        return float(self.row[RESIDUAL])

    @property
    def leg_angles(self) -> FloatArray:
        return self.row[LEG_ANGLES]


@dataclasses.dataclass(frozen=True, eq=False)
class BatchSolution:
    """
    N solved poses: the fields of :class:`Solution` with a leading N.

    ``ok`` (N,) marks the samples that solved; ``status`` (N,) says why the others
    did not (:class:`SampleStatus`). A failed sample's numbers are all NaN. The
    arrays are views of ``rows`` (N, :data:`ROW`); :meth:`solution` is sample k's
    :class:`Solution`.
    """

    lengths: FloatArray
    rows: FloatArray
    ok: FloatArray
    status: FloatArray

    def __len__(self) -> int:
        return int(self.ok.shape[0])

    def solution(self, k: int) -> Solution:
        """Return sample ``k`` as a :class:`Solution` (NaN numbers if it did not solve)."""
        return Solution(self.lengths[k], self.rows[k])

    @property
    def actuator_forces(self) -> FloatArray:
        return self.rows[:, ACTUATOR]

    @property
    def spherical(self) -> FloatArray:
        return self.rows[:, SPHERICAL].reshape(-1, 3, 3)

    @property
    def prismatic(self) -> FloatArray:
        return self.rows[:, PRISMATIC].reshape(-1, 3, 6)

    @property
    def revolute(self) -> FloatArray:
        return self.rows[:, REVOLUTE].reshape(-1, 3, 6)

    @property
    def position(self) -> FloatArray:
        return self.rows[:, POSITION]

    @property
    def orientation_xyzw(self) -> FloatArray:
        return self.rows[:, ORIENTATION]

    @property
    def condition_number(self) -> FloatArray:
        return self.rows[:, CONDITION]

    @property
    def residual(self) -> FloatArray:
        return self.rows[:, RESIDUAL]

    @property
    def leg_angles(self) -> FloatArray:
        return self.rows[:, LEG_ANGLES]
