"""
The compiled input step: a chunk of events gives what the messages give one by one.

The replay runs :meth:`MonitorCycle.prepare_events` over chunks of a bag; the API
calls :meth:`MonitorCycle.on_wrench` and :meth:`MonitorCycle.prepare` message by message.
Over a random stream with every kind of input (sensor and solver frames, unknown
frames, non-finite values, missing joints, mismatched arrays, stale and missing
wrenches, repeated stamps and time jumps, with the filter, the bias and the inertia
terms on), both must give the same verdicts and numbers. The leg rates are checked
against the backward differences written out here.

The live node's :meth:`MonitorCycle.on_cycle` runs the wrenches held since the last
joint_states, its input step, the warm-started solve and the load magnitudes in one
compiled call: over the same stream (plus unreachable and beyond-stroke lengths) it
must give what :meth:`MonitorCycle.on_wrench` for each wrench, then
:meth:`MonitorCycle.prepare` and :meth:`MonitorCycle.solve` give: every wrench's
problem, every row and load bit for bit (the loads to :func:`load_magnitudes` of the
row), every refusal the same reason and detail.

The node's :func:`~rps_force_monitor.monitoring.node_cycle.run_node_cycle` reads the
messages themselves and runs that call, the outputs' bytes and the diagnostics' peaks
in one compiled call: over the same stream, as message objects, it must give what
:meth:`MonitorCycle.on_cycle` of their records, then :meth:`OutputWire.fill` and
:meth:`MonitorDiagnostics.record_cycle` give: the same refusals, rows and loads, byte
for byte and peak for peak, and its reports the same numbers.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from rps_force_monitor import Mechanism, MechanismConfig
from rps_force_monitor.bag.storage import deserialise, message_types, serialise
from rps_force_monitor.core import compiled
from rps_force_monitor.monitoring import inputs, node_cycle
from rps_force_monitor.monitoring.cycle import (
    JointStateInput, MonitorCycle, Prepared, Refusal, Refused, Solved, WrenchInput,
    WrenchProblem)
from rps_force_monitor.monitoring.diagnostics import Level, load_magnitudes, MonitorDiagnostics
from rps_force_monitor.monitoring.messages import time_of
from rps_force_monitor.monitoring.wire import ALL_OUTPUTS, OutputWire
from rps_force_monitor.params.records import MonitorConfig, SensorFrame

MS = 1_000_000
PAPER = MechanismConfig(base_radius=0.4, platform_radius=0.3, link_s_length=0.3,
                        link_t_length=0.3, platform_mass=2.0, link_t_mass=(0.5,) * 3)
STROKE = dataclasses.replace(PAPER, leg_length_range=(0.3, 0.45))
JOINTS = ('limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic')
SENSOR = SensorFrame(translation=(0.01, -0.02, 0.05),
                     rotation_xyzw=(0.0, 0.0, math.sin(0.3), math.cos(0.3)))
_REFUSAL_CODES = {Refusal.NON_FINITE_INPUT: inputs.NON_FINITE_INPUT,
                  Refusal.MISSING_JOINT: inputs.MISSING_JOINT,
                  Refusal.MISMATCHED_ARRAYS: inputs.MISMATCHED_ARRAYS,
                  Refusal.NO_WRENCH: inputs.NO_WRENCH, Refusal.STALE_WRENCH: inputs.STALE_WRENCH}
_FRAMES = {'base': inputs.FRAME_BASE, 'platform': inputs.FRAME_PLATFORM,
           'base_axes_at_c': inputs.FRAME_NONE}


# The settings each stream runs under: none, the filter, bias and inertia, no wrench needed.
SETTINGS = [
    {},
    {'wrench_filter_time_constant': 0.003, 'wrench_bias': (1.0, -2.0, 3.0, 0.1, 0.2, -0.3),
     'wrench_bias_frame': 'ft', 'inertia_enabled': True},
    {'platform_wrench_required': False, 'inertia_enabled': True,
     'length_offsets': (0.01, -0.02, 0.03)},
]


def _config(**values):
    return MonitorConfig(sensor_frame_names=('ft',), sensor_frames={'ft': SENSOR},
                         wrench_timeout=0.004, **values)


def _stream(seed, count=3000):
    """Return random messages of every kind, in bag order, with jumps and repeats."""
    rng = np.random.default_rng(seed)
    stamp = 10 * MS
    messages = []
    for _ in range(count):
        stamp += int(rng.choice([0, MS // 2, MS, 3 * MS, -40 * MS], p=[.05, .3, .55, .07, .03]))
        if rng.random() < 0.45:
            frame = rng.choice(['base', 'platform', 'ft', '/ft', 'tool'], p=[.2, .3, .4, .05, .05])
            values = rng.normal(0.0, 20.0, 6)
            if rng.random() < 0.03:
                values[rng.integers(6)] = rng.choice([math.nan, math.inf])
            messages.append(WrenchInput(stamp - int(rng.integers(0, MS)), str(frame),
                                        tuple(values[:3]), tuple(values[3:])))
            continue
        names = list(JOINTS) + ['limb1_revolute']
        rng.shuffle(names)
        if rng.random() < 0.02:
            names.remove('limb2_prismatic')
        positions = list(0.35 + 0.05 * rng.random(len(names)))
        velocities = list(rng.normal(0.0, 0.1, len(names))) if rng.random() < 0.5 else []
        if rng.random() < 0.02:
            positions[names.index('limb3_prismatic')] = math.nan
        if rng.random() < 0.02:
            positions.pop()
        messages.append(JointStateInput(stamp, tuple(names), tuple(positions),
                                        tuple(velocities)))
    return messages


def _events(cycle, messages):
    """Lay the messages out as events, as the replay does from its decoded chunks."""
    events = np.zeros((len(messages), 3), dtype=np.int64)
    values = np.zeros((len(messages), inputs.EVENT_FLOATS))
    for k, message in enumerate(messages):
        if isinstance(message, WrenchInput):
            events[k] = inputs.WRENCH, message.stamp_ns, cycle.frame_code(message.frame_id)
            values[k] = message.force + message.torque
            continue
        code, picked, _ = cycle.pick(message.names, len(message.positions),
                                     len(message.velocities))
        events[k] = (inputs.JOINTS_WITH_VELOCITIES if message.velocities else inputs.JOINTS,
                     message.stamp_ns, code)
        if not code:
            values[k, :3] = [message.positions[j] for j in picked]
            if message.velocities:
                values[k, 3:] = [message.velocities[j] for j in picked]
    return events, values


@pytest.mark.parametrize('settings', SETTINGS)
def test_a_chunk_of_events_gives_what_the_messages_give_one_by_one(settings):
    messages = _stream(seed=len(settings))
    one = MonitorCycle(Mechanism(PAPER), _config(**settings))
    expected = []
    for message in messages:
        if isinstance(message, WrenchInput):
            problem = one.on_wrench(message)
            expected.append(('wrench', problem))
        else:
            expected.append(('joints', one.prepare(message)))
    assert {type(e[1]) for e in expected if e[0] == 'joints'} >= {Prepared}

    bulk = MonitorCycle(Mechanism(PAPER), _config(**settings))
    rng = np.random.default_rng(7)
    start = 0
    while start < len(messages):  # chunks of random sizes: the state carries over
        end = min(len(messages), start + int(rng.integers(1, 700)))
        events, values = _events(bulk, messages[start:end])
        verdicts, out = bulk.prepare_events(events, values)
        for k, (kind, result) in enumerate(expected[start:end]):
            if kind == 'wrench':
                codes = {None: inputs.TAKEN, WrenchProblem.NON_FINITE: inputs.NON_FINITE,
                         WrenchProblem.UNKNOWN_FRAME: inputs.UNKNOWN_FRAME}
                assert verdicts[k, 0] == codes[result]
            elif isinstance(result, Prepared):
                assert verdicts[k, 0] == inputs.PREPARED
                assert verdicts[k, 1] == _FRAMES[result.platform_wrench_frame]
                np.testing.assert_array_equal(out[k, :3], result.lengths)
                np.testing.assert_array_equal(out[k, 3:9], result.platform_wrench or (0.0,) * 6)
                if result.leg_rates is not None:
                    np.testing.assert_array_equal(out[k, 9:12], result.leg_rates)
                    np.testing.assert_array_equal(out[k, 12:15], result.leg_accelerations)
            else:
                assert verdicts[k, 0] == _REFUSAL_CODES[result.reason], result
        start = end
    assert bulk.time_jumps == one.time_jumps > 0
    assert bulk.held_wrench == one.held_wrench
    refusals = {e[1].reason for e in expected if e[0] == 'joints' and hasattr(e[1], 'reason')}
    assert {Refusal.MISSING_JOINT, Refusal.MISMATCHED_ARRAYS, Refusal.NON_FINITE_INPUT} <= \
        refusals
    if settings.get('platform_wrench_required', True):
        assert {Refusal.STALE_WRENCH, Refusal.NO_WRENCH} <= refusals
    if one.config.zero_wrench_samples <= 50:
        assert bulk.wrench_conditioner._readings == one.wrench_conditioner._readings


def test_leg_rates_are_backward_differences_through_the_low_pass():
    tau = 0.005
    cycle = MonitorCycle(Mechanism(PAPER), _config(inertia_enabled=True,
                                                   platform_wrench_required=False,
                                                   acceleration_filter_time_constant=tau))
    stamps = [0, MS, 3 * MS, 3 * MS, 4 * MS]
    lengths = [(0.35, 0.36, 0.37), (0.351, 0.359, 0.37), (0.353, 0.357, 0.371),
               (0.36, 0.36, 0.36), (0.354, 0.356, 0.371)]
    got = [cycle.prepare(JointStateInput(t, JOINTS, q)) for t, q in zip(stamps, lengths)]
    rates, accelerations = [np.zeros(3)], [np.zeros(3)]
    for k in (1, 2):
        dt = (stamps[k] - stamps[k - 1]) * 1e-9
        rates.append((np.subtract(lengths[k], lengths[k - 1])) / dt)
        gain = dt / (tau + dt)
        accelerations.append(accelerations[-1] + gain * ((rates[-1] - rates[-2]) / dt
                                                         - accelerations[-1]))
    rates.append(rates[-1])  # a repeated stamp repeats the last estimate
    accelerations.append(accelerations[-1])
    dt = 1e-3
    rates.append((np.subtract(lengths[4], lengths[2])) / dt)  # from the last new stamp
    accelerations.append(accelerations[2] + dt / (tau + dt) * ((rates[-1] - rates[2]) / dt
                                                               - accelerations[2]))
    for prepared, rate, acceleration in zip(got, rates, accelerations):
        np.testing.assert_allclose(prepared.leg_rates, rate, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(prepared.leg_accelerations, acceleration, rtol=1e-12,
                                   atol=1e-9)


@pytest.mark.parametrize('stamp', [-5 * 10**18 // 2, 0, 1_718_000_000 * 10**9])
def test_the_longest_timeout_keeps_a_wrench_fresh_at_any_stamp(stamp):
    """``wrench_timeout`` at its maximum, 3600 s: a wrench 3599 s older is fresh at any stamp."""
    config = MonitorConfig(wrench_timeout=3600.0)
    old = stamp - 3599 * 10**9
    one = MonitorCycle(Mechanism(PAPER), config)
    one.on_wrench(WrenchInput(old, 'platform', (0.0, 0.0, -5.0), (0.0, 0.0, 0.0)))
    prepared = one.prepare(JointStateInput(stamp, JOINTS, (0.35, 0.35, 0.35)))
    assert isinstance(prepared, Prepared) and prepared.platform_wrench == (0, 0, -5.0, 0, 0, 0)
    bulk = MonitorCycle(Mechanism(PAPER), config)
    events = np.array([[inputs.WRENCH, old, bulk.frame_code('platform')],
                       [inputs.JOINTS, stamp, inputs.PREPARED]], dtype=np.int64)
    values = np.array([[0.0, 0.0, -5.0, 0.0, 0.0, 0.0], [0.35, 0.35, 0.35, 0.0, 0.0, 0.0]])
    verdicts, _ = bulk.prepare_events(events, values)
    assert verdicts[1, 0] == inputs.PREPARED and verdicts[1, 1] == inputs.FRAME_PLATFORM


def _with_far_lengths(messages, seed):
    """Make some joint_states beyond :data:`STROKE`: a leg far too long, or just too long."""
    rng = np.random.default_rng(seed)
    changed = []
    for message in messages:
        if isinstance(message, JointStateInput) and rng.random() < 0.04:
            positions = list(message.positions)
            positions[int(rng.integers(len(positions)))] = float(rng.choice([5.0, 0.47]))
            message = JointStateInput(message.stamp_ns, message.names, tuple(positions),
                                      message.velocities)
        changed.append(message)
    return changed


@pytest.mark.parametrize('settings', SETTINGS)
def test_the_live_cycle_equals_on_wrench_then_prepare_then_solve(settings):
    messages = _with_far_lengths(_stream(seed=10 + len(settings)), seed=len(settings))
    live = MonitorCycle(Mechanism(STROKE), _config(**settings))
    steps = MonitorCycle(Mechanism(STROKE), _config(**settings))
    solved = 0
    reasons = set()
    held, problems = [], []
    for k, message in enumerate(messages):
        if isinstance(message, WrenchInput):  # held for the next joint_states, as the node does
            held.append(message)
            problems.append(steps.on_wrench(message))
            if k % 97 == 0:  # sometimes a long run of them: the buffers grow
                for _ in range(20):
                    held.append(message)
                    problems.append(steps.on_wrench(message))
            continue
        got_problems, got = live.on_cycle(held, message)
        assert got_problems == problems
        held, problems = [], []
        prepared = steps.prepare(message)
        expected = prepared if isinstance(prepared, Refused) else steps.solve(prepared)
        assert type(got) is type(expected)
        if isinstance(expected, Refused):
            assert (got.stamp_ns, got.reason, got.detail) == (
                expected.stamp_ns, expected.reason, expected.detail)
            reasons.add(expected.reason)
            continue
        solved += 1
        assert (got.stamp_ns, got.positions, got.velocities) == (
            expected.stamp_ns, expected.positions, expected.velocities)
        np.testing.assert_array_equal(got.solution.lengths, expected.solution.lengths)
        assert got.solution.row.tobytes() == expected.solution.row.tobytes()
        assert np.array(got.loads).tobytes() == np.array(
            load_magnitudes(expected.solution)).tobytes()
    assert [live.on_wrench(m) for m in held] == problems  # held at the end: taken alone
    assert solved > 500
    # A leg far too long is beyond the stroke (checked before the kinematics); within
    # this stroke every three lengths close a pose, so none is unreachable.
    assert {Refusal.BEYOND_STROKE, Refusal.MISSING_JOINT, Refusal.NON_FINITE_INPUT} <= reasons
    assert Refusal.UNREACHABLE not in reasons
    assert live.time_jumps == steps.time_jumps > 0
    assert live.held_wrench == steps.held_wrench
    assert live.wrench_conditioner._readings == steps.wrench_conditioner._readings


def test_a_solved_cycle_of_the_live_call_owns_its_numbers():
    """The kernel's buffers are reused every cycle: a cycle kept must not change after."""
    cycle = MonitorCycle(Mechanism(PAPER), _config(platform_wrench_required=False))
    names = ('limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic')
    first = cycle.on_joint_state(JointStateInput(0, names, (0.35, 0.36, 0.37)))
    assert isinstance(first, Solved)
    row, loads = first.solution.row.copy(), list(first.loads)
    second = cycle.on_joint_state(JointStateInput(1_000_000, names, (0.38, 0.34, 0.36)))
    assert isinstance(second, Solved)
    assert first.solution.row.tobytes() == row.tobytes() and first.loads.tolist() == loads
    assert second.solution.row.tobytes() != row.tobytes()


