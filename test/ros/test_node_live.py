"""
The running node over real DDS: parameters set while it runs, its services, the overload outputs.

One monitor process serves the module (each test sets what it needs and puts it back).
Every number is checked against the core API solving the same inputs, the load
fractions against their closed form: each load's magnitude over its rating.
"""

from __future__ import annotations

import math

from helpers import params_yaml
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterEvent
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import latest_status, MonitorProcess, Probe, status_values, unique_namespace
from rps_force_monitor import Mechanism
from std_srvs.srv import Trigger

PARAMS = params_yaml(platform_mass=3.0, link_s_mass=[1.0, 1.2, 0.8], link_t_mass=[0.6],
                     platform_mass_centre=[0.01, 0.0, 0.02], length_offsets=[0.3, 0.3, 0.3],
                     diagnostics_period=0.2, zero_wrench_samples=5)
SECOND = 1_000_000_000
MS = 1_000_000
RATINGS = ('actuator_force_rating', 'spherical_force_rating', 'prismatic_force_rating',
           'prismatic_moment_rating', 'revolute_force_rating', 'revolute_moment_rating')
NO_RATINGS = dict.fromkeys(RATINGS, 0.0)
_STAMPS = iter(range(1000 * SECOND, 2000 * SECOND, 10 * MS))


@pytest.fixture(scope='module')
def params_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('live') / 'monitor.yaml'
    path.write_text(PARAMS)
    return path


@pytest.fixture(scope='module')
def live(params_file):
    """Start one monitor for the module, and a probe in its namespace."""
    namespace = unique_namespace('live')
    process = MonitorProcess(params_file, namespace)
    probe = Probe(namespace)
    probe.wait_for_monitor()
    yield probe
    probe.close()
    code, _, err = process.stop()
    assert code == 0, err


@pytest.fixture(scope='module')
def reference(params_file):
    return Mechanism.from_params_file(params_file)


def _lengths(reference, k):
    rng = np.random.default_rng(k)
    return reference.inverse_kinematics(rng.uniform(0.3, 0.42), rng.uniform(-3, 3),
                                        rng.uniform(0.0, 0.25)).lengths[0]


def _loads(solution):
    """Return each limb's six load magnitudes, by rating name: the closed form."""
    loads = {name: [] for name in RATINGS}
    for i in range(3):
        p, r = solution.prismatic[i], solution.revolute[i]
        for name, value in zip(RATINGS, (
                abs(solution.actuator_forces[i]), np.linalg.norm(solution.spherical[i]),
                np.linalg.norm(p[:3]), np.linalg.norm(p[3:]), np.linalg.norm(r[:3]),
                np.linalg.norm(r[3:]))):
            loads[name].append(float(value))
    return loads


def _peak_fraction(solution, ratings):
    loads = _loads(solution)
    return max((max(loads[name]) / rating for name, rating in ratings.items() if rating > 0),
               default=0.0)


def _cycle(probe, lengths, wrench, frame='base', readings=1):
    """Send ``readings`` wrenches then a joint_states; return its outputs and load outputs."""
    counts = {topic: len(probe.received[topic]) for topic in ('overload', 'peak_load_fraction')}
    for _ in range(readings):
        stamp = next(_STAMPS)
        probe.send_wrench(stamp, wrench, frame)
        probe.spin_until(lambda: False, 0.005)
    probe.spin_until(lambda: False, 0.01)
    stamp = next(_STAMPS)
    probe.send_joints(stamp, np.asarray(lengths) - 0.3)
    outputs = probe.wait_cycle(stamp)
    assert probe.spin_until(lambda: all(len(probe.received[t]) > n for t, n in counts.items())
                            ), 'no overload outputs'
    return outputs, {t: probe.received[t][n].data for t, n in counts.items()}


def _set(probe, values, atomically=False):
    results = probe.set_monitor_parameters(values, atomically=atomically)
    return [(r.successful, r.reason) for r in results]


def _wrench(msg):
    f, t = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z, t.x, t.y, t.z])


def _assert_outputs(outputs, expected):
    np.testing.assert_allclose(outputs['actuator_forces'].effort, expected.actuator_forces,
                               rtol=0, atol=1e-9)
    for k in range(3):
        np.testing.assert_allclose(_wrench(outputs[f'reactions/limb{k + 1}_revolute']),
                                   expected.revolute[k], rtol=0, atol=1e-9)
        np.testing.assert_allclose(_wrench(outputs[f'reactions/limb{k + 1}_spherical'])[:3],
                                   expected.spherical[k], rtol=0, atol=1e-9)


