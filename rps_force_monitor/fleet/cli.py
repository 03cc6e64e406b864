"""
``rps-force-fleet``: replay every bag under the inputs, one task per bag, into one table.

The inputs and options are checked before any work; the bags already done (the same
path, size, modification time and options hash in the journal) are skipped and
counted; the others run on local worker processes (``--jobs``) or on Ray (``--ray``).
Each finished bag's row goes to the journal at once, and only then does the driver
move its output bag, staged by the worker, into place; ``fleet.csv`` and
``fleet.parquet`` are rebuilt from the rows every few seconds and at the end, then
``fleet.png``. SIGINT or SIGTERM stops the
workers (their unfinished output bags are discarded), writes the table of the bags
finished and exits 130 or 143.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
import os
from pathlib import Path
import re
import sys
import time
from typing import Any

from rps_force_monitor.bag.storage import storage_of, STORAGES
from rps_force_monitor.cli.arguments import (
    add_compression, add_params_files, ArgumentParser, params_files, positive_number,
    UsageError)
from rps_force_monitor.cli.outputs import (
    signals_held, stop_handled, stop_on_signals, Terminated)
from rps_force_monitor.cli.progress import announce_compiling
from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.fleet.bags import BagFile, find_bags
from rps_force_monitor.fleet.curves import curve_exponents, read_sn_curves, signal_curves
from rps_force_monitor.fleet.runner import Progress, run_local, run_ray
from rps_force_monitor.fleet.table import (
    append_journal, machine_rows, read_journal, Row, STATUS_ERROR, STATUS_NOTHING_SOLVED,
    STATUS_OK, STATUS_REFUSALS,
    write_tables)
from rps_force_monitor.fleet.task import BagTask, FleetOptions, place_output
from rps_force_monitor.monitoring.fatigue import DEFAULT_EXPONENTS, SnCurve
from rps_force_monitor.params.file import read_params_files
from rps_force_monitor.params.records import MechanismConfig, MonitorConfig

__all__ = ['main', 'plan']

PROG = 'rps-force-fleet'
EXIT_OK, EXIT_FAILED, EXIT_REFUSED, EXIT_NOTHING_SOLVED = 0, 2, 3, 4
REBUILD_S = 5.0  # the table is rebuilt at most this often while bags finish
# Errors of the executor, not of the bag: a rerun tries those bags again.
_RETRY = ('the worker process replaying it died', 'the Ray task replaying it failed')


def _parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description='Replay many bags as rps-force-replay does, one task per bag, on local '
                    'processes or a Ray cluster, into one table: DIR/fleet.csv and '
                    'DIR/fleet.parquet (a row per bag: its machine, status, counts, and per '
                    'joint load its peak, the stamp of the peak, the fraction of its rating '
                    'and the time above the warn and error fractions), DIR/fleet.png and, '
                    'unless --summaries-only, each output bag under DIR/bags/.',
        epilog='A rerun into the same DIR skips the bags already done (the same path, size, '
               'modification time, parameters and options). Exit status: 0 every cycle of '
               'every bag solved; 3 some cycles refused or time went backwards; 2 bad '
               'arguments or parameters (nothing done), or some bag could not be replayed '
               '(its row says why; the others are done); 130 / 143 stopped by SIGINT / '
               'SIGTERM (the bags finished are kept).')
    parser.add_argument('inputs', nargs='+', metavar='INPUT', type=Path,
                        help='a bag, a bag folder, or a folder searched for bags')
    parser.add_argument('--output', required=True, metavar='DIR', type=Path,
                        help='the folder of the table, the picture and the output bags '
                             '(made if missing; its parent must exist)')
    add_params_files(parser, 'the machine of every bag')
    parser.add_argument('--joint-states-topic', default='/joint_states', metavar='TOPIC',
                        help='default /joint_states; a bag without it whose one topic ending '
                             'in its name is NS/joint_states is read there, in namespace NS')
    parser.add_argument('--platform-wrench-topic', default='/platform_wrench', metavar='TOPIC',
                        help='default /platform_wrench; in namespace NS when the joint states '
                             'are')
    parser.add_argument('--storage', choices=sorted(STORAGES),
                        help="output storage (default: each input's)")
    add_compression(parser)
    parser.add_argument('--namespace', default=None,
                        help="prefix of the output topics (default: each bag's namespace)")
    parser.add_argument('--machine-from', metavar='REGEX',
                        help="the machine's name in the bag's path: the group named machine, "
                             'else group 1, else the whole match (default: the namespace, '
                             "else the name of the bag's parent folder)")
    parser.add_argument('--jobs', type=int, default=None, metavar='N',
                        help='local worker processes (default: the cores)')
    parser.add_argument('--ray', metavar='auto|ADDRESS',
                        help='run on Ray: auto (ray.init(): the cluster this machine is part '
                             'of, else a new local one) or the address of a cluster')
    parser.add_argument('--summaries-only', action='store_true',
                        help='write no output bags: the table and the picture only')
    parser.add_argument('--wohler-exponents', metavar='M', type=positive_number, nargs='+',
                        default=list(DEFAULT_EXPONENTS),
                        help='Wöhler exponents of the rainflow damage sums (default 3 5 10): '
                             "each signal's DEL per bag in fleet.csv, each machine's total in "
                             'machines.csv')
    parser.add_argument('--sn-curve', metavar='FILE', type=Path,
                        help='S-N curves (YAML or .csv) per joint load kind or per signal: '
                             "s_ref (a range), m, n_ref (default 1e6); machines.csv's Miner "
                             'sums')
    parser.add_argument('--quiet', action='store_true', help='no progress, no summary')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; return its exit status."""
    os.environ.setdefault('RAY_USAGE_STATS_ENABLED', '0')  # Ray reports nothing home
    try:
        with stop_on_signals():
            return _main(argv)
    except Terminated as err:  # before any bag was started
        print(f'{PROG}: stopped by {err}; no bag started', file=sys.stderr)
        return err.exit_status


