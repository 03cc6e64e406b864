"""The public facade: a configured 3-RPS that solves one pose or a batch (docs/interfaces.md)."""

from __future__ import annotations

from collections.abc import Mapping
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.decoupled import Reactions, solve_decoupled
from rps_force_monitor.core.geometry import Geometry
from rps_force_monitor.core.kinematics import (
    complete_leg_state, forward_kinematics, forward_kinematics_single, inverse_kinematics,
    leg_state_from_poses, LegState, Poses, to_poses, WARM_START_RADIUS)
from rps_force_monitor.core.loads import (
    BODY_NAMES, check_wrenches, gather_loads, PLATFORM_WRENCH_FRAMES)
from rps_force_monitor.core.motion import inertia_loads, motion_of
from rps_force_monitor.core.results import BatchSolution, SampleStatus, Solution
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.vectors import ARRAY
from rps_force_monitor.errors import (
    BelowBaseError, BeyondStrokeError, ForwardKinematicsError, InputError, PoseOutOfRangeError,
    SingularPoseError, UnreachablePoseError)
from rps_force_monitor.params.records import MechanismConfig
from rps_force_monitor.params.tables import NODE_NAME

__all__ = ['Mechanism', 'POSE_TOLERANCE']

# How far (m for the platform centre c, rad for its normal) the pose forward kinematics
# returns may lie from the pose asked of solve_pose: rounding, far below any physical scale.
POSE_TOLERANCE = 1e-9

_SAMPLE_STATUS = np.array([SampleStatus.OK, SampleStatus.UNREACHABLE,
                           SampleStatus.OTHER_ASSEMBLY_MODE, SampleStatus.UNREACHABLE],
                          dtype=np.int8)  # indexed by FkStatus


