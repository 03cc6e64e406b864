"""
``rps-force-fleet`` over bags the tests write, its table checked against replay() of each.

The command runs as installed, in a subprocess; the Ray test runs the same executor
in-process on a local two-CPU Ray.
"""

from __future__ import annotations

from decimal import Decimal
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys

from bag_helpers import damage, read_bag, storage_file, WRENCH, wrench, write_bag
from fleet_helpers import assert_row, expected_row, scenario
from helpers import installed_command, pip_only
import pytest
from rps_force_monitor.fleet.table import COLUMNS, read_csv, read_journal
from rps_force_monitor.params.file import read_params_file


def _fleet(*args, check_status=None, pythonpath=None):
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED='0')
    if pythonpath is not None:
        env['PYTHONPATH'] = os.pathsep.join([str(pythonpath), env.get('PYTHONPATH', '')])
    run = subprocess.run([installed_command('rps-force-fleet'), *map(str, args)],
                         capture_output=True, text=True, timeout=300, env=env, check=False)
    if check_status is not None:
        assert run.returncode == check_status, run.stderr + run.stdout
    return run


def _rows(out: Path) -> dict[str, dict]:
    text = (out / 'fleet.csv').read_text()
    assert '\r' not in text  # LF line ends, for awk
    assert re.search(r',(\d+\.\d{9}),(\d+\.\d{9}),', text)  # start_s, end_s exact
    return {row['bag']: row for row in read_csv(out / 'fleet.csv')}


def _check_table(rows, fleet, params_file):
    params = read_params_file(params_file)
    assert sorted(rows) == sorted(str(p.resolve()) for p in fleet.values())
    for machine, bag in fleet.items():
        row = rows[str(bag.resolve())]
        assert row['machine'] == machine and row['error'] == ''
        assert_row(row, expected_row(bag, params, '/robot7' if machine == 'robot7' else ''))
        # Exact: seconds from the log times' integer nanoseconds, nine decimals.
        assert row['start_s'] == Decimal('4999.999800000')
        assert row['end_s'] == Decimal('5000.199100000')
        assert row['limb1_actuator_force_above_warn_s'] is not None


def test_local_workers_give_the_table_of_replaying_each_bag(tmp_path, fleet, params_file):
    out = tmp_path / 'out'
    run = _fleet(tmp_path / 'archive', '--output', out, '--params-file', params_file,
                 '--jobs', '2', check_status=3)  # robot1 has refused cycles
    rows = _rows(out)
    _check_table(rows, fleet, params_file)
    assert rows[str(fleet['robot1'].resolve())]['status'] == 'refusals'
    assert rows[str(fleet['robot1'].resolve())]['refusals'] == 'unreachable:2'
    assert 'bags 3: ok 2, refusals 1, error 0' in run.stdout and 'worst: machine' in run.stdout
    assert 'fleet: 3/3 bags' in run.stderr and 'cycles/s' in run.stderr
    # The parquet file is the same table.
    pq = pip_only('pyarrow.parquet')
    table = pq.read_table(out / 'fleet.parquet')
    assert table.column_names == [name for name, _ in COLUMNS]
    assert {r['bag']: r for r in table.to_pylist()} == rows
    # The output bags, mirrored under DIR/bags; the namespaced bag's outputs in its namespace.
    outputs = {machine: out / 'bags' / bag.relative_to(tmp_path / 'archive')
               for machine, bag in fleet.items()}
    assert rows[str(fleet['robot7'].resolve())]['output'] == str(outputs['robot7'])
    topics = read_bag(outputs['robot7'])
    assert len(topics['/robot7/actuator_forces']) == 200
    assert len(read_bag(outputs['robot1'])['/actuator_forces']) == 198
    assert (out / 'fleet.png').stat().st_size > 10_000
    assert f'written in {out}: fleet.csv, machines.csv, fleet.parquet, machines.parquet, ' \
           'fleet.png' in run.stdout
    assert not list(out.rglob('.*partial*'))  # no staging left


def test_without_pyarrow_and_matplotlib_the_summary_names_only_what_it_wrote(
        tmp_path, fleet, params_file):
    # An install without the fleet extra, emulated (this environment has both): the two
    # imports fail in the command's process, as they would where they are not installed.
    out = tmp_path / 'out'
    code = ("import sys; sys.modules['pyarrow'] = sys.modules['matplotlib'] = None; "
            'from rps_force_monitor.fleet.cli import main; sys.exit(main(sys.argv[1:]))')
    run = subprocess.run([sys.executable, '-c', code, str(tmp_path / 'archive'), '--output',
                          str(out), '--params-file', str(params_file), '--jobs', '1',
                          '--summaries-only'], capture_output=True, text=True, timeout=300,
                         env=dict(os.environ, RAY_USAGE_STATS_ENABLED='0'), cwd='/',
                         check=False)
    assert run.returncode == 3, run.stderr
    assert 'pyarrow is not installed' in run.stderr and 'matplotlib is not installed' in run.stderr
    assert f'written in {out}: fleet.csv, machines.csv\n' in run.stdout, run.stdout
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith('.')) == [
        'fleet-rows.jsonl', 'fleet.csv', 'machines.csv']


