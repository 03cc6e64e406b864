"""
Hold the chunk encoders of rps_force_monitor.monitoring.wire to the cycle-by-cycle ones.

Three references, each independent of the batch code: the single-cycle methods the
live node uses; rosbags' CDR serialiser of the message objects
:mod:`rps_force_monitor.monitoring.messages` builds (zero padding, so byte for byte);
and the ``mcap`` and ``mcap_ros2`` readers, which decode a bag of the chunks' bytes
written through rosbags back to the numbers the chunk was made of.
"""

from __future__ import annotations

from pathlib import Path

from helpers import pip_only
import numpy as np
import pytest
from rps_force_monitor.bag.storage import (
    deserialise, message_types, output_topic, OutputBag, REPLAY_TYPES, serialise)
from rps_force_monitor.core import results
from rps_force_monitor.core.results import ROW, Solution
from rps_force_monitor.monitoring.cycle import Solved
from rps_force_monitor.monitoring.diagnostics import _number
from rps_force_monitor.monitoring.frames import FrameTransform, transform_frames
from rps_force_monitor.monitoring.messages import (
    cycle_outputs, load_messages, marker_array, MarkerContent, output_messages, OUTPUT_TOPICS,
    REACTION_TOPICS, tf_message)
from rps_force_monitor.monitoring.wire import ALL_OUTPUTS, LoadWire, OutputWire, TfWire

JOINTS = ('leg_a', 'leg_b', 'leg_c')
SECOND = 1_000_000_000


def _numbers(rng, shape):
    """Floats of every magnitude and sign, with infinities, NaNs, zeros and subnormals."""
    values = rng.normal(0.0, 1.0, shape) * 10.0 ** rng.integers(-300, 300, shape)
    flat = values.reshape(-1)
    specials = np.array([0.0, -0.0, 5e-324, -1.7976931348623157e308, np.inf, -np.inf,
                         np.nan, 1.0])
    picks = rng.random(flat.size) < 0.1
    flat[picks] = rng.choice(specials, int(picks.sum()))
    return values


