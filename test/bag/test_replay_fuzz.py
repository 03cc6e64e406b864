"""
A corrupt bag never ends in a traceback (issue 9): truncated, zeroed and flipped bytes.

Small bags of both storages are damaged at many seeded offsets and replayed. A case
may end in exactly two ways: exit 2 with one ``ERROR:`` line and nothing written, or
exit 0 / 3 with a complete output, because sqlite3 keeps no checksums and rosbags
writes mcap chunks without a CRC: damage inside a number reads as another number.
Most cases call ``main()`` in-process (a process per case would take minutes); a few
run the installed command.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import sqlite3
import subprocess
import zlib

from bag_helpers import damage, joint_state, MS, storage_file, T0, wrench, write_bag
from helpers import installed_command, params_yaml, pip_only
import numpy as np
import pytest
from rps_force_monitor.cli.replay import main

PARAMS = params_yaml(length_offsets=[0.3, 0.3, 0.3], wrench_timeout=0.005, diagnostics_period=0.01)
STORAGES = ('sqlite3', 'mcap')


def _messages(n):
    messages = []
    for k in range(n):
        stamp = T0 + k * MS
        messages.append(('/platform_wrench', stamp, wrench(stamp, [1.0, 2.0, -30.0, 0, 0, 0.1])))
        messages.append(('/joint_states', stamp, joint_state(stamp, [0.064, 0.07, 0.06])))
    return messages


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Write a 12-cycle bag of each storage and the parameters, outside every case's folder."""
    folder = tmp_path_factory.mktemp('fuzz')
    (folder / 'params.yaml').write_text(PARAMS)
    paths = {s: write_bag(folder / s, _messages(12), storage=s) for s in STORAGES}
    for bag in paths.values():  # undamaged, each replays completely
        assert _replay_damaged(folder, bag, storage_file(bag).read_bytes()) == 'exit 0'
    return folder, paths


def _replay_damaged(folder, bag, data):
    """Replay a copy of ``bag`` whose storage file holds ``data``; return what went wrong."""
    work = folder / 'case'
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(bag, work / 'in')
    storage_file(work / 'in').write_bytes(data)
    err, out = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            status = main([str(work / 'in'), '--output', str(work / 'out'), '--csv',
                           str(work / 'cycles.csv'), '--params-file',
                           str(folder / 'params.yaml'), '--quiet'])
    except Exception as error:  # the defect this test looks for: report it, go on
        return f'{type(error).__name__}: {error}'
    return _judge(status, err.getvalue(), sorted(p.name for p in work.iterdir()))


def _judge(status, stderr, left):
    """Return None for an acceptable outcome, else what was wrong; 'exit 0' for a clean run."""
    lines = stderr.strip().splitlines()
    if status == 2:
        if len(lines) != 1 or not lines[0].startswith('ERROR: input bag '):
            return f'exit 2 with stderr {stderr!r}'
        if left != ['in']:
            return f'exit 2 but left {left}'
        return None
    if status in (0, 3):  # damage the storage cannot see: a complete output
        if left != ['cycles.csv', 'in', 'out']:
            return f'exit {status}, left {left}'
        return 'exit 0' if status == 0 and not stderr else None
    return f'exit {status}: {stderr!r}'


def _offsets(size, count, seed):
    rng = np.random.default_rng(seed)
    return sorted({0, size - 1, *rng.integers(0, size, count - 2).tolist()})


@pytest.mark.parametrize('kind, count, size', [
    ('truncate', 16, 0), ('zero', 20, 16), ('zero', 6, 4096), ('flip', 28, 1)])
@pytest.mark.parametrize('storage', STORAGES)
def test_a_damaged_bag_is_one_error_or_a_complete_run(bags, storage, kind, count, size):
    folder, paths = bags
    data = storage_file(paths[storage]).read_bytes()
    failures = {}
    for offset in _offsets(len(data), count, seed=len(kind) * count):
        problem = _replay_damaged(folder, paths[storage], damage(data, kind, offset, size))
        if problem not in (None, 'exit 0'):
            failures[offset] = problem
    assert not failures, failures


@pytest.mark.parametrize('storage, target', [
    ('mcap', 'qos'), ('sqlite3', 'metadata'), ('mcap', 'metadata'),
    ('sqlite3', 'metadata_half')])
