"""
``rps-force-replay`` with careless arguments, signals and unexpected topics (issue 9).

Every output is written under a temporary name and moved into place only when the
whole run succeeded, so a refused or stopped run leaves the folder as it found it:
the tests compare the folder's listing (and the input's bytes) before and after.
The expected numbers come from :meth:`Mechanism.solve`, never from an earlier replay.
"""

from __future__ import annotations

import csv
import hashlib
import math
import signal
import subprocess

from bag_helpers import (
    joint_state, MS, read_bag, REPLAY_PARAMS as PARAMS, stamp_of, storage_file, T0, wrench,
    write_bag)
from helpers import installed_command
import numpy as np
import pytest
from rps_force_monitor import Mechanism

GLOBAL_TOPICS = {'/diagnostics', '/tf'}
OUTPUT_TOPICS = {'/actuator_forces', '/platform_pose', '/overload',
                 '/peak_load_fraction'} | GLOBAL_TOPICS | {
    f'/reactions/limb{i}_{joint}' for i in (1, 2, 3)
    for joint in ('revolute', 'prismatic', 'spherical')}


def _messages(mechanism, n, *, wrenches=True, last=None):
    """Cycles at 1 kHz, every one solvable, the wrench 0.2 ms ahead; ``last`` replaces the end."""
    t = np.arange(n) * 1e-3
    poses = mechanism.inverse_kinematics(0.33 + 0.05 * np.sin(3 * t), 2 * t,
                                         0.2 * np.abs(np.sin(5 * t)))
    messages = []
    for k in range(n):
        stamp = T0 + k * MS
        if wrenches:
            messages.append(('/platform_wrench', stamp - MS // 5,
                             wrench(stamp - MS // 5, [3.0, -2.0, -40.0, 0.5, 0.2, 0.1])))
        messages.append(('/joint_states', stamp + MS // 10,
                         joint_state(stamp, poses.lengths[k] - 0.3)))
    if last is not None:
        messages[-1] = (messages[-1][0], messages[-1][1], last)
    return messages, poses.lengths


def _replay(*args, cwd=None):
    return subprocess.run([installed_command('rps-force-replay'), *map(str, args)],
                          capture_output=True, text=True, timeout=120, check=False, cwd=cwd)


def _snapshot(folder):
    """Every path under ``folder`` (hidden ones too) with a digest of each file's bytes."""
    return {str(p.relative_to(folder)): (hashlib.sha256(p.read_bytes()).hexdigest()
                                         if p.is_file() else 'folder')
            for p in sorted(folder.rglob('*'))}


def _one_error(run, *words):
    assert run.returncode == 2, (run.stdout, run.stderr)
    assert 'Traceback' not in run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('ERROR: '), run.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


# Finding 1: `--csv bag_sql/bag_sql.db3` truncated the input bag to 0 bytes.
@pytest.mark.parametrize('option, target', [
    ('--csv', 'in/in.db3'), ('--csv', 'in/cycles.csv'), ('--plot', 'in/forces.png'),
    ('--output', 'in'), ('--output', 'in/out'), ('--output', '.'), ('--csv', 'params.yaml')])
@pytest.mark.parametrize('force', [False, True])
def test_an_output_that_is_an_input_is_refused_and_the_input_kept(
        tmp_path, params_file, mechanism, option, target, force):
    messages, _ = _messages(mechanism, 30)
    write_bag(tmp_path / 'in', messages)
    before = _snapshot(tmp_path)
    args = ['in', '--params-file', 'params.yaml', '--output', 'out', option, target]
    if option == '--output':
        args[3:5] = []
    run = _replay(*args, *(['--force'] if force else []), cwd=tmp_path)
    _one_error(run, option, repr(target), 'input')
    assert _snapshot(tmp_path) == before  # the input untouched, nothing written


def test_the_folder_of_an_input_storage_file_is_the_input(tmp_path, params_file, mechanism):
    messages, _ = _messages(mechanism, 10)
    write_bag(tmp_path / 'in', messages)
    before = _snapshot(tmp_path)
    run = _replay('in/in.db3', '--output', 'in/out', '--params-file', 'params.yaml',
                  cwd=tmp_path)
    _one_error(run, '--output', "'in/out'", 'input')
    assert _snapshot(tmp_path) == before
    run = _replay('in/in.db3', '--output', 'out', '--params-file', 'params.yaml', '--quiet',
                  cwd=tmp_path)  # a storage file is a bag too
    assert run.returncode == 0, run.stderr
    assert len(read_bag(tmp_path / 'out')['/actuator_forces']) == 10


# Finding 1: an existing CSV was overwritten without a word.
def test_an_existing_output_is_kept_unless_force(tmp_path, params_file, mechanism):
    messages, lengths = _messages(mechanism, 20)
    source = write_bag(tmp_path / 'in', messages)
    table = tmp_path / 'cycles.csv'
    table.write_text('precious\n')
    run = _replay(source, '--output', tmp_path / 'out', '--params-file', params_file,
                  '--csv', table)
    _one_error(run, '--csv', 'exists already', '--force')
    assert table.read_text() == 'precious\n' and not (tmp_path / 'out').exists()

    run = _replay(source, '--output', tmp_path / 'out', '--params-file', params_file,
                  '--csv', table, '--force')
    assert run.returncode == 0, run.stderr
    with table.open() as stream:
        rows = list(csv.DictReader(stream))
    want = mechanism.solve(lengths[7], [3.0, -2.0, -40.0, 0.5, 0.2, 0.1],
                           platform_wrench_frame='base')
    assert len(rows) == 20 and rows[7]['status'] == 'ok'
    assert float(rows[7]['limb2_actuator_force_N']) == pytest.approx(
        want.actuator_forces[1], abs=1e-9)
    # --force replaces an earlier output bag too, with this run's numbers.
    (tmp_path / 'other.csv').write_text('x\n')
    again = _replay(source, '--output', tmp_path / 'out', '--params-file', params_file,
                    '--csv', tmp_path / 'other.csv', '--force')
    assert again.returncode == 0, again.stderr
    assert len(read_bag(tmp_path / 'out')['/actuator_forces']) == 20
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith('.')] == []


def test_force_never_replaces_a_folder_that_is_not_a_bag(tmp_path, params_file, mechanism):
    messages, _ = _messages(mechanism, 10)
    source = write_bag(tmp_path / 'in', messages)
    (tmp_path / 'work').mkdir()
    (tmp_path / 'work' / 'thesis.tex').write_text('years of it')
    before = _snapshot(tmp_path)
    run = _replay(source, '--output', tmp_path / 'work', '--params-file', params_file, '--force')
    _one_error(run, '--output', 'not a bag')
    assert _snapshot(tmp_path) == before


# Finding 1: every failed run left an empty (or half-written) CSV behind.
def test_a_run_that_fails_half_way_leaves_no_output(tmp_path, params_file, mechanism):
    # 3000 cycles: the first 2048 are solved and written before the bad last message.
    messages, _ = _messages(mechanism, 3000, last=b'\x00\x07 not CDR')
    source = write_bag(tmp_path / 'in', messages)
    before = _snapshot(tmp_path)
    run = _replay(source, '--output', tmp_path / 'out', '--params-file', params_file,
                  '--csv', tmp_path / 'cycles.csv', '--plot', tmp_path / 'forces.png', '--quiet')
    _one_error(run, 'corrupt')
    assert _snapshot(tmp_path) == before


# Finding 2: `--plot /nonexistent/dir/out.png` failed only after the whole replay, and
# `--plot out.yaml` ended in a traceback; both left the output bag behind.
@pytest.mark.parametrize('extra, words', [
    (['--plot', 'missing/dir/out.png'], ['--plot', 'does not exist']),
    (['--plot', 'out.yaml'], ['--plot', 'unknown format', '.png']),
    (['--plot', 'forces'], ['--plot', 'unknown format']),
    (['--csv', 'cycles.txt'], ['--csv', 'unknown format', '.csv']),
    (['--csv', 'missing/cycles.csv'], ['--csv', 'does not exist']),
    (['--output', 'missing/dir/out'], ['--output', 'does not exist']),
    (['--output', 'twice.csv', '--csv', 'twice.csv'], ['--csv', '--output', 'twice.csv']),
    (['--csv', 'c.csv', '--plot', 'c.csv'], ['--plot', 'unknown format']),
    # A bag is a folder: result.mcap would be a folder holding result.mcap.mcap.
    (['--output', 'result.mcap'], ['--output', 'a bag is a folder', "'result' will hold "
                                   'result.mcap']),
    (['--output', 'result.db3'], ['--output', 'a bag is a folder', 'without .db3']),
])
def test_output_arguments_are_checked_before_the_work(tmp_path, params_file, mechanism, extra,
                                                      words):
    messages, _ = _messages(mechanism, 30)
    write_bag(tmp_path / 'in', messages)
    before = _snapshot(tmp_path)  # a missing folder stays missing: it is never created
    args = ['in', '--params-file', 'params.yaml']
    if '--output' not in extra:
        args += ['--output', 'out']
    run = _replay(*args, *extra, cwd=tmp_path)
    _one_error(run, *words)  # the only line: no progress, the replay never started
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize('suffix, magic', [('.svg', b'<?xml'), ('.pdf', b'%PDF-'),
                                           ('.PNG', b'\x89PNG')])
def test_plot_formats_follow_the_suffix(tmp_path, params_file, mechanism, suffix, magic):
    messages, _ = _messages(mechanism, 30)
    source = write_bag(tmp_path / 'in', messages)
    picture = tmp_path / f'forces{suffix}'
    run = _replay(source, '--output', tmp_path / 'out', '--params-file', params_file,
                  '--plot', picture, '--quiet')
    assert run.returncode == 0, run.stderr
    assert picture.read_bytes().startswith(magic)


# Finding 3: Ctrl-C gave a KeyboardInterrupt traceback and a half-written CSV; SIGTERM a
# half-written bag folder with its .db3-journal, and the rerun refused ("exists already").
@pytest.fixture(scope='module')
def long_bags(tmp_path_factory):
    """Bags long enough that a signal sent at the 50 % progress line lands mid-run."""
    folder = tmp_path_factory.mktemp('long')
    (folder / 'params.yaml').write_text(PARAMS)
    mechanism = Mechanism.from_params_file(folder / 'params.yaml')
    # 6000 cycles: half of them is past the first solved batch of 2048, so the output bag
    # and the CSV are half written when the signal comes.
    messages, _ = _messages(mechanism, 6000)
    return folder, {storage: write_bag(folder / storage, messages, storage=storage)
                    for storage in ('sqlite3', 'mcap')}


@pytest.mark.parametrize('signum, storage', [
    (signal.SIGINT, 'sqlite3'), (signal.SIGTERM, 'sqlite3'), (signal.SIGINT, 'mcap'),
    (signal.SIGTERM, 'mcap')])
def test_a_signal_ends_the_replay_cleanly_with_nothing_left(
        tmp_path, long_bags, signum, storage):
    folder, bags = long_bags
    process = subprocess.Popen(
        [installed_command('rps-force-replay'), str(bags[storage]), '--output',
         str(tmp_path / 'out'), '--params-file', str(folder / 'params.yaml'), '--csv',
         str(tmp_path / 'cycles.csv'), '--plot', str(tmp_path / 'forces.png')],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        seen = []
        for line in process.stderr:
            seen.append(line)
            if line.startswith('replay: 50%'):
                break
        assert seen and seen[-1].startswith('replay: 50%'), seen
        assert any(p.name.startswith('.out.partial') for p in tmp_path.iterdir())
        process.send_signal(signum)
        _, rest = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 128 + signum, rest  # the shell's status for the signal
    assert 'Traceback' not in rest and 'KeyboardInterrupt' not in rest, rest
    assert [line for line in rest.splitlines() if not line.startswith('replay: ')] == [
        f'rps-force-replay: stopped by {signal.Signals(signum).name}; no output written']
    assert list(tmp_path.iterdir()) == []  # no bag, no CSV, no picture, no temporary


# Finding 5: `--joint-states-topic /platform_wrench` (a WrenchStamped topic) exited 0 with 0
# cycles read; `--platform-wrench-topic /nonexistent` exited 3 with 2,000 no_wrench refusals.
@pytest.mark.parametrize('option, topic, carries, expected', [
    ('--joint-states-topic', '/platform_wrench', 'geometry_msgs/msg/WrenchStamped',
     'sensor_msgs/msg/JointState'),
    ('--platform-wrench-topic', '/joint_states', 'sensor_msgs/msg/JointState',
     'geometry_msgs/msg/WrenchStamped')])
def test_a_topic_of_the_wrong_type_is_named(tmp_path, params_file, mechanism, option, topic,
                                            carries, expected):
    messages, _ = _messages(mechanism, 30)
    source = write_bag(tmp_path / 'in', messages)
    run = _replay(source, '--output', tmp_path / 'out', '--params-file', params_file,
                  option, topic)
    _one_error(run, topic, carries, expected, option)
    assert not (tmp_path / 'out').exists()


def test_a_missing_wrench_topic_is_named(tmp_path, params_file, mechanism):
    messages, _ = _messages(mechanism, 30)
    source = write_bag(tmp_path / 'in', messages)
    run = _replay(source, '--output', tmp_path / 'out', '--params-file', params_file,
                  '--platform-wrench-topic', '/nonexistent')
    _one_error(run, '/nonexistent', '--platform-wrench-topic', 'platform_wrench_required')
    assert not (tmp_path / 'out').exists()


def test_a_missing_wrench_topic_is_fine_when_not_required(tmp_path, mechanism):
    params = tmp_path / 'gravity.yaml'
    params.write_text(PARAMS + '    platform_wrench_required: false\n')
    messages, lengths = _messages(mechanism, 40, wrenches=False)
    source = write_bag(tmp_path / 'in', messages, types={'/joint_states': 'sensor_msgs/msg/'
                                                                          'JointState'})
    run = _replay(source, '--output', tmp_path / 'out', '--params-file', params)
    assert run.returncode == 0, run.stderr
    assert 'no /platform_wrench topic in the bag: solved with gravity alone' in run.stdout
    assert 'cycles read 40, solved 40, refused 0' in run.stdout
    forces = read_bag(tmp_path / 'out')['/actuator_forces']
    assert len(forces) == 40
    for k in (0, 17, 39):
        want = mechanism.solve(lengths[k])  # gravity on the masses, no platform wrench
        assert stamp_of(forces[k][1]) == T0 + k * MS
        np.testing.assert_allclose(forces[k][1].effort, want.actuator_forces, rtol=0, atol=1e-9)
    assert math.isfinite(forces[0][1].effort[0]) and abs(forces[0][1].effort[0]) > 1.0


# Finding 6: `--namespace robot1` wrote relative topic names.
@pytest.mark.parametrize('namespace', ['robot1', '/robot1/', 'robot1/'])
def test_a_relative_namespace_is_made_absolute(tmp_path, params_file, mechanism, namespace):
    messages, _ = _messages(mechanism, 30)
    source = write_bag(tmp_path / 'in', messages)
    run = _replay(source, '--output', tmp_path / 'out', '--params-file', params_file,
                  '--namespace', namespace, '--quiet')
    assert run.returncode == 0, run.stderr
    topics = read_bag(tmp_path / 'out')
    assert set(topics) == {t if t in GLOBAL_TOPICS else '/robot1' + t for t in OUTPUT_TOPICS}
    names = {s.name for _, m in topics['/diagnostics'] for s in m.status}
    assert names and all(n.startswith('/robot1/rps_force_monitor: ') for n in names), names
    assert storage_file(tmp_path / 'out').suffix == '.db3'
