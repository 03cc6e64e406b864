"""
The frames of a solved cycle, as /tf and the markers carry them (docs/conventions.md).

ROS-free and message-free, shared by the live node and the replay tool so that both
publish the same transforms for the same cycle. Per cycle, seven transforms from
``{prefix}{base_frame}``:

| child | origin | axes |
|---|---|---|
| ``{prefix}{platform_frame}`` | c | the platform's: ``platform_pose`` |
| ``{prefix}limb{i}_leg_base`` | A_i | (u_i, v_i, w_i) |
| ``{prefix}limb{i}_leg_top`` | a_i = A_i + L_i w_i | (u_i, v_i, w_i) |

The leg axes are those the solver expressed the reactions in: from the leg angle
psi_i, w_i = cos psi_i n_i + sin psi_i z and v_i = w_i x u_i. The frame (u_i, n_i, z)
is the base frame turned by theta_i - 90 deg about z, and (u_i, v_i, w_i) is that
frame turned by psi_i - 90 deg about its x axis u_i, so R_base_leg's quaternion is
the product of the two half-angle quaternions, in closed form.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from rps_force_monitor.core import results
from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.geometry import Geometry
from rps_force_monitor.core.results import Solution
from rps_force_monitor.core.screws import FloatArray

__all__ = ['FrameTransform', 'TfSchedule', 'cycle_transforms', 'leg_frame_ids', 'leg_rotations',
           'mechanism_lines', 'sphere_centres', 'transform_frames', 'transform_values',
           'transform_values_many', 'warm_up']

LIMBS = (1, 2, 3)


@dataclasses.dataclass(frozen=True, slots=True)
class FrameTransform:
    """
    One transform: ``child``'s origin and axes in ``parent``.

    ``p_parent = translation + R(rotation_xyzw) p_child``: a geometry_msgs/Transform's
    fields, the rotation a unit quaternion (x, y, z, w) with w >= 0.
    """

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]


def leg_frame_ids(frame_prefix: str = '') -> tuple[tuple[str, str], ...]:
    """Return (``limb{i}_leg_base``, ``limb{i}_leg_top``) of each limb, with the prefix."""
    return tuple((f'{frame_prefix}limb{i}_leg_base', f'{frame_prefix}limb{i}_leg_top')
                 for i in LIMBS)


def _leg_axes(geometry: Geometry, leg_angles: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return w_i and v_i (rows, limb by limb; leading axes as ``leg_angles``'s but the last)."""
    c, s = np.cos(leg_angles)[..., None], np.sin(leg_angles)[..., None]
    z = np.array([0.0, 0.0, 1.0])
    return c * geometry.radial + s * z, s * geometry.radial - c * z


def _sphere_centres(geometry: Geometry, lengths: FloatArray, leg_angles: FloatArray,
                    ) -> FloatArray:
    leg, _ = _leg_axes(geometry, leg_angles)
    result: FloatArray = geometry.base_joints + np.asarray(lengths)[..., None] * leg
    return result


def _leg_rotations(geometry: Geometry, leg_angles: FloatArray) -> FloatArray:
    theta = np.arctan2(np.asarray(geometry.sin_theta), np.asarray(geometry.cos_theta))
    half_a = 0.5 * (theta - 0.5 * math.pi)  # about z, taking (x, y, z) to (u, n, z)
    half_b = 0.5 * (leg_angles - 0.5 * math.pi)  # about u, taking n to v
    ca, sa, cb, sb = np.cos(half_a), np.sin(half_a), np.cos(half_b), np.sin(half_b)
    quaternions: FloatArray = np.stack((ca * sb, sa * sb, sa * cb, ca * cb), axis=-1)
    return np.where(quaternions[..., 3:] < 0.0, -quaternions, quaternions)


def sphere_centres(geometry: Geometry, solution: Solution) -> FloatArray:
    """Return a_i = A_i + L_i w_i (rows, limb by limb), in the base frame."""
    return _sphere_centres(geometry, solution.lengths, solution.leg_angles)


def leg_rotations(geometry: Geometry, solution: Solution) -> FloatArray:
    """Return the quaternions (x, y, z, w) of R_base_leg of the three limbs, shape (3, 4)."""
    return _leg_rotations(geometry, solution.leg_angles)


def transform_frames(frame_prefix: str = '', base_frame: str = 'base',
                     platform_frame: str = 'platform') -> tuple[str, tuple[str, ...]]:
    """
    Return the parent and the seven children of a cycle's transforms, in their order.

    The parent ``{frame_prefix}{base_frame}``; the children ``{frame_prefix}{platform_frame}``,
    then per limb i = 1..3 ``limb{i}_leg_base`` and ``limb{i}_leg_top``, prefixed.
    """
    children = [frame_prefix + platform_frame]
    for base_id, top_id in leg_frame_ids(frame_prefix):
        children += [base_id, top_id]
    return frame_prefix + base_frame, tuple(children)


def transform_values(geometry: Geometry, solution: Solution) -> FloatArray:
    """
    Return the numbers of the seven transforms, shape (7, 7), in :func:`transform_frames` order.

    Each row is a translation (3) and a quaternion (x, y, z, w): the platform's pose
    (``Solution.position``, ``Solution.orientation_xyzw``), then per limb (A_i, q_i)
    and (a_i, q_i), q_i the quaternion of R_base_leg.
    """
    values: FloatArray = transform_values_many(geometry, solution.lengths[None],
                                               solution.row[None])[0]
    return values