def test_overload_and_peak_load_fraction_follow_ratings_set_while_running(live, reference):
    probe = live
    wrench = np.array([30.0, -20.0, -260.0, 4.0, -3.0, 2.0])
    lengths = _lengths(reference, 1)
    _, loads = _cycle(probe, lengths, wrench)
    assert loads == {'overload': False, 'peak_load_fraction': 0.0}  # no ratings yet

    ratings = {**NO_RATINGS, 'actuator_force_rating': 60.0, 'revolute_force_rating': 150.0,
               'prismatic_moment_rating': 12.0}
    assert _set(probe, ratings) == [(True, '')] * len(ratings)
    assert probe.monitor_parameters(list(ratings)) == ratings
    over = under = 0
    for k in range(8):
        lengths = _lengths(reference, 10 + k)
        scaled = wrench * (0.3 + 0.25 * k)
        outputs, loads = _cycle(probe, lengths, scaled)
        expected = reference.solve(lengths, scaled, platform_wrench_frame='base')
        _assert_outputs(outputs, expected)
        fraction = _peak_fraction(expected, ratings)
        assert loads['peak_load_fraction'] == pytest.approx(fraction, rel=1e-9, abs=1e-12)
        assert loads['overload'] is (fraction > 1.0)  # load_error_fraction
        over, under = over + (fraction > 1.0), under + (fraction <= 1.0)
    assert over and under, 'the poses must load the joints on both sides of the ratings'

    def reported():
        statuses = [s for m in probe.received['/diagnostics'] for s in m.status
                    if s.name.endswith(': parameters')]
        return any('actuator_force_rating = 60.0' in status_values(s).get('changed', '')
                   for s in statuses)
    assert probe.spin_until(reported)
    assert probe.spin_until(lambda: latest_status(probe, ': loads') is not None)
    _cycle(probe, lengths, scaled)
    assert probe.spin_until(lambda: 'limb1_actuator_force_fraction' in status_values(
        latest_status(probe, ': loads')))
    assert _set(probe, NO_RATINGS) == [(True, '')] * len(NO_RATINGS)


def test_refused_parameters_change_nothing(live, reference):
    probe = live
    lengths = _lengths(reference, 3)
    wrench = np.array([5.0, 5.0, -120.0, 1.0, 0.5, -0.5])
    expected = reference.solve(lengths, wrench, platform_wrench_frame='base')
    rating = max(_loads(expected)['actuator_force_rating']) / 0.7  # a peak of 70 % of it
    assert _set(probe, {'actuator_force_rating': rating}) == [(True, '')]

    # A value the tables refuse: the reason is the ConfigError's text.
    (result,) = _set(probe, {'load_error_fraction': 0.5})
    assert result == (False, "parameter 'load_error_fraction' = 0.5: must not be below "
                             "'load_warn_fraction' = 0.8")
    # A key set only while unconfigured: the node's callback refuses it, saying how.
    (result,) = _set(probe, {'base_radius': 0.5})
    assert result == (False, "parameter 'base_radius' can be set only while the node is "
                             'unconfigured (it is active): deactivate and clean up, set it, '
                             'then configure')
    # Of another type than the parameter's: rclpy refuses it, and the type stays.
    (result,) = _set(probe, {'wrench_timeout': 1})
    assert result == (False, "Wrong parameter type, expected 'Type.DOUBLE' got 'Type.INTEGER'")
    (result,) = _set(probe, {'hardware_id': 5})
    assert result == (False, "Wrong parameter type, expected 'Type.STRING' got 'Type.INTEGER'")
    # All or none: one bad value refuses the good one beside it.
    (result,) = _set(probe, {'actuator_force_rating': 1.0, 'load_error_fraction': 0.5},
                     atomically=True)
    assert not result[0] and "'load_error_fraction' = 0.5" in result[1]

    assert probe.monitor_parameters(['load_error_fraction', 'hardware_id', 'base_radius',
                                     'actuator_force_rating', 'wrench_timeout']) == {
        'load_error_fraction': 1.0, 'hardware_id': '3rps', 'base_radius': 0.4,
        'actuator_force_rating': rating, 'wrench_timeout': 0.05}
    # The outputs say the same: the geometry of 0.4 m, a 70 % peak that is no overload
    # (it would be at an error fraction of 0.5 or a rating of 1 N).
    outputs, loads = _cycle(probe, lengths, wrench)
    _assert_outputs(outputs, expected)
    assert loads['peak_load_fraction'] == pytest.approx(0.7, rel=1e-9)
    assert loads['overload'] is False
    assert _set(probe, {'actuator_force_rating': 0.0}) == [(True, '')]