class Mechanism:
    """
    A configured 3-RPS: kinematics and the force-decoupling solver.

    :meth:`solve` remembers the last forward-kinematics solution and warm-starts
    the next one from it, as a monitor following a smooth motion wants; call
    :meth:`reset` after a jump (a bag restarted, say). An instance is not meant to
    be shared between threads.
    """

    def __init__(self, config: MechanismConfig) -> None:
        self.config = config
        self.geometry = Geometry.from_config(config)
        # The last two leg-angle solutions of solve(): the next start extrapolates them.
        self._warm_leg_angles: list[float] | None = None
        self._previous_leg_angles: list[float] | None = None

    @classmethod
    def from_params_file(cls, path: str | Path, *, node_name: str = NODE_NAME) -> Mechanism:
        """Build from a ROS 2 parameters file (docs/interfaces.md keys)."""
        return cls(MechanismConfig.from_params_file(path, node_name=node_name))

    def reset(self) -> None:
        """Forget the warm start: the next :meth:`solve` starts from the home assembly mode."""
        self._warm_leg_angles = None
        self._previous_leg_angles = None

    def inverse_kinematics(self, height: ArrayLike, tilt_azimuth: ArrayLike,
                           tilt: ArrayLike) -> Poses:
        """Poses, leg lengths included, from height z, tilt azimuth phi and tilt (rad)."""
        return inverse_kinematics(self.geometry, height, tilt_azimuth, tilt)

    def solve(self, lengths: ArrayLike, platform_wrench: ArrayLike | None = None,
              body_wrenches: Mapping[str, ArrayLike] | None = None, *,
              platform_wrench_frame: str = 'base_axes_at_c', leg_rates: ArrayLike | None = None,
              leg_accelerations: ArrayLike | None = None) -> Solution:
        """
        Solve one pose from its leg lengths (3,) and its loads.

        ``platform_wrench`` (6,) is in base axes with its force through c;
        ``body_wrenches`` maps body names (``platform``, ``limb{i}_s``, ``limb{i}_t``)
        to (6,) wrenches in base axes with their force through the body's reference
        point. Configured gravity is included. ``platform_wrench_frame`` ``'base'``
        reads the platform wrench as the ROS ``base`` frame has it (torque about O),
        ``'platform'`` in platform axes with torque about c. With ``leg_rates`` (3,)
        (m/s) and/or ``leg_accelerations`` (3,) (m/s^2), the other zero, every body's
        inertia force and moment joins the loads (kinetostatics). Raises
        :class:`~rps_force_monitor.errors.InputError` for bad arguments,
        :class:`~rps_force_monitor.errors.ForwardKinematicsError` when no pose
        closes, :class:`~rps_force_monitor.errors.BeyondStrokeError` for a length
        outside ``leg_length_range`` (lengths that close no pose are unreachable
        first), :class:`~rps_force_monitor.errors.SingularPoseError` above
        ``condition_number_limit``.
        """
        lengths_arr = _as_floats('lengths', lengths, (3,))
        _finite('lengths', lengths_arr)
        platform, bodies, motion = _single_loads(platform_wrench, body_wrenches, leg_rates,
                                                 leg_accelerations)
        start = self._warm_leg_angles
        previous = self._previous_leg_angles
        if start is not None and previous is not None and max(
                abs(x - y) for x, y in zip(start, previous)) < WARM_START_RADIUS:
            # At a steady control rate the linear extrapolation of the last two
            # solutions starts one Newton iteration closer than the last one alone.
            start = [2.0 * x - y for x, y in zip(start, previous)]
        state = forward_kinematics_single(self.geometry, lengths_arr, start)
        self._check_stroke(lengths_arr)  # before it is remembered: no pose to continue from
        self._previous_leg_angles = self._warm_leg_angles
        self._warm_leg_angles = state.leg_angles
        return self._solution(state, lengths_arr, platform, bodies, platform_wrench_frame,
                              motion)

    def solve_pose(self, height: float, tilt_azimuth: float, tilt: float,
                   platform_wrench: ArrayLike | None = None,
                   body_wrenches: Mapping[str, ArrayLike] | None = None, *,
                   platform_wrench_frame: str = 'base_axes_at_c',
                   leg_rates: ArrayLike | None = None,
                   leg_accelerations: ArrayLike | None = None,
                   pose_tolerance: float = POSE_TOLERANCE) -> Solution:
        """
        Solve the pose of height z (m), tilt azimuth phi and tilt (rad), or refuse it.

        The leg lengths follow by inverse kinematics. The same lengths also close
        other poses (other assembly modes, some of them with the platform above the
        base), so forward kinematics starts from this pose's own leg angles, never
        from the home guess, and must end within ``pose_tolerance`` (m for c, rad
        for the platform normal) of it. Loads and options are those of
        :meth:`solve`, whose warm start this leaves alone. Raises
        :class:`~rps_force_monitor.errors.InputError` for a non-finite value,
        :class:`~rps_force_monitor.errors.PoseOutOfRangeError` for a tilt outside
        [0, 90) deg, :class:`~rps_force_monitor.errors.BelowBaseError` when a sphere
        centre is not above the base,
        :class:`~rps_force_monitor.errors.BeyondStrokeError` for a leg length
        outside ``leg_length_range``,
        :class:`~rps_force_monitor.errors.SingularPoseError` above
        ``condition_number_limit``, and
        :class:`~rps_force_monitor.errors.UnreachablePoseError` when forward
        kinematics does not return to the pose.
        """
        z, phi, beta = (_finite_scalar(name, value) for name, value in (
            ('height', height), ('tilt_azimuth', tilt_azimuth), ('tilt', tilt)))
        pose = (f'pose (z {z:.6g} m, tilt azimuth {math.degrees(phi):.6g} deg, tilt '
                f'{math.degrees(beta):.6g} deg)')
        if not 0.0 <= beta < 0.5 * math.pi:
            raise PoseOutOfRangeError(
                f'{pose} is outside the parametrisation: the tilt must be in [0, 90) deg, '
                'the platform facing up (a tilt the other way is the same tilt at the '
                'azimuth + 180 deg)')
        poses = self.inverse_kinematics(z, phi, beta)
        heights = poses.sphere_centres[0, :, 2]
        low = int(np.argmin(heights))
        if not heights[low] > 0.0:
            raise BelowBaseError(
                f'{pose} is below the base: sphere centre a{low + 1} is at z = '
                f'{heights[low]:.6g} m, and every sphere centre must be above the base (z > 0)')
        lengths = poses.lengths[0]
        self._check_stroke(lengths)
        platform, bodies, motion = _single_loads(platform_wrench, body_wrenches, leg_rates,
                                                 leg_accelerations)
        try:
            state: LegState | None = forward_kinematics_single(
                self.geometry, lengths, poses.leg_angles[0].tolist(), cold_start=False)
        except ForwardKinematicsError:
            state = None
        deviation = math.inf if state is None else _pose_deviation(state, poses)
        if state is None or not deviation <= pose_tolerance:
            # Where the lengths do not pin the pose down, the pose is singular.
            self._check_condition(float(self.solve_poses(poses).condition_number[0]), lengths,
                                  pose)
            ending = ('does not converge' if state is None else
                      f'ends {deviation:.3g} away, beyond pose_tolerance {pose_tolerance:g}')
            raise UnreachablePoseError(
                f'{pose} is unreachable: forward kinematics at its leg lengths '
                f'({_shown(lengths)}) m, started from the pose, {ending}')
        return self._solution(state, lengths, platform, bodies, platform_wrench_frame, motion,
                              pose)

    def solve_batch(self, lengths: ArrayLike, platform_wrench: ArrayLike | None = None,
                    body_wrenches: Mapping[str, ArrayLike] | None = None, *,
                    platform_wrench_frame: str = 'base_axes_at_c',
                    leg_rates: ArrayLike | None = None,
                    leg_accelerations: ArrayLike | None = None) -> BatchSolution:
        """
        Solve N poses at once: ``lengths`` (N, 3); wrenches (N, 6), or (6,) for all.

        Every sample starts forward kinematics from the home assembly mode, so a
        result does not depend on the order of the samples. A sample that cannot be
        solved never raises: ``ok`` is False, ``status`` says why, its numbers are NaN.
        ``leg_rates`` and ``leg_accelerations`` are (N, 3), as in :meth:`solve`.
        """
        lengths_arr = _as_floats('lengths', lengths, (-1, 3))
        n = lengths_arr.shape[0]
        platform = None if platform_wrench is None else check_wrenches(
            'platform_wrench', platform_wrench, n)
        bodies = _check_bodies(body_wrenches, n)
        motion = _motion_inputs(leg_rates, leg_accelerations, n)
        finite = np.all(np.isfinite(lengths_arr), axis=1)
        for values in (([] if platform is None else [platform]) + list(bodies.values())
                       + list(motion or ())):
            finite &= np.all(np.isfinite(values), axis=1)

        state, fk_status = forward_kinematics(self.geometry, lengths_arr)
        status = np.where(finite, _SAMPLE_STATUS[fk_status], SampleStatus.NON_FINITE_INPUT)
        shortest, longest = self.config.leg_length_range
        beyond = np.any((lengths_arr < shortest) | (lengths_arr > longest), axis=1)
        status[(status == SampleStatus.OK) & beyond] = SampleStatus.BEYOND_STROKE
        solved = np.flatnonzero(status == SampleStatus.OK)
        if solved.size < n:  # solve only what closed: no NaN through the linear algebra
            state = _take(self.geometry, state, solved)
        reactions = self._solve_state(
            state,
            None if platform is None else _columns(platform[solved]),
            {name: _columns(wrench[solved]) for name, wrench in bodies.items()},
            platform_wrench_frame,
            None if motion is None else [_columns(m[solved]) for m in motion])
        singular = ~(reactions.condition_number <= self.config.condition_number_limit)
        status[solved[singular]] = SampleStatus.SINGULAR
        ok = status == SampleStatus.OK
        poses = to_poses(state)

        def spread(values: FloatArray) -> FloatArray:
            if solved.size == n and not singular.any():
                return values
            out = np.full((n,) + values.shape[1:], np.nan)
            out[solved] = values
            out[~ok] = np.nan
            return out

        return BatchSolution(
            lengths=lengths_arr,
            actuator_forces=spread(reactions.actuator_forces),
            spherical=spread(reactions.spherical),
            prismatic=spread(reactions.prismatic),
            revolute=spread(reactions.revolute),
            position=spread(poses.position),
            orientation_xyzw=spread(poses.orientation_xyzw),
            condition_number=spread(reactions.condition_number),
            residual=spread(reactions.residual),
            leg_angles=spread(poses.leg_angles),
            ok=ok,
            status=status,
        )

    def solve_poses(self, poses: Poses, platform_wrench: ArrayLike | None = None,
                    body_wrenches: Mapping[str, ArrayLike] | None = None) -> Reactions:
        """
        Solve given poses (from :meth:`inverse_kinematics`, say); no singularity check.

        The returned fields have a leading N; ``condition_number`` tells singular
        poses apart.
        """
        n = len(poses)
        platform = None if platform_wrench is None else _columns(
            check_wrenches('platform_wrench', platform_wrench, n))
        bodies = {name: _columns(w) for name, w in _check_bodies(body_wrenches, n).items()}
        return self._solve_state(leg_state_from_poses(self.geometry, poses), platform, bodies,
                                 'base_axes_at_c', None)

    def _check_stroke(self, lengths: FloatArray) -> None:
        shortest, longest = self.config.leg_length_range
        for k, length in enumerate(lengths.tolist()):
            if not shortest <= length <= longest:
                raise BeyondStrokeError(
                    f'leg lengths ({_shown(lengths)}) m are beyond the stroke: leg {k + 1} at '
                    f'{length:.6g} m is outside leg_length_range [{shortest:g}, {longest:g}] m')

    def _check_condition(self, condition: float, lengths: FloatArray,
                         pose: str | None = None) -> None:
        limit = self.config.condition_number_limit
        if not condition <= limit:
            pose = pose or f'pose at leg lengths ({_shown(lengths)}) m'
            raise SingularPoseError(f'{pose} is singular: condition number {condition:.3g} '
                                    f'exceeds condition_number_limit {limit:g}', condition)

    def _solution(self, state: LegState, lengths: FloatArray, platform: list[float] | None,
                  bodies: Mapping[str, list[float]], platform_wrench_frame: str,
                  motion: list[list[float]] | None, pose: str | None = None) -> Solution:
        """Solve one forward-kinematics state; refuse it above ``condition_number_limit``."""
        reactions = self._solve_state(state, platform, bodies, platform_wrench_frame, motion)
        condition = float(reactions.condition_number)
        self._check_condition(condition, lengths, pose)
        return Solution(
            lengths=lengths,
            actuator_forces=reactions.actuator_forces,
            spherical=reactions.spherical,
            prismatic=reactions.prismatic,
            revolute=reactions.revolute,
            position=np.array(state.position),
            orientation_xyzw=np.array(state.orientation_xyzw()),
            condition_number=condition,
            residual=float(reactions.residual),
            leg_angles=np.array(state.leg_angles),
        )

    def _solve_state(self, state: LegState, platform: list[Any] | None,
                     bodies: Mapping[str, list[Any]], platform_wrench_frame: str,
                     motion: list[list[Any]] | None) -> Reactions:
        if platform_wrench_frame not in PLATFORM_WRENCH_FRAMES:
            raise InputError(f'unknown platform_wrench_frame {platform_wrench_frame!r}: '
                             f'expected one of {", ".join(PLATFORM_WRENCH_FRAMES)}')
        inertia = None
        if motion is not None:  # d'Alembert: the inertia wrenches are loads like any other
            inertia = inertia_loads(self.geometry, state,
                                    motion_of(self.geometry, state, motion[0], motion[1]))
        loads = gather_loads(self.geometry, state, platform_wrench=platform,
                             platform_wrench_frame=platform_wrench_frame, body_wrenches=bodies,
                             inertia=inertia)
        return solve_decoupled(self.geometry, state, loads)


