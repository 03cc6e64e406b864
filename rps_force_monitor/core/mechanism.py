"""The public facade: a configured 3-RPS that solves one pose or a batch (docs/interfaces.md)."""

from __future__ import annotations

from collections.abc import Mapping
import math
from pathlib import Path
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.decoupled import Reactions
from rps_force_monitor.core.geometry import Geometry
from rps_force_monitor.core.kinematics import (
    COLD, fk_error, FkStatus, GIVEN, inverse_kinematics, Poses, WARM)
from rps_force_monitor.core.loads import BODY_NAMES, check_wrenches, PLATFORM_WRENCH_FRAMES
from rps_force_monitor.core.results import (
    ACTUATOR, BatchSolution, CONDITION, NORMAL, POSITION, PRISMATIC, RESIDUAL, REVOLUTE, ROW,
    SampleStatus, Solution, SPHERICAL)
from rps_force_monitor.core.sample import (
    IN_ACCELERATIONS, IN_BODIES, IN_LENGTHS, IN_RATES, IN_WRENCH, INPUTS, solve_one,
    solve_samples)
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.errors import (
    BelowBaseError, BeyondStrokeError, InputError, PoseOutOfRangeError, SingularPoseError,
    UnreachablePoseError)
from rps_force_monitor.params.records import MechanismConfig
from rps_force_monitor.params.tables import NODE_NAME

__all__ = ['Mechanism', 'POSE_TOLERANCE']

# How far (m for the platform centre c, rad for its normal) the pose forward kinematics
# returns may lie from the pose asked of solve_pose: rounding, far below any physical scale.
POSE_TOLERANCE = 1e-9

