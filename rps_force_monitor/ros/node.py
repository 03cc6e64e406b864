"""
The live node ``force_monitor`` (docs/interfaces.md): runtime force monitoring over ROS 2.

A thin adapter: messages in, :class:`~rps_force_monitor.monitoring.cycle.MonitorCycle` in the
middle, messages out. Every parameter comes from the tables of
:mod:`rps_force_monitor.params` and goes through the same validation as the
offline tools.
"""

from __future__ import annotations

import array
import gc
import math
import os
import re
import sys
import tempfile
import time
from typing import Any, Callable

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Vector3, Wrench, WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.clock import ROSClock
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message, serialize_message
from rps_force_monitor.cli.arguments import UsageError
from rps_force_monitor.core.compiled import cache_directory
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.errors import ConfigError, RpsForceMonitorError
from rps_force_monitor.monitoring.cycle import MonitorCycle, Solved
from rps_force_monitor.monitoring.diagnostics import MonitorDiagnostics
from rps_force_monitor.monitoring.messages import (
    diagnostics_message, joint_state_input, MessageTypes, OUTPUT_TOPICS, reaction_arrows,
    wrench_input)
from rps_force_monitor.monitoring.wire import OutputWire, TemplateError
from rps_force_monitor.params.records import MechanismConfig, MonitorConfig
from rps_force_monitor.params.tables import (
    MECHANISM_PARAMETERS, MONITOR_PARAMETERS, NODE_NAME, ParameterSpec, sensor_frame_parameters)
from rps_force_monitor.ros.arguments import (
    check_parameters, explain_rcl_failure, help_text, QOS_POLICIES, read_arguments,
    read_params_files)
from rps_force_monitor.ros.spinning import spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

__all__ = ['ForceMonitorNode', 'RCLPY_TYPES', 'main']

RCLPY_TYPES = MessageTypes(
    Time=Time, Header=Header, Vector3=Vector3, Wrench=Wrench, WrenchStamped=WrenchStamped,
    Point=Point, Quaternion=Quaternion, Pose=Pose, PoseStamped=PoseStamped,
    JointState=JointState, DiagnosticArray=DiagnosticArray, DiagnosticStatus=DiagnosticStatus,
    KeyValue=KeyValue, floats=lambda values: array.array('d', values),
    level=lambda level: bytes([level]))

RCLError = rclpy_implementation.RCLError
UnknownROSArgsError = rclpy_implementation.UnknownROSArgsError
INPUT_QUEUE_DEPTH = 100

_ARROW_COLOURS = {'revolute': (0.9, 0.3, 0.1), 'spherical': (0.1, 0.5, 0.9),
                  'actuator': (0.2, 0.8, 0.2)}


class _Publisher:
    """
    A publisher that knows how many subscriptions it has without asking rmw each cycle.

    The count follows the publisher's matched events, and :meth:`refresh` (called at
    the diagnostics rate) reads it afresh in case an event was missed; ``on_change`` is
    called whenever it is set.
    """

    def __init__(self, node: Node, msg_type: Any, topic: str, qos: QoSProfile) -> None:
        self.subscriptions = 0
        self.on_change: Callable[[], None] = lambda: None
        self.publisher = node.create_publisher(
            msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(matched=self._matched))
        self.refresh()

    def _matched(self, info: Any) -> None:
        self.subscriptions = info.current_count
        self.on_change()

    def refresh(self) -> None:
        self.subscriptions = self.publisher.get_subscription_count()
        self.on_change()


class _Outputs:
    """
    The eleven output topics, published as serialised CDR cut from templates.

    :class:`~rps_force_monitor.monitoring.wire.OutputWire` builds the templates from
    rclpy's own serialisation of the messages ``output_messages`` builds (as the replay
    does), checks them at start-up, and each cycle writes the numbers into them: the
    bytes publishing those message objects would send, without building or serialising
    any message. ``wanted`` has bit i set when ``OUTPUT_TOPICS[i]`` has a subscriber: a
    topic nobody subscribes to is not serialised, and the reactions and the pose are not
    even laid out when nobody takes any of them (with volatile durability no late joiner
    could receive them anyway).
    """

    def __init__(self, node: Node, config: MonitorConfig, qos: QoSProfile) -> None:
        self.wire = OutputWire(RCLPY_TYPES, serialize_message, deserialize_message,
                               config.actuator_joints, config.frame_prefix)
        types = {'actuator_forces': JointState, 'platform_pose': PoseStamped}
        self.publishers = [_Publisher(node, types.get(topic, WrenchStamped), topic, qos)
                           for topic in OUTPUT_TOPICS]
        self._publish = [publisher.publisher.publish for publisher in self.publishers]
        self.wanted = 0
        for publisher in self.publishers:
            publisher.on_change = self._count
        self._count()

    def _count(self) -> None:
        self.wanted = sum(1 << k for k, publisher in enumerate(self.publishers)
                          if publisher.subscriptions)

    def publish(self, solved: Solved) -> None:
        publish = self._publish
        octets, spans = self.wire.fill(solved, self.wanted)
        for topic, first, end in spans:
            publish[topic](octets[first:end])


