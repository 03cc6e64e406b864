"""
The live node ``force_monitor`` (docs/interfaces.md): runtime force monitoring over ROS 2.

A thin adapter: messages in, :class:`~rps_force_monitor.monitoring.cycle.MonitorCycle` in the
middle, messages out. A managed (lifecycle) node: *configure* reads and checks every
parameter and builds the monitor, *activate* starts the outputs, *deactivate* stops them
(the inputs are still taken and counted on /diagnostics), *cleanup* and *shutdown* release
it all; ``autostart`` does the first two at start-up. Every parameter comes from the
tables of :mod:`rps_force_monitor.params` and goes through the same validation as the
offline tools, at start-up and when set while running.
"""

from __future__ import annotations

import array
import dataclasses
import gc
import math
import os
import re
import sys
import tempfile
import time
from typing import Any, Callable, Mapping, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (
    Point, Pose, PoseStamped, Quaternion, Transform, TransformStamped, Vector3, Wrench,
    WrenchStamped)
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult)
import rclpy
from rclpy.clock import ROSClock
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message, serialize_message
from rps_force_monitor.cli.arguments import UsageError
from rps_force_monitor.core.compiled import cache_directory
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.errors import ConfigError, MissingParameterError, RpsForceMonitorError
from rps_force_monitor.monitoring.conditioning import ZeroWrenchError
from rps_force_monitor.monitoring.cycle import MonitorCycle, Solved, WrenchProblem
from rps_force_monitor.monitoring.diagnostics import (
    JOINT_LOADS, Level, MonitorDiagnostics, peak_load_fraction, StatusReport)
from rps_force_monitor.monitoring.frames import TfSchedule, transform_frames, transform_values
from rps_force_monitor.monitoring.messages import (
    diagnostics_message, LOAD_TOPICS, marker_array, marker_contents,
    MessageTypes, OUTPUT_TOPICS, pose_frame, TF_TOPIC, wrench_input)
from rps_force_monitor.monitoring.node_cycle import run_node_cycle, warm_up_monitor
from rps_force_monitor.monitoring.wire import LoadWire, OutputWire, TemplateError, TfWire
from rps_force_monitor.params.records import MechanismConfig, MonitorConfig
from rps_force_monitor.params.share import paper_params_file
from rps_force_monitor.params.tables import (
    MECHANISM_PARAMETERS, MONITOR_PARAMETERS, NODE_NAME, ParameterSpec, sensor_frame_parameters)
from rps_force_monitor.params.validation import coerce
from rps_force_monitor.ros.arguments import (
    check_parameters, explain_rcl_failure, help_text, NodeArguments, QOS_POLICIES,
    read_arguments, read_params_files, yaml_text)
from rps_force_monitor.ros.spinning import spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, ColorRGBA, Float64, Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

try:  # a ROS 2 installation has tf2_msgs; PyPI has no package of it
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = None

__all__ = ['ForceMonitorNode', 'LOAD_TOPICS', 'RCLPY_TYPES', 'descriptor_range', 'main']

RCLPY_TYPES = MessageTypes(
    Time=Time, Header=Header, Vector3=Vector3, Wrench=Wrench, WrenchStamped=WrenchStamped,
    Point=Point, Quaternion=Quaternion, Pose=Pose, PoseStamped=PoseStamped,
    JointState=JointState, DiagnosticArray=DiagnosticArray, DiagnosticStatus=DiagnosticStatus,
    KeyValue=KeyValue, floats=lambda values: array.array('d', values),
    level=lambda level: bytes([level]), TransformStamped=TransformStamped, Transform=Transform,
    TFMessage=TFMessage, Bool=Bool, Float64=Float64, Marker=Marker, MarkerArray=MarkerArray,
    ColorRGBA=ColorRGBA)

RCLError = rclpy_implementation.RCLError
UnknownROSArgsError = rclpy_implementation.UnknownROSArgsError
INPUT_QUEUE_DEPTH = 100
# Wrench messages held for the next joint_states before they are taken without one: a
# wrench stream whose joint_states stopped is still taken and counted.
HELD_WRENCHES = 64
# Seconds between two reports of a failed configuration on /diagnostics (its parameters
# could not be read, diagnostics_period among them).
FAILURE_REPORT_PERIOD = 1.0