def test_summaries_only_writes_no_bag_and_the_same_table(tmp_path, fleet, params_file):
    out = tmp_path / 'out'
    _fleet(tmp_path / 'archive', '--output', out, '--params-file', params_file, '--jobs', '2',
           '--summaries-only', '--quiet', check_status=3)
    assert not (out / 'bags').exists()
    rows = _rows(out)
    assert all(row['output'] == '' for row in rows.values())
    _check_table(rows, fleet, params_file)


def test_a_corrupt_and_a_wrongly_typed_bag_are_rows_in_error(
        tmp_path, fleet, params_file, mechanism):
    broken = tmp_path / 'archive' / 'robot3' / 'damaged'
    shutil.copytree(fleet['robot0'], broken)
    data = storage_file(broken).read_bytes()
    storage_file(broken).write_bytes(damage(data, 'zero', len(data) // 2, 4096))
    # A recorder that died: the bag's intact part is replayed, its row says so.
    cut = tmp_path / 'archive' / 'robot5' / 'cut'
    shutil.copytree(fleet['robot0'], cut)
    storage_file(cut).write_bytes(damage(data, 'truncate', len(data) * 3 // 4))
    # A wrongly typed topic: wrenches on the joint states' topic.
    typed = write_bag(tmp_path / 'archive' / 'robot4' / 'typed', [
        ('/joint_states', t, message) for topic, t, message in scenario(mechanism, 20, 4)
        if topic == '/platform_wrench'], types={'/joint_states': WRENCH})
    # A wrong setup: every wrench in a frame the parameters do not name.
    framed = write_bag(tmp_path / 'archive' / 'robot6' / 'framed', [
        (topic, t, wrench(t, [0, 0, -30, 0, 0, 0], frame_id='ft_sensor_link')
         if topic == '/platform_wrench' else message)
        for topic, t, message in scenario(mechanism, 20, 6)])
    out = tmp_path / 'out'
    run = _fleet(tmp_path / 'archive', '--output', out, '--params-file', params_file,
                 '--summaries-only', '--jobs', '2', check_status=2)
    rows = _rows(out)
    assert len(rows) == 7
    row = rows[str(framed.resolve())]
    assert row['status'] == 'nothing_solved' and row['solved'] == 0, row
    assert row['error'].startswith('wrong setup? 20 of 20 platform wrenches are in frame '
                                   "'ft_sensor_link'"), row
    assert f'nothing solved: {framed.resolve()}: wrong setup?' in run.stdout
    assert ', nothing solved 1,' in run.stdout
    from rps_force_monitor.fleet.picture import picture_matrix
    _, labels, _, _, _ = picture_matrix(list(rows.values()))
    assert 'robot6: framed (nothing solved)' in labels, labels
    row = rows[str(cut.resolve())]
    assert row['status'] == 'refusals' and 'is unfinished' in row['error'], row
    assert 0 < row['cycles'] < rows[str(fleet['robot0'].resolve())]['cycles'], row
    for bag in (broken, typed):
        row = rows[str(bag.resolve())]
        assert row['status'] == 'error' and row['error'], row
        assert row['cycles'] is None and row['limb1_actuator_force_peak'] is None
    assert 'carries geometry_msgs/msg/WrenchStamped' in rows[str(typed.resolve())]['error']
    assert rows[str(broken.resolve())]['machine'] == 'robot3'
    assert [rows[str(b.resolve())]['status'] for b in fleet.values()] == ['ok', 'refusals', 'ok']
    assert 'ERROR: 2 of 7 bags could not be replayed' in run.stderr
    assert run.stdout.count('error: ') == 2
    # Alone, the wrong setup has its own status.
    alone = _fleet(framed.parent, '--output', tmp_path / 'alone', '--params-file', params_file,
                   '--summaries-only', check_status=4)
    assert 'ERROR: 1 of 1 bags solved no cycle' in alone.stderr, alone.stderr


def test_a_rerun_skips_the_bags_done_and_replays_what_changed(tmp_path, fleet, params_file):
    out = tmp_path / 'out'
    args = [tmp_path / 'archive', '--output', out, '--params-file', params_file, '--jobs', '2']
    _fleet(*args, check_status=3)
    first = _rows(out)
    run = _fleet(*args, check_status=3)
    assert '3 of 3 bags already done' in run.stderr and 'replayed now 0 bags' in run.stdout
    assert _rows(out) == first
    # Nothing to do on Ray either: Ray is not even imported (a ray that cannot be is not
    # noticed; before, this rerun started Ray for nothing).
    shim = tmp_path / 'no_ray'
    shim.mkdir()
    (shim / 'ray.py').write_text("raise ImportError('ray was imported')\n")
    run = _fleet(*args, '--ray', 'auto', check_status=3, pythonpath=shim)
    assert 'replayed now 0 bags' in run.stdout and 'Ray' not in run.stderr, run.stderr
    assert 'ray was imported' not in run.stderr
    assert _rows(out) == first
    # Touch one bag: only it is replayed.
    stat = storage_file(fleet['robot0']).stat()
    os.utime(storage_file(fleet['robot0']), ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    run = _fleet(*args, check_status=3)
    assert '2 of 3 bags already done' in run.stderr and 'replayed now 1 bags' in run.stdout
    again = _rows(out)
    assert again[str(fleet['robot0'].resolve())]['mtime_ns'] == stat.st_mtime_ns + 10**9
    assert {k: v for k, v in again.items() if 'robot0' not in k} == {
        k: v for k, v in first.items() if 'robot0' not in k}
    # A compression sqlite3 outputs cannot have: refused before any work.
    run = _fleet(*args, '--compression', 'lz4', check_status=2)
    assert run.stderr.startswith('ERROR: --compression lz4: 2 of 3 bags are sqlite3'), run.stderr
    assert run.stderr.count('\n') == 1 and _rows(out) == again
    # Another parameter and storage: every bag again, with another options hash.
    params_file.write_text(params_file.read_text() + '    load_warn_fraction: 0.5\n')
    run = _fleet(*args, '--storage', 'mcap', '--compression', 'lz4', check_status=3)
    assert 'already done' not in run.stderr and 'replayed now 3 bags' in run.stdout
    rows = _rows(out)
    hashes = {row['options_hash'] for row in rows.values()}
    assert len(hashes) == 1 and hashes != {first[str(fleet['robot0'].resolve())]['options_hash']}
    make_reader = pip_only('mcap.reader').make_reader
    for row in rows.values():  # each output an mcap of lz4 chunks
        (mcap_file,) = Path(row['output']).glob('*.mcap')
        with mcap_file.open('rb') as stream:
            summary = make_reader(stream, validate_crcs=True).get_summary()
        assert {c.compression for c in summary.chunk_indexes} == {'lz4'}


def test_ray_gives_the_same_rows_as_local_workers(tmp_path, fleet, params_file):
    ray = pytest.importorskip('ray', reason='Ray is not installed (the fleet extra)')
    from rps_force_monitor.fleet.cli import plan
    from rps_force_monitor.fleet.runner import run_local, run_ray
    from rps_force_monitor.fleet.task import FleetOptions

    options = FleetOptions(params=read_params_file(params_file), summaries_only=True)
    work = plan([tmp_path / 'archive'], tmp_path / 'out', options)
    local, remote = [], []
    run_local(work.tasks, 2, local.append)
    os.environ['RAY_USAGE_STATS_ENABLED'] = '0'
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address='127.0.0.1',
             runtime_env={'env_vars': {'NUMBA_NUM_THREADS': '1'}}, log_to_driver=False)
    try:
        run_ray(work.tasks, 'auto', remote.append)
    finally:
        ray.shutdown()
    strip = [{k: v for k, v in row.items() if k != 'replay_s'}
             for row in sorted(local, key=lambda r: r['bag'])]
    assert strip == [{k: v for k, v in row.items() if k != 'replay_s'}
                     for row in sorted(remote, key=lambda r: r['bag'])]
    params = read_params_file(params_file)
    for row in remote:
        machine = row['machine']
        assert_row(row, expected_row(Path(row['bag']), params,
                                     '/robot7' if machine == 'robot7' else ''))


def _start_on_four_bags(tmp_path, mechanism, params_file, *args, session=False):
    """Start the fleet on four bags of 15,000 cycles (a few seconds each) into tmp/out."""
    first = write_bag(tmp_path / 'archive' / 'robot0' / 'shift0',
                      scenario(mechanism, 15_000, 0), storage='mcap')
    for k in range(1, 4):
        shutil.copytree(first, tmp_path / 'archive' / f'robot{k}' / 'shift0')
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED='0')
    return subprocess.Popen(
        [installed_command('rps-force-fleet'), str(tmp_path / 'archive'), '--output',
         str(tmp_path / 'out'), '--params-file', str(params_file), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=session)


def _wait_for_the_first_bag(process):
    """Read the fleet's progress until its first bag of four is done."""
    seen = []
    for line in process.stderr:
        seen.append(line)
        if line.startswith('fleet: 1/4 bags'):
            break
    assert seen and seen[-1].startswith('fleet: 1/4 bags'), seen


def _check_the_rerun_resumes(tmp_path, params_file, kept):
    """Rerun into tmp/out: the rows ``kept`` are skipped as they are, the rest replayed."""
    out = tmp_path / 'out'
    run = _fleet(tmp_path / 'archive', '--output', out, '--params-file', params_file,
                 '--jobs', '2', check_status=0)
    assert f'{len(kept)} of 4 bags already done' in run.stderr, run.stderr
    rows = _rows(out)
    assert len(rows) == 4 and {k: rows[k] for k in kept} == kept


def test_a_stopped_run_keeps_the_bags_it_finished_and_the_rerun_resumes(
        tmp_path, mechanism, params_file):
    """SIGTERM after the first bag: exit 143, no partial output, and the rerun skips it."""
    import signal

    out = tmp_path / 'out'
    process = _start_on_four_bags(tmp_path, mechanism, params_file, '--jobs', '1')
    try:
        _wait_for_the_first_bag(process)
        process.send_signal(signal.SIGTERM)
        _, rest = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 143, rest
    assert 'Traceback' not in rest, rest
    kept = _rows(out)
    assert 1 <= len(kept) < 4 and all(row['status'] == 'ok' for row in kept.values())
    leftovers = [p for p in out.rglob('*') if '.partial' in p.name]
    assert leftovers == [], leftovers
    _check_the_rerun_resumes(tmp_path, params_file, kept)


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` now (from /proc)."""
    parents = {}
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier}
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


@pytest.mark.skipif(not Path('/proc/self/stat').exists(), reason='needs /proc')
def test_a_killed_driver_leaves_no_worker_and_no_bag_the_journal_does_not_hold(
        tmp_path, mechanism, params_file):
    """SIGKILL of the driver mid-run: its tree gone within 5 s, the rerun completes."""
    import signal
    import time

    out = tmp_path / 'out'
    process = _start_on_four_bags(tmp_path, mechanism, params_file, '--jobs', '2')
    try:
        _wait_for_the_first_bag(process)
        tree = _descendants(process.pid)
        assert tree, 'no worker was running'
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    deadline = time.monotonic() + 5.0
    while any(_alive(pid) for pid in tree) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [pid for pid in tree if _alive(pid)], 'processes outlived the driver'
    journal = {Path(row['output']).resolve() for row in read_journal(out).values()
               if row.get('output')}
    placed = {p.parent.resolve() for p in (out / 'bags').rglob('metadata.yaml')}
    assert placed <= journal, placed - journal
    # Nor a finished bag handed over to the driver and never placed: its worker removed it.
    assert not [p for p in out.rglob('*') if '.partial' in p.name]
    run = _fleet(tmp_path / 'archive', '--output', out, '--params-file', params_file,
                 '--jobs', '2', check_status=0)
    assert len(_rows(out)) == 4, run.stderr
    assert not [p for p in out.rglob('*') if '.partial' in p.name]


def test_ctrl_c_on_the_process_group_ends_workers_quietly_with_one_summary(
        tmp_path, mechanism, params_file):
    """A terminal's SIGINT reaches the driver and every worker: one line, 130, resume exact."""
    import signal

    out = tmp_path / 'out'
    process = _start_on_four_bags(tmp_path, mechanism, params_file, '--jobs', '2',
                                  session=True)
    try:
        _wait_for_the_first_bag(process)
        os.killpg(process.pid, signal.SIGINT)
        _, rest = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.communicate()
    assert process.returncode == 130, rest
    assert 'Traceback' not in rest and 'Error' not in rest, rest
    (line,) = [x for x in rest.splitlines() if 'stopped by' in x]
    kept = _rows(out)
    assert line.startswith(f'rps-force-fleet: stopped by SIGINT; {len(kept)} of 4 bags done'), line
    assert not [p for p in out.rglob('*') if '.partial' in p.name]
    _check_the_rerun_resumes(tmp_path, params_file, kept)


def _hand_over(output):
    """Stage a finished bag under this worker's pid and hand it over: a worker's last step."""
    from rps_force_monitor.cli.outputs import StagedOutput
    staged = StagedOutput(Path(output)).__enter__()
    staged.temporary.mkdir()
    (staged.temporary / 'metadata.yaml').write_text('finished\n')
    return staged.hand_over()


def test_a_stop_removes_the_bag_a_worker_handed_over_and_the_driver_never_read(tmp_path):
    """
    Force the race the process group's SIGINT met under load.

    A worker finished its bag and handed it over just before the stop, and its row never
    reached the driver.
    """
    import concurrent.futures as cf
    import multiprocessing
    from rps_force_monitor.fleet.runner import _stop_pool
    from rps_force_monitor.fleet.task import BagTask

    output = tmp_path / 'bags' / 'robot0' / 'shift0'
    output.parent.mkdir(parents=True)
    task = BagTask(bag=str(tmp_path / 'shift0'), output=str(output), options=None,
                   size_bytes=0, mtime_ns=0, options_hash='')
    pool = cf.ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context('fork'))
    handed = Path(pool.submit(_hand_over, output).result(timeout=60))
    assert handed.exists() and '.partial-' in handed.parent.name
    _stop_pool(pool, [task])  # the row is read, but as if it were not: nothing placed it
    assert not handed.parent.exists()
    assert not output.exists() and list(output.parent.iterdir()) == []


# The fleet, its SIGINT sent inside the driver's step that journals its first row.
SIGNAL_AT_THE_FIRST_JOURNAL_ROW = """
import os, signal, sys
from rps_force_monitor.fleet import cli

journal = cli.append_journal


def append_then_signal(*args):
    journal(*args)
    os.kill(os.getpid(), signal.SIGINT)


cli.append_journal = append_then_signal
sys.argv[0] = 'rps-force-fleet'
sys.exit(cli.main())
"""


def test_a_stop_while_a_row_is_journaled_keeps_it_in_the_table_and_the_line(
        tmp_path, mechanism, params_file):
    """
    Force the race the process group's SIGINT met under load: a row journaled, then the stop.

    The table and the stop's line left that bag out, and the rerun skipped one bag more
    than the line said were kept.
    """
    for k in range(2):
        write_bag(tmp_path / 'archive' / f'robot{k}' / 'shift0', scenario(mechanism, 200, k))
    out = tmp_path / 'out'
    run = subprocess.run(
        [sys.executable, '-c', SIGNAL_AT_THE_FIRST_JOURNAL_ROW, str(tmp_path / 'archive'),
         '--output', str(out), '--params-file', str(params_file), '--jobs', '1'],
        capture_output=True, text=True, timeout=300, check=False)
    assert run.returncode == 130, run.stderr
    (line,) = [x for x in run.stderr.splitlines() if 'stopped by' in x]
    assert line.startswith('rps-force-fleet: stopped by SIGINT; 1 of 2 bags done'), line
    journaled = {row['bag'] for row in read_journal(out).values()}
    assert set(_rows(out)) == journaled and len(journaled) == 1
    rerun = _fleet(tmp_path / 'archive', '--output', out, '--params-file', params_file,
                   '--jobs', '1', check_status=0)
    assert '1 of 2 bags already done' in rerun.stderr, rerun.stderr
    assert len(_rows(out)) == 2


@pytest.mark.parametrize('rated', [True, False])
def test_the_fleet_picture_labels_every_row_and_keeps_its_text_in_the_frame(rated):
    from helpers import texts_outside
    from rps_force_monitor.fleet.picture import fleet_figure
    from rps_force_monitor.monitoring.diagnostics import LOAD_KEYS
    rows = []
    for k, status in enumerate(['ok', 'refusals', 'nothing_solved', 'error']):
        row = {'bag': f'/archive/robot{k}/shift1', 'machine': f'robot{k}', 'status': status}
        if status in ('ok', 'refusals'):
            for j, key in enumerate(LOAD_KEYS):
                row[f'{key}_peak'] = 10.0 * (j + 1) * (k + 1)
                row[f'{key}_peak_fraction'] = 0.05 * (j + 1) * (k + 1) if rated else None
        rows.append(row)
    figure = fleet_figure(rows, warn_fraction=0.8, error_fraction=0.95)
    heatmap, bar = figure.axes
    labels = [t.get_text() for t in heatmap.get_yticklabels()]
    assert sorted(labels) == ['robot0: shift1', 'robot1: shift1',
                              'robot2: shift1 (nothing solved)']  # the bag in error left out
    assert bar.get_ylabel() == ('peak load / rating' if rated
                                else "peak / the load's largest")
    assert texts_outside(figure) == []
