"""
``rps-force-replay`` over bags the tests write with rosbags, checked against the core API.

The expected numbers come from :meth:`Mechanism.solve`, one cycle at a time, never
from an earlier replay.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import subprocess

from bag_helpers import (
    joint_state, MS, read_bag, REPLAY_PARAMS as PARAMS, stamp_of, T0, wrench, write_bag)
from helpers import installed_command, pip_only, singular_tilt
import numpy as np
import pytest
from rps_force_monitor import Mechanism
from rps_force_monitor.bag.replay import replay
from rps_force_monitor.params.file import read_params_file


def _scenario(mechanism, n=240, seed=3):
    """
    Cycles at 1 kHz with the wrench 0.2 ms ahead; a few bad ones on purpose.

    Returns the bag's messages and the expected outcome of every cycle: the lengths
    and wrench it was solved with, or None where it must be refused.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    poses = mechanism.inverse_kinematics(0.33 + 0.05 * np.sin(3 * t), 2 * t,
                                         0.2 * np.abs(np.sin(5 * t)))
    singular = mechanism.inverse_kinematics(0.35, 0.0, singular_tilt(mechanism)).lengths[0]
    messages, expected = [], []
    for k in range(n):
        stamp = T0 + k * MS
        load = rng.normal(0, [20, 20, 40, 2, 2, 2])
        messages.append(('/platform_wrench', stamp - MS // 5, wrench(stamp - MS // 5, load)))
        positions = poses.lengths[k] - 0.3
        if k == 50:
            positions = [math.nan, 0.1, 0.1]
        elif k == 60:
            positions = singular - 0.3
        elif k == 70:
            positions = [-0.2, 0.2, 0.2]  # (0.1, 0.5, 0.5) m: within the stroke, no pose
        messages.append(('/joint_states', stamp + MS // 10, joint_state(stamp, positions)))
        expected.append(None if k in (50, 60, 70) else (stamp, poses.lengths[k], load))
    return messages, expected


def _check_outputs(bag, mechanism, expected):
    topics = read_bag(bag)
    forces = {stamp_of(m): (log, m) for log, m in topics['/actuator_forces']}
    good = [e for e in expected if e is not None]
    assert len(forces) == len(topics['/actuator_forces']) == len(good)  # none lost or doubled
    for stamp, lengths, load in good:
        log, msg = forces[stamp]
        assert log == stamp + MS // 10  # logged when the node would have published it
        want = mechanism.solve(lengths, load, platform_wrench_frame='base')
        scale = max(1.0, float(np.abs(want.revolute).max()))
        np.testing.assert_allclose(msg.effort, want.actuator_forces, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(msg.position, lengths - 0.3, atol=1e-12)
    for k in range(3):
        for joint, frame in (('revolute', 'leg_base'), ('prismatic', 'leg_base'),
                             ('spherical', 'leg_top')):
            messages = topics[f'/reactions/limb{k + 1}_{joint}']
            assert len(messages) == len(good)
            for (log, msg), (stamp, lengths, load) in zip(messages[::37], good[::37]):
                assert stamp_of(msg) == stamp and msg.header.frame_id == f'limb{k + 1}_{frame}'
                want = mechanism.solve(lengths, load, platform_wrench_frame='base')
                values = getattr(want, joint)[k]
                if joint == 'spherical':
                    values = np.concatenate((values, [0.0, 0.0, 0.0]))
                f, t = msg.wrench.force, msg.wrench.torque
                np.testing.assert_allclose([f.x, f.y, f.z, t.x, t.y, t.z], values, rtol=0,
                                           atol=1e-9 * max(1.0, float(np.abs(values).max())))
    poses = topics['/platform_pose']
    assert len(poses) == len(good) and poses[0][1].header.frame_id == 'base'
    return topics


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_replay_equals_the_api_cycle_by_cycle(tmp_path, params_file, mechanism, storage):
    messages, expected = _scenario(mechanism)
    source = write_bag(tmp_path / 'in', messages, storage=storage)
    summary = replay(source, tmp_path / 'out', params=read_params_file(params_file))
    topics = _check_outputs(tmp_path / 'out', mechanism, expected)
    suffixes = {p.suffix for p in (tmp_path / 'out').iterdir()}
    assert ('.mcap' if storage == 'mcap' else '.db3') in suffixes  # the input's storage
    assert summary.joint_states == 240 and summary.solved == 237
    assert dict(summary.refused) == {'non_finite_input': 1, 'singular': 1, 'unreachable': 1}
    # Diagnostics every 0.1 s of bag time, stamped on that clock, counting the refusals.
    diagnostics = topics['/diagnostics']
    assert 2 <= len(diagnostics) <= 4
    last = {s.name.split(': ')[1]: s for s in diagnostics[-1][1].status}
    values = {kv.key: kv.value for kv in last['inputs'].values}
    assert values['refused_singular'] == '1' and values['cycles_solved'] == '237'
    # The metadata's span is the outputs': from the first cycle's log time to the last
    # message's (the final report, at the last input's log time).
    from rosbags.rosbag2 import Reader
    with Reader(tmp_path / 'out') as reader:
        logged = [log for _, log, _ in reader.messages()]
        assert reader.start_time == min(logged) == expected[0][0] + MS // 10
        assert reader.end_time == max(logged) + 1 == max(log for _, log, _ in messages) + 1
    # Each peak: the largest load of the API's cycles, its stamp, and its log time since
    # the bag's start (its first message, the wrench 0.2 ms before the first cycle).
    solved = [(stamp, mechanism.solve(lengths, load, platform_wrench_frame='base'))
              for stamp, lengths, load in (e for e in expected if e)]
    start = min(log for _, log, _ in messages)
    for key, pick in (('limb2_actuator_force', lambda s: abs(s.actuator_forces[1])),
                      ('limb3_revolute_moment', lambda s: np.linalg.norm(s.revolute[2, 3:]))):
        stamp, best = max(((t, pick(s)) for t, s in solved), key=lambda item: item[1])
        value, peak_stamp, since = summary.peaks[key]
        assert value == pytest.approx(best, rel=1e-9)
        assert peak_stamp == stamp
        assert since == pytest.approx((stamp + MS // 10 - start) * 1e-9, abs=1e-12)


def test_a_replay_without_an_output_bag_gives_the_same_summary(
        tmp_path, params_file, mechanism):
    messages, expected = _scenario(mechanism, n=80)
    source = write_bag(tmp_path / 'in', messages)
    before = sorted(tmp_path.iterdir())
    summary = replay(source, None, params=read_params_file(params_file))
    assert sorted(tmp_path.iterdir()) == before and summary.written == {}
    assert summary.joint_states == 80 and summary.solved == 77
    worst = max(mechanism.solve(lengths, load, platform_wrench_frame='base').condition_number
                for _, lengths, load in (e for e in expected if e))
    assert summary.condition_number_max == pytest.approx(worst, rel=1e-9)


def test_replay_output_storage_can_be_chosen(tmp_path, params_file, mechanism):
    messages, _ = _scenario(mechanism, n=20)
    source = write_bag(tmp_path / 'in', messages, storage='sqlite3')
    replay(source, tmp_path / 'out', params=read_params_file(params_file), storage='mcap')
    assert any(p.suffix == '.mcap' for p in (tmp_path / 'out').iterdir())


def test_output_mcap_is_a_standard_bag(tmp_path, params_file, mechanism):
    """An independent reader (mcap + mcap-ros2-support) decodes every output."""
    make_reader = pip_only('mcap.reader').make_reader
    DecoderFactory = pip_only('mcap_ros2.decoder').DecoderFactory

    messages, expected = _scenario(mechanism, n=60)
    source = write_bag(tmp_path / 'in', messages, storage='mcap')
    replay(source, tmp_path / 'out', params=read_params_file(params_file))
    (mcap_file,) = (tmp_path / 'out').glob('*.mcap')
    counts: dict[str, int] = {}
    with mcap_file.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == '/actuator_forces':
                assert schema.name == 'sensor_msgs/msg/JointState'
                stamp = stamp_of(decoded)
                lengths, load = next((e[1], e[2]) for e in expected if e and e[0] == stamp)
                want = mechanism.solve(lengths, load, platform_wrench_frame='base')
                np.testing.assert_allclose(decoded.effort, want.actuator_forces, atol=1e-9)
                assert message.log_time == stamp + MS // 10
    good = sum(e is not None for e in expected)
    assert counts['/actuator_forces'] == good and counts['/reactions/limb3_spherical'] == good


def _mcap_messages(bag):
    """Return an mcap bag's messages and its chunks' compressions in order (the mcap library)."""
    make_reader = pip_only('mcap.reader').make_reader
    (mcap_file,) = bag.glob('*.mcap')
    with mcap_file.open('rb') as stream:
        reader = make_reader(stream, validate_crcs=True)
        messages = [(channel.topic, message.log_time, message.data)
                    for _, channel, message in reader.iter_messages()]
        indexes = sorted(reader.get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
        compressions = [c.compression for c in indexes]
    return messages, compressions


def test_compressed_outputs_hold_the_uncompressed_messages(tmp_path, params_file, mechanism):
    """
    Chunks of zstd (the default for mcap) and lz4, read back by the mcap library: the same.

    Enough cycles for several chunks of about 1 MiB: each is compressed on a thread of its
    own while the next fills, and written in order.
    """
    from rps_force_monitor.cli.replay import main
    messages, _ = _scenario(mechanism, n=1500)
    source = write_bag(tmp_path / 'in', messages, storage='mcap')
    got, sizes = {}, {}
    for compression in (None, 'zstd', 'lz4', 'none'):
        out = tmp_path / f'out_{compression}'
        chosen = [] if compression is None else ['--compression', compression]
        assert main([str(source), '--output', str(out), '--params-file', str(params_file),
                     '--quiet', *chosen]) == 3  # the scenario's three refused cycles
        got[compression] = _mcap_messages(out)
        sizes[compression] = next(out.glob('*.mcap')).stat().st_size
    plain, chunks = got['none']
    assert len(chunks) >= 3 and set(chunks) == {''} and len(plain) > 1500 * 10
    assert got[None] == got['zstd'] == (plain, ['zstd'] * len(chunks))
    assert got['lz4'] == (plain, ['lz4'] * len(chunks))
    assert sizes['zstd'] < sizes['lz4'] < sizes['none']  # a figure, not a limit: bench/
    # sqlite3 has no chunks: a compression asked for one is refused before any work.
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        status = main([str(source), '--output', str(tmp_path / 'sq'), '--params-file',
                       str(params_file), '--storage', 'sqlite3', '--compression', 'zstd'])
    assert status == 2 and err.getvalue().count('\n') == 1, err.getvalue()
    assert 'ERROR: ' in err.getvalue() and '--storage mcap' in err.getvalue()
    assert not (tmp_path / 'sq').exists()


def _replayed(*args):
    from rps_force_monitor.cli.replay import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main([str(a) for a in args])
    return status, out.getvalue(), err.getvalue()


def test_a_wrench_frame_no_parameter_names_is_called_a_wrong_setup(tmp_path, params_file):
    """Every wrench in a frame not configured: the summary names it and the parameter."""
    messages = []
    for k in range(50):
        stamp = T0 + k * MS
        messages.append(('/platform_wrench', stamp, wrench(stamp, [0, 0, -30, 0, 0, 0],
                                                           frame_id='ft_sensor_link')))
        messages.append(('/joint_states', stamp, joint_state(stamp, [0.5, 0.5, 0.5])))
    source = write_bag(tmp_path / 'in', messages)
    status, out, err = _replayed(source, '--output', tmp_path / 'out', '--params-file',
                                 params_file, '--fatigue', tmp_path / 'fatigue.csv')
    assert status == 4, err  # its own status: done, nothing solved
    first = out.splitlines()[0]
    assert first.startswith('wrong setup? 50 of 50 platform wrenches are in frame '
                            "'ft_sensor_link', which no parameter names (taken: base_frame "
                            "'base', platform_frame 'platform')"), first
    assert "add 'ft_sensor_link' to sensor_frame_names" in first
    assert 'largest condition number none (no cycle solved)' in out and 'nan' not in out
    assert 'fatigue: no cycle solved, nothing to count' in out and '0.000 N' not in out
    assert err.splitlines()[-1].startswith('ERROR: no cycle of 50 solved (50 no_wrench); '
                                           'wrong setup? 50 of 50 platform wrenches')
    assert (tmp_path / 'out' / 'metadata.yaml').is_file()  # written: /diagnostics says why


@pytest.mark.parametrize('renamed', [20, 2])
def test_joint_names_no_parameter_names_are_called_a_wrong_setup(
        tmp_path, params_file, renamed):
    """Most joint_states without the actuator joints: named; a few: no wrong setup."""
    messages = []
    for k in range(21):
        names = ['leg1', 'leg2', 'leg3'] if k < renamed else None
        messages.append(('/platform_wrench', T0 + k * MS,
                         wrench(T0 + k * MS, [0, 0, -30, 0, 0, 0])))
        messages.append(('/joint_states', T0 + k * MS,  # 0.3 m offsets: legs of 0.364 m
                         joint_state(T0 + k * MS, [0.064, 0.064, 0.064], names=names)))
    source = write_bag(tmp_path / 'in', messages)
    status, out, err = _replayed(source, '--output', tmp_path / 'out', '--params-file',
                                 params_file)
    assert status == 3, err  # some cycles solved: refused cycles, not nothing solved
    if renamed == 2:
        assert 'wrong setup' not in out + err
        return
    assert out.startswith('wrong setup? 20 of 21 joint_states refused: no limb1_prismatic, '
                          'limb2_prismatic, limb3_prismatic in joint_states; the parameter '
                          "actuator_joints names ['limb1_prismatic', 'limb2_prismatic', "
                          "'limb3_prismatic']"), out
    assert 'wrong setup? 20 of 21 joint_states' in err.splitlines()[-1]


def test_an_actuator_joint_named_twice_is_refused_with_its_name(tmp_path, params_file):
    """Which of two positions is the leg's cannot be told: the cycle is refused, and says so."""
    names = ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic', 'limb2_prismatic']
    messages = [('/platform_wrench', T0, wrench(T0, [0, 0, -30, 0, 0, 0])),
                ('/joint_states', T0, joint_state(T0, [0.064, 0.064, 0.064, 0.07], names=names)),
                ('/platform_wrench', T0 + MS, wrench(T0 + MS, [0, 0, -30, 0, 0, 0])),
                ('/joint_states', T0 + MS, joint_state(T0 + MS, [0.064] * 3)),
                # Another joint twice is no concern of the monitor's.
                ('/platform_wrench', T0 + 2 * MS, wrench(T0 + 2 * MS, [0, 0, -30, 0, 0, 0])),
                ('/joint_states', T0 + 2 * MS, joint_state(
                    T0 + 2 * MS, [0.064, 0.064, 0.064, 1.0, 2.0],
                    names=names[:3] + ['gripper', 'gripper']))]
    source = write_bag(tmp_path / 'in', messages)
    status, out, err = _replayed(source, '--output', tmp_path / 'out', '--params-file',
                                 params_file, '--csv', tmp_path / 'cycles.csv')
    assert status == 3, err
    assert 'cycles read 3, solved 2, refused 1 (1 duplicate_joint)' in out, out
    with (tmp_path / 'cycles.csv').open() as stream:
        rows = list(csv.DictReader(stream))
    assert [r['status'] for r in rows] == ['duplicate_joint', 'ok', 'ok']


def test_command_csv_plot_and_summary(tmp_path, params_file, mechanism):
    messages, expected = _scenario(mechanism, n=120)
    source = write_bag(tmp_path / 'in', messages)
    table, picture = tmp_path / 'cycles.csv', tmp_path / 'forces.png'
    run = subprocess.run([installed_command('rps-force-replay'), str(source), '--output',
                          str(tmp_path / 'out'), '--params-file', str(params_file), '--csv',
                          str(table), '--plot', str(picture)],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 3, run.stderr  # done, with refused cycles
    assert 'Traceback' not in run.stderr
    assert 'cycles read 120, solved 117, refused 3 (1 non_finite_input, 1 singular, ' \
           '1 unreachable)' in run.stdout
    assert 'limb1_actuator_force' in run.stdout and ' at 5000.' in run.stdout
    assert 'WARNING: 3 cycles refused' in run.stderr
    with table.open() as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 120
    assert rows[50]['status'] == 'non_finite_input' and rows[50]['limb1_actuator_force_N'] == ''
    assert rows[60]['status'] == 'singular' and rows[70]['status'] == 'unreachable'
    stamp, lengths, load = expected[10]
    assert rows[10]['status'] == 'ok' and float(rows[10]['stamp_s']) == pytest.approx(stamp * 1e-9)
    want = mechanism.solve(lengths, load, platform_wrench_frame='base')
    row = rows[10]
    assert float(row['limb2_revolute_torque_v']) == pytest.approx(want.revolute[1, 4], abs=1e-9)
    assert float(row['limb3_spherical_force_w']) == pytest.approx(want.spherical[2, 2], abs=1e-9)
    assert float(rows[10]['condition_number']) == pytest.approx(want.condition_number, rel=1e-5)
    header = picture.read_bytes()[:8]
    assert header == b'\x89PNG\r\n\x1a\n' and picture.stat().st_size > 20_000


def test_the_csv_is_what_csv_writer_writes_of_every_cycle(tmp_path, params_file, mechanism):
    """
    Every row, solved or refused, is what csv.writer writes of its cells, lines ending in LF.

    The csv module reads the file and writes it back the same, byte for byte (with LF
    line ends, which awk and cut take as they are: no CR in the last cell); each
    number is its value formatted by format() (.12g, the condition number .6g); the
    solved rows' numbers are the API's for their cycle.
    """
    messages, expected = _scenario(mechanism, n=300, seed=5)
    source = write_bag(tmp_path / 'in', messages)
    table = tmp_path / 'cycles.csv'
    with table.open('w', newline='', encoding='utf-8') as stream:
        replay(source, None, params=read_params_file(params_file), csv_stream=stream)
    text = table.read_bytes().decode('utf-8')
    with table.open(newline='', encoding='utf-8') as stream:
        rows = list(csv.reader(stream))
    again = io.StringIO(newline='')
    csv.writer(again, lineterminator='\n').writerows(rows)
    assert again.getvalue() == text and '\r' not in text
    header, rows = rows[0], rows[1:]
    assert len(rows) == len(expected) and all(len(row) == len(header) == 54 for row in rows)
    assert not any(cell == '-0' for row in rows for cell in row)  # no negative zero
    names = {name: j for j, name in enumerate(header)}
    for row, want in zip(rows, expected):
        if want is None:
            assert row[-1] != 'ok' and set(row[4:-1]) == {''}
            continue
        stamp, lengths, load = want
        assert row[0] == f'{stamp // 10**9}.{stamp % 10**9:09d}' and row[-1] == 'ok'
        for cell in row[1:-2]:
            assert cell == format(float(cell), '.12g')
        assert row[-2] == format(float(row[-2]), '.6g')
        solution = mechanism.solve(lengths, load, platform_wrench_frame='base')
        scale = max(1.0, float(np.abs(solution.revolute).max()))
        got = np.array(row[1:-2], dtype=float)
        np.testing.assert_allclose(got[:3], lengths, atol=1e-11)
        np.testing.assert_allclose(got[3:6], solution.actuator_forces, atol=1e-9 * scale)
        for i in range(3):
            for j, axis in enumerate(('force_u', 'force_v', 'force_w', 'torque_u', 'torque_v',
                                      'torque_w')):
                for joint, values in (('prismatic', solution.prismatic),
                                      ('revolute', solution.revolute)):
                    assert float(row[names[f'limb{i + 1}_{joint}_{axis}']]) == pytest.approx(
                        values[i, j], abs=1e-9 * scale)
                if j < 3:
                    assert float(row[names[f'limb{i + 1}_spherical_{axis}']]) == pytest.approx(
                        solution.spherical[i, j], abs=1e-9 * scale)
        assert float(row[-2]) == pytest.approx(solution.condition_number, rel=1e-5)


def _run_replay(source, output, *extra):
    return subprocess.run([installed_command('rps-force-replay'), str(source), '--output',
                           str(output), *extra], capture_output=True, text=True, timeout=120,
                          check=False)


def test_time_going_backwards_resets_and_is_reported(tmp_path, params_file, mechanism):
    messages, expected = _scenario(mechanism, n=40)
    restarted = messages + [(topic, log + 10**9, msg) for topic, log, msg in messages]
    source = write_bag(tmp_path / 'in', restarted)  # the same recording twice in a row
    run = _run_replay(source, tmp_path / 'out', '--params-file', str(params_file))
    assert run.returncode == 3 and 'time went backwards 1 times' in run.stdout, run.stdout
    topics = read_bag(tmp_path / 'out')
    forces = topics['/actuator_forces']
    assert len(forces) == 2 * sum(e is not None for e in expected)
    last = {s.name.split(': ')[1]: s for s in topics['/diagnostics'][-1][1].status}
    assert {kv.key: kv.value for kv in last['inputs'].values}['time_jumps'] == '1'
    # The second pass computes the same numbers as the first: the reset left nothing behind.
    half = len(forces) // 2
    for (_, first), (_, second) in zip(forces[:half], forces[half:]):
        assert stamp_of(first) == stamp_of(second)
        np.testing.assert_allclose(first.effort, second.effort, atol=1e-12)


@pytest.mark.parametrize('case', ['missing', 'corrupt', 'no_topics', 'wrong_type', 'empty',
                                  'output_exists', 'bad_params',
                                  'not_a_bag'])
def test_bad_input_gives_one_clear_error(tmp_path, params_file, mechanism, case):
    messages, _ = _scenario(mechanism, n=30)
    source = tmp_path / 'in'
    extra = ['--params-file', str(params_file)]
    expected_message = {
        'missing': 'does not exist', 'corrupt': 'cannot be read',
        'no_topics': 'has no /joint_states topic', 'wrong_type':
        '/joint_states in', 'empty': 'has no /joint_states messages',
        'output_exists': 'exists already',
        'bad_params': "parameter 'base_radius'",
        'not_a_bag': 'is a folder without the metadata.yaml of a ROS 2 bag'}[case]
    if case == 'corrupt':
        write_bag(source, messages)
        for db in source.glob('*.db3'):
            db.write_bytes(b'this is not an sqlite database' * 100)
    elif case == 'no_topics':
        write_bag(source, [('/other', 0, joint_state(0, [0.1] * 3))],
                  types={'/other': 'sensor_msgs/msg/JointState'})
    elif case == 'wrong_type':
        write_bag(source, [('/joint_states', 0, wrench(0, [0] * 6))],
                  types={'/joint_states': 'geometry_msgs/msg/WrenchStamped'})
    elif case == 'empty':
        write_bag(source, [])
    elif case == 'output_exists':
        write_bag(source, messages)
        (tmp_path / 'out').mkdir()
    elif case == 'not_a_bag':
        source.mkdir()
        (source / 'notes.txt').write_text('not a bag')
    elif case == 'bad_params':
        write_bag(source, messages)
        bad = tmp_path / 'bad.yaml'
        bad.write_text(PARAMS.replace('base_radius: 0.4', 'base_radius: -0.4'))
        extra = ['--params-file', str(bad)]
    run = _run_replay(source, tmp_path / 'out', *extra)
    assert run.returncode == 2, (run.stdout, run.stderr)
    assert 'Traceback' not in run.stderr
    lines = run.stderr.strip().splitlines()
    assert lines[-1].startswith('ERROR: ') and expected_message in lines[-1], run.stderr
    if case != 'output_exists':
        assert not (tmp_path / 'out').exists()  # never a silently shorter output


def test_topic_names_can_be_changed(tmp_path, params_file, mechanism):
    messages, expected = _scenario(mechanism, n=20)
    renamed = [(('/arm/js' if t == '/joint_states' else '/arm/ft'), log, m)
               for t, log, m in messages]
    source = write_bag(tmp_path / 'in', renamed, types={
        '/arm/js': 'sensor_msgs/msg/JointState', '/arm/ft': 'geometry_msgs/msg/WrenchStamped'})
    run = _run_replay(source, tmp_path / 'out', '--params-file', str(params_file),
                      '--joint-states-topic', '/arm/js', '--platform-wrench-topic', '/arm/ft',
                      '--quiet')
    assert run.returncode == 0, run.stderr
    assert len(read_bag(tmp_path / 'out')['/actuator_forces']) == 20


def test_replay_with_inertia_differentiates_the_lengths(tmp_path, params_file):
    """No velocities in the bag: rates and accelerations by the documented estimator."""
    text = PARAMS + ('    inertia_enabled: true\n    acceleration_filter_time_constant: 0.004\n'
                     '    platform_inertia: [0.05, 0.0, 0.0, 0.05, 0.0, 0.09]\n')
    params = tmp_path / 'inertia.yaml'
    params.write_text(text)
    mechanism = Mechanism.from_params_file(params)
    n, dt, tau = 200, 1e-3, 0.004
    t = np.arange(n) * dt
    poses = mechanism.inverse_kinematics(0.35 + 0.04 * np.sin(20 * t), 15 * t,
                                         0.2 * np.abs(np.sin(10 * t)))
    messages = []
    for k in range(n):
        stamp = T0 + k * MS
        messages.append(('/platform_wrench', stamp, wrench(stamp, [0, 0, -30, 0, 0, 0])))
        messages.append(('/joint_states', stamp, joint_state(stamp, poses.lengths[k] - 0.3)))
    source = write_bag(tmp_path / 'in', messages)
    replay(source, tmp_path / 'out', params=read_params_file(params))
    forces = read_bag(tmp_path / 'out')['/actuator_forces']
    assert len(forces) == n
    rates, accels = np.zeros(3), np.zeros(3)
    moved = 0.0
    for k in range(n):
        if k:
            new_rates = (poses.lengths[k] - poses.lengths[k - 1]) / dt
            accels = accels + dt / (tau + dt) * ((new_rates - rates) / dt - accels)
            rates = new_rates
        mechanism.reset()
        want = mechanism.solve(poses.lengths[k], [0, 0, -30, 0, 0, 0],
                               platform_wrench_frame='base', leg_rates=rates,
                               leg_accelerations=accels)
        np.testing.assert_allclose(forces[k][1].effort, want.actuator_forces, rtol=0, atol=1e-9)
        static = mechanism.solve(poses.lengths[k], [0, 0, -30, 0, 0, 0],
                                 platform_wrench_frame='base')
        moved = max(moved, float(np.abs(want.actuator_forces - static.actuator_forces).max()))
    assert moved > 0.5  # the inertia terms were really there


def test_progress_on_a_terminal_counts_cycles_with_the_rate_and_the_time_left(
        tmp_path, params_file, mechanism):
    """The bar as a user sees it: the command's stderr a terminal (a pseudo-terminal)."""
    import os
    import pty

    messages, _ = _scenario(mechanism, n=600)
    source = write_bag(tmp_path / 'in', messages)
    controller, terminal = pty.openpty()
    try:
        run = subprocess.Popen([installed_command('rps-force-replay'), str(source), '--output',
                                str(tmp_path / 'out'), '--params-file', str(params_file)],
                               stdout=subprocess.DEVNULL, stderr=terminal)
        os.close(terminal)
        shown = b''
        while True:
            try:
                block = os.read(controller, 4096)
            except OSError:  # the command closed its end
                break
            if not block:
                break
            shown += block
        assert run.wait(timeout=120) == 3  # the scenario refuses three cycles
    finally:
        os.close(controller)
    bars = [b for b in shown.decode().split('\r') if b.startswith('replay [')]
    assert bars, shown
    assert bars[-1].split(']')[1].split()[:2] == ['100.0%', '600/600']
    assert 'cycles/s' in bars[-1] and bars[-1].rstrip().endswith('0:00 left')
    done = [int(b.split(']')[1].split()[1].split('/')[0].replace(',', '')) for b in bars]
    assert done == sorted(done) and len(done) >= 2  # it moved on before the end