_RATINGS = tuple(rating for _, rating in JOINT_LOADS)
_DOUBLE_MAX = sys.float_info.max
_INT64 = (-(1 << 63), (1 << 63) - 1)
_BAD_CONFIGURATION = (RpsForceMonitorError, InvalidParameterTypeException,
                      InvalidParameterValueException, RCLError, ValueError, TypeError,
                      RuntimeError)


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


def raw_publish(publisher: Any) -> Callable[[bytes], None]:
    """
    Return the cheapest call that publishes serialised bytes on an rclpy ``publisher``.

    ``Publisher.publish`` checks the message's type and enters its handle's context in
    Python, 1.1 us a message measured here (13 a cycle at 1 kHz); its pybind11 handle's
    ``publish_raw`` sends the same bytes without. The node publishes only while active
    and destroys its publishers from the executor's one thread, so the handle's guard
    against destruction during a call is not needed. An rclpy whose handle has no
    ``publish_raw`` gets ``publish``.
    """
    raw = getattr(getattr(publisher, 'handle', None), 'publish_raw', None)
    return raw if callable(raw) else publisher.publish  # type: ignore[no-any-return]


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

    def __init__(self, node: Node, wire: OutputWire, qos: QoSProfile) -> None:
        self.wire = wire
        types = {'actuator_forces': JointState, 'platform_pose': PoseStamped}
        self.publishers = [_Publisher(node, types.get(topic, WrenchStamped), topic, qos)
                           for topic in OUTPUT_TOPICS]
        self._publish = [raw_publish(publisher.publisher) for publisher in self.publishers]
        self.wanted = 0
        for publisher in self.publishers:
            publisher.on_change = self._count
        self._count()

    def _count(self) -> None:
        self.wanted = sum(1 << k for k, publisher in enumerate(self.publishers)
                          if publisher.subscriptions)

    def publish(self, octets: bytes, spans: Sequence[tuple[int, int, int]]) -> None:
        """Publish each span of the filled templates (:meth:`OutputWire.fill`) on its topic."""
        publish = self._publish
        for topic, first, end in spans:
            publish[topic](octets[first:end])


class _LoadOutputs:
    """
    ``overload`` and ``peak_load_fraction``, every solved cycle, to the topics subscribed.

    With no rating configured the fraction is 0 whatever the loads: the cycle's loads
    are then not even measured.
    """

    def __init__(self, node: Node, wire: LoadWire, qos: QoSProfile) -> None:
        self.wire = wire
        self.overload = _Publisher(node, Bool, LOAD_TOPICS[0], qos)
        self.peak = _Publisher(node, Float64, LOAD_TOPICS[1], qos)
        self.publishers = [self.overload, self.peak]
        self.wanted = False
        for publisher in self.publishers:
            publisher.on_change = self._count
        self._count()
        self._publish_overload = raw_publish(self.overload.publisher)
        self._publish_peak = raw_publish(self.peak.publisher)

    def _count(self) -> None:
        self.wanted = bool(self.overload.subscriptions or self.peak.subscriptions)

    def publish(self, loads: list[float] | FloatArray, config: MonitorConfig,
                rated: bool) -> None:
        fraction = peak_load_fraction(loads, config) if rated else 0.0
        overload, peak = self.wire.encode(fraction, config.load_error_fraction)
        if self.overload.subscriptions:
            self._publish_overload(overload)
        if self.peak.subscriptions:
            self._publish_peak(peak)


