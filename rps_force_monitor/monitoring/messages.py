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
from functools import lru_cache
from typing import Any

import numpy as np

from rps_force_monitor.core.geometry import Geometry
from rps_force_monitor.core.screws import FloatArray, rotation_from_quaternion
from rps_force_monitor.monitoring.diagnostics import StatusReport
from rps_force_monitor.monitoring.frames import FrameTransform, mechanism_lines
from rps_force_monitor.monitoring.records import JointStateInput, Solved, stamp_ns, WrenchInput

__all__ = ['CycleOutputs', 'EFFORT_TOPICS', 'LOAD_TOPICS', 'MarkerContent', 'MessageTypes',
           'OUTPUT_TOPICS', 'REACTION_TOPICS', 'TF_TOPIC', 'WrenchOutput', 'cycle_outputs',
           'diagnostics_message', 'effort_messages', 'joint_state_input', 'load_messages',
           'marker_array', 'marker_contents', 'output_messages', 'pose_frame', 'reaction_arrows',
           'reaction_frames', 'stamp_ns', 'tf_message', 'wrench_input']

REACTION_TOPICS = tuple(f'reactions/limb{i}_{joint}' for i in (1, 2, 3)
                        for joint in ('revolute', 'prismatic', 'spherical'))
OUTPUT_TOPICS = ('actuator_forces',) + REACTION_TOPICS + ('platform_pose',)
# Every solved cycle's load summary (std_msgs/Bool, std_msgs/Float64), relative names
# as OUTPUT_TOPICS'; and the transforms, on the absolute /tf (tf2_msgs/TFMessage).
LOAD_TOPICS = ('overload', 'peak_load_fraction')
# The estimate from the efforts (geometry_msgs/WrenchStamped, sensor_msgs/JointState,
# std_msgs/Bool), with wrench_source efforts; effort_residual alone with the cross-check.
EFFORT_TOPICS = ('estimated_wrench', 'effort_residual', 'contact')
TF_TOPIC = '/tf'


@dataclasses.dataclass(frozen=True)
class MessageTypes:
    """
    Constructors of the messages the package publishes, and two field adapters.

    The last eight are needed only by :func:`tf_message` (TFMessage, TransformStamped,
    Transform), :func:`load_messages` (Bool, Float64) and :func:`marker_array` (Marker,
    MarkerArray, ColorRGBA).
    """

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
    TransformStamped: Any = None
    Transform: Any = None
    TFMessage: Any = None
    Bool: Any = None
    Float64: Any = None
    Marker: Any = None  # called with header, ns, id, type, action, pose, scale, color, points
    MarkerArray: Any = None
    ColorRGBA: Any = None


def time_of(time_type: Any, stamp: int) -> Any:
    """Build a builtin_interfaces/Time of ``time_type`` (rclpy's or rosbags') from nanoseconds."""
    sec, nanosec = divmod(stamp, 1_000_000_000)
    return time_type(sec=sec, nanosec=nanosec)


def joint_state_input(msg: Any) -> JointStateInput:
    """Read a sensor_msgs/JointState."""
    # The message's own sequences, not copies: the cycle only reads them, before the
    # message goes.
    return JointStateInput(stamp_ns(msg.header.stamp), msg.name, msg.position, msg.velocity,
                           msg.effort)


def wrench_input(msg: Any) -> WrenchInput:
    """Read a geometry_msgs/WrenchStamped."""
    f, t = msg.wrench.force, msg.wrench.torque
    return WrenchInput(stamp_ns(msg.header.stamp), msg.header.frame_id,
                       (f.x, f.y, f.z), (t.x, t.y, t.z))


def _header(types: MessageTypes, stamp: int, frame_id: str) -> Any:
    return types.Header(stamp=time_of(types.Time, stamp), frame_id=frame_id)


def _vector(types: MessageTypes, values: Sequence[float]) -> Any:
    return types.Vector3(x=values[0], y=values[1], z=values[2])


@dataclasses.dataclass(frozen=True, slots=True)
class WrenchOutput:
    """One reaction topic's content."""

    topic: str
    frame_id: str
    force: tuple[float, float, float]
    torque: tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class CycleOutputs:
    """Everything one solved cycle publishes, as plain values (docs/interfaces.md)."""

    stamp_ns: int
    joint_names: tuple[str, ...]
    positions: tuple[float, ...]
    velocities: tuple[float, ...]
    efforts: tuple[float, ...]
    reactions: tuple[WrenchOutput, ...]  # in REACTION_TOPICS order
    pose_frame_id: str
    position: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]


