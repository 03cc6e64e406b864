"""
The managed node's lifecycle over real DDS, through its lifecycle_msgs services.

The monitor runs in its own process with ``autostart:=false``; a probe node here asks
for the transitions (``~/change_state``), reads the state (``~/get_state``) and checks
what comes out at each step against the core API. One monitor process serves the whole
module, its transitions taken in the order of the tests.
"""

from __future__ import annotations

import numpy as np
import pytest
from ros_helpers import (
    latest_status, LOAD_OUTPUTS, MonitorProcess, OUTPUTS, Probe, status_values,
    unique_namespace)
from rps_force_monitor import Mechanism
from std_srvs.srv import Trigger

SECOND = 1_000_000_000
MS = 1_000_000
WRENCH = np.array([4.0, -3.0, -70.0, 0.5, -0.4, 0.2])


@pytest.fixture(scope='module')
def waiting(paper_params_file):
    """Start a monitor with autostart false, and a probe in its namespace."""
    namespace = unique_namespace('lifecycle')
    process = MonitorProcess(paper_params_file, namespace, '-p', 'autostart:=false',
                             '-p', 'diagnostics_period:=0.2')
    probe = Probe(namespace)
    yield process, probe
    probe.close()
    code, _, err = process.stop()
    assert code == 0, err


@pytest.fixture(scope='module')
def reference(paper_params_file):
    return Mechanism.from_params_file(paper_params_file)


def _lengths(reference, k):
    return reference.inverse_kinematics(0.33 + 0.01 * k, 0.4 * k, 0.05 + 0.01 * k).lengths[0]


def _send_cycle(probe, stamp, lengths):
    probe.send_wrench(stamp - MS, WRENCH)
    probe.spin_until(lambda: False, 0.01)
    probe.send_joints(stamp, lengths)


def _output_publishers(probe):
    namespace = probe.node.get_namespace()
    return {topic for topic, _ in probe.monitor_topics()
            if topic in {f'{namespace}/{name}' for name in OUTPUTS + LOAD_OUTPUTS}}


def _solved_total(probe):
    status = latest_status(probe, ': inputs')
    return None if status is None else int(status_values(status)['cycles_solved'])


def _now_ns(probe):
    """Return the system clock's time, which the monitor on this host stamps its reports with."""
    return probe.node.get_clock().now().nanoseconds


def _inputs_after(probe, after_ns):
    """Wait for an inputs report the monitor made after ``after_ns``; return (stamp, values)."""
    namespace = probe.node.get_namespace()

    def found():
        for msg in reversed(probe.received['/diagnostics']):
            stamp = msg.header.stamp.sec * SECOND + msg.header.stamp.nanosec
            for status in msg.status:
                if status.name == f'{namespace}/rps_force_monitor: inputs' and stamp > after_ns:
                    return stamp, status_values(status)
        return None
    assert probe.spin_until(lambda: found() is not None), f'no inputs report after {after_ns}'
    return found()


def test_without_autostart_the_node_waits_unconfigured_with_no_outputs(waiting, reference):
    process, probe = waiting
    assert probe.lifecycle_state() == 'unconfigured'
    assert process.process.poll() is None
    # Nothing built: no output publishers, no subscriptions, no diagnostics of its own
    # (monitor_topics waits until the graph holds the monitor's /diagnostics publisher).
    assert _output_publishers(probe) == set()
    assert probe.joint_states.get_subscription_count() == 0
    _send_cycle(probe, 100 * SECOND, _lengths(reference, 0))
    probe.spin_until(lambda: False, 0.5)
    assert all(not probe.received[topic] for topic in OUTPUTS + LOAD_OUTPUTS)
    assert latest_status(probe, ': inputs') is None
    answer = probe.call(Trigger, 'reset')
    assert not answer.success and 'not configured' in answer.message


def test_configure_builds_the_monitor_and_activate_starts_the_outputs(waiting, reference):
    process, probe = waiting
    assert probe.change_state('configure')
    assert probe.lifecycle_state() == 'inactive'
    # Inactive: the inputs are taken and solved, nothing is published.
    probe.wait_for_monitor()
    stamp = 200 * SECOND
    _send_cycle(probe, stamp, _lengths(reference, 1))
    assert probe.spin_until(lambda: (_solved_total(probe) or 0) >= 1)
    assert probe.outputs_at(stamp) == {}
    assert probe.change_state('activate')
    assert probe.lifecycle_state() == 'active'
    stamp += 10 * MS
    lengths = _lengths(reference, 2)
    _send_cycle(probe, stamp, lengths)
    outputs = probe.wait_cycle(stamp)
    expected = reference.solve(lengths, WRENCH, platform_wrench_frame='base')
    np.testing.assert_allclose(outputs['actuator_forces'].effort, expected.actuator_forces,
                               rtol=0, atol=1e-9)
    assert probe.spin_until(lambda: probe.received['peak_load_fraction'])
    assert probe.received['peak_load_fraction'][-1].data == 0.0  # no ratings configured
    assert probe.received['overload'][-1].data is False
    inputs = status_values(latest_status(probe, ': inputs'))
    assert probe.spin_until(lambda: status_values(latest_status(probe, ': inputs'))[
        'lifecycle_state'] == 'active'), inputs


