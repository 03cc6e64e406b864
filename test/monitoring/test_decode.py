"""
Hold the bulk decoder of the inputs (rps_force_monitor.monitoring.decode) to rosbags.

The reference is rosbags' own deserialiser, message by message: every stamp, string
and count, and every number bit for bit (NaN payloads too), whatever mixture of
layouts, byte orders and odd arrays a chunk holds.
"""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.serde import SerdeError
from rps_force_monitor.bag.storage import typestore
from rps_force_monitor.monitoring.decode import (
    decode_joint_states, decode_wrenches, JOINT_STATE, LAYOUT_BUDGET, WRENCH_STAMPED)

SECOND = 1_000_000_000
JOINTS = ['leg_a', 'leg_b', 'leg_c']


def _types():
    return typestore().types


def _header(sec, nanosec, frame_id):
    t = _types()
    return t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
        sec=sec, nanosec=nanosec), frame_id=frame_id)


def _joint_state(sec, nanosec, names, position, velocity=(), effort=(), frame_id=''):
    return _types()[JOINT_STATE](
        header=_header(sec, nanosec, frame_id), name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64))


def _wrench(sec, nanosec, frame_id, values):
    t = _types()
    f, m = values[:3], values[3:]
    return t[WRENCH_STAMPED](header=_header(sec, nanosec, frame_id), wrench=t[
        'geometry_msgs/msg/Wrench'](force=t['geometry_msgs/msg/Vector3'](x=f[0], y=f[1], z=f[2]),
                                    torque=t['geometry_msgs/msg/Vector3'](x=m[0], y=m[1],
                                                                          z=m[2])))


def _cdr(msg, little_endian=True):
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__, little_endian=little_endian))


def _deserialise(raw, msgtype):
    return typestore().deserialize_cdr(raw, msgtype)


class _Counting:
    """The reference deserialiser, counting its calls."""

    def __init__(self):
        self.calls = 0

    def __call__(self, raw, msgtype):
        self.calls += 1
        return _deserialise(raw, msgtype)


def _numbers(rng, count):
    """Float64s of every magnitude and sign, with NaNs of several payloads, infs and zeros."""
    values = rng.normal(0.0, 1.0, count) * 10.0 ** rng.integers(-300, 300, count)
    specials = np.array([0x7FF8_0000_0000_0000, 0xFFF8_0000_0000_0001, 0x7FF0_0000_0000_0001,
                         0x7FF0_0000_0000_0000, 0xFFF0_0000_0000_0000, 0x8000_0000_0000_0000,
                         0x0000_0000_0000_0001], dtype='<u8').view('<f8')
    picks = rng.random(count) < 0.2
    values[picks] = rng.choice(specials, int(picks.sum()))
    return values


def _stamp(rng):
    return int(rng.integers(-2**31, 2**31)), int(rng.integers(0, 2**32))


def _same(got, expected):
    """Return whether two float64 arrays are equal in shape and in every bit."""
    got, expected = np.asarray(got, dtype=np.float64), np.asarray(expected, dtype=np.float64)
    return got.shape == expected.shape and got.tobytes() == expected.tobytes()


def _check_partition(runs, count):
    index = np.concatenate([run.index for run in runs]) if runs else np.zeros(0, int)
    assert sorted(index.tolist()) == list(range(count))  # each message in exactly one run
    for run in runs:
        assert run.index.dtype == np.intp and run.stamp_ns.dtype == np.int64
        assert np.all(np.diff(run.index) > 0)  # in chunk order
    firsts = [int(run.index[0]) for run in runs]
    assert firsts == sorted(firsts)


def _check_joint_states(raws, runs):
    _check_partition(runs, len(raws))
    for run in runs:
        assert run.positions.dtype == run.velocities.dtype == np.float64
        assert len(run.positions) == len(run.velocities) == len(run.stamp_ns) == len(run.index)
        for row, k in enumerate(run.index.tolist()):
            msg = _deserialise(raws[k], JOINT_STATE)
            stamp = msg.header.stamp
            assert int(run.stamp_ns[row]) == stamp.sec * SECOND + stamp.nanosec, k
            assert run.frame_id == msg.header.frame_id and run.names == tuple(msg.name), k
            assert _same(run.positions[row], msg.position), k
            assert _same(run.velocities[row], msg.velocity), k
            assert _same(run.efforts[row], msg.effort), k