def _node_parts(settings):
    """Build a cycle, an output wire and diagnostics, as the node does."""
    config = _config(**settings)
    wire = OutputWire(message_types(), serialise, deserialise, JOINTS, 'robot1/')
    return (MonitorCycle(Mechanism(STROKE), config), wire,
            MonitorDiagnostics(config, name='/test', condition_number_limit=1e6, start_ns=0))


def _message(types, record):
    """Return the message (rosbags') of an input record: what rclpy hands the node."""
    header = types.Header(stamp=time_of(types.Time, record.stamp_ns),
                          frame_id=getattr(record, 'frame_id', ''))
    if isinstance(record, WrenchInput):
        return types.WrenchStamped(header=header, wrench=types.Wrench(
            force=types.Vector3(*record.force), torque=types.Vector3(*record.torque)))
    return types.JointState(header=header, name=list(record.names),
                            position=types.floats(record.positions),
                            velocity=types.floats(record.velocities), effort=types.floats([]))


@pytest.mark.parametrize('settings', SETTINGS)
def test_the_node_cycle_equals_on_cycle_then_fill_then_record_cycle(settings):
    messages = _with_far_lengths(_stream(seed=20 + len(settings)), seed=len(settings))
    node, apart = _node_parts(settings), _node_parts(settings)
    types, rng = message_types(), np.random.default_rng(len(settings))
    held, solved, filled = [], 0, 0
    for k, record in enumerate(messages):
        if isinstance(record, WrenchInput):
            held.append(record)
            continue
        now = 5 * MS * k
        wanted = int(rng.choice([0, 1, ALL_OUTPUTS, int(rng.integers(ALL_OUTPUTS))]))
        problems, refused, octets, spans = node_cycle.run_node_cycle(
            *node, [_message(types, w) for w in held], _message(types, record), wanted, now)
        cycle, wire, diagnostics = apart
        expected_problems, expected = cycle.on_cycle(held, record)
        diagnostics.record_cycle(expected, now, getattr(expected, 'loads', None))
        held = []
        assert problems == expected_problems
        if isinstance(expected, Refused):
            assert refused == expected and (octets, spans) == (b'', ())
            continue
        solved += 1
        assert refused is None
        got = node[0].solved_cycle()
        assert (got.stamp_ns, got.positions, got.velocities) == (
            expected.stamp_ns, expected.positions, expected.velocities)
        np.testing.assert_array_equal(got.solution.lengths, expected.solution.lengths)
        assert got.solution.row.tobytes() == expected.solution.row.tobytes()
        assert got.loads.tobytes() == expected.loads.tobytes()
        expected_octets, expected_spans = wire.fill(expected, wanted)
        assert spans == expected_spans
        assert [octets[a:b] for _, a, b in spans] == [expected_octets[a:b] for _, a, b in spans]
        filled += bool(spans)
        for got_peaks, want in zip(node[2].peak_arrays, diagnostics.peak_arrays):
            assert got_peaks.tobytes() == want.tobytes()
        if k % 500 == 0:  # a report period ends: the same figures, and the peaks start again
            assert node[2].report(now) == diagnostics.report(now)
    assert solved > 500 and filled > 300
    assert node[2].report(10**12) == apart[2].report(10**12)
    assert node[0].wrench_conditioner._readings == apart[0].wrench_conditioner._readings
    assert node[0].time_jumps == apart[0].time_jumps > 0