@lru_cache(maxsize=8)
def reaction_frames(frame_prefix: str = '') -> tuple[tuple[str, str, str, int], ...]:
    """
    Return (topic, frame id, joint, limb index) of each reaction topic, in topic order.

    Frames as docs/conventions.md gives them: ``limb{i}_leg_top`` for the spherical
    joint, ``limb{i}_leg_base`` for the prismatic and revolute ones.
    """
    frames = []
    for topic in REACTION_TOPICS:
        limb, joint = topic.split('/')[1].split('_')
        frame = 'leg_top' if joint == 'spherical' else 'leg_base'
        frames.append((topic, f'{frame_prefix}{limb}_{frame}', joint, int(limb[-1]) - 1))
    return tuple(frames)


def pose_frame(frame_prefix: str = '', base_frame: str = 'base') -> str:
    """Return the frame id of ``platform_pose``: ``{frame_prefix}{base_frame}``."""
    return f'{frame_prefix}{base_frame}'


def cycle_outputs(solved: Solved, actuator_joints: Sequence[str], frame_prefix: str = '', *,
                  reactions: bool = True, base_frame: str = 'base') -> CycleOutputs:
    """
    Lay out the outputs of one solved cycle: topics, frames and values.

    ``actuator_forces`` echoes the received positions (and velocities when they
    came) and carries the actuator forces in ``effort``. Every header gets the
    cycle's joint_states stamp. With ``reactions`` False the reaction topics are
    left out (``reactions`` is empty): a live cycle nobody takes them from.
    """
    s = solved.solution
    laid_out = []
    if reactions:
        wrenches = {'revolute': s.revolute.tolist(), 'prismatic': s.prismatic.tolist(),
                    'spherical': [row + [0.0, 0.0, 0.0] for row in s.spherical.tolist()]}
        for topic, frame_id, joint, limb in reaction_frames(frame_prefix):
            wrench = wrenches[joint][limb]
            laid_out.append(WrenchOutput(topic, frame_id, tuple(wrench[:3]),  # type: ignore
                                         tuple(wrench[3:])))  # type: ignore
    return CycleOutputs(
        stamp_ns=solved.stamp_ns, joint_names=tuple(actuator_joints),
        positions=tuple(solved.positions), velocities=tuple(solved.velocities or ()),
        efforts=tuple(s.actuator_forces.tolist()), reactions=tuple(laid_out),
        pose_frame_id=pose_frame(frame_prefix, base_frame),
        position=tuple(s.position.tolist()),  # type: ignore[arg-type]
        orientation_xyzw=tuple(s.orientation_xyzw.tolist()))  # type: ignore[arg-type]


def output_messages(types: MessageTypes, outputs: CycleOutputs) -> list[tuple[str, Any]]:
    """Build the messages of one cycle as (relative topic, message), in OUTPUT_TOPICS order."""
    stamp = outputs.stamp_ns
    out: list[tuple[str, Any]] = [('actuator_forces', types.JointState(
        header=_header(types, stamp, ''), name=list(outputs.joint_names),
        position=types.floats(outputs.positions), velocity=types.floats(outputs.velocities),
        effort=types.floats(outputs.efforts)))]
    for reaction in outputs.reactions:
        out.append((reaction.topic, types.WrenchStamped(
            header=_header(types, stamp, reaction.frame_id),
            wrench=types.Wrench(force=_vector(types, reaction.force),
                                torque=_vector(types, reaction.torque)))))
    (px, py, pz), (qx, qy, qz, qw) = outputs.position, outputs.orientation_xyzw
    out.append(('platform_pose', types.PoseStamped(
        header=_header(types, stamp, outputs.pose_frame_id),
        pose=types.Pose(position=types.Point(x=px, y=py, z=pz),
                        orientation=types.Quaternion(x=qx, y=qy, z=qz, w=qw)))))
    return out


def tf_message(types: MessageTypes, stamp: int, transforms: Sequence[FrameTransform]) -> Any:
    """
    Build a tf2_msgs/TFMessage of ``transforms``, every one stamped ``stamp`` (ns).

    The transforms are :func:`~rps_force_monitor.monitoring.frames.cycle_transforms`' of
    a cycle, and ``stamp`` the cycle's joint_states stamp.
    """
    out = []
    for t in transforms:
        (x, y, z), (qx, qy, qz, qw) = t.translation, t.rotation_xyzw
        out.append(types.TransformStamped(
            header=_header(types, stamp, t.parent), child_frame_id=t.child,
            transform=types.Transform(translation=types.Vector3(x=x, y=y, z=z),
                                      rotation=types.Quaternion(x=qx, y=qy, z=qz, w=qw))))
    return types.TFMessage(transforms=out)


def load_messages(types: MessageTypes, fraction: float,
                  error_fraction: float) -> list[tuple[str, Any]]:
    """
    Build ``overload`` (std_msgs/Bool) and ``peak_load_fraction`` (std_msgs/Float64).

    ``fraction`` is :func:`~rps_force_monitor.monitoring.diagnostics.peak_load_fraction`
    of the cycle (0 without ratings); the cycle is overloaded when it exceeds
    ``error_fraction`` (``load_error_fraction``). In :data:`LOAD_TOPICS` order.
    """
    return [('overload', types.Bool(data=bool(fraction > error_fraction))),
            ('peak_load_fraction', types.Float64(data=float(fraction)))]


