"""
An unfinished bag (its recorder died) replays its intact part (issue 26 item 5).

Bags of 4,500 cycles, in each storage and as an mcap of zstd chunks (rosbags closes a
chunk at 1 MiB: these have two), are cut at five offsets each: in the first chunk, at
its end, in the last one, at the end of the data and in the summary (mcap); through the
file (sqlite3). Each cut bag's replay must give, line for line, the cycles of the same
prefix of the whole bag's replay (its CSV), exit 3 and one WARNING line saying how many
messages and seconds were read. A bag damaged in its middle still gives one ERROR line.
"""

from __future__ import annotations

import contextlib
import io
import re
import shutil
import subprocess

from bag_helpers import damage, joint_state, MS, storage_file, T0, wrench, write_bag
from helpers import installed_command, params_yaml
import pytest
from rps_force_monitor.bag.motion import read_motion
from rps_force_monitor.bag.salvage import MAGIC
from rps_force_monitor.cli.replay import main
from rps_force_monitor.params.file import read_params_files

PARAMS = params_yaml(length_offsets=[0.3, 0.3, 0.3], wrench_timeout=0.005)
CYCLES = 4500
WARNING = re.compile(r"^WARNING: input bag '.*' is unfinished \((.*)\): read its intact part, "
                     r'(\d+) messages of the topics replayed, ([\d.]+) s of the bag$')


def _messages(n):
    messages = []
    for k in range(n):
        stamp = T0 + k * MS
        lift = 0.01 * (k % 100) / 100
        messages.append(('/platform_wrench', stamp, wrench(stamp, [1.0, 2.0, -30.0 - k % 7,
                                                                   0, 0, 0.1])))
        messages.append(('/joint_states', stamp, joint_state(
            stamp, [0.064 + lift, 0.07, 0.06], efforts=[10.0 + lift, 11.0, 12.0])))
    return messages


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Write the whole bags and replay them: each bag and its CSV lines, by kind."""
    folder = tmp_path_factory.mktemp('salvage')
    (folder / 'params.yaml').write_text(PARAMS)
    found = {}
    for kind in ('mcap', 'mcap-zstd', 'sqlite3'):
        bag = write_bag(folder / kind, _messages(CYCLES), storage=kind.split('-')[0],
                        zstd_chunks=kind == 'mcap-zstd')
        status, stderr, lines = _replay(folder, bag)
        assert status == 0 and not stderr, stderr
        assert len(lines) == CYCLES + 1
        found[kind] = bag, lines
    return folder, found


def _replay(folder, bag):
    """Replay a bag in process; return its exit status, stderr and CSV lines."""
    work = folder / 'work'
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = main([str(bag), '--output', str(work / 'out'), '--csv', str(work / 'c.csv'),
                       '--params-file', str(folder / 'params.yaml'), '--quiet'])
    csv = work / 'c.csv'
    return status, err.getvalue(), csv.read_text().splitlines() if csv.exists() else []


def _chunks(data):
    """Return (start, end) of every top-level chunk record of an mcap, and the DataEnd's start."""
    at, chunks = 8, []
    while data[at] != 0x0F:
        length = int.from_bytes(data[at + 1:at + 9], 'little')
        if data[at] == 0x06:
            chunks.append((at, at + 9 + length))
        at += 9 + length
    return chunks, at