def _range_text(spec: ParameterSpec) -> str:
    if spec.kind not in ('double', 'integer', 'double_array'):
        return ''
    if spec.minimum == -math.inf and spec.maximum == math.inf:
        return 'any finite value'
    return f'range {spec.interval()}'


class ForceMonitorNode(Node):
    """Solve the 3-RPS statics for every joint_states message and publish the results."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._ros_time = self._uses_ros_time()
        params = self._declare_parameters()
        mechanism_config = MechanismConfig.from_params(params)
        self.config = MonitorConfig.from_params(params)
        self._check_qos_overrides(['joint_states', 'platform_wrench'])
        self.mechanism = Mechanism(mechanism_config)
        # Compile (or load from the cache) before subscribing: no cycle pays for it, and no
        # input queues up behind it.
        ready = self.mechanism.warm_up(batch=False)
        cache = cache_directory()
        self.get_logger().info(f'compiled kernels ready in {ready:.2f} s ' + (
            f'(cache {cache})' if cache else '(no cache: compiled in memory)'))
        self.cycle = MonitorCycle(self.mechanism, self.config)
        self.diagnostics = MonitorDiagnostics(
            self.config, name=self.get_fully_qualified_name(),
            condition_number_limit=mechanism_config.condition_number_limit,
            start_ns=self.get_clock().now().nanoseconds)

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        overrides = QoSOverridingOptions.with_default_policies()
        self.outputs = _Outputs(self, self.config, reliable)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                           reliable)
        self.marker_publisher = (self.create_publisher(MarkerArray, 'reaction_markers', reliable)
                                 if self.config.publish_markers else None)
        # Sensor-data QoS (REP 2003: best effort, volatile), but deep enough that a 1 kHz
        # stream survives the process pausing for tens of milliseconds; qos_overrides.*
        # parameters can change it.
        inputs = QoSProfile(depth=INPUT_QUEUE_DEPTH,
                            reliability=qos_profile_sensor_data.reliability,
                            durability=qos_profile_sensor_data.durability,
                            history=qos_profile_sensor_data.history)
        self.joint_states_subscription = self.create_subscription(
            JointState, 'joint_states', self.joint_states_callback, inputs,
            qos_overriding_options=overrides)
        self.platform_wrench_subscription = self.create_subscription(
            WrenchStamped, 'platform_wrench', self.platform_wrench_callback, inputs,
            qos_overriding_options=overrides)
        self.diagnostics_timer = self.create_timer(self.config.diagnostics_period,
                                                   self.diagnostics_timer_callback)
        self.get_logger().info(
            f'monitoring {", ".join(self.config.actuator_joints)}: R = '
            f'{mechanism_config.base_radius} m, r = {mechanism_config.platform_radius} m')

    def _declare_parameters(self) -> dict[str, Any]:
        """Declare every parameter with its description and range; return their values."""
        def declare(name: str, spec: ParameterSpec) -> Any:
            default = spec.default if spec.default not in (None, []) else None
            descriptor = ParameterDescriptor(
                description=spec.description + (' Required.' if spec.default is None else ''),
                additional_constraints=_range_text(spec), read_only=spec.read_only,
                dynamic_typing=True)  # types are checked by the shared validation
            value = self.declare_parameter(name, default, descriptor).value
            return list(value) if isinstance(value, (array.array, tuple)) else value

        params = {name: declare(name, spec)
                  for name, spec in {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}.items()}
        for frame in params.get('sensor_frame_names') or ():
            for name, spec in sensor_frame_parameters(frame).items():
                params[name] = declare(name, spec)
        values = {k: v for k, v in params.items() if v is not None}
        # rclpy ignores overrides nobody declares; pass their names on so that the shared
        # validation can catch a misspelt key ('platform_radiu' for 'platform_radius').
        for name, parameter in self._overrides().items():
            values.setdefault(name, parameter.value)
        return values

    def _overrides(self) -> dict[str, Any]:
        """
        Return every parameter override the node was given, declared or not.

        rclpy has no public route to the overrides nobody declares (declaring every key
        from them would clash with the typed, read-only declarations), so this reads
        ``Node._parameter_overrides``, here only. It raises if rclpy renames it, rather
        than letting a misspelt key pass unseen; the parameter tests catch both.
        """
        overrides = getattr(self, '_parameter_overrides', None)
        if not isinstance(overrides, dict):
            raise RuntimeError('this rclpy keeps no Node._parameter_overrides: the check for '
                               'unknown parameters needs another route to the overrides')
        return overrides

    def _check_qos_overrides(self, topics: list[str]) -> None:
        """
        Check the qos_overrides.* of the node's subscriptions before rclpy applies them.

        rclpy raises on a mistyped or unknown policy value, a traceback at start-up, and
        passes over a policy it does not override: each is a ConfigError naming the key.
        """
        choices = {'history': [p.name.lower() for p in HistoryPolicy if p.name != 'UNKNOWN'],
                   'reliability': [p.name.lower() for p in ReliabilityPolicy
                                   if p.name != 'UNKNOWN']}
        overrides = self._overrides()
        for topic in topics:
            prefix = f'qos_overrides.{self.resolve_topic_name(topic)}.subscription.'
            for name, parameter in overrides.items():
                if not name.startswith(prefix):
                    continue
                policy, value = name[len(prefix):], parameter.value
                if policy not in QOS_POLICIES:
                    raise ConfigError(f'parameter {name!r} is not known: the node takes only '
                                      f'{", ".join(QOS_POLICIES[:-1])} and {QOS_POLICIES[-1]} '
                                      f'for {topic}')
                if policy == 'depth':
                    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                        raise ConfigError(f'parameter {name!r} = {value!r}: expected an '
                                          'integer >= 0')
                elif not isinstance(value, str) or value.lower() not in choices[policy]:
                    raise ConfigError(f'parameter {name!r} = {value!r}: expected one of '
                                      f'{", ".join(choices[policy])}')

    def _uses_ros_time(self) -> bool:
        clock = self.get_clock()
        return isinstance(clock, ROSClock) and clock.ros_time_is_active

    def _now_ns(self) -> int:
        # The node's clock reads the system clock unless ROS time (use_sim_time) is active,
        # which the diagnostics timer looks up: Clock.now() costs 14 us and the lookup 4 us,
        # every call, at 1 kHz.
        if self._ros_time:
            return int(self.get_clock().now().nanoseconds)
        return time.time_ns()

    def platform_wrench_callback(self, msg: WrenchStamped) -> None:
        """Hold the wrench for the next cycles (or count why not)."""
        try:
            problem = self.cycle.on_wrench(wrench_input(msg))
        except RpsForceMonitorError as err:  # never expected: the cycle validates
            self.get_logger().error(f'platform_wrench: {err}', throttle_duration_sec=1.0)
            return
        self.diagnostics.record_wrench(problem, self._now_ns())
        if problem is not None:
            self.get_logger().warning(
                f'platform_wrench refused ({problem.value}): frame {msg.header.frame_id!r}',
                throttle_duration_sec=1.0)

    def joint_states_callback(self, msg: JointState) -> None:
        """Run one monitoring cycle and publish it, or report why not."""
        try:
            outcome = self.cycle.on_joint_state(joint_state_input(msg))
        except RpsForceMonitorError as err:  # never expected: the cycle returns refusals
            self.get_logger().error(f'joint_states: {err}', throttle_duration_sec=1.0)
            return
        if isinstance(outcome, Solved):  # publish first: the bookkeeping can wait
            if self.outputs.wanted:
                self.outputs.publish(outcome)
            if self.marker_publisher is not None:
                self.marker_publisher.publish(self._markers(outcome, msg.header))
        else:
            self.get_logger().warning(f'cycle refused ({outcome.reason.value}): '
                                      f'{outcome.detail}', throttle_duration_sec=1.0)
        self.diagnostics.time_jumps = self.cycle.time_jumps
        self.diagnostics.record_cycle(outcome, self._now_ns())

    def diagnostics_timer_callback(self) -> None:
        """Publish the health of the last period on /diagnostics."""
        self._ros_time = self._uses_ros_time()
        now = self._now_ns()
        for publisher in self.outputs.publishers:
            publisher.refresh()
        self.diagnostics_publisher.publish(
            diagnostics_message(RCLPY_TYPES, now, self.diagnostics.report(now)))

    def _markers(self, solved: Solved, header: Header) -> MarkerArray:
        markers = MarkerArray()
        frame = f'{self.config.frame_prefix}base'
        for index, (name, start, end) in enumerate(
                reaction_arrows(self.mechanism.geometry, solved, self.config.marker_scale)):
            r, g, b = _ARROW_COLOURS[name.split('_')[1]]
            markers.markers.append(Marker(
                header=Header(stamp=header.stamp, frame_id=frame), ns=name, id=index,
                type=Marker.ARROW, action=Marker.ADD,
                points=[Point(x=start[0], y=start[1], z=start[2]),
                        Point(x=end[0], y=end[1], z=end[2])],
                scale=Vector3(x=0.005, y=0.01, z=0.015), color=ColorRGBA(r=r, g=g, b=b, a=1.0)))
        return markers


def main(args: list[str] | None = None) -> int:
    """
    Run the node until shut down; exit non-zero with the reason on bad parameters.

    ``args`` is an ``argv`` (the program first), ``sys.argv`` by default. Exit status
    1: a bad, missing or unknown parameter; 2: bad arguments or a parameters file rcl
    cannot read; 3: output templates that cannot be built from rclpy's serialiser or
    fail their check. Every refusal is one ``ERROR:`` line.
    """
    from rclpy.experimental import EventsExecutor

    argv = list(sys.argv if args is None else args)
    try:
        arguments = read_arguments(argv)
    except UsageError as err:
        print(f'ERROR: {err}', file=sys.stderr)
        return 2
    if arguments.show_help:
        print(help_text(), end='')
        return 0
    try:
        _init_quietly(argv)
    except (RCLError, UnknownROSArgsError) as err:
        reason = explain_rcl_failure(arguments) or _rcl_reason(err)
        print(f'ERROR: failed to initialize rcl: {reason}', file=sys.stderr)
        return 2
    try:
        files = read_params_files(arguments)
    except ConfigError as err:  # rcl read it a moment ago, this reader cannot
        print(f'ERROR: {err}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        check_parameters(arguments, files)
        node = ForceMonitorNode()
    except (ConfigError, InvalidParameterTypeException, InvalidParameterValueException) as err:
        print(f'ERROR: {err}', file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    except TemplateError as err:  # never expected: this rclpy serialises as no other did
        print(f'ERROR: the output templates: {err}', file=sys.stderr)
        rclpy.try_shutdown()
        return 3
    # The EventsExecutor keeps up with 1 kHz where the SingleThreadedExecutor drops
    # inputs (spin_until says how to spin it).
    # Everything built at start-up lives as long as the node: keep it out of the cyclic
    # garbage collector's way, so that its full collections stay short at 1 kHz.
    gc.collect()
    gc.freeze()
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        spin_until(executor, lambda: False)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # SIGINT or SIGTERM: the normal way to stop
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _init_quietly(argv: list[str]) -> None:
    """
    Call ``rclpy.init``, keeping what rcl logs when it refuses the arguments off stderr.

    rcl logs "Failed to parse global arguments" on file descriptor 2 before raising;
    the exception says more, and the caller makes one ``ERROR:`` line of it. What rcl
    writes when it starts is passed on.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as logged:
        os.dup2(logged.fileno(), 2)
        failed = True
        try:
            rclpy.init(args=argv)
            failed = False
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            if not failed:
                logged.seek(0)
                sys.stderr.write(logged.read().decode(errors='replace'))
                sys.stderr.flush()


def _rcl_reason(err: BaseException) -> str:
    """Make rcl's error one sentence: without its 'failed to initialize rcl' or source lines."""
    if isinstance(err, UnknownROSArgsError):
        return f"unknown ROS argument(s): {str(err).strip('[]')}"
    text = re.sub(r', at \S+:\d+', '', ' '.join(str(err).split()))
    return text.removeprefix('failed to initialize rcl: ')


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