class _TfOutput:
    """
    ``/tf``: the seven transforms of a solved cycle, on the cycles its schedule says are due.

    Bytes from :class:`~rps_force_monitor.monitoring.wire.TfWire`, as the replay writes
    them; due cycles are counted whether or not anybody subscribes, so that live and
    offline pick the same ones. Without tf2_msgs (``wire`` None) nothing is published.
    """

    def __init__(self, node: Node, wire: TfWire | None, period: float) -> None:
        self.wire = wire
        self.schedule = TfSchedule(period)
        self.publishers = [] if wire is None else [_Publisher(
            node, TFMessage, TF_TOPIC, QoSProfile(depth=100,
                                                  reliability=ReliabilityPolicy.RELIABLE))]

    def publish(self, cycle: MonitorCycle) -> None:
        """Publish the transforms of the cycle just solved, if due."""
        if self.wire is None or not self.schedule.due(cycle.last_stamp_ns):
            return
        publisher = self.publishers[0]
        if publisher.subscriptions:
            solved = cycle.solved_cycle()
            publisher.publisher.publish(self.wire.encode(
                solved.stamp_ns, transform_values(cycle.mechanism.geometry, solved.solution)))


def _range_text(spec: ParameterSpec) -> str:
    if spec.kind not in ('double', 'integer', 'double_array'):
        return ''
    if spec.minimum == -math.inf and spec.maximum == math.inf:
        return 'any finite value'
    text = f'range {spec.interval()}'
    return text + (', each value' if spec.kind == 'double_array' else '')


def descriptor_range(spec: ParameterSpec) -> dict[str, Any]:
    """
    Return the descriptor fields that give a numeric parameter's range to ROS tools.

    rcl's ranges are closed and finite, so an exclusive minimum becomes the next double
    above it, and an infinite side the largest finite double (which makes rclpy refuse
    inf and NaN, as the tables do). rclpy checks a range only for a value of the
    range's own type (a double against ``floating_point_range``), and admits a double
    within 1e-6 (relative) of a bound: the tables' check, on every value, is the exact
    one, and ``additional_constraints`` states the exact interval. For a double array
    the range is each value's (rclpy does not check arrays).
    """
    if spec.kind in ('double', 'double_array'):
        low = (-_DOUBLE_MAX if spec.minimum == -math.inf else
               math.nextafter(spec.minimum, math.inf) if spec.exclusive_minimum
               else float(spec.minimum))
        high = _DOUBLE_MAX if spec.maximum == math.inf else float(spec.maximum)
        return {'floating_point_range': [FloatingPointRange(from_value=low, to_value=high,
                                                            step=0.0)]}
    if spec.kind == 'integer':
        low = _INT64[0] if spec.minimum == -math.inf else int(spec.minimum) + int(
            spec.exclusive_minimum)
        high = _INT64[1] if spec.maximum == math.inf else int(spec.maximum)
        return {'integer_range': [IntegerRange(from_value=low, to_value=high, step=1)]}
    return {}


def _python(value: Any) -> Any:
    """Return a parameter's value as the tables take it: arrays as lists."""
    return list(value) if isinstance(value, (array.array, tuple)) else value


