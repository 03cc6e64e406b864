"""
The monitoring cycle shared by the live node and the replay tool (docs/interfaces.md).

ROS-free: it takes plain records built from ``joint_states`` and ``platform_wrench``
messages and returns either a solved cycle or the reason it was refused. Pairing,
freshness (judged by header stamps only, never by arrival time), refusal and the
time-jump reset live here once, so a live run and a replay of the same messages
compute the same thing.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import enum
import math
from typing import Union

import numpy as np

from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.core.results import SampleStatus, Solution
from rps_force_monitor.core.screws import FloatArray, rotation_from_quaternion, transform_wrench
from rps_force_monitor.errors import (
    BeyondStrokeError, ForwardKinematicsError, InputError, SingularPoseError,
    UnreachableLengthsError)
from rps_force_monitor.monitoring.conditioning import WrenchConditioner
from rps_force_monitor.monitoring.rates import LegRateEstimator
from rps_force_monitor.params.records import MonitorConfig

__all__ = ['JointStateInput', 'MonitorCycle', 'Prepared', 'Refusal', 'Refused', 'Solved',
           'WrenchInput']


class Refusal(enum.Enum):
    """Why a cycle published no numbers (the value names it in diagnostics)."""

    NON_FINITE_INPUT = 'non_finite_input'
    MISSING_JOINT = 'missing_joint'
    MISMATCHED_ARRAYS = 'mismatched_arrays'
    NO_WRENCH = 'no_wrench'
    STALE_WRENCH = 'stale_wrench'
    UNREACHABLE = 'unreachable'
    OTHER_ASSEMBLY_MODE = 'other_assembly_mode'
    SINGULAR = 'singular'
    BEYOND_STROKE = 'beyond_stroke'


class WrenchProblem(enum.Enum):
    """Why a platform wrench message was not taken."""

    NON_FINITE = 'non_finite'
    UNKNOWN_FRAME = 'unknown_frame'


@dataclasses.dataclass(frozen=True)
class JointStateInput:
    """The fields of a sensor_msgs/JointState the cycle reads."""

    stamp_ns: int
    names: Sequence[str]
    positions: Sequence[float]
    velocities: Sequence[float] = ()


@dataclasses.dataclass(frozen=True)
class WrenchInput:
    """The fields of a geometry_msgs/WrenchStamped the cycle reads."""

    stamp_ns: int
    frame_id: str
    force: Sequence[float]
    torque: Sequence[float]


@dataclasses.dataclass(frozen=True)
class _HeldWrench:
    stamp_ns: int
    frame: str  # 'base' or 'platform' (sensor frames are moved to the platform on arrival)
    wrench: tuple[float, ...]


@dataclasses.dataclass(frozen=True)
class Prepared:
    """A cycle that passed every input check, ready to solve."""

    stamp_ns: int
    lengths: tuple[float, float, float]
    positions: tuple[float, float, float]  # the actuator joints' positions as received
    velocities: tuple[float, float, float] | None
    platform_wrench: tuple[float, ...] | None
    platform_wrench_frame: str
    leg_rates: tuple[float, float, float] | None = None  # with inertia_enabled
    leg_accelerations: tuple[float, float, float] | None = None


@dataclasses.dataclass(frozen=True)
class Solved:
    """A cycle that produced numbers."""

    stamp_ns: int
    positions: tuple[float, float, float]
    velocities: tuple[float, float, float] | None
    solution: Solution


@dataclasses.dataclass(frozen=True)
class Refused:
    """A cycle that produced no numbers, and why."""

    stamp_ns: int
    reason: Refusal
    detail: str


Outcome = Union[Solved, Refused]

_SAMPLE_REFUSAL = {
    SampleStatus.NON_FINITE_INPUT: Refusal.NON_FINITE_INPUT,
    SampleStatus.UNREACHABLE: Refusal.UNREACHABLE,
    SampleStatus.OTHER_ASSEMBLY_MODE: Refusal.OTHER_ASSEMBLY_MODE,
    SampleStatus.SINGULAR: Refusal.SINGULAR,
    SampleStatus.BEYOND_STROKE: Refusal.BEYOND_STROKE,
}


class MonitorCycle:
    """
    Turn input messages into solved cycles or refusals, one joint_states at a time.

    ``platform_wrench`` messages are held as they come; each ``joint_states``
    message starts a cycle that uses the last wrench held if it is fresh (its stamp
    no older than ``wrench_timeout`` before the cycle's). A ``joint_states`` stamp
    earlier than the last one means time went backwards (a bag restarted): the
    cycle resets its warm start and its leg-rate estimator and drops wrenches from
    the abandoned future, then goes on.
    """

    def __init__(self, mechanism: Mechanism, config: MonitorConfig) -> None:
        self.mechanism = mechanism
        prefix = config.frame_prefix
        # Every accepted frame id, with and without the prefix, maps to its name; a name
        # to the solver's frame, or a sensor's pose on the platform, its rotation built
        # once here rather than from the quaternion at every wrench message.
        names = {config.base_frame: 'base', config.platform_frame: 'platform'}
        self._frames: dict[str, str | tuple[FloatArray, tuple[float, float, float]]] = dict(
            names.items())
        for name, frame in config.sensor_frames.items():
            names[name] = name
            self._frames[name] = (rotation_from_quaternion(frame.rotation_xyzw),
                                  frame.translation)
        self._names = {key: name for name in names for key in (name, prefix + name)}
        self.wrench_conditioner = WrenchConditioner(config, self._names)
        self.rates = LegRateEstimator(config.acceleration_filter_time_constant)
        self.retune(config)
        self._wrench: _HeldWrench | None = None
        self._last_stamp_ns: int | None = None
        self.time_jumps = 0
        # The joint names of the last joint_states that had them all, and where they were.
        self._names_seen: list[str] | None = None
        self._picked: list[int] = []

    @property
    def held_wrench(self) -> tuple[str, tuple[float, ...]] | None:
        """Return the wrench the next cycles take (after bias and filter) and its frame."""
        return None if self._wrench is None else (self._wrench.frame, self._wrench.wrench)

    def retune(self, config: MonitorConfig) -> None:
        """
        Take settings changed while running (:meth:`MonitorConfig.retuned`).

        The frames, joints and offsets it was built with stay: those are read-only.
        """
        self.config = config
        self._timeout_ns = int(round(config.wrench_timeout * 1e9))
        self.rates.time_constant = config.acceleration_filter_time_constant
        self.wrench_conditioner.retune(config)

    def reset(self) -> None:
        """Forget the held wrench, the last stamp, the filter, the warm start and the rates."""
        self._wrench = None
        self._last_stamp_ns = None
        self.wrench_conditioner.reset()
        self.restart()

    def restart(self) -> None:
        """Forget the warm start and the leg rates: the next cycle starts afresh."""
        self.mechanism.reset()
        self.rates.reset()

    def on_wrench(self, message: WrenchInput) -> WrenchProblem | None:
        """Hold a platform wrench for the cycles to come; say why if it is not taken."""
        name = self._names.get(message.frame_id.lstrip('/'))
        if name is None:
            return WrenchProblem.UNKNOWN_FRAME
        values = tuple(float(x) for x in message.force) + tuple(float(x) for x in message.torque)
        if len(values) != 6 or not all(map(math.isfinite, values)):
            return WrenchProblem.NON_FINITE
        values = self.wrench_conditioner.condition(name, message.stamp_ns,
                                                   values)  # type: ignore[arg-type]
        frame = self._frames[name]
        if not isinstance(frame, str):  # a sensor fixed on the platform: move it there now
            values = tuple(transform_wrench(values, *frame).tolist())
            frame = 'platform'
        self._wrench = _HeldWrench(message.stamp_ns, frame, values)
        return None

    def prepare(self, message: JointStateInput) -> Prepared | Refused:
        """Check a joint_states message and pair it with the held wrench."""
        stamp = message.stamp_ns
        if self._last_stamp_ns is not None and stamp < self._last_stamp_ns:
            self.time_jumps += 1
            self.restart()
            if self._wrench is not None and self._wrench.stamp_ns > stamp:
                self._wrench = None
        self._last_stamp_ns = stamp

        names, positions, velocities = message.names, message.positions, message.velocities
        if len(positions) != len(names) or (len(velocities) and len(velocities) != len(names)):
            return Refused(stamp, Refusal.MISMATCHED_ARRAYS,
                           f'{len(names)} names, {len(positions)} positions, '
                           f'{len(velocities)} velocities')
        if names == self._names_seen:  # a driver sends the same names every time
            picked = self._picked
        else:
            index = {name: k for k, name in enumerate(names)}
            missing = [j for j in self.config.actuator_joints if j not in index]
            if missing:
                return Refused(stamp, Refusal.MISSING_JOINT,
                               f'no {", ".join(missing)} in joint_states')
            picked = [index[j] for j in self.config.actuator_joints]
            self._names_seen, self._picked = list(names), picked
        q = tuple(float(positions[k]) for k in picked)
        qd = tuple(float(velocities[k]) for k in picked) if len(velocities) else None
        if not all(map(math.isfinite, q + (qd or ()))):
            return Refused(stamp, Refusal.NON_FINITE_INPUT, f'positions {q}, velocities {qd}')
        lengths = tuple(x + off for x, off in zip(q, self.config.length_offsets))
        motion = self.rates.update(stamp, lengths, qd) if self.config.inertia_enabled else None

        wrench = self._wrench
        if wrench is not None and wrench.stamp_ns < stamp - self._timeout_ns:
            if self.config.platform_wrench_required:
                age = (stamp - wrench.stamp_ns) * 1e-9
                return Refused(stamp, Refusal.STALE_WRENCH,
                               f'platform wrench {age:.3f} s older than joint_states')
            wrench = None
        if wrench is None and self.config.platform_wrench_required:
            return Refused(stamp, Refusal.NO_WRENCH, 'no platform wrench received yet')
        return Prepared(stamp, lengths, q, qd,  # type: ignore[arg-type]
                        None if wrench is None else wrench.wrench,
                        'base_axes_at_c' if wrench is None else wrench.frame,
                        *(motion or (None, None)))  # type: ignore[arg-type]

    def solve(self, prepared: Prepared) -> Outcome:
        """Solve one prepared cycle with the warm-started single-sample path."""
        try:
            solution = self.mechanism.solve(prepared.lengths, prepared.platform_wrench,
                                            platform_wrench_frame=prepared.platform_wrench_frame,
                                            leg_rates=prepared.leg_rates,
                                            leg_accelerations=prepared.leg_accelerations)
        except UnreachableLengthsError as err:
            return Refused(prepared.stamp_ns, Refusal.UNREACHABLE, str(err))
        except ForwardKinematicsError as err:
            return Refused(prepared.stamp_ns, Refusal.OTHER_ASSEMBLY_MODE, str(err))
        except BeyondStrokeError as err:
            return Refused(prepared.stamp_ns, Refusal.BEYOND_STROKE, str(err))
        except SingularPoseError as err:
            return Refused(prepared.stamp_ns, Refusal.SINGULAR, str(err))
        except InputError as err:  # validated above; kept so a cycle can never raise
            return Refused(prepared.stamp_ns, Refusal.NON_FINITE_INPUT, str(err))
        return Solved(prepared.stamp_ns, prepared.positions, prepared.velocities, solution)

    def on_joint_state(self, message: JointStateInput) -> Outcome:
        """Run one whole cycle: check, pair, solve."""
        prepared = self.prepare(message)
        return prepared if isinstance(prepared, Refused) else self.solve(prepared)

    def solve_many(self, prepared: Sequence[Prepared]) -> list[Outcome]:
        """
        Solve many prepared cycles with the vectorised batch path (the replay's way).

        Cycles are grouped by the frame their wrench came in; the results come back in
        the order given. Each agrees with :meth:`solve` to rounding: both paths end
        forward kinematics at the same pose.
        """
        outcomes: list[Outcome | None] = [None] * len(prepared)
        groups: dict[tuple[str, bool], list[int]] = {}
        for k, item in enumerate(prepared):
            key = (item.platform_wrench_frame, item.platform_wrench is not None)
            groups.setdefault(key, []).append(k)
        for (frame, has_wrench), members in groups.items():
            lengths = np.array([prepared[k].lengths for k in members], dtype=float)
            wrenches = (np.array([prepared[k].platform_wrench for k in members], dtype=float)
                        if has_wrench else None)
            moving = prepared[members[0]].leg_rates is not None
            batch = self.mechanism.solve_batch(
                lengths, wrenches, platform_wrench_frame=frame,
                leg_rates=np.array([prepared[k].leg_rates for k in members]) if moving else None,
                leg_accelerations=(np.array([prepared[k].leg_accelerations for k in members])
                                   if moving else None))
            for row, k in enumerate(members):
                item = prepared[k]
                status = SampleStatus(int(batch.status[row]))
                if status != SampleStatus.OK:
                    outcomes[k] = Refused(item.stamp_ns, _SAMPLE_REFUSAL[status],
                                          f'batch status {status.name.lower()}')
                    continue
                outcomes[k] = Solved(item.stamp_ns, item.positions, item.velocities,
                                     batch.solution(row))
        return outcomes  # type: ignore[return-value]