def _default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


class _Plan:
    """The bags of a run: those done already (their rows) and the tasks of the others."""

    def __init__(self, bags: list[BagFile], done: dict[str, Row], tasks: list[BagTask]) -> None:
        self.bags, self.done, self.tasks = bags, done, tasks


def plan(inputs: Sequence[Path], output: Path, options: FleetOptions) -> _Plan:
    """Find the bags, read the journal, and return what is done and what is to do."""
    output = output.resolve()
    for given in inputs:
        source = given.resolve()
        if source == output or output in source.parents:
            raise UsageError(f'input {str(given)!r} lies in --output {str(output)!r}')
        if (source / 'metadata.yaml').is_file() and source in output.parents:
            raise UsageError(f'--output {str(output)!r} lies inside the bag {str(given)!r}')
    bags = find_bags(list(inputs), exclude=output)
    if options.compression not in (None, 'none') and options.storage != 'mcap':
        chunkless = sum(storage_of(b.path) != 'mcap' for b in bags)
        if chunkless and not options.summaries_only:
            raise UsageError(f'--compression {options.compression}: {chunkless} of {len(bags)} '
                             'bags are sqlite3, and so would their outputs be, which have no '
                             'chunks to compress: add --storage mcap, or leave --compression '
                             'out (zstd for mcap outputs, none for sqlite3)')
    digest = options.digest()
    root = Path(os.path.commonpath([str(b.path.parent) for b in bags]))
    journal = read_journal(output) if output.is_dir() else {}
    done: dict[str, Row] = {}
    tasks: list[BagTask] = []
    for bag in bags:
        key = str(bag.path)
        relative = bag.path.relative_to(root)
        target = output / 'bags' / (relative.with_suffix('') if bag.path.is_file()
                                    else relative)
        row = journal.get(key)
        if row is not None and _still_done(row, bag, digest, options.summaries_only):
            done[key] = row
            continue
        tasks.append(BagTask(key, None if options.summaries_only else str(target),
                             bag.size_bytes, bag.mtime_ns, options, digest))
    return _Plan(bags, done, tasks)


def _still_done(row: Row, bag: BagFile, digest: str, summaries_only: bool) -> bool:
    if (row.get('size_bytes'), row.get('mtime_ns'), row.get('options_hash')) != (
            bag.size_bytes, bag.mtime_ns, digest):
        return False
    if row.get('status') == STATUS_ERROR:
        return not str(row.get('error', '')).startswith(_RETRY)
    return summaries_only or bool(row.get('output')) and Path(str(row['output'])).exists()