def test_damaged_text_in_a_bag_is_one_error_line(bags, storage, target):
    """A NUL in the YAML a bag holds (QoS profiles, metadata.yaml): its errors span lines."""
    folder, paths = bags
    work = folder / 'text'
    shutil.rmtree(work, ignore_errors=True)
    bag = shutil.copytree(paths[storage], work / 'in')
    if target == 'qos':  # a channel's offered_qos_profiles YAML in the summary (the last one)
        data = storage_file(bag).read_bytes()
        at = data.rindex(b'offered_qos_profiles') + len('offered_qos_profiles') + 4
        storage_file(bag).write_bytes(damage(data, 'zero', at, 1))
    else:
        text = (bag / 'metadata.yaml').read_text()
        (bag / 'metadata.yaml').write_text(text[:len(text) // 2] if target == 'metadata_half'
                                           else text.replace('message_count', '\0', 1))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = main([str(bag), '--output', str(work / 'out'), '--params-file',
                       str(folder / 'params.yaml'), '--quiet'])
    assert _judge(status, err.getvalue(), sorted(p.name for p in work.iterdir())) is None
    assert status == 2, err.getvalue()
    assert target == 'metadata_half' or 'YAML' in err.getvalue(), err.getvalue()


def _chunk_payloads(path):
    """Return (start, end) of the message records in every chunk, by the mcap library."""
    make_reader = pip_only('mcap.reader').make_reader
    with path.open('rb') as stream:
        summary = make_reader(stream).get_summary()
    # A chunk record: opcode and length (9 bytes), three uint64, a uint32 CRC, the
    # compression string (uint32 length + text) and the records' uint64 length.
    return [(c.chunk_start_offset + 9 + 24 + 4 + 4 + len(c.compression) + 8,
             c.chunk_start_offset + 9 + c.chunk_length) for c in summary.chunk_indexes]


def test_a_damaged_mcap_with_chunk_crcs_is_always_an_error(bags):
    """A chunk CRC sees what the storage otherwise cannot: every flipped byte is an error."""
    from rps_force_monitor.bag.storage import add_mcap_crcs
    folder, paths = bags
    bag = folder / 'crc'
    shutil.rmtree(bag, ignore_errors=True)
    shutil.copytree(paths['mcap'], bag)
    add_mcap_crcs(storage_file(bag))
    data = storage_file(bag).read_bytes()
    ((start, end),) = _chunk_payloads(storage_file(bag))
    rng = np.random.default_rng(7)
    failures = {}
    for offset in sorted(rng.integers(start, end, 12).tolist()):
        err = io.StringIO()
        work = folder / 'case'
        shutil.rmtree(work, ignore_errors=True)
        shutil.copytree(bag, work / 'in')
        storage_file(work / 'in').write_bytes(damage(data, 'flip', offset))
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            status = main([str(work / 'in'), '--output', str(work / 'out'), '--params-file',
                           str(folder / 'params.yaml'), '--quiet'])
        if status != 2 or 'checksum' not in err.getvalue():
            failures[offset] = (status, err.getvalue())
    assert not failures, failures


@pytest.mark.parametrize('compression', [None, 'zstd', 'lz4', 'none'])
def test_the_output_mcap_carries_crcs_an_independent_reader_checks(bags, compression):
    """Check that the replay's mcap has every CRC, each right (rosbags writes 0, "none")."""
    import lz4.frame
    records = pip_only('mcap.records')
    Chunk, DataEnd, Footer = records.Chunk, records.DataEnd, records.Footer
    zstandard = pip_only('zstandard')  # the mcap library's zstd
    stream_reader = pip_only('mcap.stream_reader')
    CRCValidationError, StreamReader = stream_reader.CRCValidationError, stream_reader.StreamReader
    zstd = pytest.importorskip('backports.zstd')  # rosbags' zstd before Python 3.14
    folder, paths = bags
    out = folder / 'crc_out'
    shutil.rmtree(out, ignore_errors=True)
    chosen = [] if compression is None else ['--compression', compression]
    assert main([str(paths['mcap']), '--output', str(out), '--params-file',
                 str(folder / 'params.yaml'), '--quiet', *chosen]) == 0
    data = storage_file(out).read_bytes()
    # The mcap library checks every chunk's CRC and the data section's while it reads...
    with storage_file(out).open('rb') as stream:
        messages = list(StreamReader(stream, validate_crcs=True).records)
    assert sum(type(r).__name__ == 'Message' for r in messages) > 12 * 10
    # ...but skips a CRC of 0: each must be there.
    with storage_file(out).open('rb') as stream:
        records = list(StreamReader(stream, emit_chunks=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    (data_end,) = [r for r in records if isinstance(r, DataEnd)]
    (footer,) = [r for r in records if isinstance(r, Footer)]
    # zstd is the default, as ros2 bag record writes mcap.
    assert {c.compression for c in chunks} == {'' if compression == 'none' else
                                               compression or 'zstd'}
    plain = {'': bytes, 'zstd': zstd.decompress, 'lz4': lz4.frame.decompress}
    assert chunks and all(c.uncompressed_crc == zlib.crc32(plain[c.compression](c.data)) != 0
                          for c in chunks)
    assert data_end.data_section_crc != 0
    assert footer.summary_crc == zlib.crc32(data[footer.summary_start:len(data) - 8 - 4]) != 0
    # A flipped byte in a chunk's messages is now caught by the reader: by the CRC, or
    # by the decompression before it (zstd's own checks, lz4's).
    ((start, end),) = _chunk_payloads(storage_file(out))
    with pytest.raises(CRCValidationError if compression == 'none'
                       else (CRCValidationError, zstandard.ZstdError, RuntimeError)):
        list(StreamReader(io.BytesIO(damage(data, 'flip', (start + end) // 2)),
                          validate_crcs=True).records)


def test_a_bag_that_lost_messages_is_an_error(tmp_path):
    """Rows gone from the storage, unknown to it: the bag's metadata still counts them."""
    (tmp_path / 'params.yaml').write_text(PARAMS)
    bag = write_bag(tmp_path / 'in', _messages(12))
    with contextlib.closing(sqlite3.connect(storage_file(bag))) as db:
        db.execute('DELETE FROM messages WHERE id % 5 = 0')
        db.commit()
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = main([str(bag), '--output', str(tmp_path / 'out'), '--params-file',
                       str(tmp_path / 'params.yaml'), '--quiet'])
    assert status == 2 and 'ERROR: ' in err.getvalue() and '12' in err.getvalue(), err.getvalue()
    assert not (tmp_path / 'out').exists()


# Finding 4: an mcap with 4 KB zeroed in the middle ended in `OverflowError: Python int too
# large to convert to C ssize_t`, a traceback with exit 1. The installed command, as a user
# runs it, on a longer bag. Before the fix, 4 KB zeroed at the middle of this mcap lost 43 %
# of its messages without a word (exit 0); from byte 60,817 of its chunk's records, it was
# that OverflowError.
# (A bag cut short is no longer an error: test_salvage.py replays its intact part.)
@pytest.mark.parametrize('storage, kind, size, at', [
    ('mcap', 'zero', 4096, 'middle'), ('mcap', 'zero', 4096, 'chunk+60817'),
    ('sqlite3', 'zero', 4096, 'middle')])
def test_a_damaged_bag_as_a_command(tmp_path, storage, kind, size, at):
    (tmp_path / 'params.yaml').write_text(PARAMS)
    bag = write_bag(tmp_path / 'in', _messages(400), storage=storage)
    data = storage_file(bag).read_bytes()
    offset = (len(data) // 2 if at == 'middle'
              else _chunk_payloads(storage_file(bag))[0][0] + int(at.split('+')[1]))
    storage_file(bag).write_bytes(damage(data, kind, offset, size))
    run = subprocess.run([installed_command('rps-force-replay'), str(bag), '--output',
                          str(tmp_path / 'out'), '--csv', str(tmp_path / 'cycles.csv'),
                          '--params-file', str(tmp_path / 'params.yaml')],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 2, (run.returncode, run.stderr)
    assert 'Traceback' not in run.stderr
    lines = [line for line in run.stderr.splitlines() if not line.startswith('replay: ')]
    assert len(lines) == 1 and lines[0].startswith('ERROR: input bag '), run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ['in', 'params.yaml']