def test_the_node_cycle_refuses_a_stamp_as_fill_does():
    """Seconds beyond int32 cannot be written in a message: fill raises, in one call or three."""
    cycle, wire, diagnostics = _node_parts({'platform_wrench_required': False})
    types = message_types()
    message = _message(types, JointStateInput(0, JOINTS, (0.35, 0.36, 0.37)))
    message.header.stamp.sec, message.header.stamp.nanosec = 2**31 - 1, 2 * 10**9
    with pytest.raises(ValueError, match='int32'):
        node_cycle.run_node_cycle(cycle, wire, diagnostics, [], message, ALL_OUTPUTS, 0)


@pytest.mark.skipif(not compiled.JIT_ENABLED, reason='counts compiled signatures')
def test_the_node_cycle_compiles_once_before_any_message():
    """warm_up compiles the types the node passes: no cycle compiles it afresh."""
    cycle, wire, diagnostics = _node_parts({})
    types = message_types()
    node_cycle.warm_up(cycle.mechanism.geometry.kernel)
    before = len(node_cycle.node_cycle.signatures)
    for k in range(3):
        wrench = WrenchInput(k * MS, 'base', (0.0, 0.0, -20.0), (0.0, 0.0, 0.0))
        joints = JointStateInput(k * MS, JOINTS, (0.35, 0.36, 0.37), (0.0, 0.1, 0.0) * (k % 2))
        node_cycle.run_node_cycle(cycle, wire, diagnostics, [_message(types, wrench)],
                                  _message(types, joints), ALL_OUTPUTS, k)
    assert before == len(node_cycle.node_cycle.signatures) == 1


def test_a_burst_of_bad_input_then_silence_is_reported_once_as_a_warning():
    """The period's WARN names the refusals even when the inputs went silent after them."""
    config = _config()
    diagnostics = MonitorDiagnostics(config, name='/test', condition_number_limit=1e6,
                                     start_ns=0)
    for k in range(5):  # a short burst of bad input, then nothing
        diagnostics.count_refused(Refusal.NON_FINITE_INPUT, 10_000_000 + k * 1_000_000)
    later = 10_000_000 + int((config.input_timeout + 0.5) * 1e9)
    (inputs_status,) = [r for r in diagnostics.report(later) if r.name.endswith(': inputs')]
    assert inputs_status.level == Level.WARN
    assert inputs_status.message == 'refused input: 5 non_finite_input; no joint_states for 1.00 s'
    # Its reasons published, the next period's report says what is true now: silence.
    (inputs_status,) = [r for r in diagnostics.report(later + 10**9)
                        if r.name.endswith(': inputs')]
    assert inputs_status.level == Level.STALE
    assert inputs_status.message == 'no joint_states for 2.00 s'