def effort_messages(types: MessageTypes, stamp: int, actuator_joints: Sequence[str],
                    wrench_frame: str, residual: Sequence[float] | FloatArray | None,
                    wrench: Sequence[float] | FloatArray | None, contact: bool | None
                    ) -> list[tuple[str, Any]]:
    """
    Build the efforts' outputs of one cycle that has them, in :data:`EFFORT_TOPICS` order.

    ``estimated_wrench`` (the estimate, ``wrench`` (6,): force then torque about c in
    ``wrench_frame``, the platform frame, as an input ``platform_wrench`` in that frame),
    ``effort_residual`` (r, N, as the effort of each actuator joint) and ``contact``;
    each is left out when its value is None.
    """
    out: list[tuple[str, Any]] = []
    if wrench is not None:
        out.append(('estimated_wrench', types.WrenchStamped(
            header=_header(types, stamp, wrench_frame),
            wrench=types.Wrench(force=_vector(types, [float(x) for x in wrench[:3]]),
                                torque=_vector(types, [float(x) for x in wrench[3:6]])))))
    if residual is not None:
        out.append(('effort_residual', types.JointState(
            header=_header(types, stamp, ''), name=list(actuator_joints),
            position=types.floats(()), velocity=types.floats(()),
            effort=types.floats([float(x) for x in residual]))))
    if contact is not None:
        out.append(('contact', types.Bool(data=bool(contact))))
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


# Colours (r, g, b) of the markers, by the kind of what they draw.
MARKER_COLOURS = {'revolute': (0.9, 0.3, 0.1), 'spherical': (0.1, 0.5, 0.9),
                  'actuator': (0.2, 0.8, 0.2), 'leg': (0.6, 0.6, 0.6),
                  'platform': (0.3, 0.3, 0.3)}
ARROW_SCALE = (0.005, 0.01, 0.015)  # shaft diameter, head diameter, head length (m)
LINE_WIDTH = 0.01  # m


@dataclasses.dataclass(frozen=True, slots=True)
class MarkerContent:
    """One visualization_msgs/Marker of ``reaction_markers``, message-free."""

    ns: str
    id: int  # noqa: A003 (the Marker field's name)
    kind: str  # 'arrow' (Marker.ARROW, two points) or 'line_strip' (Marker.LINE_STRIP)
    points: tuple[tuple[float, float, float], ...]
    scale: tuple[float, float, float]
    colour: tuple[float, float, float, float]


def marker_contents(geometry: Geometry, solved: Solved, scale: float) -> list[MarkerContent]:
    """
    Return the markers of one cycle, in the base frame: the reaction arrows, then the mechanism.

    Ids 0 to 8 are :func:`reaction_arrows`' (``scale`` m per N); then a line strip per
    leg (``limb{i}_leg``: A_i to a_i) and the platform's outline (``platform``).
    """
    markers = [MarkerContent(name, index, 'arrow', (start, end), ARROW_SCALE,  # type: ignore
                             (*MARKER_COLOURS[name.split('_')[1]], 1.0))
               for index, (name, start, end) in enumerate(
                   reaction_arrows(geometry, solved, scale))]
    for name, points in mechanism_lines(geometry, solved.solution):
        markers.append(MarkerContent(name, len(markers), 'line_strip', points,
                                     (LINE_WIDTH, 0.0, 0.0),
                                     (*MARKER_COLOURS[name.split('_')[-1]], 1.0)))
    return markers


_MARKER_TYPES = {'arrow': 0, 'line_strip': 4}  # visualization_msgs/Marker.ARROW, LINE_STRIP
_MARKER_ADD = 0


def marker_array(types: MessageTypes, stamp: int, frame_id: str,
                 contents: Sequence[MarkerContent]) -> Any:
    """Build the visualization_msgs/MarkerArray of ``reaction_markers`` from its contents."""
    header = _header(types, stamp, frame_id)
    identity = types.Pose(position=types.Point(x=0.0, y=0.0, z=0.0),
                          orientation=types.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
    return types.MarkerArray(markers=[
        types.Marker(header=header, ns=m.ns, id=m.id, type=_MARKER_TYPES[m.kind],
                     action=_MARKER_ADD, pose=identity, scale=_vector(types, m.scale),
                     color=types.ColorRGBA(r=m.colour[0], g=m.colour[1], b=m.colour[2],
                                           a=m.colour[3]),
                     points=[types.Point(x=x + 0.0, y=y + 0.0, z=z + 0.0)  # no -0.0
                             for x, y, z in m.points])
        for m in contents])