_OK, _NON_FINITE, _OTHER_MODE, _SINGULAR, _BEYOND_STROKE = (
    SampleStatus.OK, SampleStatus.NON_FINITE_INPUT, SampleStatus.OTHER_ASSEMBLY_MODE,
    SampleStatus.SINGULAR, SampleStatus.BEYOND_STROKE)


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
        # The last two leg-angle solutions of solve() (rows), of which _count are set:
        # the next start extrapolates them.
        self._memory = np.zeros((2, 3))
        self._count = 0
        # One sample's inputs, packed as the kernel takes them and refilled at every call;
        # the body wrenches are zeroed only when a call has left some.
        self._inputs = np.zeros(INPUTS)
        self._views = {'lengths': self._inputs[IN_LENGTHS],
                       'platform_wrench': self._inputs[IN_WRENCH],
                       'leg_rates': self._inputs[IN_RATES],
                       'leg_accelerations': self._inputs[IN_ACCELERATIONS],
                       'body_wrenches': self._inputs[IN_BODIES].reshape(7, 6)}
        self._bodies_loaded = False
        self._moved = False

    @classmethod
    def from_params_file(cls, path: str | Path, *, node_name: str = NODE_NAME) -> Mechanism:
        """Build from a ROS 2 parameters file (docs/interfaces.md keys)."""
        return cls(MechanismConfig.from_params_file(path, node_name=node_name))

    def reset(self) -> None:
        """Forget the warm start: the next :meth:`solve` starts from the home assembly mode."""
        self._count = 0

    def warm_up(self, *, batch: bool = True) -> float:
        """
        Compile the kernels, or load them from the cache, before the first real solve.

        A monitor calls this before it subscribes, so that no cycle pays for it. With
        ``batch`` False only :meth:`solve`'s kernel. Returns the seconds it took.
        """
        start = time.perf_counter()
        g = self.geometry.kernel
        inputs = np.zeros(INPUTS)
        inputs[IN_LENGTHS] = 1.0
        solve_one(g, inputs, COLD, np.zeros((2, 3)), 0, 0, False, np.empty(ROW))
        if batch:  # through solve_batch: the very argument types every batch passes
            self.solve_batch(np.ones((1, 3)))
        return time.perf_counter() - start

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
        outside ``leg_length_range`` (checked before forward kinematics: 1e9 m is
        beyond the stroke, not unreachable),
        :class:`~rps_force_monitor.errors.SingularPoseError` above ``condition_number_limit``.
        """
        frame, moving = self._single_inputs(lengths, platform_wrench, body_wrenches,
                                            platform_wrench_frame, leg_rates, leg_accelerations)
        out = np.empty(ROW)
        status = solve_one(self.geometry.kernel, self._inputs, WARM, self._memory, self._count,
                           frame, moving, out)
        return self.solved(status, out)

    def warm_start(self) -> tuple[FloatArray, FloatArray, FloatArray, int]:
        """
        Return what a compiled caller needs to solve as :meth:`solve` does, warm-started.

        The geometry's kernel array, the packed inputs (lengths, wrench, rates and
        accelerations to fill; no body wrenches), the last leg angles and how many of
        them are set. Pass the solve's status and row to :meth:`solved` afterwards.
        """
        if self._bodies_loaded:
            self._views['body_wrenches'][:] = 0.0
            self._bodies_loaded = False
        self._moved = True  # the caller may leave rates behind: the next solve() clears them
        return self.geometry.kernel, self._inputs, self._memory, self._count

    def solved(self, status: int, out: FloatArray) -> Solution:
        """Remember a warm-started solve's pose; return its Solution, or raise for ``status``."""
        self.remember(status)
        if status == _OK:  # what _solution gives, without its call
            return Solution(self.last_lengths(), out)
        return self._solution(status, out)

    def remember(self, status: int) -> None:
        """Remember a warm-started solve's pose for the next one's start, singular or not."""
        if (status == _OK or status == _SINGULAR) and self._count < 2:
            self._count += 1

    def last_lengths(self) -> FloatArray:
        """Return a copy of the leg lengths of the last solve (what its Solution holds)."""
        return self._inputs[:3].copy()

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
        frame, moving = self._single_inputs(lengths, platform_wrench, body_wrenches,
                                            platform_wrench_frame, leg_rates, leg_accelerations)
        memory = np.zeros((2, 3))
        memory[0] = poses.leg_angles[0]
        out = np.empty(ROW)
        status = solve_one(self.geometry.kernel, self._inputs, GIVEN, memory, 1, frame, moving,
                           out)
        closed = status == _OK or status == _SINGULAR
        asked = np.concatenate((poses.position[0], poses.rotation[0][:, 2]))
        deviation = float(np.max(np.abs(np.concatenate((out[POSITION], out[NORMAL])) - asked))
                          ) if closed else math.inf
        if not deviation <= pose_tolerance:
            # Where the lengths do not pin the pose down, the pose is singular.
            self._check_condition(float(self.solve_poses(poses).condition_number[0]), lengths,
                                  pose)
            ending = ('does not converge' if not closed else
                      f'ends {deviation:.3g} away, beyond pose_tolerance {pose_tolerance:g}')
            raise UnreachablePoseError(
                f'{pose} is unreachable: forward kinematics at its leg lengths '
                f'({_shown(lengths)}) m, started from the pose, {ending}')
        return self._solution(status, out, pose)

    def solve_batch(self, lengths: ArrayLike, platform_wrench: ArrayLike | None = None,
                    body_wrenches: Mapping[str, ArrayLike] | None = None, *,
                    platform_wrench_frame: str = 'base_axes_at_c',
                    leg_rates: ArrayLike | None = None,
                    leg_accelerations: ArrayLike | None = None) -> BatchSolution:
        """
        Solve N poses at once, in parallel over the cores: ``lengths`` (N, 3).

        Wrenches are (N, 6), or (6,) for all. Every sample starts forward kinematics
        from the home assembly mode, so a result does not depend on the order of the
        samples. A sample that cannot be solved never raises: ``ok`` is False,
        ``status`` says why, its numbers are NaN. ``leg_rates`` and
        ``leg_accelerations`` are (N, 3), as in :meth:`solve`.
        """
        lengths_arr = _for_kernel(_as_floats('lengths', lengths, (-1, 3)))
        out, status = self._solve_many(lengths_arr, np.zeros((0, 3)), platform_wrench,
                                       body_wrenches, platform_wrench_frame, leg_rates,
                                       leg_accelerations)
        out[status == _SINGULAR] = np.nan
        return BatchSolution(lengths=lengths_arr, rows=out, ok=status == _OK, status=status)

    def solve_poses(self, poses: Poses, platform_wrench: ArrayLike | None = None,
                    body_wrenches: Mapping[str, ArrayLike] | None = None) -> Reactions:
        """
        Solve given poses (from :meth:`inverse_kinematics`, say); no singularity check.

        The returned fields have a leading N; ``condition_number`` tells singular
        poses apart.
        """
        angles = _for_kernel(poses.leg_angles)
        out, _ = self._solve_many(_for_kernel(poses.lengths), angles,
                                  platform_wrench, body_wrenches, 'base_axes_at_c', None, None)
        n = len(poses)
        return Reactions(actuator_forces=out[:, ACTUATOR],
                         spherical=out[:, SPHERICAL].reshape(n, 3, 3),
                         prismatic=out[:, PRISMATIC].reshape(n, 3, 6),
                         revolute=out[:, REVOLUTE].reshape(n, 3, 6),
                         condition_number=out[:, CONDITION], residual=out[:, RESIDUAL])

    def _single_inputs(self, lengths: ArrayLike, platform_wrench: ArrayLike | None,
                       body_wrenches: Mapping[str, ArrayLike] | None, frame_name: str,
                       rates: ArrayLike | None, accelerations: ArrayLike | None,
                       ) -> tuple[int, bool]:
        """
        Copy one sample's inputs into the kernel's buffer; raise InputError if malformed.

        Returns the frame's index and whether the legs move. The kernel checks that the
        inputs are finite (:meth:`_solution` says which is not).
        """
        frame = _frame_index(frame_name)
        views = self._views
        _fill('lengths', views['lengths'], lengths)
        _fill('platform_wrench', views['platform_wrench'], platform_wrench)
        if body_wrenches or self._bodies_loaded:
            bodies = views['body_wrenches']
            bodies[:] = 0.0
            for name, wrench in (body_wrenches or {}).items():
                _fill(f'body_wrenches[{name!r}]', bodies[_body_index(name)], wrench)
            self._bodies_loaded = bool(body_wrenches)
        moving = rates is not None or accelerations is not None
        if moving or self._moved:
            _fill('leg_rates', views['leg_rates'], rates)
            _fill('leg_accelerations', views['leg_accelerations'], accelerations)
            self._moved = moving
        return frame, moving

    def _solve_many(self, lengths: FloatArray, leg_angles: FloatArray,
                    platform_wrench: ArrayLike | None,
                    body_wrenches: Mapping[str, ArrayLike] | None, frame_name: str,
                    rates: ArrayLike | None, accelerations: ArrayLike | None,
                    ) -> tuple[FloatArray, FloatArray]:
        """Check N samples' inputs and solve them all: (N, ROW) numbers, (N,) statuses."""
        frame = _frame_index(frame_name)
        n = lengths.shape[0]
        wrenches = np.zeros((1, 6)) if platform_wrench is None else _rows(
            check_wrenches('platform_wrench', platform_wrench, n))
        bodies = np.zeros((1, 7, 6))
        if body_wrenches:
            bodies = np.zeros((n, 7, 6))
            for name, wrench in body_wrenches.items():
                bodies[:, _body_index(name)] = check_wrenches(f'body_wrenches[{name!r}]',
                                                              wrench, n)
        moving = rates is not None or accelerations is not None
        motion = []
        for name, value in (('leg_rates', rates), ('leg_accelerations', accelerations)):
            array = np.zeros((1, 3)) if value is None else _as_floats(name, value, (-1, 3))
            if value is not None and array.shape[0] != n:
                raise InputError(f'Expected `{name}` to have shape (N, 3) with N = {n}, '
                                 f'got {array.shape}.')
            motion.append(_for_kernel(array))
        out = np.empty((n, ROW))
        status = np.empty(n, dtype=np.int8)
        solve_samples(self.geometry.kernel, lengths, leg_angles, wrenches, frame, bodies,
                      motion[0], motion[1], moving, out, status)
        return out, status

    def _solution(self, status: int, out: FloatArray, pose: str | None = None) -> Solution:
        """Build the record of one solved sample, or raise what its status says."""
        lengths = self.last_lengths()
        if status == _OK:
            return Solution(lengths, out)
        if status == _NON_FINITE:
            named = [(name, view) for name, view in self._views.items() if name != 'body_wrenches']
            named += [(f'body_wrenches[{body!r}]', row)
                      for body, row in zip(BODY_NAMES, self._views['body_wrenches'])]
            for name, buffer in named:
                if not np.all(np.isfinite(buffer)):
                    raise InputError(f'`{name}` must be finite, got {buffer.tolist()}')
        if status == _SINGULAR:
            self._check_condition(float(out[CONDITION]), lengths, pose)
        if status == _BEYOND_STROKE:
            self._check_stroke(lengths)
        if status == _OTHER_MODE:
            raise fk_error(self.geometry, lengths, FkStatus.OTHER_ASSEMBLY_MODE)
        raise fk_error(self.geometry, lengths, FkStatus.INVALID_LENGTHS if not np.all(
            lengths > 0.0) else FkStatus.NOT_CONVERGED)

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


