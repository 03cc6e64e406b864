"""
Message conversion, written once for the live node and the replay tool.

Inputs are read by attribute (``msg.header.stamp.sec``, ``msg.name``, ...), which
rclpy's messages and rosbags' deserialised ones both have. Outputs are built through
a :class:`MessageTypes` namespace of constructors called with every field by
keyword, which both accept: the node passes rclpy's classes, the replay tool its
typestore's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
from typing import Any

import numpy as np

from rps_force_monitor.cycle import JointStateInput, Solved, WrenchInput
from rps_force_monitor.diagnostics import StatusReport
from rps_force_monitor.geometry import Geometry
from rps_force_monitor.screws import FloatArray, rotation_from_quaternion

__all__ = ['MessageTypes', 'OUTPUT_TOPICS', 'diagnostics_message', 'joint_state_input',
           'output_messages', 'stamp_ns', 'wrench_input']

REACTION_TOPICS = tuple(f'reactions/limb{i}_{joint}' for i in (1, 2, 3)
                        for joint in ('revolute', 'prismatic', 'spherical'))
OUTPUT_TOPICS = ('actuator_forces',) + REACTION_TOPICS + ('platform_pose',)


@dataclasses.dataclass(frozen=True)
class MessageTypes:
    """Constructors of the messages the package publishes, and two field adapters."""

    Time: Any
    Header: Any
    Vector3: Any
    Wrench: Any
    WrenchStamped: Any
    Point: Any
    Quaternion: Any
    Pose: Any
    PoseStamped: Any
    JointState: Any
    DiagnosticArray: Any
    DiagnosticStatus: Any
    KeyValue: Any
    floats: Callable[[Sequence[float]], Any]  # a float64[] field
    level: Callable[[int], Any]  # DiagnosticStatus.level (a byte)


def stamp_ns(stamp: Any) -> int:
    """Nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def joint_state_input(msg: Any) -> JointStateInput:
    """Read a sensor_msgs/JointState."""
    return JointStateInput(stamp_ns(msg.header.stamp), list(msg.name), list(msg.position),
                           list(msg.velocity))


def wrench_input(msg: Any) -> WrenchInput:
    """Read a geometry_msgs/WrenchStamped."""
    f, t = msg.wrench.force, msg.wrench.torque
    return WrenchInput(stamp_ns(msg.header.stamp), msg.header.frame_id,
                       (f.x, f.y, f.z), (t.x, t.y, t.z))


def _header(types: MessageTypes, stamp: int, frame_id: str) -> Any:
    sec, nanosec = divmod(stamp, 1_000_000_000)
    return types.Header(stamp=types.Time(sec=sec, nanosec=nanosec), frame_id=frame_id)


def _vector(types: MessageTypes, values: Sequence[float] | FloatArray) -> Any:
    return types.Vector3(x=float(values[0]), y=float(values[1]), z=float(values[2]))


def output_messages(types: MessageTypes, solved: Solved, actuator_joints: Sequence[str],
                    frame_prefix: str = '') -> list[tuple[str, Any]]:
    """
    Build the outputs of one solved cycle as (relative topic, message) pairs.

    In :data:`OUTPUT_TOPICS` order; every header carries the cycle's joint_states
    stamp. ``actuator_forces`` echoes the received positions (and velocities when
    they came) and puts the actuator forces in ``effort``.
    """
    s = solved.solution
    stamp = solved.stamp_ns
    out: list[tuple[str, Any]] = [('actuator_forces', types.JointState(
        header=_header(types, stamp, ''), name=list(actuator_joints),
        position=types.floats(solved.positions),
        velocity=types.floats(solved.velocities or ()),
        effort=types.floats(s.actuator_forces.tolist())))]
    zero = (0.0, 0.0, 0.0)
    for k in range(3):
        limb = f'limb{k + 1}'
        base_frame = f'{frame_prefix}{limb}_leg_base'
        for joint, wrench, frame in (
                ('revolute', s.revolute[k], base_frame),
                ('prismatic', s.prismatic[k], base_frame),
                ('spherical', np.concatenate((s.spherical[k], zero)),
                 f'{frame_prefix}{limb}_leg_top')):
            out.append((f'reactions/{limb}_{joint}', types.WrenchStamped(
                header=_header(types, stamp, frame),
                wrench=types.Wrench(force=_vector(types, wrench[:3]),
                                    torque=_vector(types, wrench[3:])))))
    x, y, z, w = (float(v) for v in s.orientation_xyzw)
    out.append(('platform_pose', types.PoseStamped(
        header=_header(types, stamp, f'{frame_prefix}base'),
        pose=types.Pose(position=types.Point(x=float(s.position[0]), y=float(s.position[1]),
                                             z=float(s.position[2])),
                        orientation=types.Quaternion(x=x, y=y, z=z, w=w)))))
    return out


def diagnostics_message(types: MessageTypes, stamp: int, reports: Sequence[StatusReport]) -> Any:
    """Build a diagnostic_msgs/DiagnosticArray."""
    return types.DiagnosticArray(header=_header(types, stamp, ''), status=[
        types.DiagnosticStatus(level=types.level(int(r.level)), name=r.name, message=r.message,
                               hardware_id=r.hardware_id,
                               values=[types.KeyValue(key=k, value=v) for k, v in r.values])
        for r in reports])


def reaction_arrows(geometry: Geometry, solved: Solved,
                    scale: float) -> list[tuple[str, tuple[float, ...], tuple[float, ...]]]:
    """
    Return arrows (name, start, end) in the base frame for the reaction forces of a cycle.

    Per limb: the R joint's force at A_i, the S joint's force at a_i (the force the
    platform exerts on link t) and the actuator force along the leg from its middle;
    ``scale`` metres per newton.
    """
    s = solved.solution
    rotation = rotation_from_quaternion(s.orientation_xyzw)
    spheres = s.position + geometry.platform_points @ rotation.T
    arrows = []
    for k in range(3):
        base_joint = geometry.base_joints[k]
        u = geometry.revolute_axis[k]
        leg = (spheres[k] - base_joint) / s.lengths[k]
        frame = np.stack((u, np.cross(leg, u), leg), axis=1)
        middle = 0.5 * (spheres[k] + base_joint)
        for name, start, force in (
                (f'limb{k + 1}_revolute', base_joint, frame @ s.revolute[k][:3]),
                (f'limb{k + 1}_spherical', spheres[k], frame @ s.spherical[k]),
                (f'limb{k + 1}_actuator', middle, s.actuator_forces[k] * leg)):
            end = start + scale * force
            arrows.append((name, tuple(start.tolist()), tuple(end.tolist())))
    return arrows