class ForceMonitorNode(LifecycleNode):
    """
    Solve the 3-RPS statics for every joint_states message and publish the results.

    A managed node (docs/interfaces.md, section 2.1): the parameters are declared at
    construction; *configure* checks them and builds the monitor, *activate* and
    *deactivate* start and stop the outputs, *cleanup* and *shutdown* release the monitor.
    With ``autostart`` (the default) the construction configures and activates it, and
    raises the configuration's error if it fails.
    """

    # What configuring builds; None when unconfigured.
    config: MonitorConfig | None
    mechanism: Mechanism | None
    cycle: MonitorCycle | None
    diagnostics: MonitorDiagnostics | None
    outputs: _Outputs | None
    loads: _LoadOutputs | None
    tf: _TfOutput | None
    marker_publisher: Any
    diagnostics_timer: Any
    _subscriptions_made: list[Any]

    def __init__(self, *, arguments: NodeArguments | None = None,
                 files: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
                 **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        # The command line's parameter sources, checked where each value is given at every
        # configuration (ros/arguments.py); None in-process, with parameter_overrides.
        self._arguments, self._files = arguments, dict(files or {})
        self._ros_time = self._uses_ros_time()
        # Overrides whose declaration rclpy refused (out of the descriptor's range): declared
        # with their default, and configured with the value given, so that the tables'
        # check names it as the offline tools do.
        self._refused_overrides: dict[str, Any] = {}
        self._declared = self._declare_parameters()
        self._reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                           self._reliable)
        self.configure_error: BaseException | None = None
        self._failure_timer: Any = None
        self._quiet = False  # autostart: the caller reports a failure, not the log
        self._active = False
        self._rated = False
        self._release()
        self.create_service(Trigger, '~/reset', self.reset_callback)
        self.create_service(Trigger, '~/zero_wrench', self.zero_wrench_callback)
        self.add_on_set_parameters_callback(self.validate_parameters)
        self.add_post_set_parameters_callback(self.apply_parameters)
        autostart = coerce(MONITOR_PARAMETERS['autostart'], self._value('autostart'))
        if autostart:
            self._autostart()

    # --- parameters -----------------------------------------------------------------

    def _declare_parameters(self) -> list[str]:
        """Declare every parameter with its description, range and mutability; return names."""
        def declare(name: str, spec: ParameterSpec) -> None:
            default = spec.default if spec.default not in (None, []) else None
            descriptor = ParameterDescriptor(
                description=spec.description + (' Required.' if spec.default is None else ''),
                additional_constraints=_range_text(spec), read_only=spec.read_only,
                dynamic_typing=True,  # types are checked by the shared validation
                **descriptor_range(spec))
            try:
                self.declare_parameter(name, default, descriptor)
            except InvalidParameterValueException:  # out of the descriptor's range
                self._refused_overrides[name] = self._overrides()[name].value
                self.declare_parameter(name, default, descriptor, ignore_override=True)
            names.append(name)

        names: list[str] = []
        for name, spec in {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}.items():
            declare(name, spec)
        frames = self._value('sensor_frame_names')
        if isinstance(frames, list) and all(isinstance(frame, str) for frame in frames):
            for frame in frames:
                for name, spec in sensor_frame_parameters(frame).items():
                    declare(name, spec)
        return names

    def _value(self, name: str) -> Any:
        """Return a declared parameter's value as given (an override rclpy refused included)."""
        if name in self._refused_overrides:
            return self._refused_overrides[name]
        return _python(self.get_parameter(name).value)

    def _parameter_values(self) -> dict[str, Any]:
        """Return every parameter value the node was given, for the shared validation."""
        values = {name: self._value(name) for name in self._declared}
        values = {name: value for name, value in values.items() if value is not None}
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

    def _changes(self, parameters: list[Parameter]) -> dict[str, Any]:
        """Return the parameters of MONITOR_PARAMETERS among ``parameters``, as values."""
        return {p.name: _python(p.value) for p in parameters if p.name in MONITOR_PARAMETERS}

    def validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """
        Accept or refuse parameters set while running, all or none (on-set callback).

        rclpy has already refused read-only keys and values outside a descriptor's range.
        Configured, the changes must make a valid configuration with the others
        (:meth:`MonitorConfig.retuned`: the ConfigError is the reason); unconfigured, the
        next configuration checks them. Keys of no table (``qos_overrides.*``,
        ``use_sim_time``) are left to rclpy.
        """
        changes = self._changes(parameters)
        if changes and self.config is not None:
            try:
                self.config.retuned(changes)
            except ConfigError as err:
                return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def apply_parameters(self, parameters: list[Parameter]) -> None:
        """Take parameters that were set, into everything that depends on them (post-set)."""
        changes = self._changes(parameters)
        for name in changes:
            self._refused_overrides.pop(name, None)
        if not changes or self.config is None:
            return
        self._take_held_wrenches()  # with the settings they came under
        old, config = self.config, self.config.retuned(changes)
        changed = [f'{name} = {yaml_text(value)}' for name, value in changes.items()]
        self.config = config
        self._rated = any(getattr(config, rating) > 0.0 for rating in _RATINGS)
        assert self.cycle is not None and self.diagnostics is not None
        self.cycle.retune(config)
        self.diagnostics.retune(config, changed)
        if config.diagnostics_period != old.diagnostics_period:
            self._start_diagnostics_timer()
        if config.publish_markers != old.publish_markers:
            self._set_markers(config.publish_markers)
        if self.tf is not None:
            self.tf.schedule.period = config.tf_period
        self.get_logger().info('parameters set: ' + '; '.join(changed))

    # --- lifecycle ------------------------------------------------------------------

    def _autostart(self) -> None:
        """Configure and activate now; raise the configuration's error if it fails."""
        self._quiet = True
        try:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise self.configure_error or ConfigError('the configuration failed')
            self.trigger_activate()
        finally:
            self._quiet = False

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read and check the parameters, build the monitor and its publishers."""
        try:
            self._configure()
        except _BAD_CONFIGURATION as err:
            self._release()
            self.configure_error = err
            if not self._quiet:
                self._report_failure()
            return TransitionCallbackReturn.FAILURE
        failed_before = self.configure_error is not None
        self.configure_error = None
        if self._failure_timer is not None:
            self.destroy_timer(self._failure_timer)
            self._failure_timer = None
        if failed_before:
            self._publish_lifecycle_status(Level.OK, 'configured', [])
        # What configuring built lives until cleanup: keep it out of the cyclic garbage
        # collector's way, so that its full collections stay short at 1 kHz.
        gc.collect()
        gc.freeze()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start publishing the outputs."""
        self._active = True
        self.get_logger().info('active: publishing the outputs')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop publishing the outputs; the inputs are still taken, solved and counted."""
        self._active = False
        self.get_logger().info('inactive: outputs stopped, inputs still monitored')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the monitor, its subscriptions, publishers and timer."""
        self._release()
        gc.unfreeze()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything, from whichever state."""
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything after an unexpected error; the node goes back unconfigured."""
        self._release()
        self.get_logger().error('unexpected error in a transition: the monitor was released')
        return TransitionCallbackReturn.SUCCESS

    def _configure(self) -> None:
        """Check every parameter, then build the monitor; raise on the first problem."""
        if self._arguments is not None:
            check_parameters(self._arguments, self._files)
        params = self._parameter_values()
        mechanism_config = MechanismConfig.from_params(params)
        config = MonitorConfig.from_params(params)
        self._check_qos_overrides(['joint_states', 'platform_wrench'])
        wire = OutputWire(RCLPY_TYPES, serialize_message, deserialize_message,
                          config.actuator_joints, config.frame_prefix,
                          base_frame=config.base_frame)
        load_wire = LoadWire(RCLPY_TYPES, serialize_message, deserialize_message)
        parent, children = transform_frames(config.frame_prefix, config.base_frame,
                                            config.platform_frame)
        tf_wire = None
        if TFMessage is not None:
            try:
                tf_wire = TfWire(RCLPY_TYPES, serialize_message, deserialize_message, parent,
                                 children)
            except TemplateError as err:  # never seen; /tf is not worth refusing to start
                self.get_logger().error(f'/tf is not published: its template: {err}')
        mechanism = Mechanism(mechanism_config)
        # Compile (or load from the cache) before subscribing: no cycle pays for it, and no
        # input queues up behind it.
        ready = warm_up_monitor(mechanism, batch=False)
        cache = cache_directory()
        self.get_logger().info(f'compiled kernels ready in {ready:.2f} s ' + (
            f'(cache {cache})' if cache else '(no cache: compiled in memory)'))
        self.config, self.mechanism = config, mechanism
        self._rated = any(getattr(config, rating) > 0.0 for rating in _RATINGS)
        self.cycle = MonitorCycle(mechanism, config)
        self.diagnostics = MonitorDiagnostics(
            config, name=self.get_fully_qualified_name(),
            condition_number_limit=mechanism_config.condition_number_limit,
            start_ns=self.get_clock().now().nanoseconds)
        self.outputs = _Outputs(self, wire, self._reliable)
        self.loads = _LoadOutputs(self, load_wire, self._reliable)
        self.tf = _TfOutput(self, tf_wire, config.tf_period)
        if TFMessage is None and config.publish_tf:
            self.get_logger().info(
                'publish_tf: tf2_msgs is not installed (a ROS 2 installation has it; PyPI has '
                'no package of it), so /tf is not published; the replay writes it')
        self._set_markers(config.publish_markers)
        # Sensor-data QoS (REP 2003: best effort, volatile), but deep enough that a 1 kHz
        # stream survives the process pausing for tens of milliseconds; qos_overrides.*
        # parameters can change it.
        inputs = QoSProfile(depth=INPUT_QUEUE_DEPTH,
                            reliability=qos_profile_sensor_data.reliability,
                            durability=qos_profile_sensor_data.durability,
                            history=qos_profile_sensor_data.history)
        overrides = QoSOverridingOptions.with_default_policies()
        self._subscriptions_made = [
            self.create_subscription(JointState, 'joint_states', self.joint_states_callback,
                                     inputs, qos_overriding_options=overrides),
            self.create_subscription(WrenchStamped, 'platform_wrench',
                                     self.platform_wrench_callback, inputs,
                                     qos_overriding_options=overrides)]
        self._start_diagnostics_timer()
        self.get_logger().info(
            f'monitoring {", ".join(config.actuator_joints)}: R = '
            f'{mechanism_config.base_radius} m, r = {mechanism_config.platform_radius} m')

    def _release(self) -> None:
        """Destroy what configuring built (whatever of it exists) and forget the monitor."""
        self._active = False
        for subscription in getattr(self, '_subscriptions_made', ()):
            self.destroy_subscription(subscription)
        self._subscriptions_made = []
        for group in (getattr(self, 'outputs', None), getattr(self, 'loads', None),
                      getattr(self, 'tf', None)):
            for publisher in getattr(group, 'publishers', ()):
                self.destroy_publisher(publisher.publisher)
        if getattr(self, 'marker_publisher', None) is not None:
            self.destroy_publisher(self.marker_publisher)
        if getattr(self, 'diagnostics_timer', None) is not None:
            self.destroy_timer(self.diagnostics_timer)
        self._held_wrenches: list[tuple[WrenchStamped, int]] = []
        self.config = None
        self.mechanism = None
        self.cycle = None
        self.diagnostics = None
        self.outputs = None
        self.loads = None
        self.tf = None
        self.marker_publisher = None
        self.diagnostics_timer = None

    def _start_diagnostics_timer(self) -> None:
        assert self.config is not None
        if self.diagnostics_timer is not None:
            self.destroy_timer(self.diagnostics_timer)
        self.diagnostics_timer = self.create_timer(self.config.diagnostics_period,
                                                   self.diagnostics_timer_callback)

    def _set_markers(self, on: bool) -> None:
        if on and self.marker_publisher is None:
            self.marker_publisher = self.create_publisher(MarkerArray, 'reaction_markers',
                                                          self._reliable)
        elif not on and self.marker_publisher is not None:
            self.destroy_publisher(self.marker_publisher)
            self.marker_publisher = None

    def failure_text(self) -> str:
        """Say why the last configuration failed, as main's ``ERROR:`` line does."""
        err = self.configure_error
        if isinstance(err, TemplateError):
            return f'the output templates: {err}'
        return str(err)

    def _report_failure(self) -> None:
        """Log a failed configuration and report it on /diagnostics until one succeeds."""
        self.get_logger().error(f'configure failed: {self.failure_text()}')
        self._publish_failure()
        if self._failure_timer is None:
            self._failure_timer = self.create_timer(FAILURE_REPORT_PERIOD, self._publish_failure)

    def _publish_failure(self) -> None:
        if self.configure_error is not None:
            self._publish_lifecycle_status(Level.ERROR, f'configure failed: '
                                           f'{self.failure_text()}',
                                           [('error', self.failure_text())])

    def _publish_lifecycle_status(self, level: Level, message: str,
                                  values: list[tuple[str, str]]) -> None:
        hardware_id = self._value('hardware_id')
        state = 'unconfigured' if self.config is None else (
            'active' if self._active else 'inactive')
        report = StatusReport(level, f'{self.get_fully_qualified_name()}: lifecycle', message,
                              hardware_id if isinstance(hardware_id, str) else '3rps',
                              (('lifecycle_state', state), *values))
        self.diagnostics_publisher.publish(diagnostics_message(RCLPY_TYPES, self._now_ns(),
                                                               [report]))

    # --- services -------------------------------------------------------------------

    def reset_callback(self, request: Trigger.Request, response: Trigger.Response
                       ) -> Trigger.Response:
        """``~/reset``: forget the warm start, the leg rates and the load peaks."""
        if self.cycle is None or self.diagnostics is None:
            response.success, response.message = False, 'not configured: nothing to reset'
            return response
        self._take_held_wrenches()
        self.cycle.restart()
        self.diagnostics.reset_peaks()
        response.success = True
        response.message = 'forgot the warm start, the leg rates and the load peaks'
        self.get_logger().info(f'reset: {response.message}')
        return response

    def zero_wrench_callback(self, request: Trigger.Request, response: Trigger.Response
                             ) -> Trigger.Response:
        """
        ``~/zero_wrench``: make the mean of the last readings the wrench bias.

        Sets the node's own ``wrench_bias`` and ``wrench_bias_frame`` (both at once),
        through the same checks as any parameter set while running, so that the bias can
        be read, saved and given back at the next start.
        """
        if self.cycle is None:
            response.success, response.message = False, 'not configured: no readings held'
            return response
        self._take_held_wrenches()
        try:
            bias, frame = self.cycle.wrench_conditioner.bias_from_readings()
        except ZeroWrenchError as err:
            response.success, response.message = False, str(err)
            return response
        result = self.set_parameters_atomically([
            Parameter('wrench_bias', value=[float(x) for x in bias]),
            Parameter('wrench_bias_frame', value=frame)])
        if not result.successful:
            response.success, response.message = False, result.reason
            return response
        assert self.config is not None
        response.success = True
        response.message = (f'wrench_bias = {yaml_text(list(bias))} in frame {frame!r}: the '
                            f'mean of the last {self.config.zero_wrench_samples} readings')
        return response

    # --- the cycle ------------------------------------------------------------------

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
        """
        Hold the wrench message, with its arrival time, for the next joint_states.

        The next cycle takes every wrench held before its own input step, in one
        compiled call (:meth:`MonitorCycle.on_cycle`): only it can use them. Held
        wrenches are taken without a cycle before anything else reads the wrench state
        (the diagnostics report, the services, a parameter set) and when
        :data:`HELD_WRENCHES` have piled up without a joint_states.
        """
        if self.cycle is None:  # released while a message was in flight
            return
        held = self._held_wrenches
        held.append((msg, self._now_ns()))
        if len(held) >= HELD_WRENCHES:
            self._take_held_wrenches()

    def _take_held_wrenches(self) -> None:
        """Take the wrenches held, without a cycle, as they came (or count why not)."""
        held, self._held_wrenches = self._held_wrenches, []
        if self.cycle is None:
            return
        self._record_wrenches(held, [self.cycle.on_wrench(wrench_input(msg)) for msg, _ in held])

    def _record_wrenches(self, held: list[tuple[WrenchStamped, int]],
                         problems: list[WrenchProblem | None]) -> None:
        """Count each wrench taken at its arrival time, and say why a refused one was."""
        diagnostics = self.diagnostics
        if diagnostics is None:
            return
        for (msg, arrived), problem in zip(held, problems):
            diagnostics.record_wrench(problem, arrived)
            if problem is not None:
                self.get_logger().warning(
                    f'platform_wrench refused ({problem.value}): frame {msg.header.frame_id!r}',
                    throttle_duration_sec=1.0)

    def joint_states_callback(self, msg: JointState) -> None:
        """Run one monitoring cycle and publish it when active, or report why not."""
        cycle, diagnostics, outputs = self.cycle, self.diagnostics, self.outputs
        if cycle is None or diagnostics is None or outputs is None:  # released meanwhile
            return
        held, self._held_wrenches = self._held_wrenches, []
        active = self._active
        try:
            # The cycle, its outputs' bytes and its count in the diagnostics, in one call.
            problems, refused, octets, spans = run_node_cycle(
                cycle, outputs.wire, diagnostics, [m for m, _ in held], msg,
                outputs.wanted if active else 0, self._now_ns())
        except RpsForceMonitorError as err:  # never expected: the cycle returns refusals
            self.get_logger().error(f'joint_states: {err}', throttle_duration_sec=1.0)
            return
        if spans:  # publish first: the bookkeeping can wait
            outputs.publish(octets, spans)
        if held:
            self._record_wrenches(held, problems)
        if refused is not None:
            self.get_logger().warning(f'cycle refused ({refused.reason.value}): '
                                      f'{refused.detail}', throttle_duration_sec=1.0)
            return
        if not active:
            return
        loads = self.loads
        if loads is not None and loads.wanted:
            loads.publish(cycle.loads, cycle.config, self._rated)
        # The cycle's record, built only for what needs more than its loads.
        if self.tf is not None and self.config is not None and self.config.publish_tf:
            self.tf.publish(cycle)
        if self.marker_publisher is not None:
            self.marker_publisher.publish(self._markers(cycle.solved_cycle()))

    def diagnostics_timer_callback(self) -> None:
        """Publish the health of the last period on /diagnostics."""
        if self.diagnostics is None or not self.context.ok():  # released, or shutting down
            return
        self._take_held_wrenches()
        self._ros_time = self._uses_ros_time()
        now = self._now_ns()
        for group in (self.outputs, self.loads, self.tf):
            for publisher in getattr(group, 'publishers', ()):
                publisher.refresh()
        if self.cycle is not None:  # read here, not every cycle: only the report shows it
            self.diagnostics.time_jumps = self.cycle.time_jumps
        state = ('lifecycle_state', 'active' if self._active else 'inactive')
        reports = [dataclasses.replace(r, values=r.values + (state,))
                   if r.name.endswith(': inputs') else r for r in self.diagnostics.report(now)]
        self.diagnostics_publisher.publish(diagnostics_message(RCLPY_TYPES, now, reports))

    def _markers(self, solved: Solved) -> MarkerArray:
        assert self.config is not None and self.mechanism is not None
        return marker_array(RCLPY_TYPES, solved.stamp_ns,
                            pose_frame(self.config.frame_prefix, self.config.base_frame),
                            marker_contents(self.mechanism.geometry, solved,
                                            self.config.marker_scale))