def _main(argv: Sequence[str] | None) -> int:
    try:
        args = _parser().parse_args(argv)
        curves = signal_curves(read_sn_curves(args.sn_curve)) if args.sn_curve else {}
        options, monitor = _options(args, curves)
        jobs = args.jobs if args.jobs is not None else _default_jobs()
        if jobs < 1:
            raise UsageError(f'--jobs {jobs}: at least 1')
        output: Path = args.output
        if output.exists() and not output.is_dir():
            raise UsageError(f'--output {str(output)!r} exists and is not a folder')
        if not output.resolve().parent.is_dir():
            raise UsageError(f'--output {str(output)!r}: folder '
                             f'{str(output.resolve().parent)!r} does not exist')
        work = plan(args.inputs, output, options)
        output.mkdir(exist_ok=True)
        return _run(args, work, options, monitor, jobs, output.resolve(), curves)
    except (UsageError, RpsForceMonitorError, OSError, ImportError) as err:
        text = ' '.join(str(err).splitlines())
        print(f'ERROR: {text}', file=sys.stderr)
        return EXIT_FAILED


def _options(args: Any, curves: dict[str, SnCurve]) -> tuple[FleetOptions, MonitorConfig]:
    params = read_params_files(params_files(args))
    MechanismConfig.from_params(params)  # bad parameters: one error now, not one per bag
    monitor = MonitorConfig.from_params(params)
    if args.machine_from is not None:
        try:
            re.compile(args.machine_from)
        except re.error as err:
            raise UsageError(f'--machine-from {args.machine_from!r}: {err}') from err
    return FleetOptions(params=params, joint_topic=args.joint_states_topic,
                        wrench_topic=args.platform_wrench_topic, storage=args.storage,
                        compression=args.compression,
                        namespace=args.namespace, machine_from=args.machine_from,
                        summaries_only=args.summaries_only,
                        wohler_exponents=tuple(dict.fromkeys(
                            [*args.wohler_exponents, *curve_exponents(curves)]))), monitor


def _run(args: Any, work: _Plan, options: FleetOptions, monitor: MonitorConfig, jobs: int,
         output: Path, curves: dict[str, SnCurve]) -> int:
    rows: dict[str, Row] = dict(work.done)
    if work.done and not args.quiet:
        print(f'{PROG}: {len(work.done)} of {len(work.bags)} bags already done with these '
              'parameters and options: skipped', file=sys.stderr)
    if work.tasks and not args.quiet and not args.ray:  # a cluster's machines have their own
        announce_compiling(PROG)
    progress = Progress(len(work.tasks), sum(t.size_bytes for t in work.tasks),
                        None if args.quiet else sys.stderr)
    warnings: list[str] = []
    last = [time.monotonic()]

    def rebuild(now: bool = False) -> None:
        if now or time.monotonic() - last[0] >= REBUILD_S:
            warnings[:] = write_tables(output, rows.values(),
                                       exponents=options.wohler_exponents, curves=curves)
            last[0] = time.monotonic()

    def on_row(row: Row) -> None:
        # Journaled, placed and counted as one step for a signal: the stop's table and
        # its line hold every bag the journal holds (the signal is raised as the block ends).
        with signals_held():
            append_journal(output, row, options.wohler_exponents)  # first: see place_output
            placed = place_output(row)
            if placed is not row:
                append_journal(output, placed, options.wohler_exponents)
                row = placed
            rows[row['bag']] = row
            progress.add(row)
        rebuild()

    started = time.monotonic()
    try:
        if args.ray:
            run_ray(work.tasks, args.ray, on_row, rebuild)
        else:
            run_local(work.tasks, jobs, on_row, rebuild)
    except Terminated as err:
        progress.close()
        rebuild(now=True)
        print(f'{PROG}: stopped by {err}; {len(rows)} of {len(work.bags)} bags done are kept '
              f'in {str(output)!r} (a rerun goes on from there)', file=sys.stderr)
        stop_handled()  # said: the block's end must not say "no bag started" as well
        # Every row is on disk and said. A worker the signal ended while it wrote to the
        # pool can leave the pool's manager thread waiting for ever, and the interpreter's
        # exit joins that thread (a CI run hung there after this line): end here.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(err.exit_status)
    progress.close()
    rebuild(now=True)
    for warning in warnings:
        print(f'WARNING: {warning}', file=sys.stderr)
    written = ['fleet.csv', 'machines.csv'] + ([] if warnings else ['fleet.parquet',
                                                                    'machines.parquet'])
    try:
        from rps_force_monitor.fleet.picture import draw_fleet
        draw_fleet(list(rows.values()), output / 'fleet.png',
                   warn_fraction=monitor.load_warn_fraction,
                   error_fraction=monitor.load_error_fraction)
        written.append('fleet.png')
    except ImportError:
        print('WARNING: fleet.png not drawn: matplotlib is not installed (pip install '
              'matplotlib; the fleet extra has it)', file=sys.stderr)
    mine = [rows[str(b.path)] for b in work.bags]
    statuses = Counter(str(r.get('status')) for r in mine)
    if not args.quiet:
        _print_summary(mine, statuses, len(work.done), progress, time.monotonic() - started,
                       output, machine_rows(mine, options.wohler_exponents, curves), written)
    if statuses[STATUS_ERROR]:
        print(f'ERROR: {statuses[STATUS_ERROR]} of {len(mine)} bags could not be replayed '
              "(fleet.csv's error column says why)", file=sys.stderr)
        return EXIT_FAILED
    if statuses[STATUS_NOTHING_SOLVED]:
        print(f'ERROR: {statuses[STATUS_NOTHING_SOLVED]} of {len(mine)} bags solved no cycle '
              "(fleet.csv's error column names a wrong setup where it sees one)",
              file=sys.stderr)
        return EXIT_NOTHING_SOLVED
    if statuses[STATUS_REFUSALS]:
        print(f'WARNING: {statuses[STATUS_REFUSALS]} of {len(mine)} bags had refused cycles '
              'or time going backwards', file=sys.stderr)
        return EXIT_REFUSED
    return EXIT_OK


