"""
The live node's outputs: the rclpy message types, the publishers and what each publishes.

Everything the node publishes per cycle lives here, built at *configure* by
:class:`NodeOutputs` and destroyed at *cleanup*: the eleven cycle topics
(:class:`TopicOutputs`), ``overload`` and ``peak_load_fraction`` (:class:`LoadOutputs`),
``/tf`` (:class:`TfOutput`), ``reaction_markers`` (:class:`MarkerOutput`) and the
estimate from the efforts (:class:`EffortOutputs`). A new
output is a class here and a line in :class:`NodeOutputs`, not a change of the node.
"""

from __future__ import annotations

import array
from typing import Any, Callable, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (
    Point, Pose, PoseStamped, Quaternion, Transform, TransformStamped, Vector3, Wrench,
    WrenchStamped)
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.monitoring.cycle import MonitorCycle
from rps_force_monitor.monitoring.diagnostics import peak_fraction_of, rating_inverses
from rps_force_monitor.monitoring.frames import TfSchedule, transform_frames, transform_values
from rps_force_monitor.monitoring.messages import (
    LOAD_TOPICS, marker_array, marker_contents, MessageTypes, OUTPUT_TOPICS, pose_frame, TF_TOPIC)
from rps_force_monitor.monitoring.records import Solved
from rps_force_monitor.monitoring.wire import (
    EffortWire, LoadWire, OutputWire, TemplateError, TfWire)
from rps_force_monitor.params.records import MonitorConfig
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, ColorRGBA, Float64, Header
from visualization_msgs.msg import Marker, MarkerArray

try:  # a ROS 2 installation has tf2_msgs; PyPI has no package of it
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = None

__all__ = ['EffortOutputs', 'LOAD_TOPICS', 'LoadOutputs', 'MarkerOutput', 'NodeOutputs',
           'OutputWires', 'Publisher', 'RCLPY_TYPES', 'TFMessage', 'TfOutput', 'TopicOutputs',
           'raw_publish']

RCLPY_TYPES = MessageTypes(
    Time=Time, Header=Header, Vector3=Vector3, Wrench=Wrench, WrenchStamped=WrenchStamped,
    Point=Point, Quaternion=Quaternion, Pose=Pose, PoseStamped=PoseStamped,
    JointState=JointState, DiagnosticArray=DiagnosticArray, DiagnosticStatus=DiagnosticStatus,
    KeyValue=KeyValue, floats=lambda values: array.array('d', values),
    level=lambda level: bytes([level]), TransformStamped=TransformStamped, Transform=Transform,
    TFMessage=TFMessage, Bool=Bool, Float64=Float64, Marker=Marker, MarkerArray=MarkerArray,
    ColorRGBA=ColorRGBA)


class Publisher:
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


