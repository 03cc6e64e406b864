"""
``rps-force-replay``: the command line of the replay (:mod:`rps_force_monitor.bag.replay`).

The command checks every argument before it reads anything (no output may be, hold
or lie inside an input; an existing one only with ``--force``; folders and formats
known), writes the bag, the CSV and the plot under temporary names, and moves them
into place only once all three are done (:mod:`rps_force_monitor.cli.outputs`): a
failure, SIGINT or SIGTERM leaves nothing behind.
"""

from __future__ import annotations

from collections.abc import Sequence
import contextlib
import os
from pathlib import Path
import sys
from typing import Any

from rps_force_monitor.bag.replay import replay
from rps_force_monitor.bag.reports import ReplaySummary, write_fatigue_csv
from rps_force_monitor.bag.storage import STORAGES
from rps_force_monitor.cli.arguments import (
    add_compression, add_params_files, ArgumentParser, params_files, positive_number,
    UsageError)
from rps_force_monitor.cli.outputs import (
    check_apart, check_output, commit_all, load_kernels, run_stopping_on_signals,
    StagedOutput)
from rps_force_monitor.cli.progress import announce_compiling
from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.monitoring.fatigue import DEFAULT_EXPONENTS
from rps_force_monitor.params.file import read_params_files
from rps_force_monitor.warm import warm_up

__all__ = ['main']

EXIT_OK = 0
EXIT_REFUSED = 3  # completed, but cycles were refused, time jumped or the bag was unfinished
EXIT_FAILED = 2
EXIT_NOTHING_SOLVED = 4  # completed, but no cycle solved: the setup, most likely
PROG = 'rps-force-replay'