def transform_values_many(geometry: Geometry, lengths: FloatArray, rows: FloatArray,
                          ) -> FloatArray:
    """Return :func:`transform_values` of N solved cycles, (N, 7, 7): lengths (N, 3), rows."""
    values = np.empty((len(rows), 7, 7))
    _transforms(geometry.radial, geometry.base_joints,
                np.ascontiguousarray(lengths, dtype=np.float64),
                np.ascontiguousarray(rows, dtype=np.float64), values)
    return values


def warm_up(geometry: Geometry) -> float:
    """Compile the transforms' kernel (/tf), or load it from the cache; return the seconds."""
    start = time.perf_counter()
    transform_values_many(geometry, np.full((1, 3), 0.5), np.zeros((1, results.ROW)))
    return time.perf_counter() - start


@kernel
def _transforms(radial: FloatArray, base_joints: FloatArray, lengths: FloatArray,
                rows: FloatArray, out: FloatArray) -> None:
    """
    Write the seven transforms of each row (N, ROW) into ``out`` (N, 7, 7).

    Compiled: the node does this for every cycle it publishes /tf for, where NumPy on
    (3,)-shaped arrays cost 40 us a cycle. The leg axis w_i = cos psi_i n_i + sin psi_i z
    (n_i = (cos theta_i, sin theta_i, 0)), a_i = A_i + L_i w_i, and R_base_leg's
    quaternion the product of the half-angle turns about z (theta_i - 90 deg) and about
    u_i (psi_i - 90 deg), w >= 0.
    """
    angles = results.LEG_ANGLES.start
    position, orientation = results.POSITION.start, results.ORIENTATION.start
    cos_a, sin_a = np.empty(3), np.empty(3)
    for i in range(3):  # about z, taking (x, y, z) to (u, n, z)
        half_a = 0.5 * (math.atan2(radial[i, 1], radial[i, 0]) - 0.5 * math.pi)
        cos_a[i], sin_a[i] = math.cos(half_a), math.sin(half_a)
    for k in range(rows.shape[0]):
        row, values = rows[k], out[k]
        for j in range(3):  # element by element: a slice copy compiles a shape check's message
            values[0, j] = row[position + j]
        for j in range(4):
            values[0, 3 + j] = row[orientation + j]
        for i in range(3):
            psi = row[angles + i]
            c, s = math.cos(psi), math.sin(psi)
            half = 0.5 * (psi - 0.5 * math.pi)
            cb, sb = math.cos(half), math.sin(half)
            ca, sa = cos_a[i], sin_a[i]
            sign = -1.0 if ca * cb < 0.0 else 1.0
            top = values[2 + 2 * i]
            for j in range(3):
                values[1 + 2 * i, j] = base_joints[i, j]
                top[j] = base_joints[i, j] + lengths[k, i] * (c * radial[i, j]
                                                              + (s if j == 2 else 0.0))
            for at in (1 + 2 * i, 2 + 2 * i):
                values[at, 3] = sign * ca * sb
                values[at, 4] = sign * sa * sb
                values[at, 5] = sign * sa * cb
                values[at, 6] = sign * ca * cb


def cycle_transforms(geometry: Geometry, solution: Solution, *, frame_prefix: str = '',
                     base_frame: str = 'base',
                     platform_frame: str = 'platform') -> tuple[FrameTransform, ...]:
    """
    Return the seven transforms of one solved cycle, parent ``{frame_prefix}{base_frame}``.

    In this order: the platform, then per limb i = 1..3 ``limb{i}_leg_base`` and
    ``limb{i}_leg_top`` (origins A_i and a_i, axes u_i, v_i, w_i).
    """
    parent, children = transform_frames(frame_prefix, base_frame, platform_frame)
    return tuple(FrameTransform(parent, child, tuple(row[:3]),  # type: ignore[arg-type]
                                tuple(row[3:]))  # type: ignore[arg-type]
                 for child, row in zip(children,
                                       transform_values(geometry, solution).tolist()))


Point = tuple[float, float, float]


def mechanism_lines(geometry: Geometry,
                    solution: Solution) -> tuple[tuple[str, tuple[Point, ...]], ...]:
    """
    Return the lines that draw the mechanism, (name, points), in the base frame.

    ``limb{i}_leg``: A_i to a_i, for i = 1..3; ``platform``: the outline a_1 a_2 a_3 a_1.
    """
    tops = [tuple(p) for p in sphere_centres(geometry, solution).tolist()]
    bases = [tuple(p) for p in geometry.base_joints.tolist()]
    lines: list[tuple[str, tuple[Point, ...]]] = [
        (f'limb{i}_leg', (base, top))  # type: ignore[list-item]
        for i, base, top in zip(LIMBS, bases, tops)]
    lines.append(('platform', (tops[0], tops[1], tops[2], tops[0])))  # type: ignore[arg-type]
    return tuple(lines)


class TfSchedule:
    """
    Which solved cycles publish /tf: every one, or one per ``period`` seconds of their stamps.

    A cycle is due when it is the first, when ``period`` is 0, when its stamp is at
    least ``period`` after the last due cycle's, or when its stamp is earlier than that
    (time went backwards: the schedule starts again from it).
    """

    def __init__(self, period: float = 0.0) -> None:
        self.period = period
        self._last: int | None = None

    @property
    def period(self) -> float:
        """Seconds of stamps between two due cycles; 0: every cycle."""
        return self._period_ns * 1e-9

    @period.setter
    def period(self, seconds: float) -> None:
        self._period_ns = max(0, int(round(seconds * 1e9)))

    def reset(self) -> None:
        """Make the next cycle due."""
        self._last = None

    def due(self, stamp_ns: int) -> bool:
        """Return whether the cycle of this stamp publishes /tf (and count it if so)."""
        last = self._last
        if (last is None or self._period_ns == 0 or stamp_ns < last
                or stamp_ns - last >= self._period_ns):
            self._last = stamp_ns
            return True
        return False