def test_zero_wrench_makes_the_mean_reading_the_bias(live, reference):
    probe = live
    lengths = _lengths(reference, 4)
    # Too few readings to average: the reason, and nothing set.
    assert _set(probe, {'zero_wrench_samples': 100000}) == [(True, '')]
    answer = probe.call(Trigger, 'zero_wrench')
    assert not answer.success
    assert 'platform_wrench readings received, zero_wrench_samples = 100000 needed' in (
        answer.message)
    assert _set(probe, {'zero_wrench_samples': 5}) == [(True, '')]
    # Readings in two frames cannot make one bias.
    _cycle(probe, lengths, np.ones(6), frame='platform', readings=2)
    _cycle(probe, lengths, np.ones(6), frame='base', readings=3)
    answer = probe.call(Trigger, 'zero_wrench')
    assert not answer.success and 'frames base, platform' in answer.message
    assert probe.monitor_parameters(['wrench_bias'])['wrench_bias'] == [0.0] * 6

    events = []
    probe.node.create_subscription(
        ParameterEvent, '/parameter_events', events.append,
        QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    # Matched here at once (this side knew the monitor's /parameter_events writer), and on
    # the monitor's side once sync returns: no event of the zero_wrench below is lost.
    probe.sync()
    reading = np.array([3.5, -2.25, -41.0, 0.75, -0.5, 0.125])
    outputs, _ = _cycle(probe, lengths, reading, readings=5)
    _assert_outputs(outputs, reference.solve(lengths, reading, platform_wrench_frame='base'))
    answer = probe.call(Trigger, 'zero_wrench')
    assert answer.success, answer.message
    assert "in frame 'base'" in answer.message and 'last 5 readings' in answer.message
    values = probe.monitor_parameters(['wrench_bias', 'wrench_bias_frame'])
    np.testing.assert_allclose(values['wrench_bias'], reading, rtol=0, atol=1e-12)
    assert values['wrench_bias_frame'] == 'base'
    name = f'{probe.node.get_namespace()}/rps_force_monitor'
    assert probe.spin_until(lambda: any(
        e.node == name and {p.name for p in e.changed_parameters} == {
            'wrench_bias', 'wrench_bias_frame'} for e in events))
    # The same reading again is now no wrench at all: gravity alone.
    outputs, _ = _cycle(probe, lengths, reading)
    _assert_outputs(outputs, reference.solve(lengths, None))
    outputs, _ = _cycle(probe, lengths, reading + [1.0, 2.0, -3.0, 0.1, 0.2, 0.3])
    _assert_outputs(outputs, reference.solve(lengths, [1.0, 2.0, -3.0, 0.1, 0.2, 0.3],
                                             platform_wrench_frame='base'))
    assert _set(probe, {'wrench_bias': [0.0] * 6, 'wrench_bias_frame': ''},
                atomically=True) == [(True, '')]
    outputs, _ = _cycle(probe, lengths, reading)
    _assert_outputs(outputs, reference.solve(lengths, reading, platform_wrench_frame='base'))


def _own_diagnostics(probe):
    """Return the /diagnostics messages of the module's monitor (others share the topic)."""
    namespace = probe.node.get_namespace()
    return [m for m in probe.received['/diagnostics']
            if any(s.name.startswith(f'{namespace}/') for s in m.status)]


def _now_ns(probe):
    """Return the system clock's time, which the monitor on this host stamps its reports with."""
    return probe.node.get_clock().now().nanoseconds


def _report_after(probe, after_ns):
    """Wait for the monitor's first report made after ``after_ns``; return its (inputs, loads)."""
    def found():
        for message in _own_diagnostics(probe):
            stamp = message.header.stamp.sec * SECOND + message.header.stamp.nanosec
            if stamp > after_ns and any(s.name.endswith(': loads') for s in message.status):
                return message
        return None
    assert probe.spin_until(lambda: found() is not None), f'no report after {after_ns}'
    statuses = {s.name.rsplit(': ', 1)[1]: s for s in found().status}
    return statuses['inputs'], status_values(statuses['loads'])


@pytest.mark.parametrize('reset', [False, True], ids=['without reset', 'with reset'])
def test_reset_clears_the_peaks(live, reference, reset):
    probe = live
    lengths = _lengths(reference, 5)
    big = np.array([0.0, 0.0, -400.0, 0.0, 0.0, 0.0])
    small = np.array([0.0, 0.0, -20.0, 0.0, 0.0, 0.0])
    # One report period holding the two cycles and nothing else, however slow they are:
    # a report after every cycle sent before, then no report until the timer is set back
    # (its first report closes the period), the inputs never stale meanwhile.
    _report_after(probe, _now_ns(probe))
    assert _set(probe, {'diagnostics_period': 1000.0, 'input_timeout': 2000.0}) == (
        [(True, '')] * 2)
    try:
        _cycle(probe, lengths, big)
        if reset:
            answer = probe.call(Trigger, 'reset')
            assert answer.success and 'peaks' in answer.message
        _cycle(probe, lengths, small)
        after = _now_ns(probe)
        assert _set(probe, {'diagnostics_period': 0.2}) == [(True, '')]
        inputs, loads = _report_after(probe, after)
        assert inputs.message == '2 cycles solved', inputs.message
        kept = reference.solve(lengths, small if reset else big, platform_wrench_frame='base')
        for k in range(3):
            assert float(loads[f'limb{k + 1}_actuator_force']) == pytest.approx(
                abs(kept.actuator_forces[k]), rel=1e-5)
            assert float(loads[f'limb{k + 1}_revolute_force']) == pytest.approx(
                np.linalg.norm(kept.revolute[k][:3]), rel=1e-5)
    finally:
        assert _set(probe, {'diagnostics_period': 0.2, 'input_timeout': 0.5}) == [(True, '')] * 2


def test_the_diagnostics_period_follows_its_parameter(live):
    """
    The reports follow a new period: never sooner than its grid allows, however loaded.

    The timer is made while the set is handled, at some S0 between the request and its
    reply; it never fires early, and stays on its grid S0 + k P when late, so the k-th
    report after the reply is stamped at S0 + k P or later, later still when some fell
    before the reply (the old period's reports all did). A timer left at 0.2 s fails it.
    """
    probe = live
    requested = _now_ns(probe)
    assert _set(probe, {'diagnostics_period': 0.5}) == [(True, '')]
    replied = _now_ns(probe)
    try:
        def stamps():
            found = [m.header.stamp.sec * SECOND + m.header.stamp.nanosec
                     for m in _own_diagnostics(probe)]
            return [stamp for stamp in found if stamp > replied]
        assert probe.spin_until(lambda: len(stamps()) >= 3), stamps()
        for k, stamp in enumerate(stamps()[:3], 1):
            assert stamp - requested >= k * 500 * MS, (k, (stamp - requested) * 1e-9)
    finally:
        assert _set(probe, {'diagnostics_period': 0.2}) == [(True, '')]


def test_markers_can_be_switched_on_and_off_while_running(live, reference):
    probe = live
    namespace = probe.node.get_namespace()
    markers = (f'{namespace}/reaction_markers', 'visualization_msgs/msg/MarkerArray')
    assert markers not in probe.monitor_topics()
    assert _set(probe, {'publish_markers': True, 'marker_scale': 0.01}) == [(True, '')] * 2
    assert probe.spin_until(lambda: markers in probe.monitor_topics())
    # The new publisher matched our subscription when the monitor made it (it knew ours);
    # our side matches it once it is discovered here.
    assert probe.spin_until(lambda: probe.subscription('reaction_markers').get_publisher_count())
    lengths = _lengths(reference, 6)
    wrench = np.array([0.0, 0.0, -40.0, 0.0, 0.0, 0.0])
    _cycle(probe, lengths, wrench)
    assert probe.spin_until(lambda: probe.received['reaction_markers'])
    arrow = next(m for m in probe.received['reaction_markers'][-1].markers
                 if m.ns == 'limb2_actuator')
    start, end = arrow.points
    length = math.dist((start.x, start.y, start.z), (end.x, end.y, end.z))
    expected = reference.solve(lengths, wrench, platform_wrench_frame='base')
    assert length == pytest.approx(0.01 * abs(expected.actuator_forces[1]), rel=1e-9)
    assert _set(probe, {'publish_markers': False}) == [(True, '')]
    assert probe.spin_until(lambda: markers not in probe.monitor_topics())
    count = len(probe.received['reaction_markers'])
    _cycle(probe, lengths, wrench)
    probe.spin_until(lambda: False, 0.3)
    assert len(probe.received['reaction_markers']) == count