def _fill(name: str, buffer: FloatArray, value: ArrayLike | None) -> None:
    """Copy one sample's vector (zero for None) into its buffer, checking its shape."""
    if value is None:
        buffer[:] = 0.0
    elif type(value) in (tuple, list) and len(value) == buffer.shape[0]:  # type: ignore
        try:  # a cycle's own floats: no intermediate array
            buffer[:] = value
        except (TypeError, ValueError) as err:
            raise InputError(f'`{name}` must be numbers, got {value!r}') from err
    else:
        buffer[:] = _as_floats(name, value, buffer.shape)


_FRAME_INDEX = {name: k for k, name in enumerate(PLATFORM_WRENCH_FRAMES)}


def _frame_index(name: str) -> int:
    try:
        return _FRAME_INDEX[name]
    except (KeyError, TypeError):
        raise InputError(f'unknown platform_wrench_frame {name!r}: expected one of '
                         f'{", ".join(PLATFORM_WRENCH_FRAMES)}') from None


def _body_index(name: str) -> int:
    try:
        return BODY_NAMES.index(name)
    except ValueError:
        raise InputError(f'unknown body {name!r}: expected one of '
                         f'{", ".join(BODY_NAMES)}') from None


def _rows(wrenches: FloatArray) -> FloatArray:
    """(N, 6) wrenches as the batch kernel takes them: one row when all are the same."""
    if wrenches.strides[0] == 0:  # (6,) broadcast by check_wrenches
        wrenches = wrenches[:1]
    return _for_kernel(wrenches)


def _for_kernel(array: ArrayLike) -> FloatArray:
    """
    Float64, C-contiguous and writeable: the one array type the kernels are compiled for.

    Numba compiles afresh for another layout, and a read-only array (a broadcast, say)
    is another type to it: the first call with one would pay seconds of compilation.
    """
    return np.require(array, dtype=np.float64, requirements=['C_CONTIGUOUS', 'WRITEABLE'])


def _shown(values: FloatArray) -> str:
    return ', '.join(f'{x:.6g}' for x in values.tolist())


def _finite_scalar(name: str, value: Any) -> float:
    number = float(_as_floats(name, value, ()))
    if not math.isfinite(number):
        raise InputError(f'`{name}` must be finite, got {number}')
    return number