def test_deactivate_stops_the_outputs_while_the_inputs_are_still_counted(waiting, reference):
    process, probe = waiting
    assert probe.change_state('deactivate')
    assert probe.lifecycle_state() == 'inactive'
    # A report made after the transition counts every cycle sent before it (the last one's
    # outputs were received): the total before these cycles.
    _, inputs = _inputs_after(probe, _now_ns(probe))
    before = int(inputs['cycles_solved'])
    stamps = [300 * SECOND + k * 10 * MS for k in range(5)]
    for k, stamp in enumerate(stamps):
        sent = _now_ns(probe)
        _send_cycle(probe, stamp, _lengths(reference, 3 + k))
        probe.spin_until(lambda: False, 0.02)
    assert probe.spin_until(lambda: _solved_total(probe) == before + 5), (
        before, _solved_total(probe))
    assert all(probe.outputs_at(stamp) == {} for stamp in stamps)
    reported, inputs = _inputs_after(probe, sent)
    assert inputs['lifecycle_state'] == 'inactive' and inputs['cycles_solved'] == str(before + 5)
    # The last joint_states arrived after it was sent: its age is at most the report's.
    assert float(inputs['joint_states_age_s']) <= (reported - sent) * 1e-9 * (1 + 1e-5)
    # Active again: the outputs come back, as the API computes them.
    assert probe.change_state('activate')
    stamp = 310 * SECOND
    lengths = _lengths(reference, 9)
    _send_cycle(probe, stamp, lengths)
    expected = reference.solve(lengths, WRENCH, platform_wrench_frame='base')
    np.testing.assert_allclose(probe.wait_cycle(stamp)['actuator_forces'].effort,
                               expected.actuator_forces, rtol=0, atol=1e-9)


def test_cleanup_releases_the_monitor_and_configure_builds_it_again(waiting, reference):
    process, probe = waiting
    assert probe.change_state('deactivate')
    assert probe.change_state('cleanup')
    assert probe.lifecycle_state() == 'unconfigured'
    assert probe.spin_until(lambda: not _output_publishers(probe)), _output_publishers(probe)
    assert probe.spin_until(lambda: probe.joint_states.get_subscription_count() == 0)
    assert probe.change_state('configure')
    assert probe.change_state('activate')
    probe.wait_for_monitor()
    stamp = 400 * SECOND
    lengths = _lengths(reference, 4)
    _send_cycle(probe, stamp, lengths)
    expected = reference.solve(lengths, WRENCH, platform_wrench_frame='base')
    np.testing.assert_allclose(probe.wait_cycle(stamp)['actuator_forces'].effort,
                               expected.actuator_forces, rtol=0, atol=1e-9)
    assert probe.change_state('shutdown')
    assert probe.lifecycle_state() == 'finalized'
    assert process.process.poll() is None  # finalized, not exited: SIGINT ends it


def test_a_failed_configure_answers_failure_and_leaves_the_node_unconfigured(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    base_radius: -0.4\n    platform_radius: 0.3\n'
                   '    link_s_length: 0.3\n    link_t_length: 0.3\n')
    namespace = unique_namespace('failed')
    process = MonitorProcess(bad, namespace, '-p', 'autostart:=false')
    probe = Probe(namespace)
    try:
        assert probe.lifecycle_state() == 'unconfigured'
        assert not probe.change_state('configure')
        assert probe.lifecycle_state() == 'unconfigured'
        reason = "parameter 'base_radius' = -0.4: allowed range is (0, 100]"

        def reported():
            status = latest_status(probe, ': lifecycle')
            return status is not None and status.level == b'\x02' and reason in status.message
        assert probe.spin_until(reported), latest_status(probe, ': lifecycle')
        values = status_values(latest_status(probe, ': lifecycle'))
        assert values['lifecycle_state'] == 'unconfigured' and reason in values['error']
        # The graph query waits for the monitor's name and /diagnostics publisher to be
        # discovered: raced, it raised NodeNameNonExistentError.
        assert _output_publishers(probe) == set()
        # Alive and still answering; a second attempt fails the same way.
        assert process.process.poll() is None
        assert not probe.change_state('configure')
        assert probe.lifecycle_state() == 'unconfigured'
        # Mended in place, without a restart: the value set over the parameter service
        # replaces the file's, and configure builds the monitor.
        (result,) = probe.set_monitor_parameters({'base_radius': 0.4})
        assert result.successful, result.reason
        assert probe.change_state('configure')
        assert probe.lifecycle_state() == 'inactive'
        assert probe.monitor_parameters(['base_radius']) == {'base_radius': 0.4}
    finally:
        probe.close()
        code, _, err = process.stop()
    assert code == 0, err
    assert f'configure failed: {reason}' in err