def main(args: list[str] | None = None) -> int:
    """
    Run the node until shut down; exit non-zero with the reason on bad parameters.

    ``args`` is an ``argv`` (the program first), ``sys.argv`` by default. Exit status
    1: a bad, missing or unknown parameter; 2: bad arguments or a parameters file rcl
    cannot read; 3: output templates that cannot be built from rclpy's serialiser or
    fail their check. Every refusal is one ``ERROR:`` line. With ``autostart`` false the
    node waits unconfigured, and a bad parameter fails its configure transition instead
    (status 1 only for an ``autostart`` that is not a boolean).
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
    # The command line's sources are checked where each value is given, before rclpy
    # declares anything: a failure there is the one to report, even when rclpy refuses the
    # same value first (use_sim_time:=abc). The node checks them again at every configure,
    # so that with autostart false a bad parameter fails the configuration, not the process.
    try:
        check_parameters(arguments, files)
        early: ConfigError | None = None
    except ConfigError as err:
        early = err
    try:
        node = ForceMonitorNode(arguments=arguments, files=files)
    except (ConfigError, InvalidParameterTypeException, InvalidParameterValueException) as err:
        refused = early or err
        hint = ''
        if isinstance(refused, MissingParameterError) and not arguments.params_files:
            hint = (' (none from a parameters file: give one with --ros-args --params-file '
                    f"FILE; {paper_params_file()} is the paper's mechanism)")
        print(f'ERROR: {refused}{hint}', file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    except TemplateError as err:  # never expected: this rclpy serialises as no other did
        print(f'ERROR: the output templates: {err}', file=sys.stderr)
        rclpy.try_shutdown()
        return 3
    # The EventsExecutor keeps up with 1 kHz where the SingleThreadedExecutor drops
    # inputs (spin_until says how to spin it).
    # Everything built at start-up lives as long as the node: keep it out of the cyclic
    # garbage collector's way, so that its full collections stay short at 1 kHz (each
    # configuration freezes what it builds as well).
    gc.collect()
    gc.freeze()
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        spin_until(executor, lambda: False)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # SIGINT or SIGTERM: the normal way to stop
    except RCLError:
        if rclpy.ok():
            raise
        # SIGINT or SIGTERM shut the context down while a callback was publishing: the
        # publish fails on the invalid context, and that too is the normal way to stop.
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