def _cuts(kind, data):
    if kind == 'sqlite3':
        return {f'{f:.0%}': int(len(data) * f) for f in (0.3, 0.5, 0.7, 0.9, 0.99)}
    chunks, data_end = _chunks(data)
    assert len(chunks) == 2, chunks
    (first, first_end), (second, second_end) = chunks
    # Far into it: a zstd chunk decompresses a block (128 kB of records) at a time.
    return {'in the first chunk': (first + first_end) // 2, 'after the first chunk': first_end,
            'in the last chunk': second + (second_end - second) * 4 // 5,
            'at the end of the data': data_end,
            'in the summary': (data_end + len(data)) // 2}


@pytest.mark.parametrize('kind', ['mcap', 'mcap-zstd', 'sqlite3'])
def test_a_bag_cut_short_replays_its_intact_prefix(bags, kind):
    folder, found = bags
    bag, whole = found[kind]
    data = storage_file(bag).read_bytes()
    read = {}
    for where, offset in _cuts(kind, data).items():
        cut = folder / 'cut'
        shutil.rmtree(cut, ignore_errors=True)
        shutil.copytree(bag, cut)
        storage_file(cut).write_bytes(damage(data, 'truncate', offset))
        status, stderr, lines = _replay(folder, cut)
        assert status == 3, (where, stderr)
        (line,) = stderr.splitlines()
        match = WARNING.match(line)
        assert match, (where, line)
        assert 1 < len(lines) <= len(whole), where
        assert lines == whole[:len(lines)], where  # the same cycles, to the digit
        messages, seconds = int(match[2]), float(match[3])
        cycles = len(lines) - 1
        # Every joint_states read is a cycle; the wrenches interleave with them.
        assert messages in (2 * cycles - 1, 2 * cycles, 2 * cycles + 1), (where, line)
        assert seconds == pytest.approx((cycles - 1) * 1e-3, abs=1.5e-3), (where, line)
        read[where] = cycles
    if kind != 'sqlite3':
        assert read['at the end of the data'] == read['in the summary'] == CYCLES
        # The cut chunk's own messages are salvaged, as far as its bytes go.
        assert 0 < read['in the first chunk'] < read['after the first chunk'] < \
            read['in the last chunk'] < CYCLES, read
    else:
        assert list(read.values()) == sorted(read.values()), read


@pytest.mark.parametrize('kind', ['mcap', 'sqlite3'])
def test_a_bag_damaged_in_its_middle_is_still_one_error(bags, kind):
    folder, found = bags
    bag, _ = found[kind]
    data = storage_file(bag).read_bytes()
    cut = folder / 'middle'
    shutil.rmtree(cut, ignore_errors=True)
    shutil.copytree(bag, cut)
    storage_file(cut).write_bytes(damage(data, 'zero', len(data) // 2, 4096))
    assert data.endswith(MAGIC) or kind == 'sqlite3'
    status, stderr, _ = _replay(folder, cut)
    assert status == 2, stderr
    (line,) = stderr.splitlines()
    assert line.startswith('ERROR: input bag '), line


@pytest.mark.parametrize('kind, damage_at', [
    ('mcap-zstd', 'a byte of the first chunk flipped'),
    ('mcap', "the first chunk's opcode made a message index's"),
    ('mcap', "the first chunk's length off by one bit"),
    ('sqlite3', 'a page of the middle zeroed')])
def test_a_cut_bag_damaged_before_its_cut_is_one_error(bags, kind, damage_at):
    """Cut as a recorder leaves it, and damaged earlier: refused, not taken for a prefix."""
    folder, found = bags
    bag, _ = found[kind]
    data = bytearray(storage_file(bag).read_bytes())
    if kind == 'sqlite3':
        page = 4096
        data[len(data) // 3 // page * page:len(data) // 3 // page * page + page] = bytes(page)
        cut_at = int(len(data) * 0.9)
    else:
        (first, first_end), (second, second_end) = _chunks(bytes(data))[0]
        if damage_at.startswith('a byte'):
            data[(first + first_end) // 2] ^= 0xFF
        elif 'opcode' in damage_at:
            data[first] = 0x07
        else:
            data[first + 4] ^= 0x01  # the length's fourth byte: 16 MiB longer
        cut_at = second + (second_end - second) * 4 // 5
    cut = folder / 'damaged'
    shutil.rmtree(cut, ignore_errors=True)
    shutil.copytree(bag, cut)
    storage_file(cut).write_bytes(bytes(data[:cut_at]))
    status, stderr, _ = _replay(folder, cut)
    assert status == 2, (damage_at, stderr)
    (line,) = stderr.splitlines()
    assert line.startswith('ERROR: input bag ') and 'Traceback' not in stderr, line


def test_the_command_salvages_a_bare_mcap_file_its_recorder_left(bags, tmp_path):
    """As a user meets it: the recorder's .mcap alone, no metadata.yaml, cut in a chunk."""
    folder, found = bags
    bag, whole = found['mcap-zstd']
    data = storage_file(bag).read_bytes()
    crashed = tmp_path / 'recording_0.mcap'
    crashed.write_bytes(data[:int(len(data) * 0.6)])
    run = subprocess.run([installed_command('rps-force-replay'), str(crashed), '--output',
                          str(tmp_path / 'out'), '--csv', str(tmp_path / 'cycles.csv'),
                          '--params-file', str(folder / 'params.yaml')],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 3, run.stderr
    assert 'Traceback' not in run.stderr
    warnings = [line for line in run.stderr.splitlines() if line.startswith('WARNING: ')]
    assert len(warnings) == 1 and WARNING.match(warnings[0]), run.stderr
    lines = (tmp_path / 'cycles.csv').read_text().splitlines()
    assert 1 < len(lines) < len(whole) and lines == whole[:len(lines)]
    assert (tmp_path / 'out' / 'metadata.yaml').is_file()


def test_the_identification_reads_an_unfinished_bag_and_says_so(bags, tmp_path):
    folder, found = bags
    bag, _ = found['sqlite3']
    shutil.copytree(bag, tmp_path / 'cut')
    data = storage_file(bag).read_bytes()
    storage_file(tmp_path / 'cut').write_bytes(data[:len(data) // 2])
    params = read_params_files([folder / 'params.yaml'])
    notes = []
    samples, _ = read_motion([tmp_path / 'cut'], params, warn=notes.append)
    (note,) = notes
    assert 'is unfinished' in note
    whole, _ = read_motion([bag], params)
    assert 0 < len(samples) < len(whole)
    assert (samples.efforts == whole.efforts[:len(samples)]).all()