def _has_negative_zero(data):
    """Whether a float64 of a message (8-aligned after the 4-byte CDR header) is -0.0."""
    words = np.frombuffer(data, dtype='<u8', count=(len(data) - 4) // 8, offset=4)
    return bool(np.any(words == np.uint64(1 << 63)))


def _negative_zeros(values):
    values = np.asarray(values)
    return int(np.count_nonzero((values == 0.0) & np.signbit(values)))


def _stamps(rng, count):
    """Stamps over the whole int32 range of seconds, its two ends among them."""
    stamps = (rng.integers(-2**31, 2**31, count) * SECOND
              + rng.integers(0, SECOND, count))
    stamps[:4] = [-2**31 * SECOND, (2**31 - 1) * SECOND + SECOND - 1, -1, 0]
    return stamps


def _chunk(rng, count):
    return (_stamps(rng, count), _numbers(rng, (count, 3)), _numbers(rng, (count, 3)),
            _numbers(rng, (count, ROW)))


def _solved(stamp, positions, velocities, row):
    return Solved(int(stamp), tuple(positions.tolist()),
                  None if velocities is None else tuple(velocities.tolist()),
                  Solution(np.ones(3), row))


def _output_wire(prefix='', base_frame='base'):
    return OutputWire(message_types(), serialise, deserialise, JOINTS, prefix,
                      base_frame=base_frame)


@pytest.mark.parametrize('prefix', ['', 'robot1/', 'werkzelle_\u00fc/'])
@pytest.mark.parametrize('moving', [True, False])
def test_a_chunk_is_the_cycles_bytes_and_the_serialisers(prefix, moving):
    wire, types = _output_wire(prefix, 'world'), message_types()
    rng = np.random.default_rng(len(prefix) + moving)
    stamps, positions, velocities, rows = _chunk(rng, 120)
    if not moving:
        velocities = None
    encoded = wire.fill_batch(stamps, positions, velocities, rows)
    assert [topic for topic, _ in encoded] == list(range(len(OUTPUT_TOPICS)))
    assert all(len(messages) == 120 for _, messages in encoded)
    for k in range(120):
        solved = _solved(stamps[k], positions[k], None if velocities is None
                         else velocities[k], rows[k])
        mine = [(topic, messages[k]) for topic, messages in encoded]
        assert all(type(data) is bytes for _, data in mine)
        assert mine == wire.encode(solved), k
        # The serialiser's bytes of the same numbers with -0.0 written as 0.0: no output
        # carries a negative zero.
        unsigned = _solved(stamps[k], positions[k] + 0.0, None if velocities is None
                           else velocities[k] + 0.0, rows[k] + 0.0)
        messages = output_messages(types, cycle_outputs(unsigned, JOINTS, prefix,
                                                        base_frame='world'))
        assert [data for _, data in mine] == [serialise(msg) for _, msg in messages], k
    assert _negative_zeros(rows) > 0  # the chunk had some to write
    for _, messages in encoded:
        assert not any(_has_negative_zero(data) for data in messages)


def test_wanted_topics_only():
    wire = _output_wire()
    stamps, positions, velocities, rows = _chunk(np.random.default_rng(3), 40)
    everything = dict(wire.fill_batch(stamps, positions, velocities, rows))
    for wanted in (0, 1, 1 << 10, (1 << 0) | (1 << 4) | (1 << 10), 0b01010101010):
        got = wire.fill_batch(stamps, positions, velocities, rows, wanted)
        topics = [k for k in range(len(OUTPUT_TOPICS)) if wanted >> k & 1]
        assert got == [(k, everything[k]) for k in topics]
        for k in (0, 17, 39):
            solved = _solved(stamps[k], positions[k], velocities[k], rows[k])
            assert [(t, messages[k]) for t, messages in got] == wire.encode(solved, wanted)
    assert dict(wire.fill_batch(stamps, positions, velocities, rows, ALL_OUTPUTS)) == everything


def test_a_chunk_after_single_cycles_and_single_cycles_after_a_chunk():
    """Both ways share the templates: neither may leave anything in the other's bytes."""
    wire = _output_wire('cell/')
    rng = np.random.default_rng(4)
    stamps, positions, velocities, rows = _chunk(rng, 10)
    before = [wire.encode(_solved(stamps[k], positions[k], velocities[k], rows[k]))
              for k in range(10)]
    chunk = wire.fill_batch(stamps, positions, velocities, rows)
    after = [wire.encode(_solved(stamps[k], positions[k], velocities[k], rows[k]))
             for k in range(10)]
    assert before == after == [[(t, messages[k]) for t, messages in chunk] for k in range(10)]
    assert wire.fill_batch(stamps[:0], positions[:0], None, rows[:0]) == [
        (k, []) for k in range(len(OUTPUT_TOPICS))]


@pytest.mark.parametrize('bad', [2**31 * SECOND, -2**31 * SECOND - 1, 2**62])
def test_a_stamp_beyond_int32_seconds_is_refused_and_named(bad):
    wire = _output_wire()
    stamps, positions, velocities, rows = _chunk(np.random.default_rng(5), 8)
    stamps[5], stamps[6] = bad, -2**62
    with pytest.raises(ValueError, match=f'^stamp {bad} ns: seconds out of the int32 range$'):
        wire.fill_batch(stamps, positions, velocities, rows)
    with pytest.raises(ValueError, match=f'^stamp {bad} ns: seconds out of the int32 range$'):
        wire.encode(_solved(stamps[5], positions[5], velocities[5], rows[5]))
    tf_wire = TfWire(message_types(), serialise, deserialise, *transform_frames())
    with pytest.raises(ValueError, match=f'^stamp {bad} ns: seconds out of the int32 range$'):
        tf_wire.encode_batch(stamps, np.zeros((8, 7, 7)))


def test_arrays_of_another_shape_are_refused():
    wire = _output_wire()
    stamps, positions, velocities, rows = _chunk(np.random.default_rng(6), 8)
    for args, name in [((stamps, positions[:1], velocities, rows), 'positions'),
                       ((stamps, positions, velocities[:, :2], rows), 'velocities'),
                       ((stamps, positions, velocities, rows[:, :-1]), 'rows')]:
        with pytest.raises(ValueError, match=f'^{name} of shape'):
            wire.fill_batch(*args)


@pytest.mark.parametrize('prefix', ['', 'cell/'])
def test_tf_chunks_are_the_cycles_bytes_and_the_serialisers(prefix):
    types = message_types()
    parent, children = transform_frames(prefix, 'world', 'top')
    wire = TfWire(types, serialise, deserialise, parent, children)
    rng = np.random.default_rng(7)
    stamps, values = _stamps(rng, 60), _numbers(rng, (60, len(children), 7))
    encoded = wire.encode_batch(stamps, values)
    assert len(encoded) == 60
    for k in range(60):
        transforms = [FrameTransform(parent, child, tuple(row[:3]), tuple(row[3:]))
                      for child, row in zip(children, (values[k] + 0.0).tolist())]
        assert type(encoded[k]) is bytes
        assert encoded[k] == wire.encode(int(stamps[k]), values[k]), k
        assert encoded[k] == serialise(tf_message(types, int(stamps[k]), transforms)), k


def test_load_chunks_are_the_cycles_bytes_and_the_serialisers():
    types = message_types()
    wire = LoadWire(types, serialise, deserialise)
    rng = np.random.default_rng(8)
    fractions = np.concatenate([rng.uniform(0.0, 2.0, 50), [0.8, np.nan, np.inf, -0.0, 0.0]])
    overload, peak = wire.encode_batch(fractions, 0.8)
    assert len(overload) == len(peak) == len(fractions)
    for k, fraction in enumerate(fractions.tolist()):
        assert (overload[k], peak[k]) == wire.encode(fraction, 0.8), k
        assert [overload[k], peak[k]] == [serialise(m) for _, m in load_messages(
            types, fraction + 0.0, 0.8)], k
    assert sum(o == wire.encode(1.0, 0.0)[0] for o in overload) == int((fractions > 0.8).sum())


def test_markers_and_diagnostic_values_carry_no_negative_zero():
    types = message_types()
    points = ((-0.0, 0.0, 0.5), (0.25, -0.0, -0.0))
    msg = marker_array(types, 5 * SECOND, 'base', [
        MarkerContent('limb1_spherical', 0, 'arrow', points, (0.01, 0.02, 0.0),
                      (1.0, 0.0, 0.0, 1.0))])
    assert [(p.x, p.y, p.z) for p in msg.markers[0].points] == [(0.0, 0.0, 0.5),
                                                                (0.25, 0.0, 0.0)]
    assert not any(np.signbit([p.x, p.y, p.z]).any() for p in msg.markers[0].points)
    assert not _has_negative_zero(serialise(msg))
    assert (_number(-0.0), _number(-1.5)) == ('0', '-1.5')


def test_empty_chunks_have_no_messages():
    types = message_types()
    tf_wire = TfWire(types, serialise, deserialise, *transform_frames())
    assert tf_wire.encode_batch(np.zeros(0, dtype=np.int64), np.zeros((0, 7, 7))) == []
    assert LoadWire(types, serialise, deserialise).encode_batch(np.zeros(0), 1.0) == ([], [])


def _read_mcap(bag: Path) -> dict[str, list]:
    make_reader = pip_only('mcap.reader').make_reader
    DecoderFactory = pip_only('mcap_ros2.decoder').DecoderFactory

    (mcap_file,) = bag.glob('*.mcap')
    out: dict[str, list] = {}
    with mcap_file.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def _bits(values) -> bytes:
    return np.asarray(values, dtype=np.float64).tobytes()


def test_an_mcap_of_chunks_reads_back_with_the_mcap_readers(tmp_path):
    types, prefix = message_types(), 'cell/'
    wire = _output_wire(prefix, 'world')
    parent, children = transform_frames(prefix, 'world', 'top')
    tf_wire, loads = TfWire(types, serialise, deserialise, parent, children), LoadWire(
        types, serialise, deserialise)
    rng = np.random.default_rng(9)
    count = 300
    stamps = rng.integers(0, 2**31, count) * SECOND + rng.integers(0, SECOND, count)
    stamps.sort()
    positions, velocities = rng.normal(0.4, 0.05, (count, 3)), rng.normal(0, 0.1, (count, 3))
    rows, tf_values = rng.normal(0, 50, (count, ROW)), rng.normal(0, 1, (count, 7, 7))
    rows[7, results.ACTUATOR] = [np.inf, -np.inf, np.nan]
    fractions = rng.uniform(0, 2, count)
    topics = {topic: REPLAY_TYPES[topic] for topic in
              (*OUTPUT_TOPICS, 'tf', 'overload', 'peak_load_fraction')}
    bag = OutputBag(tmp_path / 'out', 'mcap', 'robot1', topics)
    overload, peak = loads.encode_batch(fractions, 1.0)
    chunks = [(OUTPUT_TOPICS[k], messages) for k, messages in wire.fill_batch(
        stamps, positions, velocities, rows)]
    chunks += [('tf', tf_wire.encode_batch(stamps, tf_values)), ('overload', overload),
               ('peak_load_fraction', peak)]
    for k in range(count):
        for topic, messages in chunks:
            bag.write_raw(topic, int(stamps[k]), messages[k])
    bag.close()

    read = _read_mcap(tmp_path / 'out')
    name = {topic: output_topic(topic, 'robot1') for topic in topics}
    assert {len(read[name[topic]]) for topic in topics} == {count}
    for k in range(count):
        def message(topic):
            log_time, msg = read[name[topic]][k]
            assert log_time == stamps[k]
            if hasattr(msg, 'header'):
                stamp = msg.header.stamp
                assert stamp.sec * SECOND + stamp.nanosec == stamps[k]
            return msg

        joints = message('actuator_forces')
        assert list(joints.name) == list(JOINTS) and joints.header.frame_id == ''
        assert _bits(joints.position) == _bits(positions[k])
        assert _bits(joints.velocity) == _bits(velocities[k])
        assert _bits(joints.effort) == _bits(rows[k, results.ACTUATOR])
        wrenches = {'revolute': rows[k, results.REVOLUTE].reshape(3, 6),
                    'prismatic': rows[k, results.PRISMATIC].reshape(3, 6),
                    'spherical': np.hstack([rows[k, results.SPHERICAL].reshape(3, 3),
                                            np.zeros((3, 3))])}
        for topic in REACTION_TOPICS:
            limb, joint = topic.split('/')[1].split('_')
            msg = message(topic)
            end = 'top' if joint == 'spherical' else 'base'
            assert msg.header.frame_id == f'{prefix}{limb}_leg_{end}'
            f, t = msg.wrench.force, msg.wrench.torque
            assert _bits([f.x, f.y, f.z, t.x, t.y, t.z]) == _bits(
                wrenches[joint][int(limb[-1]) - 1]), (topic, k)
        pose = message('platform_pose')
        p, q = pose.pose.position, pose.pose.orientation
        assert pose.header.frame_id == prefix + 'world'
        assert _bits([p.x, p.y, p.z]) == _bits(rows[k, results.POSITION])
        assert _bits([q.x, q.y, q.z, q.w]) == _bits(rows[k, results.ORIENTATION])
        tf = message('tf')
        assert [(t.header.frame_id, t.child_frame_id) for t in tf.transforms] == [
            (parent, child) for child in children]
        for transform, values in zip(tf.transforms, tf_values[k]):
            stamp, r, v = transform.header.stamp, transform.transform.rotation, \
                transform.transform.translation
            assert stamp.sec * SECOND + stamp.nanosec == stamps[k]
            assert _bits([v.x, v.y, v.z, r.x, r.y, r.z, r.w]) == _bits(values)
        assert message('overload').data is bool(fractions[k] > 1.0)
        assert _bits(message('peak_load_fraction').data) == _bits(fractions[k])
