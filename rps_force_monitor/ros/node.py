"""
The live node ``force_monitor`` (docs/interfaces.md): runtime force monitoring over ROS 2.

A thin adapter: messages in, :class:`~rps_force_monitor.monitoring.cycle.MonitorCycle` in the
middle, messages out. A managed (lifecycle) node: *configure* reads and checks every
parameter and builds the monitor, *activate* starts the outputs, *deactivate* stops them
(the inputs are still taken and counted on /diagnostics), *cleanup* and *shutdown* release
it all; ``autostart`` does the first two at start-up. Every parameter comes from the
tables of :mod:`rps_force_monitor.params` and goes through the same validation as the
offline tools, at start-up and when set while running.

The node creates and wires what the rooms beside it hold: its parameters
(:mod:`~rps_force_monitor.ros.parameters`), its outputs (:mod:`~rps_force_monitor.ros.outputs`)
and its services' logic (:mod:`~rps_force_monitor.ros.services`).
"""

from __future__ import annotations

import dataclasses
import gc
import os
import re
import signal
import sys
import tempfile
import time
from typing import Any, Mapping

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import ROSClock
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rps_force_monitor.cli.arguments import UsageError
from rps_force_monitor.cli.progress import compiling_notice
from rps_force_monitor.core.compiled import cache_directory, on_first_compile
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.errors import ConfigError, MissingParameterError, RpsForceMonitorError
from rps_force_monitor.monitoring import efforts as effort_kernels
from rps_force_monitor.monitoring.cycle import MonitorCycle
from rps_force_monitor.monitoring.diagnostics import (
    JOINT_LOADS, Level, MonitorDiagnostics, StatusReport)
from rps_force_monitor.monitoring.effort_cycle import EffortCycle
from rps_force_monitor.monitoring.messages import diagnostics_message, wrench_input
from rps_force_monitor.monitoring.node_cycle import run_node_cycle, warm_up_monitor
from rps_force_monitor.monitoring.records import Refused, WrenchProblem
from rps_force_monitor.monitoring.wire import TemplateError
from rps_force_monitor.params.records import (
    fixed_while_configured, MechanismConfig, MonitorConfig)
from rps_force_monitor.params.share import paper_params_file
from rps_force_monitor.params.tables import MONITOR_PARAMETERS, NODE_NAME
from rps_force_monitor.params.validation import check_value, coerce, spec_of
from rps_force_monitor.ros import services
from rps_force_monitor.ros.arguments import (
    check_parameters, explain_rcl_failure, help_text, NodeArguments, read_arguments,
    read_params_files, yaml_text)
from rps_force_monitor.ros.efforts import run_cross_check, run_effort_cycle
from rps_force_monitor.ros.outputs import NodeOutputs, OutputWires, RCLPY_TYPES
from rps_force_monitor.ros.parameters import changes_of, NodeParameters
from rps_force_monitor.ros.spinning import spin_until, stops_quietly
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

__all__ = ['ForceMonitorNode', 'main']

RCLError = rclpy_implementation.RCLError
UnknownROSArgsError = rclpy_implementation.UnknownROSArgsError
INPUT_QUEUE_DEPTH = 100
# The outputs' history: a reliable publisher drops what a subscriber has not taken once
# that many newer messages are queued, so a recorder that pauses for 100 cycles (a
# loaded host) still gets every one.
OUTPUT_QUEUE_DEPTH = 100
# Wrench messages held for the next joint_states before they are taken without one: a
# wrench stream whose joint_states stopped is still taken and counted.
HELD_WRENCHES = 64
# Seconds between two reports of a failed configuration on /diagnostics (its parameters
# could not be read, diagnostics_period among them).
FAILURE_REPORT_PERIOD = 1.0

