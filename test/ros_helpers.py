"""
Real ROS 2 plumbing for the tests: the monitor in a process of its own, a probe node here.

Every process stays on this host (docs/interfaces.md): conftest.py exports
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of this run before
anything starts rclpy, and child processes inherit both. Each test runs its monitor
in a namespace of its own, so tests never hear each other's topics.

No test waits a fixed time for discovery, or for anything else it can see: it waits for
the condition itself, with a deadline (:data:`DEADLINE`) long enough that only a fault
reaches it, however loaded the machine. DDS discovers each endpoint on each side on its
own, so what one side sees matched says nothing of the other: :meth:`Probe.sync` makes a
service round trip that proves the monitor has discovered every endpoint of the probe.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Any, Callable

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, WrenchStamped
from helpers import installed_command
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from rps_force_monitor.monitoring import messages
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64
from visualization_msgs.msg import MarkerArray

ACTUATORS = ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic']
OUTPUTS = ['actuator_forces'] + [f'reactions/limb{i}_{j}' for i in (1, 2, 3)
                                 for j in ('revolute', 'prismatic', 'spherical')]
OUTPUTS.append('platform_pose')
LOAD_OUTPUTS = ['overload', 'peak_load_fraction']  # std_msgs/Bool, std_msgs/Float64
# With wrench_source efforts (WrenchStamped, JointState, Bool): Probe(efforts=True).
EFFORT_OUTPUTS = ['estimated_wrench', 'effort_residual', 'contact']
_COUNTER = itertools.count()
# Seconds a test waits for a condition before it fails: a bound for a fault, not a margin.
DEADLINE = 60.0


def unique_namespace(prefix: str = 'test') -> str:
    return f'/{prefix}_{os.getpid()}_{next(_COUNTER)}'


def stamp_ns(msg: Any) -> int:
    return messages.stamp_ns(msg.header.stamp)


def set_stamp(msg: Any, ns: int) -> None:
    msg.header.stamp = messages.time_of(Time, ns)


class MonitorProcess:
    """``rps-force-monitor`` started as a user would, in a namespace of its own."""

    def __init__(self, params_file: Path | str | None, namespace: str, *extra_args: str,
                 command: list[str] | None = None, env: dict[str, str] | None = None) -> None:
        """Start it with ``params_file`` in ``namespace``; None: ``command`` is the whole argv."""
        self.namespace = namespace
        argv = command or [installed_command('rps-force-monitor')]
        if params_file is not None:
            argv = argv + ['--ros-args', '--params-file', str(params_file), '-r',
                           f'__ns:={namespace}', *extra_args]
        self.process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True, env=env)

    def stop(self) -> tuple[int, str, str]:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=DEADLINE)
            except subprocess.TimeoutExpired:
                self.process.kill()
        out, err = self.process.communicate(timeout=DEADLINE)
        return self.process.returncode, out, err


class Probe:
    """A node in the test process that feeds the monitor and records everything it says."""

    def __init__(self, namespace: str, *, efforts: bool = False) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('probe', namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list[Any]] = {topic: [] for topic in OUTPUTS}
        self.received['/diagnostics'] = []
        self.received['reaction_markers'] = []
        for topic in LOAD_OUTPUTS + (EFFORT_OUTPUTS if efforts else []):
            self.received[topic] = []
        self._subscriptions = [self._subscribe(topic) for topic in self.received]
        self.joint_states = self.node.create_publisher(JointState, 'joint_states',
                                                       qos_profile_sensor_data)
        self.platform_wrench = self.node.create_publisher(WrenchStamped, 'platform_wrench',
                                                          qos_profile_sensor_data)
        self.clock = self.node.create_publisher(Clock, '/clock', 10)

    def _subscribe(self, topic: str) -> Any:
        types = {'actuator_forces': JointState, 'platform_pose': PoseStamped,
                 '/diagnostics': DiagnosticArray, 'reaction_markers': MarkerArray,
                 'overload': Bool, 'peak_load_fraction': Float64, 'effort_residual': JointState,
                 'contact': Bool}
        return self.node.create_subscription(
            types.get(topic, WrenchStamped), topic, self._recorder(topic),
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def subscription(self, topic: str) -> Any:
        """Return the probe's subscription to ``topic`` (a key of ``received``)."""
        return self._subscriptions[list(self.received).index(topic)]

    def unsubscribe_outputs(self) -> None:
        """Leave the eleven output topics (the monitor's first eleven publishers)."""
        for subscription in self._subscriptions[:len(OUTPUTS)]:
            self.node.destroy_subscription(subscription)

    def subscribe_outputs(self) -> None:
        """Take the eleven output topics again, with new subscriptions."""
        self._subscriptions[:len(OUTPUTS)] = [self._subscribe(topic) for topic in OUTPUTS]

    def _recorder(self, topic: str) -> Callable[[Any], None]:
        def record(msg: Any) -> None:
            self.received[topic].append(msg)
        return record

    def spin_until(self, predicate: Callable[[], bool], timeout: float = DEADLINE) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def wait_for_monitor(self, timeout: float = DEADLINE) -> None:
        """Wait until the monitor's subscriptions and publishers are matched with ours."""
        def connected() -> bool:
            return (self.joint_states.get_subscription_count() > 0
                    and self.platform_wrench.get_subscription_count() > 0
                    and all(s.get_publisher_count() > 0
                            for s in self._subscriptions[:len(OUTPUTS)])
                    and all(self._subscriptions[topics.index(t)].get_publisher_count() > 0
                            for t in LOAD_OUTPUTS))
        topics = list(self.received)
        assert self.spin_until(connected, timeout), 'the monitor never connected'
        # Matched on our side does not mean matched on the monitor's: best-effort samples
        # sent in between are lost, and the monitor skips outputs it sees nobody take.
        self.sync(timeout)

    def sync(self, timeout: float = DEADLINE) -> None:
        """
        Return once the monitor has discovered every endpoint this probe has made (or left).

        Fast DDS announces a participant's endpoints in order, on one reliable stream for
        its writers and one for its readers, and the monitor takes them in that order. A
        client made now has the newest writer and reader: the monitor's reply reaches it
        only once the monitor has matched that reader, hence every reader before it, and
        its request only once the monitor has matched that writer, hence every writer
        before it. Each matched event the monitor gets is queued ahead of any input sent
        after the reply. The monitor's endpoints made before its last reply were matched
        here (our side) when we saw them; a caller waits for those it needs.
        """
        from rcl_interfaces.srv import GetParameters
        self.call(GetParameters, 'get_parameters', GetParameters.Request(names=[]), timeout,
                  idempotent=True)

    def send_wrench(self, stamp: int, wrench: Any, frame_id: str = 'base') -> None:
        msg = WrenchStamped()
        set_stamp(msg, stamp)
        msg.header.frame_id = frame_id
        f, t = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, t.x, t.y, t.z = (float(x) for x in wrench)
        self.platform_wrench.publish(msg)

    def send_joints(self, stamp: int, positions: Any, names: list[str] | None = None,
                    velocities: Any = (), efforts: Any = ()) -> None:
        msg = JointState()
        set_stamp(msg, stamp)
        msg.name = list(ACTUATORS if names is None else names)
        msg.position = [float(x) for x in positions]
        msg.velocity = [float(x) for x in velocities]
        msg.effort = [float(x) for x in efforts]
        self.joint_states.publish(msg)

    def outputs_at(self, stamp: int) -> dict[str, Any]:
        """Collect the outputs of the cycle stamped ``stamp``, by topic (missing ones left out)."""
        found = {}
        for topic in OUTPUTS:
            for msg in self.received[topic]:
                if stamp_ns(msg) == stamp:
                    found[topic] = msg
        return found

    def wait_cycle(self, stamp: int, timeout: float = DEADLINE) -> dict[str, Any]:
        assert self.spin_until(lambda: len(self.outputs_at(stamp)) == len(OUTPUTS), timeout), (
            f'cycle {stamp} incomplete: {sorted(self.outputs_at(stamp))}')
        return self.outputs_at(stamp)

    def monitor_parameters(self, names: list[str], timeout: float = DEADLINE
                           ) -> dict[str, Any]:
        """Read parameters of the monitor in our namespace through its get_parameters service."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        values = self.call(GetParameters, 'get_parameters', GetParameters.Request(names=names),
                           timeout, idempotent=True).values
        return {name: parameter_value_to_python(value) for name, value in zip(names, values)}

    def call(self, srv_type: Any, name: str, request: Any = None, timeout: float = DEADLINE,
             *, idempotent: bool = False) -> Any:
        """
        Call a service of the monitor (``name`` relative to its node: 'reset') and wait.

        A service can be ready before its server hears the client's replies (DDS matches
        the two directions separately), and a request sent then is lost: an idempotent
        one is sent again every 2 s until ``timeout``; any other is sent once, after
        :meth:`sync` has made sure the monitor knows the client.
        """
        client = self.node.create_client(
            srv_type, f'{self.node.get_namespace()}/rps_force_monitor/{name}')
        try:
            assert self.spin_until(client.service_is_ready, timeout), f'no {name} service'
            if not idempotent:
                self.sync(timeout)  # a client made after this one answered: this one is known
            deadline = time.monotonic() + timeout
            while True:
                future = client.call_async(srv_type.Request() if request is None else request)
                wait = min(2.0, deadline - time.monotonic()) if idempotent else timeout
                if self.spin_until(future.done, max(wait, 0.0)) or not idempotent or (
                        time.monotonic() >= deadline):
                    break
            assert future.done(), f'{name} never answered'
            return future.result()
        finally:
            self.node.destroy_client(client)

    def lifecycle_state(self) -> str:
        """Return the monitor's lifecycle state label, through its ~/get_state service."""
        from lifecycle_msgs.srv import GetState
        return self.call(GetState, 'get_state', idempotent=True).current_state.label

    def change_state(self, label: str) -> bool:
        """Ask for a lifecycle transition by label ('configure', ...); return its success."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        request = ChangeState.Request(transition=Transition(label=label))
        return self.call(ChangeState, 'change_state', request).success

    def set_monitor_parameters(self, values: dict[str, Any], atomically: bool = False
                               ) -> list[Any]:
        """Set parameters of the monitor through its parameter services; return the results."""
        from rcl_interfaces.srv import SetParameters, SetParametersAtomically
        from rclpy.parameter import Parameter
        parameters = [Parameter(name, value=value).to_parameter_msg()
                      for name, value in values.items()]
        if atomically:
            return [self.call(SetParametersAtomically, 'set_parameters_atomically',
                              SetParametersAtomically.Request(parameters=parameters)).result]
        return list(self.call(SetParameters, 'set_parameters',
                              SetParameters.Request(parameters=parameters)).results)

    def monitor_topics(self, timeout: float = DEADLINE) -> set[tuple[str, str]]:
        """
        Return (topic, type) of every publisher and subscription of the monitor here.

        The monitor's node name reaches this participant apart from its endpoints (on
        ros_discovery_info), and a query by node raises NodeNameNonExistentError until it
        has: this waits for the name, and for the monitor's /diagnostics publisher, which
        it makes with the node, before what configuring makes; so that a topic missing
        from the answer is one the monitor does not have, not one not yet discovered.
        """
        from rclpy.node import NodeNameNonExistentError
        namespace = self.node.get_namespace()
        diagnostics = ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        found: set[tuple[str, str]] = set()

        def discovered() -> bool:
            found.clear()
            try:
                for query in (self.node.get_publisher_names_and_types_by_node,
                              self.node.get_subscriber_names_and_types_by_node):
                    for topic, types in query('rps_force_monitor', namespace):
                        found.update((topic, msg_type) for msg_type in types)
            except NodeNameNonExistentError:
                return False
            return diagnostics in found
        assert self.spin_until(discovered, timeout), f'the monitor never in the graph: {found}'
        return set(found)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def latest_status(probe: Any, suffix: str) -> Any:
    """Return the newest /diagnostics status of the probe's monitor ending in ``suffix``."""
    for msg in reversed(probe.received['/diagnostics']):
        for status in msg.status:
            if status.name.endswith(suffix) and probe.node.get_namespace() in status.name:
                return status
    return None


def status_values(status: Any) -> dict[str, str]:
    """Return a diagnostic status's key-values as a mapping."""
    return {kv.key: kv.value for kv in status.values}