def _as_floats(name: str, value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(f'`{name}` must be numbers, got {value!r}') from err
    if array.ndim != len(shape) or any(s not in (-1, a) for s, a in zip(shape, array.shape)):
        shown = '(' + ', '.join('N' if s == -1 else str(s) for s in shape) + (
            ',)' if len(shape) == 1 else ')')
        raise InputError(f'Expected `{name}` to have shape {shown}, got {array.shape}.')
    return array


_MOTION = ('leg_rates', 'leg_accelerations')


def _shown(values: FloatArray) -> str:
    return ', '.join(f'{x:.6g}' for x in values.tolist())


def _finite_scalar(name: str, value: Any) -> float:
    number = float(_as_floats(name, value, ()))
    if not math.isfinite(number):
        raise InputError(f'`{name}` must be finite, got {number}')
    return number


def _pose_deviation(state: LegState, poses: Poses) -> float:
    """Largest difference of c (m) and of the platform normal (rad) between two poses."""
    asked = list(poses.position[0]) + list(poses.rotation[0][:, 2])
    solved = list(state.position) + list(state.normal)
    return max(abs(float(x) - float(y)) for x, y in zip(solved, asked))


def _single_loads(platform_wrench: ArrayLike | None,
                  body_wrenches: Mapping[str, ArrayLike] | None, leg_rates: ArrayLike | None,
                  leg_accelerations: ArrayLike | None,
                  ) -> tuple[list[float] | None, dict[str, list[float]], list[list[float]] | None]:
    """One sample's loads, checked: platform wrench, body wrenches, leg motion."""
    platform = None
    if platform_wrench is not None:
        platform = _finite('platform_wrench',
                           check_wrenches('platform_wrench', platform_wrench, None))
    bodies = {name: _finite(f'body_wrenches[{name!r}]', wrench)
              for name, wrench in _check_bodies(body_wrenches, None).items()}
    return platform, bodies, _single_motion(leg_rates, leg_accelerations)


def _single_motion(rates: ArrayLike | None,
                   accelerations: ArrayLike | None) -> list[list[float]] | None:
    """One sample's leg rates and accelerations as floats, zero for the one not given."""
    if rates is None and accelerations is None:
        return None
    values = []
    for name, x in zip(_MOTION, (rates, accelerations)):
        if x is None:
            values.append([0.0, 0.0, 0.0])
        elif isinstance(x, (tuple, list)) and len(x) == 3 and type(x[0]) is type(
                x[1]) is type(x[2]) is float and math.isfinite(x[0] + x[1] + x[2]):
            values.append(list(x))  # a cycle's own finite floats: no NumPy round trip
        else:
            values.append(_finite(name, _as_floats(name, x, (3,))))
    return values


def _motion_inputs(rates: ArrayLike | None, accelerations: ArrayLike | None,
                   count: int) -> tuple[FloatArray, FloatArray] | None:
    """N samples' leg rates and accelerations as arrays, zero for the one not given."""
    if rates is None and accelerations is None:
        return None
    values = [np.zeros((count, 3)) if x is None else _as_floats(name, x, (-1, 3))
              for name, x in zip(_MOTION, (rates, accelerations))]
    for name, x in zip(_MOTION, values):
        if x.shape[0] != count:
            raise InputError(f'Expected `{name}` to have shape (N, 3) with N = {count}, '
                             f'got {x.shape}.')
    return values[0], values[1]


def _finite(name: str, array: FloatArray) -> list[float]:
    """Return the values as floats (single-sample components), if all are finite."""
    values = array.tolist()
    if not all(map(math.isfinite, values)):
        raise InputError(f'`{name}` must be finite, got {values}')
    return values  # type: ignore[no-any-return]


def _check_bodies(body_wrenches: Mapping[str, ArrayLike] | None,
                  count: int | None) -> dict[str, FloatArray]:
    checked = {}
    for name, wrench in (body_wrenches or {}).items():
        if name not in BODY_NAMES:
            raise InputError(f'unknown body {name!r}: expected one of {", ".join(BODY_NAMES)}')
        checked[name] = check_wrenches(f'body_wrenches[{name!r}]', wrench, count)
    return checked


def _columns(array: FloatArray) -> list[FloatArray]:
    """(N, k) -> k contiguous (N,) components."""
    return list(np.ascontiguousarray(np.asarray(array).T))


def _take(geometry: Geometry, state: LegState, index: FloatArray) -> LegState:
    """Keep the samples ``index`` of a batch state."""
    lengths = [x[index] for x in state.lengths]
    angles = [x[index] for x in state.leg_angles]
    return complete_leg_state(geometry, lengths, angles, ARRAY)