def _check_wrenches(raws, runs):
    _check_partition(runs, len(raws))
    for run in runs:
        assert run.values.dtype == np.float64 and run.values.shape == (len(run.index), 6)
        for row, k in enumerate(run.index.tolist()):
            msg = _deserialise(raws[k], WRENCH_STAMPED)
            stamp, f, t = msg.header.stamp, msg.wrench.force, msg.wrench.torque
            assert int(run.stamp_ns[row]) == stamp.sec * SECOND + stamp.nanosec, k
            assert run.frame_id == msg.header.frame_id, k
            assert _same(run.values[row], [f.x, f.y, f.z, t.x, t.y, t.z]), k


# Layouts of joint states a bag may hold: (names, positions, velocities, efforts, frame id).
LAYOUTS = [
    (JOINTS, 3, 3, 0, ''),
    (JOINTS, 3, 0, 0, ''),
    (JOINTS, 3, 3, 3, 'base'),
    (JOINTS, 2, 3, 0, ''),  # mismatched: the cycle refuses it later
    (JOINTS, 3, 5, 1, ''),
    ([], 0, 0, 0, ''),
    (['x' * 300, 'gelenk_\u00fc', ''], 3, 3, 0, 'a_long_frame/' * 9),
    (['leg_a', 'leg_b', 'leg_c', 'leg_d'], 4, 4, 4, 'cell/base'),
    (['a'], 1, 0, 7, 'f'),
]


@pytest.mark.parametrize('seed', range(6))
def test_interleaved_layouts_decode_as_rosbags_deserialises(seed):
    rng = np.random.default_rng(seed)
    raws = []
    for _ in range(600):
        names, positions, velocities, efforts, frame_id = LAYOUTS[
            int(rng.choice(len(LAYOUTS), p=[0.6] + [0.05] * (len(LAYOUTS) - 1)))]
        msg = _joint_state(*_stamp(rng), names, _numbers(rng, positions),
                           _numbers(rng, velocities), _numbers(rng, efforts), frame_id)
        raws.append(_cdr(msg, little_endian=rng.random() > 0.05))
    assert any(raw[1] == 0 for raw in raws)  # big-endian ones are among them
    runs = decode_joint_states(raws, _deserialise)
    _check_joint_states(raws, runs)
    keys = {(run.frame_id, run.names, run.positions.shape[1], run.velocities.shape[1],
             run.efforts.shape[1]) for run in runs}
    assert len(keys) == len(runs)  # one run per layout


def test_one_layout_is_decoded_from_its_first_message_alone():
    rng = np.random.default_rng(1)
    raws = [_cdr(_joint_state(*_stamp(rng), JOINTS, _numbers(rng, 3), _numbers(rng, 3)))
            for _ in range(2000)]
    counting = _Counting()
    (run,) = decode_joint_states(raws, counting)
    assert counting.calls == 2  # the first message and its probe: the rest from the matrix
    assert run.names == tuple(JOINTS) and run.positions.shape == run.velocities.shape == (2000, 3)
    _check_joint_states(raws, [run])


def test_efforts_are_read_with_the_layout_not_learned_per_message():
    # A drive publishes different efforts every cycle: they are numbers of the layout, not
    # bytes that split it (wrench_source: efforts reads them).
    rng = np.random.default_rng(3)
    raws = [_cdr(_joint_state(*_stamp(rng), JOINTS, _numbers(rng, 3), _numbers(rng, 3),
                              _numbers(rng, 3))) for _ in range(500)]
    counting = _Counting()
    (run,) = decode_joint_states(raws, counting)
    assert counting.calls == 2
    assert run.efforts.shape == (500, 3)
    _check_joint_states(raws, [run])


def test_big_endian_messages_are_deserialised_one_by_one():
    rng = np.random.default_rng(2)
    raws = [_cdr(_joint_state(*_stamp(rng), JOINTS, _numbers(rng, 3)), little_endian=False)
            for _ in range(50)]
    raws += [_cdr(_wrench(*_stamp(rng), 'base', _numbers(rng, 6)), little_endian=False)]
    assert all(raw[:2] == b'\x00\x00' for raw in raws)
    counting = _Counting()
    runs = decode_joint_states(raws[:50], counting)
    assert counting.calls == 50
    _check_joint_states(raws[:50], runs)
    _check_wrenches(raws[50:], decode_wrenches(raws[50:], _deserialise))


def test_a_message_whose_padding_differs_is_deserialised_alone():
    """The fast path compares every byte but the numbers: padding is not assumed to be zero."""
    rng = np.random.default_rng(3)
    raws = [_cdr(_joint_state(*_stamp(rng), JOINTS, _numbers(rng, 3), _numbers(rng, 3)))
            for _ in range(20)]
    # 'leg_a' ends 2 bytes short of a 4-byte boundary: two bytes of padding follow it.
    at = raws[0].index(b'leg_a\0') + 6
    assert raws[0][at:at + 2] == b'\0\0'
    raws[7] = raws[7][:at] + b'\xAB\xCD' + raws[7][at + 2:]
    counting = _Counting()
    runs = decode_joint_states(raws, counting)
    assert counting.calls == 4  # two learned layouts, each with its probe
    assert [run.index.tolist() for run in runs] == [list(range(20))]
    _check_joint_states(raws, runs)