def _print_summary(rows: list[Row], statuses: Counter[str], skipped: int, progress: Progress,
                   seconds: float, output: Path, machines: list[Row], written: list[str],
                   ) -> None:
    cycles = sum(int(r.get('cycles') or 0) for r in rows)
    nothing = statuses[STATUS_NOTHING_SOLVED]
    lines = [f'bags {len(rows)}: ok {statuses[STATUS_OK]}, refusals '
             f'{statuses[STATUS_REFUSALS]}, error {statuses[STATUS_ERROR]}'
             + (f', nothing solved {nothing}' if nothing else '')
             + f', skipped {skipped} (already done)',
             f'cycles {cycles:,}, solved {sum(int(r.get("solved") or 0) for r in rows):,}, '
             f'refused {sum(int(r.get("refused") or 0) for r in rows):,}; replayed now '
             f'{progress.done} bags, {progress.cycles:,} cycles in {seconds:.1f} s '
             f'({progress.cycles / max(seconds, 1e-9):,.0f} cycles/s, '
             f'{progress.done / max(seconds, 1e-9):.2f} bags/s)']
    rated = [r for r in rows if r.get('peak_fraction') is not None]
    if rated:
        worst = max(rated, key=lambda r: float(r['peak_fraction']))
        lines.append(f'worst: machine {worst["machine"]}, {worst["peak_load"]} at '
                     f'{float(worst["peak_fraction"]):.3g} of its rating (bag {worst["bag"]})')
    else:
        lines.append('worst: no rating configured (the table has each peak)')
    damaged = [m for m in machines if m.get('miner_max') is not None]
    if damaged:
        worst = max(damaged, key=lambda m: float(m['miner_max']))
        lines.append(f'most damaged: machine {worst["machine"]}, {worst["miner_max_signal"]} '
                     f'at a Miner sum of {float(worst["miner_max"]):.3g} (machines.csv)')
    for r in [r for r in rows if r.get('status') in (STATUS_ERROR, STATUS_NOTHING_SOLVED)][:20]:
        lines.append(f'{str(r["status"]).replace("_", " ")}: {r["bag"]}: {r.get("error")}')
    lines.append(f'written in {output}: {", ".join(written)}')
    try:
        print('\n'.join(lines), flush=True)
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
