"""
``rps-bag-play`` and ``rps-bag-record`` run as a user runs them, beside a real monitor.

Every command is the installed console script in a process of its own, over DDS on
this host (conftest.py); the bags are written and read with rosbags. The expected
numbers come from :meth:`Mechanism.solve` or from the bags the tests wrote, never
from an earlier run of the tools.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import time
import zlib

from bag_helpers import (
    joint_state, output_values, read_bag, stamp_of, STORE, T, wrench, write_bag)
from helpers import installed_command, params_yaml, pip_only
import numpy as np
import pytest
from ros_helpers import MonitorProcess, OUTPUTS, Probe, unique_namespace
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rps_force_monitor import Mechanism

MS = 1_000_000
T0 = 9 * 10**12
JOINT_STATE = 'sensor_msgs/msg/JointState'
WRENCH = 'geometry_msgs/msg/WrenchStamped'
STRING = 'std_msgs/msg/String'


def _params(tmp_path: Path, inertia: bool) -> Path:
    path = tmp_path / 'params.yaml'
    path.write_text(params_yaml(platform_mass=1.5, link_t_mass=[0.4],
                                platform_inertia=[0.04, 0.0, 0.0, 0.04, 0.0, 0.07],
                                inertia_enabled=inertia, wrench_timeout=0.02,
                                diagnostics_period=0.2))
    return path


def _session(mechanism, namespace: str, n: int, seed: int, period_ms: int = 5):
    """
    Cycles every ``period_ms``, each wrench half a period ahead of its joint_states.

    The wrenches are in the base frame. Returns the bag's messages and, by cycle
    stamp, the lengths and wrench sent.
    """
    t = np.arange(n) * period_ms * 1e-3
    poses = mechanism.inverse_kinematics(0.34 + 0.04 * np.sin(2 * t), 1.5 * t,
                                         0.15 * np.abs(np.sin(3 * t)))
    rng = np.random.default_rng(seed)
    messages, sent = [], {}
    lead = period_ms * MS // 2
    for k in range(n):
        stamp = T0 + k * period_ms * MS
        values = rng.normal(0, [10, 10, 30, 1, 1, 1])
        messages.append((f'{namespace}/platform_wrench', stamp - lead,
                         wrench(stamp - lead, values)))
        messages.append((f'{namespace}/joint_states', stamp,
                         joint_state(stamp, poses.lengths[k])))
        sent[stamp] = (poses.lengths[k], values)
    return messages, sent


def _input_bag(path: Path, messages, namespace: str) -> Path:
    return write_bag(path, messages, types={f'{namespace}/joint_states': JOINT_STATE,
                                            f'{namespace}/platform_wrench': WRENCH})


def _wait_for_monitor(namespace: str) -> None:
    """Wait until the monitor's subscriptions and publishers are in the graph."""
    probe = Probe(namespace)
    try:
        probe.wait_for_monitor()
    finally:
        probe.close()