def test_trailing_bytes_rosbags_accepts_are_kept_in_the_layout():
    rng = np.random.default_rng(4)
    raws = [_cdr(_joint_state(*_stamp(rng), JOINTS, _numbers(rng, 3))) + tail
            for tail in (b'', b'\0\0\0', b'\0\0\0', b'\x01\x02\x03', b'\0\0\0')]
    runs = decode_joint_states(raws, _deserialise)
    _check_joint_states(raws, runs)


def test_more_layouts_than_the_budget_still_decode_exactly():
    rng = np.random.default_rng(5)
    raws = [_cdr(_wrench(*_stamp(rng), f'frame_{k % (2 * LAYOUT_BUDGET + 3)}', _numbers(rng, 6)))
            for k in range(400)]
    runs = decode_wrenches(raws, _deserialise)
    assert len(runs) == 2 * LAYOUT_BUDGET + 3
    _check_wrenches(raws, runs)


@pytest.mark.parametrize('seed', range(3))
def test_wrenches_of_interleaved_frames_decode_as_rosbags_deserialises(seed):
    rng = np.random.default_rng(10 + seed)
    frames = ['base', 'platform', '', 'cell/force_torque_sensor_\u00fc', 'x' * 257]
    raws = [_cdr(_wrench(*_stamp(rng), frames[int(rng.choice(5, p=[0.8] + [0.05] * 4))],
                         _numbers(rng, 6)), little_endian=rng.random() > 0.05)
            for _ in range(500)]
    runs = decode_wrenches(raws, _deserialise)
    _check_wrenches(raws, runs)
    assert len({run.frame_id for run in runs}) == len(runs)


def test_memoryviews_decode_as_bytes_do():
    """A storage plugin may hand out views of its chunks rather than bytes."""
    rng = np.random.default_rng(8)
    raws = [_cdr(_joint_state(*_stamp(rng), JOINTS, _numbers(rng, 3), _numbers(rng, 3)))
            for _ in range(30)]
    views = [memoryview(b'..' + raw)[2:] for raw in raws]
    runs = decode_joint_states(views, _deserialise)
    _check_joint_states(raws, runs)
    assert len(runs) == 1


def test_an_empty_chunk_has_no_runs():
    assert decode_joint_states([], _deserialise) == []
    assert decode_wrenches([], _deserialise) == []


def _corruptions(raw):
    count = raw.index(b'leg_a') - 8  # the names' count, before the first name's length
    yield 'truncated', raw[:-9]
    yield 'huge count', raw[:count] + b'\xff\xff\xff\x7f' + raw[count + 4:]
    yield 'encapsulation', b'\x07\x00' + raw[2:]
    yield 'padded', raw + bytes(8)
    yield 'not utf-8', raw.replace(b'leg_b', b'leg\xff\xfe')


@pytest.mark.parametrize('which', ['truncated', 'huge count', 'encapsulation', 'padded',
                                   'not utf-8'])
def test_a_corrupt_message_raises_what_the_deserialiser_raises(which):
    rng = np.random.default_rng(6)
    raws = [_cdr(_joint_state(*_stamp(rng), JOINTS, _numbers(rng, 3), _numbers(rng, 3)))
            for _ in range(30)]
    bad = dict(_corruptions(raws[0]))[which]
    with pytest.raises(Exception) as expected:
        _deserialise(bad, JOINT_STATE)
    # Among messages of its length and after them: it must not pass for their layout.
    for chunk in (raws[:10] + [bad] + raws[10:], raws + [bad]):
        with pytest.raises(type(expected.value)) as caught:
            decode_joint_states(chunk, _deserialise)
        assert str(caught.value) == str(expected.value)
    assert isinstance(expected.value, SerdeError)


def test_a_deserialiser_the_probe_refutes_is_followed_message_by_message():
    """The probe proves a layout: a deserialiser that does not read the numbers as CDR wins."""
    rng = np.random.default_rng(7)
    raws = [_cdr(_wrench(*_stamp(rng), 'base', _numbers(rng, 6))) for _ in range(20)]

    def halving(raw, msgtype):
        msg = _deserialise(raw, msgtype)
        msg.wrench.force.y /= 2
        return msg

    (run,) = decode_wrenches(raws, halving)
    for row, raw in enumerate(raws):
        msg = halving(raw, WRENCH_STAMPED)
        assert _same(run.values[row, 1], msg.wrench.force.y)