class TopicOutputs:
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
        self.publishers = [Publisher(node, types.get(topic, WrenchStamped), topic, qos)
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


class LoadOutputs:
    """
    ``overload`` and ``peak_load_fraction``, every solved cycle, to the topics subscribed.

    With no rating configured the fraction is 0 whatever the loads: the cycle's loads
    are then not even measured.
    """

    def __init__(self, node: Node, wire: LoadWire, qos: QoSProfile) -> None:
        self.wire = wire
        self.overload = Publisher(node, Bool, LOAD_TOPICS[0], qos)
        self.peak = Publisher(node, Float64, LOAD_TOPICS[1], qos)
        self.publishers = [self.overload, self.peak]
        self.wanted = False
        for publisher in self.publishers:
            publisher.on_change = self._count
        self._count()
        self._publish_overload = raw_publish(self.overload.publisher)
        self._publish_peak = raw_publish(self.peak.publisher)
        self.inverses: list[float] = []

    def retune(self, config: MonitorConfig) -> None:
        """Take a configuration's ratings, as their inverses (at configure and retune)."""
        self.inverses = rating_inverses(config)

    def _count(self) -> None:
        self.wanted = bool(self.overload.subscriptions or self.peak.subscriptions)

    def publish(self, loads: list[float] | FloatArray, config: MonitorConfig,
                rated: bool) -> None:
        fraction = peak_fraction_of(loads, self.inverses) if rated else 0.0
        overload, peak = self.wire.encode(fraction, config.load_error_fraction)
        if self.overload.subscriptions:
            self._publish_overload(overload)
        if self.peak.subscriptions:
            self._publish_peak(peak)


class TfOutput:
    """
    ``/tf``: the seven transforms of a solved cycle, on the cycles its schedule says are due.

    Bytes from :class:`~rps_force_monitor.monitoring.wire.TfWire`, as the replay writes
    them; due cycles are counted whether or not anybody subscribes, so that live and
    offline pick the same ones. Without tf2_msgs (``wire`` None) nothing is published.
    """

    def __init__(self, node: Node, wire: TfWire | None, period: float) -> None:
        self.wire = wire
        self.schedule = TfSchedule(period)
        self.publishers = [] if wire is None else [Publisher(
            node, TFMessage, TF_TOPIC, QoSProfile(depth=100,
                                                  reliability=ReliabilityPolicy.RELIABLE))]

    def publish(self, cycle: MonitorCycle, solved: Solved | None = None) -> None:
        """Publish the transforms of the cycle just solved (``cycle``'s last, or ``solved``)."""
        stamp = cycle.last_stamp_ns if solved is None else solved.stamp_ns
        if self.wire is None or not self.schedule.due(stamp):
            return
        publisher = self.publishers[0]
        if publisher.subscriptions:
            solved = solved or cycle.solved_cycle()
            publisher.publisher.publish(self.wire.encode(
                solved.stamp_ns, transform_values(cycle.mechanism.geometry, solved.solution)))


class MarkerOutput:
    """``reaction_markers``: the cycle's reactions drawn, while ``publish_markers`` is on."""

    def __init__(self, node: Node, qos: QoSProfile) -> None:
        self.node, self.qos = node, qos
        self.publisher: Any = None

    def switch(self, on: bool) -> None:
        """Create the publisher when turned on, destroy it when turned off."""
        if on and self.publisher is None:
            self.publisher = self.node.create_publisher(MarkerArray, 'reaction_markers',
                                                        self.qos)
        elif not on and self.publisher is not None:
            self.node.destroy_publisher(self.publisher)
            self.publisher = None

    def publish(self, solved: Solved, config: MonitorConfig, cycle: MonitorCycle) -> None:
        """Publish the markers of a solved cycle."""
        self.publisher.publish(marker_array(
            RCLPY_TYPES, solved.stamp_ns, pose_frame(config.frame_prefix, config.base_frame),
            marker_contents(cycle.mechanism.geometry, solved, config.marker_scale)))


class EffortOutputs:
    """
    ``estimated_wrench``, ``effort_residual`` and ``contact``: the efforts' outputs.

    All three with ``wrench_source: efforts``; ``effort_residual`` alone while the
    sensor's cross-check runs (``consistency_threshold`` > 0), its publisher made and
    destroyed as the threshold turns it on and off. Their bytes come from
    :class:`~rps_force_monitor.monitoring.wire.EffortWire`, as the replay's do; a
    topic nobody subscribes to is not even encoded.
    """

    _TYPES = {'estimated_wrench': WrenchStamped, 'effort_residual': JointState, 'contact': Bool}

    def __init__(self, node: Node, wire: EffortWire, config: MonitorConfig,
                 qos: QoSProfile) -> None:
        self.node, self.qos, self.wire = node, qos, wire
        self.by_topic: dict[str, Publisher] = {}
        self._publish: dict[str, Callable[[bytes], None]] = {}
        self.publishers: list[Publisher] = []
        self.retune(config)

    def _topics(self, config: MonitorConfig) -> tuple[str, ...]:
        if config.wrench_source == 'efforts':
            return tuple(self._TYPES)
        return ('effort_residual',) if config.consistency_threshold > 0.0 else ()

    def retune(self, config: MonitorConfig) -> None:
        """Make the publishers the configuration needs, destroy those it no longer does."""
        topics = self._topics(config)
        for topic in [t for t in self.by_topic if t not in topics]:
            self.node.destroy_publisher(self.by_topic.pop(topic).publisher)
            del self._publish[topic]
        for topic in topics:
            if topic not in self.by_topic:
                publisher = Publisher(self.node, self._TYPES[topic], topic, self.qos)
                self.by_topic[topic] = publisher
                self._publish[topic] = raw_publish(publisher.publisher)
        self.publishers = list(self.by_topic.values())

    def _wanted(self, topic: str) -> bool:
        publisher = self.by_topic.get(topic)
        return publisher is not None and publisher.subscriptions > 0

    def publish(self, stamp_ns: int, residual: FloatArray | None, wrench: FloatArray | None,
                contact: bool | None) -> None:
        """Publish what a cycle has of the three (None: it has none) to their subscribers."""
        encoded = self.wire.encode(
            stamp_ns, residual if self._wanted('effort_residual') else None,
            wrench if self._wanted('estimated_wrench') else None,
            contact if self._wanted('contact') else None)
        for topic, data in encoded:
            self._publish[topic](data)


class OutputWires:
    """
    The byte templates of the outputs, built from rclpy's serialiser and checked.

    Built before the monitor (a :class:`~rps_force_monitor.monitoring.wire.TemplateError`
    of the cycle topics' or the loads' fails the configuration); ``/tf``'s failing is
    logged and leaves ``tf`` None, as a missing tf2_msgs does.
    """

    def __init__(self, config: MonitorConfig, logger: Any) -> None:
        self.topics = OutputWire(RCLPY_TYPES, serialize_message, deserialize_message,
                                 config.actuator_joints, config.frame_prefix,
                                 base_frame=config.base_frame)
        self.loads = LoadWire(RCLPY_TYPES, serialize_message, deserialize_message)
        self.efforts = EffortWire(RCLPY_TYPES, serialize_message, deserialize_message,
                                  config.actuator_joints,
                                  f'{config.frame_prefix}{config.platform_frame}')
        parent, children = transform_frames(config.frame_prefix, config.base_frame,
                                            config.platform_frame)
        self.tf: TfWire | None = None
        if TFMessage is not None:
            try:
                self.tf = TfWire(RCLPY_TYPES, serialize_message, deserialize_message, parent,
                                 children)
            except TemplateError as err:  # never seen; /tf is not worth refusing to start
                logger.error(f'/tf is not published: its template: {err}')


class NodeOutputs:
    """
    Every output of a configured node, with its publishers.

    ``topics`` is published by the node's cycle itself (its bytes come out of
    :func:`~rps_force_monitor.monitoring.node_cycle.run_node_cycle`); the others by
    :meth:`publish_solved`, after each solved cycle while active.
    """

    def __init__(self, node: Node, wires: OutputWires, config: MonitorConfig,
                 qos: QoSProfile) -> None:
        self.topics = TopicOutputs(node, wires.topics, qos)
        self.loads = LoadOutputs(node, wires.loads, qos)
        self.loads.retune(config)
        self.tf = TfOutput(node, wires.tf, config.tf_period)
        if TFMessage is None and config.publish_tf:
            node.get_logger().info(
                'publish_tf: tf2_msgs is not installed (a ROS 2 installation has it; PyPI has '
                'no package of it), so /tf is not published; the replay writes it')
        self.markers = MarkerOutput(node, qos)
        self.markers.switch(config.publish_markers)
        self.efforts = EffortOutputs(node, wires.efforts, config, qos)
        # The outputs whose publishers live as long as the configuration (the markers' come
        # and go with publish_markers): refresh and destroy go through them all.
        self._lasting: tuple[TopicOutputs | LoadOutputs | TfOutput | EffortOutputs, ...] = (
            self.topics, self.loads, self.tf, self.efforts)

    def publish_solved(self, cycle: MonitorCycle, config: MonitorConfig, rated: bool,
                       solved: Solved | None = None) -> None:
        """
        Publish what follows a solved cycle: its loads, its transforms, its markers.

        The cycle is ``cycle``'s last, or ``solved`` (with its loads) when given: the
        efforts' cycle solves outside the sensor's fast path.
        """
        loads = self.loads
        if loads.wanted:
            magnitudes = cycle.loads if solved is None or solved.loads is None else solved.loads
            loads.publish(magnitudes, config, rated)
        # The cycle's record, built only for what needs more than its loads.
        if config.publish_tf:
            self.tf.publish(cycle, solved)
        if self.markers.publisher is not None:
            self.markers.publish(solved or cycle.solved_cycle(), config, cycle)

    def retune(self, old: MonitorConfig, config: MonitorConfig) -> None:
        """Take settings changed while running: markers on or off, the /tf period, ratings."""
        if config.publish_markers != old.publish_markers:
            self.markers.switch(config.publish_markers)
        self.tf.schedule.period = config.tf_period
        self.loads.retune(config)
        self.efforts.retune(config)

    def refresh(self) -> None:
        """Count each publisher's subscriptions afresh (at the diagnostics rate)."""
        for group in self._lasting:
            for publisher in group.publishers:
                publisher.refresh()

    def destroy(self, node: Node) -> None:
        """Destroy every publisher."""
        for group in self._lasting:
            for publisher in group.publishers:
                node.destroy_publisher(publisher.publisher)
        if self.markers.publisher is not None:
            node.destroy_publisher(self.markers.publisher)