def _start(command: str, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    return subprocess.Popen([installed_command(command), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _run(command: str, *args: str, env: dict[str, str] | None = None,
         timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([installed_command(command), *args], capture_output=True, text=True,
                          timeout=timeout, check=False, env=env)


def _stop(process: subprocess.Popen, signum: int = signal.SIGINT) -> tuple[str, str]:
    process.send_signal(signum)
    return process.communicate(timeout=30)


def _recording(recorder: subprocess.Popen) -> None:
    line = recorder.stdout.readline()
    assert line.startswith('rps-bag-record: recording'), line + recorder.stderr.read()


def _leftovers(folder: Path) -> list[str]:
    """Name what a clean run never leaves: journals, staging folders."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob('*')
                  if p.name.endswith('-journal') or '.partial-' in p.name)


# --- rps-bag-record -------------------------------------------------------------------


def _played_into_a_monitor(tmp_path, namespace: str, bag_namespace: str, record_as: str,
                           *play_args: str, seed: int):
    """
    Play a session bag (its topics in ``bag_namespace``) into a monitor in ``namespace``.

    ``rps-bag-record --namespace record_as`` records the monitor's outputs meanwhile.
    Returns the mechanism, what was sent by stamp, the play's run and the recorded bag.
    """
    params = _params(tmp_path, inertia=False)
    mechanism = Mechanism.from_params_file(params)
    messages, sent = _session(mechanism, bag_namespace, 40, seed=seed)
    source = _input_bag(tmp_path / 'in', messages, bag_namespace)
    monitor = MonitorProcess(params, namespace)
    recorder = _start('rps-bag-record', str(tmp_path / 'live'), '--namespace', record_as)
    try:
        _wait_for_monitor(namespace)
        _recording(recorder)
        play = _run('rps-bag-play', str(source), *play_args)
        assert play.returncode == 0, play.stderr
        time.sleep(1.0)
    finally:
        out, err = _stop(recorder)
        code, _, monitor_err = monitor.stop()
    assert recorder.returncode == 0, err
    assert code == 0, monitor_err
    return mechanism, sent, play, read_bag(tmp_path / 'live')


def _check_forces(mechanism, sent, forces) -> None:
    """Most cycles came back, each with the API's actuator forces for what was sent."""
    assert len(forces) >= len(sent) // 2
    for message in forces:
        lengths, values = sent[stamp_of(message)]
        expected = mechanism.solve(lengths, values, platform_wrench_frame='base')
        np.testing.assert_allclose(message.position, lengths, rtol=0, atol=1e-12)
        np.testing.assert_allclose(message.effort, expected.actuator_forces, rtol=0, atol=1e-9)


def test_record_takes_a_namespace_without_its_leading_slash(tmp_path):
    namespace = unique_namespace('relns')
    mechanism, sent, _, recorded = _played_into_a_monitor(
        tmp_path, namespace, namespace, namespace.lstrip('/'), seed=4)
    for topic in OUTPUTS:
        assert recorded.get(f'{namespace}/{topic}'), (topic, sorted(recorded))
    _check_forces(mechanism, sent, [m for _, m in recorded[f'{namespace}/actuator_forces']])


def test_play_puts_a_root_bag_in_the_monitors_namespace(tmp_path):
    """A bag of /joint_states and /platform_wrench, played with --namespace into /NS."""
    namespace = unique_namespace('playns')
    mechanism, sent, play, recorded = _played_into_a_monitor(
        tmp_path, namespace, '', namespace, '--namespace', namespace.lstrip('/'), seed=6)
    # The monitor's subscriptions were found in the namespace before the play began.
    assert 'every topic has' in play.stderr and 'playing anyway' not in play.stderr, play.stderr
    _check_forces(mechanism, sent, [m for _, m in recorded[f'{namespace}/actuator_forces']])
    bad = _run('rps-bag-play', str(tmp_path / 'in'), '--namespace', 'not a namespace',
               '--wait-for-subscribers', '0')
    assert bad.returncode == 2 and bad.stderr.startswith("ERROR: --namespace '/not a namespace'")


@pytest.mark.parametrize('monitor_running', [False, True], ids=['no-monitor', 'unfed-monitor'])
def test_record_fails_when_none_of_its_topics_had_a_message(tmp_path, monitor_running):
    namespace = unique_namespace('none')
    monitor = MonitorProcess(_params(tmp_path, False), namespace) if monitor_running else None
    try:
        if monitor is not None:
            _wait_for_monitor(namespace)
        # The unfed monitor publishes /diagnostics every 0.2 s: that alone does not count.
        run = _run('rps-bag-record', str(tmp_path / 'out'), '--namespace', namespace,
                   '--duration', '1.5')
    finally:
        if monitor is not None:
            monitor.stop()
    assert run.returncode == 1, run.stdout + run.stderr
    errors = [line for line in run.stderr.splitlines() if line.startswith('ERROR:')]
    assert len(errors) == 1, run.stderr
    for topic in OUTPUTS:
        assert f'{namespace}/{topic}' in errors[0]
    assert 'Traceback' not in run.stderr
    assert not (tmp_path / 'out').exists() and _leftovers(tmp_path) == []


def test_record_inputs_so_that_the_session_replays_to_the_live_outputs(tmp_path):
    params = _params(tmp_path, inertia=True)
    mechanism = Mechanism.from_params_file(params)
    namespace = unique_namespace('inputs')
    # 100 Hz: the monitor hears its inputs best effort, and the comparison needs it to
    # lose none on a loaded machine (the recorder may hear one the monitor lost).
    n = 150
    messages, sent = _session(mechanism, namespace, n, seed=11, period_ms=10)
    source = _input_bag(tmp_path / 'in', messages, namespace)
    monitor = MonitorProcess(params, namespace)
    recorder = _start('rps-bag-record', str(tmp_path / 'live'), '--namespace', namespace,
                      '--inputs')
    try:
        _wait_for_monitor(namespace)
        _recording(recorder)
        # Both the monitor and the recorder listen to the inputs: wait for the two.
        play = _run('rps-bag-play', str(source), '--subscribers', '2')
        assert play.returncode == 0, play.stderr
        assert 'every topic has 2 subscribers' in play.stderr
        time.sleep(1.0)
    finally:
        out, err = _stop(recorder)
        code, _, monitor_err = monitor.stop()
    assert recorder.returncode == 0, err
    assert code == 0, monitor_err
    live = read_bag(tmp_path / 'live')
    # The inputs as sent, each once.
    assert [stamp_of(m) for _, m in live[f'{namespace}/joint_states']] == sorted(sent)
    assert len(live[f'{namespace}/platform_wrench']) == n

    replay = _run('rps-force-replay', str(tmp_path / 'live'), '--output',
                  str(tmp_path / 'offline'), '--params-file', str(params),
                  '--joint-states-topic', f'{namespace}/joint_states',
                  '--platform-wrench-topic', f'{namespace}/platform_wrench',
                  '--namespace', namespace, '--quiet')
    assert replay.returncode == 0, replay.stderr
    offline = read_bag(tmp_path / 'offline')
    for topic in OUTPUTS:
        name = f'{namespace}/{topic}'
        recorded = [m for _, m in live[name]]
        replayed = [m for _, m in offline[name]]
        assert [stamp_of(m) for m in recorded] == [stamp_of(m) for m in replayed], topic
        assert len(recorded) == n, topic
        for a, b in zip(recorded, replayed):
            np.testing.assert_allclose(output_values(a), output_values(b), rtol=0, atol=1e-9,
                                       err_msg=topic)


def _strings(topic: str, n: int, period_ms: int = 10):
    return [(topic, T0 + k * period_ms * MS, T[STRING](data=f'message {k}')) for k in range(n)]


def _string_bag(path: Path, topic: str, n: int) -> Path:
    return write_bag(path, _strings(topic, n), types={topic: STRING})


def test_record_named_topics_with_their_types_from_the_graph(tmp_path):
    namespace = unique_namespace('named')
    source = write_bag(tmp_path / 'in', _strings(f'{namespace}/chatter', 50)
                       + _strings('/other_chatter_' + namespace[1:], 50),
                       types={f'{namespace}/chatter': STRING,
                              '/other_chatter_' + namespace[1:]: STRING})
    # A relative name is in the namespace; an absolute one is taken as it is.
    recorder = _start('rps-bag-record', str(tmp_path / 'rec'), '--namespace', namespace,
                      '--topics', 'chatter', '/other_chatter_' + namespace[1:])
    try:
        _recording(recorder)
        play = _run('rps-bag-play', str(source), '--wait-for-subscribers', '20')
        assert play.returncode == 0, play.stderr
        time.sleep(0.5)
    finally:
        out, err = _stop(recorder)
    assert recorder.returncode == 0, err
    with Reader(tmp_path / 'rec') as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    assert types[f'{namespace}/chatter'] == STRING
    assert types['/other_chatter_' + namespace[1:]] == STRING
    recorded = read_bag(tmp_path / 'rec')
    for topic in (f'{namespace}/chatter', '/other_chatter_' + namespace[1:]):
        assert [m.data for _, m in recorded[topic]] == [f'message {k}' for k in range(50)]
    assert 'WARNING' in err and f'{namespace}/actuator_forces' in err  # no monitor here


@pytest.mark.parametrize('signum, storage, force', [(signal.SIGINT, 'sqlite3', False),
                                                    (signal.SIGTERM, 'mcap', True)],
                         ids=['SIGINT-sqlite3', 'SIGTERM-mcap-force-lz4'])
def test_record_stops_on_a_signal_with_its_bag_closed_and_kept(tmp_path, signum, storage,
                                                               force):
    namespace = unique_namespace('sig')
    n = 1000  # 2 s at 500 Hz: the signal comes while messages arrive
    played = [(f'{namespace}/actuator_forces', T0 + k * 2 * MS,
               joint_state(T0 + k * 2 * MS, [0.3, 0.31, 0.32 + k * 1e-6])) for k in range(n)]
    source = write_bag(tmp_path / 'in', played,
                       types={f'{namespace}/actuator_forces': JOINT_STATE})
    output = tmp_path / 'rec'
    if force:  # an older recording, replaced only by a recording that succeeded
        _string_bag(output, '/old', 3)
    recorder = _start('rps-bag-record', str(output), '--namespace', namespace,
                      '--storage', storage, *(['--force'] if force else []),
                      *(['--compression', 'lz4'] if storage == 'mcap' else []))
    player = None
    try:
        _recording(recorder)
        assert _leftovers(tmp_path) != []  # written in its staging folder
        if not force:
            assert not output.exists()  # nothing under the final name before it is done
        player = _start('rps-bag-play', str(source), '--wait-for-subscribers', '20')
        assert player.stdout.readline().startswith('rps-bag-play: playing')
        time.sleep(1.0)
    finally:
        out, err = _stop(recorder, signum)
        if player is not None:
            player.communicate(timeout=30)
    assert recorder.returncode == 0, err
    assert 'Traceback' not in err and 'ERROR' not in err, err
    assert _leftovers(tmp_path) == []
    data_suffix = '.db3' if storage == 'sqlite3' else '.mcap'
    assert {p.suffix for p in output.iterdir()} == {'.yaml', data_suffix}
    if storage == 'mcap':  # closed with every chunk's CRC, which the mcap library checks
        import lz4.frame
        Chunk = pip_only('mcap.records').Chunk
        StreamReader = pip_only('mcap.stream_reader').StreamReader
        with (output / f'{output.name}.mcap').open('rb') as stream:
            chunks = [r for r in StreamReader(stream, emit_chunks=True, validate_crcs=True).records
                      if isinstance(r, Chunk)]
        assert chunks and {c.compression for c in chunks} == {'lz4'}
        assert all(c.uncompressed_crc == zlib.crc32(lz4.frame.decompress(c.data)) != 0
                   for c in chunks)
    with Reader(output) as reader:
        connections = {c.topic: c for c in reader.connections}
        assert '/old' not in connections
        got = [(c.topic, STORE.deserialize_cdr(raw, c.msgtype))
               for c, _, raw in reader.messages()]
        assert reader.message_count == len(got) > 0
        assert connections[f'{namespace}/actuator_forces'].msgcount == len(got)
    # A contiguous run of what was played, in order, each message intact.
    first = (stamp_of(got[0][1]) - T0) // (2 * MS)
    for k, (topic, message) in enumerate(got, start=first):
        assert topic == f'{namespace}/actuator_forces'
        assert stamp_of(message) == played[k][1]
        np.testing.assert_array_equal(message.position, played[k][2].position)
    assert f'wrote {len(got)} messages' in out


def test_record_refuses_an_output_before_it_starts(tmp_path):
    missing = _run('rps-bag-record', str(tmp_path / 'no' / 'such' / 'bag'))
    assert missing.returncode == 2 and missing.stdout == ''
    assert missing.stderr.startswith('ERROR:') and str(tmp_path / 'no' / 'such') in missing.stderr
    assert len(missing.stderr.splitlines()) == 1, missing.stderr

    named = _run('rps-bag-record', str(tmp_path / 'out.mcap'))  # a bag is a folder
    assert named.returncode == 2 and 'a bag is a folder' in named.stderr, named.stderr
    assert len(named.stderr.splitlines()) == 1 and not (tmp_path / 'out.mcap').exists()

    existing = _string_bag(tmp_path / 'old', '/old', 3)
    refused = _run('rps-bag-record', str(existing))
    assert refused.returncode == 2 and refused.stdout == ''
    assert refused.stderr.startswith('ERROR:') and '--force' in refused.stderr

    # --force, but the run records nothing: the old bag stays as it was.
    failed = _run('rps-bag-record', str(existing), '--force', '--namespace',
                  unique_namespace('nobody'), '--duration', '0.5')
    assert failed.returncode == 1, failed.stderr
    assert [m.data for _, m in read_bag(existing)['/old']] == [f'message {k}' for k in range(3)]
    assert _leftovers(tmp_path) == []


# --- rps-bag-play ---------------------------------------------------------------------


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_play_ends_cleanly_on_a_signal(tmp_path, signum):
    source = _string_bag(tmp_path / 'in', unique_namespace('play') + '/chatter', 1000)
    player = _start('rps-bag-play', str(source), '--wait-for-subscribers', '0')
    line = player.stdout.readline()
    assert line.startswith('rps-bag-play: playing 1000 messages'), line + player.stderr.read()
    time.sleep(0.5)
    out, err = _stop(player, signum)
    assert player.returncode == 128 + signum, err
    assert 'Traceback' not in err
    assert err.strip().splitlines()[-1].startswith(
        f'rps-bag-play: stopped by {signal.Signals(signum).name} after ')


def test_play_says_what_it_waits_for(tmp_path):
    topic = unique_namespace('wait') + '/chatter'
    source = _string_bag(tmp_path / 'in', topic, 5)
    play = _run('rps-bag-play', str(source), '--wait-for-subscribers', '1.5')
    assert play.returncode == 0, play.stderr
    lines = play.stderr.splitlines()
    assert len(lines) == 2, play.stderr
    assert topic in lines[0] and '1.5 s' in lines[0]
    assert topic in lines[1] and 'playing anyway' in lines[1] and 'still no' in lines[1]
    assert 'published 5 messages on 1 topics' in play.stdout


def _corrupt(tmp_path: Path, storage: str, how: str) -> Path:
    topic = '/corrupt/joint_states'
    messages = [(topic, T0 + k * MS, joint_state(T0 + k * MS, [0.3, 0.3, 0.3]))
                for k in range(3000)]
    if how == 'missing':
        return tmp_path / 'no_such_bag'
    if how == 'undecodable':  # a readable bag whose 11th message is no JointState
        with Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.SQLITE3) as out:
            connection = out.add_connection(topic, JOINT_STATE, typestore=STORE)
            for k, (_, log_time, message) in enumerate(messages[:20]):
                raw = STORE.serialize_cdr(message, JOINT_STATE)
                out.write(connection, log_time, raw[:30] if k == 10 else raw)
        return tmp_path / 'bag'
    bag = write_bag(tmp_path / 'bag', messages, storage=storage, types={topic: JOINT_STATE})
    if how == 'no-metadata':
        (bag / 'metadata.yaml').unlink()
        return bag
    data_file = next(p for p in bag.iterdir() if p.suffix != '.yaml')
    data = data_file.read_bytes()
    kind, fraction = how.split('-')
    offset = int(len(data) * float(fraction))
    if kind == 'truncated':
        data = data[:offset]
    else:  # 4 KB zeroed
        data = data[:offset] + bytes(4096) + data[offset + 4096:]
    data_file.write_bytes(data)
    return bag


@pytest.mark.parametrize('storage, how', [
    ('sqlite3', 'missing'), ('sqlite3', 'no-metadata'), ('sqlite3', 'undecodable'),
    ('sqlite3', 'truncated-0.1'), ('sqlite3', 'truncated-0.6'), ('sqlite3', 'zeroed-0.5'),
    ('mcap', 'truncated-0.05'), ('mcap', 'truncated-0.6'), ('mcap', 'zeroed-0.3'),
    ('mcap', 'zeroed-0.9')])
def test_play_refuses_a_corrupt_or_missing_bag_in_one_line(tmp_path, storage, how):
    bag = _corrupt(tmp_path, storage, how)
    play = _run('rps-bag-play', str(bag), '--wait-for-subscribers', '0', '--rate', '100')
    assert play.returncode == 2, play.stdout + play.stderr
    errors = [line for line in play.stderr.splitlines() if line.startswith('ERROR:')]
    assert len(errors) == 1 and str(bag) in errors[0], play.stderr
    assert 'Traceback' not in play.stderr


def _chatter_bag(tmp_path: Path, namespace: str) -> Path:
    topic = f'{namespace}/actuator_forces'
    return write_bag(tmp_path / 'in', [(topic, T0 + k * 10 * MS, joint_state(
        T0 + k * 10 * MS, [0.3, 0.3, 0.3])) for k in range(50)], types={topic: JOINT_STATE})


@pytest.mark.parametrize('side', ['player', 'recorder'])
def test_a_users_discovery_range_is_left_alone(tmp_path, side):
    # OFF discovers nobody, not even on this host: the side that keeps it hears nothing.
    namespace = unique_namespace('range')
    source = _chatter_bag(tmp_path, namespace)
    off = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='OFF')
    recorder = _start('rps-bag-record', str(tmp_path / 'rec'), '--namespace', namespace,
                      env=off if side == 'recorder' else None)
    try:
        _recording(recorder)
        play = _run('rps-bag-play', str(source), '--wait-for-subscribers', '2',
                    env=off if side == 'player' else None)
        time.sleep(0.5)
    finally:
        out, err = _stop(recorder)
    assert play.returncode == 0, play.stderr
    assert recorder.returncode == 1, out + err
    assert f'{namespace}/actuator_forces' in play.stderr.splitlines()[-1]
    assert 'playing anyway' in play.stderr.splitlines()[-1]
    assert not (tmp_path / 'rec').exists()


@pytest.mark.parametrize('command, options', [
    ('rps-bag-play', ['--rate', '--topics', '--clock', '--wait-for-subscribers',
                      '--subscribers', '--namespace']),
    ('rps-bag-record', ['--namespace', '--inputs', '--topics', '--storage', '--compression',
                        '--duration', '--force'])])
def test_help(command, options):
    run = _run(command, '--help')
    assert run.returncode == 0 and run.stderr == ''
    assert run.stdout.startswith(f'usage: {command}')
    for option in options:
        assert option in run.stdout
    assert 'Exit status' in run.stdout and 'SIGINT' in run.stdout