_RATINGS = tuple(rating for _, rating in JOINT_LOADS)
_BAD_CONFIGURATION = (RpsForceMonitorError, InvalidParameterTypeException,
                      InvalidParameterValueException, RCLError, ValueError, TypeError,
                      RuntimeError)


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
    efforts: EffortCycle | None  # the efforts' side of the cycle (estimate, cross-check)
    diagnostics: MonitorDiagnostics | None
    outputs: NodeOutputs | None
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
        self.parameters = NodeParameters(self)
        self._reliable = QoSProfile(depth=OUTPUT_QUEUE_DEPTH,
                                    reliability=ReliabilityPolicy.RELIABLE)
        # By the logger's name: Numba's listeners live as long as the process, and one that
        # held the node would keep it, its context and its DDS participant alive too.
        logger = rclpy.logging.get_logger(self.get_logger().name)
        on_first_compile(lambda: logger.info(compiling_notice()))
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
        autostart = coerce(MONITOR_PARAMETERS['autostart'], self.parameters.value('autostart'))
        if autostart:
            self._autostart()

    # --- parameters -----------------------------------------------------------------

    def _overrides(self) -> dict[str, Any]:
        """Return every parameter override the node was given (NodeParameters.overrides)."""
        return self.parameters.overrides()

    def validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """
        Accept or refuse parameters being set, all or none (on-set callback).

        rclpy has already refused a value of another type than the parameter's and one
        outside a descriptor's closed range. Unconfigured, every parameter of the tables
        may be set, each value checked alone (the next configure checks them together).
        Configured (inactive or active), only the live ones may, and the changes must
        make a valid configuration with the others (:meth:`MonitorConfig.retuned`); the
        rest are refused, with the way to change them. Keys of no table
        (``qos_overrides.*``, ``use_sim_time``) are left to rclpy.
        """
        changes = changes_of(parameters)
        try:
            if self.config is None:
                for name, value in changes.items():
                    spec = spec_of(name)
                    if spec is not None and value is not None:  # None: declared, no value
                        check_value(spec, value, name)
                return SetParametersResult(successful=True)
            fixed = fixed_while_configured(changes)
            if fixed:
                state = 'active' if self._active else 'inactive'
                return SetParametersResult(successful=False, reason=(
                    f'parameter {fixed[0]!r} can be set only while the node is unconfigured '
                    f'(it is {state}): deactivate and clean up, set it, then configure'))
            if changes:
                self.config.retuned(changes)
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def apply_parameters(self, parameters: list[Parameter]) -> None:
        """Take parameters that were set, into everything that depends on them (post-set)."""
        changes = self.parameters.mended(parameters)
        if 'sensor_frame_names' in changes:  # unconfigured: its frames' keys can be set next
            self.parameters.declare_sensor_frames()
        if not changes or self.config is None:
            return
        self._take_held_wrenches()  # with the settings they came under
        old, config = self.config, self.config.retuned(changes)
        changed = [f'{name} = {yaml_text(value)}' for name, value in changes.items()]
        self.config = config
        self._rated = any(getattr(config, rating) > 0.0 for rating in _RATINGS)
        assert self.cycle is not None and self.diagnostics is not None
        self.cycle.retune(config)
        if self.efforts is not None:
            self.efforts.retune(config)
        self.diagnostics.retune(config, changed)
        if config.diagnostics_period != old.diagnostics_period:
            self._start_diagnostics_timer()
        if self.outputs is not None:
            self.outputs.retune(old, config)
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
            check_parameters(self._arguments, self._files, set_keys=self.parameters.set_keys)
        params = self.parameters.values()
        mechanism_config = MechanismConfig.from_params(params)
        config = MonitorConfig.from_params(params)
        self.parameters.check_qos_overrides(['joint_states', 'platform_wrench'])
        wires = OutputWires(config, self.get_logger())
        mechanism = Mechanism(mechanism_config)
        # Compile (or load from the cache) before subscribing: no cycle pays for it, and no
        # input queues up behind it.
        ready = warm_up_monitor(mechanism, api=False)
        if config.wrench_source == 'efforts':
            ready += effort_kernels.warm_up(mechanism)
        cache = cache_directory()
        self.get_logger().info(f'compiled kernels ready in {ready:.2f} s ' + (
            f'(cache {cache})' if cache else '(no cache: compiled in memory)'))
        self.config, self.mechanism = config, mechanism
        self._rated = any(getattr(config, rating) > 0.0 for rating in _RATINGS)
        self.cycle = MonitorCycle(mechanism, config)
        self.efforts = EffortCycle(self.cycle, mechanism, config)
        self.diagnostics = MonitorDiagnostics(
            config, name=self.get_fully_qualified_name(),
            condition_number_limit=mechanism_config.condition_number_limit,
            start_ns=self.get_clock().now().nanoseconds)
        self.outputs = NodeOutputs(self, wires, config, self._reliable)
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
        outputs = getattr(self, 'outputs', None)  # absent at the first call, from __init__
        if outputs is not None:
            outputs.destroy(self)
        if getattr(self, 'diagnostics_timer', None) is not None:
            self.destroy_timer(self.diagnostics_timer)
        self._held_wrenches: list[tuple[WrenchStamped, int]] = []
        self.config = None
        self.mechanism = None
        self.cycle = None
        self.efforts = None
        self.diagnostics = None
        self.outputs = None
        self.diagnostics_timer = None

    def _start_diagnostics_timer(self) -> None:
        assert self.config is not None
        if self.diagnostics_timer is not None:
            self.destroy_timer(self.diagnostics_timer)
        self.diagnostics_timer = self.create_timer(self.config.diagnostics_period,
                                                   self.diagnostics_timer_callback)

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

    @stops_quietly
    def _publish_failure(self) -> None:
        if self.configure_error is not None:
            self._publish_lifecycle_status(Level.ERROR, f'configure failed: '
                                           f'{self.failure_text()}',
                                           [('error', self.failure_text())])

    def _publish_lifecycle_status(self, level: Level, message: str,
                                  values: list[tuple[str, str]]) -> None:
        hardware_id = self.parameters.value('hardware_id')
        state = 'unconfigured' if self.config is None else (
            'active' if self._active else 'inactive')
        report = StatusReport(level, f'{self.get_fully_qualified_name()}: lifecycle', message,
                              hardware_id if isinstance(hardware_id, str) else '3rps',
                              (('lifecycle_state', state), *values))
        self.diagnostics_publisher.publish(diagnostics_message(RCLPY_TYPES, self._now_ns(),
                                                               [report]))

    # --- services -------------------------------------------------------------------

    @stops_quietly
    def reset_callback(self, request: Trigger.Request, response: Trigger.Response
                       ) -> Trigger.Response:
        """``~/reset``: forget the warm start, the leg rates and the load peaks."""
        return services.reset(response, self.cycle, self.diagnostics, self._take_held_wrenches,
                              self.get_logger(), self.efforts)

    @stops_quietly
    def zero_wrench_callback(self, request: Trigger.Request, response: Trigger.Response
                             ) -> Trigger.Response:
        """``~/zero_wrench``: make the mean of the last readings the wrench bias."""
        return services.zero_wrench(response, self.cycle, self._take_held_wrenches,
                                    self.set_parameters_atomically, lambda: self.config)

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

    @stops_quietly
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

    @stops_quietly
    def joint_states_callback(self, msg: JointState) -> None:
        """Run one monitoring cycle and publish it when active, or report why not."""
        cycle, diagnostics, outputs = self.cycle, self.diagnostics, self.outputs
        if cycle is None or diagnostics is None or outputs is None:  # released meanwhile
            return
        active = self._active
        efforts, config = self.efforts, self.config
        if efforts is not None and config is not None and cycle.efforts_source:
            self._take_held_wrenches()
            refused = run_effort_cycle(efforts, outputs, diagnostics, msg, active, config,
                                       self._rated, self._now_ns())
            if refused is not None:
                self._log_refused(refused)
            return
        held, self._held_wrenches = self._held_wrenches, []
        try:
            # The cycle, its outputs' bytes and its count in the diagnostics, in one call.
            problems, refused, octets, spans = run_node_cycle(
                cycle, outputs.topics.wire, diagnostics, [m for m, _ in held], msg,
                outputs.topics.wanted if active else 0, self._now_ns())
        except RpsForceMonitorError as err:  # never expected: the cycle returns refusals
            self.get_logger().error(f'joint_states: {err}', throttle_duration_sec=1.0)
            return
        if spans:  # publish first: the bookkeeping can wait
            outputs.topics.publish(octets, spans)
        if held:
            self._record_wrenches(held, problems)
        if refused is not None:
            self._log_refused(refused)
            return
        if active and config is not None:
            outputs.publish_solved(cycle, config, self._rated)
        if efforts is not None and efforts.consistency.enabled:
            run_cross_check(efforts, outputs, msg, active)

    def _log_refused(self, refused: Refused) -> None:
        self.get_logger().warning(f'cycle refused ({refused.reason.value}): {refused.detail}',
                                  throttle_duration_sec=1.0)

    @stops_quietly
    def diagnostics_timer_callback(self) -> None:
        """Publish the health of the last period on /diagnostics."""
        if self.diagnostics is None or not self.context.ok():  # released, or shutting down
            return
        self._take_held_wrenches()
        self._ros_time = self._uses_ros_time()
        now = self._now_ns()
        if self.outputs is not None:
            self.outputs.refresh()
        if self.cycle is not None:  # read here, not every cycle: only the report shows it
            self.diagnostics.time_jumps = self.cycle.time_jumps
        state = ('lifecycle_state', 'active' if self._active else 'inactive')
        reports = [dataclasses.replace(r, values=r.values + (state,))
                   if r.name.endswith(': inputs') else r for r in self.diagnostics.report(now)]
        config, efforts = self.config, self.efforts
        if efforts is not None and config is not None and (
                config.wrench_source == 'efforts' or efforts.consistency.enabled):
            reports.append(efforts.report(self.get_fully_qualified_name(), config.hardware_id))
        self.diagnostics_publisher.publish(diagnostics_message(RCLPY_TYPES, now, reports))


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
    # rclpy's signal handler shuts the context down, then calls the handler it found:
    # Python's own for SIGINT raises KeyboardInterrupt wherever the interpreter is, in a
    # callback's publish too, which the executor logs as FATAL. One that only records
    # the signal leaves the stop to the shut-down context, which ends the spin; a signal
    # before rclpy's handler is in place is the record's to tell.
    signals: list[int] = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda number, frame: signals.append(number))
    try:
        _init_quietly(argv)
    except (RCLError, UnknownROSArgsError) as err:
        reason = explain_rcl_failure(arguments) or _rcl_reason(err)
        print(f'ERROR: failed to initialize rcl: {reason}', file=sys.stderr)
        return 2
    if signals:  # before rclpy's handler: nothing started yet
        rclpy.try_shutdown()
        print('rps-force-monitor: stopped while starting', file=sys.stderr)
        return 0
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
    except Exception:
        if rclpy.ok():
            raise
        # SIGINT or SIGTERM shut the context down while the node was being built: its
        # next publisher or timer fails on the invalid context. A stop, not a failure.
        print('rps-force-monitor: stopped while starting', file=sys.stderr)
        return 0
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