def _parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog='rps-force-replay',
        description='Run the force monitor over a ROS 2 bag (sqlite3 or mcap) and write its '
                    'outputs to a new bag, exactly as the live node would publish them: '
                    'actuator_forces, reactions/limb{1,2,3}_{revolute,prismatic,spherical}, '
                    'platform_pose, overload and peak_load_fraction (in --namespace) for every '
                    'solved cycle, /tf (the platform and leg frames; with publish_tf, every '
                    'tf_period s of stamps) and /diagnostics (every diagnostics_period s).',
        epilog='Every output is written under a temporary name and moved into place only when '
               'the whole run succeeded. Exit status: 0 every cycle solved; 3 done, but some '
               'cycles were refused or time went backwards (see the summary); 4 done, but no '
               'cycle solved (the outputs written; the summary names a wrong setup when it sees '
               'one); 2 bad arguments, '
               'parameters or bag (nothing written); 130 / 143 stopped by SIGINT / SIGTERM '
               '(nothing written).')
    parser.add_argument('input', metavar='INPUT_BAG', type=Path,
                        help='the bag to replay: its folder (sqlite3 or mcap), or its one '
                             'storage file')
    parser.add_argument('--output', required=True, metavar='OUTPUT_BAG', type=Path,
                        help='the new bag to write (must not exist, unless --force)')
    add_params_files(parser, 'the machine')
    parser.add_argument('--joint-states-topic', default='/joint_states', metavar='TOPIC',
                        help='the sensor_msgs/JointState topic (default /joint_states)')
    parser.add_argument('--platform-wrench-topic', default='/platform_wrench', metavar='TOPIC',
                        help='the geometry_msgs/WrenchStamped topic (default /platform_wrench)')
    parser.add_argument('--wrench-source', choices=('sensor', 'efforts'),
                        help="the platform wrench of each cycle: the sensor's (platform_wrench) "
                             'or estimated from the joint_states efforts, with '
                             'estimated_wrench, effort_residual and contact written and the '
                             "contacts in the summary (default: the parameters file's "
                             'wrench_source, else sensor)')
    parser.add_argument('--storage', choices=sorted(STORAGES),
                        help="output storage (default: the input's)")
    add_compression(parser)
    parser.add_argument('--namespace', default='', help='prefix of the output topics')
    parser.add_argument('--csv', metavar='FILE.csv', type=Path, help='one row per cycle')
    parser.add_argument('--fatigue', metavar='FILE.csv', type=Path,
                        help='rainflow counts (ASTM E1049) of every actuator force and signed '
                             'reaction component: a row per signal with its cycles, largest '
                             'range, damage sum and damage-equivalent load per Wöhler exponent')
    parser.add_argument('--wohler-exponents', metavar='M', type=positive_number, nargs='+',
                        help='Wöhler exponents of the damage sums and DELs (default 3 5 10); '
                             'the summary gives the worst DEL per joint load')
    parser.add_argument('--plot', metavar='FILE', type=Path,
                        help="actuator forces over time and each joint's peak load, in the "
                             'format of its suffix: .png, .svg, .pdf, ...')
    parser.add_argument('--force', action='store_true',
                        help='replace outputs that exist (never an input, never a folder that '
                             'is not a bag)')
    parser.add_argument('--quiet', action='store_true', help='no progress bar, no summary')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; return its exit status."""
    return run_stopping_on_signals(PROG, _main, argv)


def _main(argv: Sequence[str] | None) -> int:
    try:
        args = _parser().parse_args(argv)
        files = params_files(args)
        params = read_params_files(files)
        if args.wrench_source is not None:
            params['wrench_source'] = args.wrench_source
        _check_outputs(args, files)
        if not args.quiet:
            announce_compiling(PROG)
        load_kernels(warm_up)
        exponents = (args.wohler_exponents or (
            DEFAULT_EXPONENTS if args.fatigue is not None else None))
        with contextlib.ExitStack() as stack:
            bag = stack.enter_context(StagedOutput(args.output))
            table, picture, damage = (
                None if path is None else stack.enter_context(StagedOutput(path))
                for path in (args.csv, args.plot, args.fatigue))
            csv_stream = (None if table is None else stack.enter_context(
                table.temporary.open('x', newline='', encoding='utf-8')))
            summary = replay(args.input, bag.temporary, params=params,
                             joint_topic=args.joint_states_topic,
                             wrench_topic=args.platform_wrench_topic, storage=args.storage,
                             csv_stream=csv_stream, progress=None if args.quiet else sys.stderr,
                             namespace=args.namespace, wohler_exponents=exponents,
                             compression=args.compression)
            if damage is not None:
                with damage.temporary.open('x', newline='', encoding='utf-8') as stream:
                    write_fatigue_csv(stream, summary.fatigue)
            if csv_stream is not None:
                csv_stream.close()  # flushed now: a full disk is an error before the commit
            if picture is not None:
                from rps_force_monitor.bag.plot import plot_replay
                plot_replay(summary, picture.temporary)
            commit_all([bag, table, picture, damage])  # last: SIGINT and SIGTERM are ignored now
    except (UsageError, RpsForceMonitorError, OSError) as err:  # BagError, ConfigError too
        text = ' '.join(str(err).splitlines())  # one line, whatever a library put in it
        print(f'ERROR: {text}', file=sys.stderr)
        return EXIT_FAILED
    _print_summary(summary, args.quiet)
    if summary.salvaged:
        print(f'WARNING: {summary.salvaged}', file=sys.stderr)
    setup = f'; wrong setup? {summary.wrong_setup}' if summary.wrong_setup else ''
    if summary.nothing_solved:
        reasons = ', '.join(f'{n} {r}' for r, n in summary.refused.most_common())
        print(f'ERROR: no cycle of {summary.joint_states} solved'
              + (f' ({reasons})' if reasons else '') + setup, file=sys.stderr)
        return EXIT_NOTHING_SOLVED
    if summary.refused or summary.time_jumps:
        print(f'WARNING: {sum(summary.refused.values())} cycles refused, time went backwards '
              f'{summary.time_jumps} times{setup}', file=sys.stderr)
    return EXIT_OK if summary.complete else EXIT_REFUSED


def _check_outputs(args: Any, files: list[Path]) -> None:
    """Refuse, before any work, every output that could destroy an input or fail late."""
    inputs = [args.input, *files]
    if args.input.is_file() and (args.input.parent / 'metadata.yaml').is_file():
        inputs.append(args.input.parent)  # a bag's storage file: its folder is the bag
    check_output(args.output, option='--output', inputs=inputs, force=args.force, bag=True)
    if args.output.exists() and not _is_bag_folder(args.output):  # what --force may replace
        raise UsageError(f'--output {str(args.output)!r} exists and is not a bag (no '
                         'metadata.yaml): not replacing it, --force or not')
    if args.csv is not None:
        check_output(args.csv, option='--csv', inputs=inputs, force=args.force,
                     suffixes=('.csv',))
    if args.fatigue is not None:
        check_output(args.fatigue, option='--fatigue', inputs=inputs, force=args.force,
                     suffixes=('.csv',))
    if args.plot is not None:
        from rps_force_monitor.bag.plot import formats
        check_output(args.plot, option='--plot', inputs=inputs, force=args.force,
                     suffixes=formats())
    check_apart({'--output': args.output, '--csv': args.csv, '--plot': args.plot,
                 '--fatigue': args.fatigue})


def _is_bag_folder(path: Path) -> bool:
    return path.is_dir() and ((path / 'metadata.yaml').is_file() or not any(path.iterdir()))


def _print_summary(summary: ReplaySummary, quiet: bool) -> None:
    if quiet:
        return
    try:
        print('\n'.join(summary.lines()), flush=True)
    except BrokenPipeError:  # `| head`: the outputs are in place, the reader left early
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
