"""
``rps-force-replay``: run the node's cycle over a rosbag, offline (docs/interfaces.md).

The same :class:`~rps_force_monitor.monitoring.cycle.MonitorCycle` as the live node pairs
``joint_states`` with ``platform_wrench`` by header stamps and refuses what it
cannot trust; the prepared cycles are solved in vectorised batches; every output is
written as the node publishes it, stamped with its cycle's ``joint_states`` stamp
and logged at that message's log time, and with it the cycle's ``overload`` and
``peak_load_fraction`` and (with ``publish_tf``, every ``tf_period`` of stamps) its
seven transforms on ``/tf`` (:mod:`rps_force_monitor.monitoring.frames`).
``/diagnostics`` goes into the output bag every ``diagnostics_period`` seconds of bag
time, as a live node on the bag's ``/clock`` would publish it.

The command checks every argument before it reads anything (no output may be, hold
or lie inside an input; an existing one only with ``--force``; folders and formats
known), writes the bag, the CSV and the plot under temporary names, and moves them
into place only once all three are done (:mod:`rps_force_monitor.cli.outputs`): a
failure, SIGINT or SIGTERM leaves nothing behind.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
import contextlib
import csv
import dataclasses
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, IO

from rps_force_monitor.bag.storage import (
    absolute_namespace, BagError, deserialise, InputBag, message_types, output_topic, OutputBag,
    REPLAY_TYPES, serialise, STORAGES)
from rps_force_monitor.cli.arguments import ArgumentParser, UsageError
from rps_force_monitor.cli.outputs import (
    check_apart, check_output, commit_all, report_terminated, StagedOutput, stop_on_signals,
    Terminated)
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.monitoring.cycle import MonitorCycle, Outcome, Prepared, Refused, Solved
from rps_force_monitor.monitoring.diagnostics import (
    load_magnitudes, MonitorDiagnostics, peak_load_fraction)
from rps_force_monitor.monitoring.frames import TfSchedule, transform_frames, transform_values
from rps_force_monitor.monitoring.messages import (
    diagnostics_message, joint_state_input, marker_array, marker_contents, OUTPUT_TOPICS,
    pose_frame, wrench_input)
from rps_force_monitor.monitoring.wire import LoadWire, OutputWire, TfWire
from rps_force_monitor.params.file import read_params_file
from rps_force_monitor.params.records import MechanismConfig, MonitorConfig
from rps_force_monitor.params.share import share_directory
from rps_force_monitor.params.tables import NODE_NAME

__all__ = ['ReplaySummary', 'main', 'replay']

EXIT_OK = 0
EXIT_REFUSED = 3  # the replay completed, but some cycles were refused or time jumped
EXIT_FAILED = 2
PROG = 'rps-force-replay'
BATCH = 2048  # cycles solved together: NumPy speed without holding a whole bag


@dataclasses.dataclass
class ReplaySummary:
    """What a replay read, solved and refused, and each joint's peak load."""

    joint_states: int = 0
    wrenches: int = 0
    solved: int = 0
    refused: Counter[str] = dataclasses.field(default_factory=Counter)
    wrenches_rejected: Counter[str] = dataclasses.field(default_factory=Counter)
    time_jumps: int = 0
    peaks: dict[str, tuple[float, int]] = dataclasses.field(default_factory=dict)
    # (stamp ns, A1, A2, A3) of every solved cycle, for the plot.
    actuator_series: list[tuple[int, float, float, float]] = dataclasses.field(
        default_factory=list)
    written: dict[str, int] = dataclasses.field(default_factory=dict)  # by full topic name
    seconds: float = 0.0
    # Set when the bag has no platform wrench and the parameters allow it.
    wrench_missing: str = ''

    def lines(self) -> list[str]:
        out = [f'cycles read {self.joint_states}, solved {self.solved}, refused '
               f'{sum(self.refused.values())}'
               + (' (' + ', '.join(f'{n} {r}' for r, n in sorted(self.refused.items())) + ')'
                  if self.refused else ''),
               f'platform wrenches read {self.wrenches}, not taken '
               f'{sum(self.wrenches_rejected.values())}'
               + (' (' + ', '.join(f'{n} {r}' for r, n in sorted(self.wrenches_rejected.items()))
                  + ')' if self.wrenches_rejected else ''),
               f'time went backwards {self.time_jumps} times (each time the cycle reset)',
               f'messages written {sum(self.written.values())} in {self.seconds:.2f} s '
               f'({self.joint_states / max(self.seconds, 1e-9):,.0f} cycles/s)']
        if self.written:
            out.append('  ' + ', '.join(f'{topic} {n}' for topic, n in self._by_topic()))
        if self.wrench_missing:
            out.insert(0, self.wrench_missing)
        if self.peaks:
            out.append('peak loads (N, N m) and the stamp (s) they came at:')
            for key in sorted(self.peaks):
                value, stamp = self.peaks[key]
                out.append(f'  {key:24s} {value:10.3f}  at {stamp * 1e-9:.6f}')
        return out

    def _by_topic(self) -> list[tuple[str, int]]:
        """Return (topic, messages) written, the nine reaction topics as one."""
        grouped: dict[str, int] = {}
        for topic, count in self.written.items():
            head, found, _ = topic.rpartition('/reactions/')
            key = f'{head}/reactions/* (9 topics)' if found else topic
            grouped[key] = grouped.get(key, 0) + count
        return list(grouped.items())


class _Progress:
    """A progress bar on stderr when it is a terminal, a line per quarter otherwise."""

    def __init__(self, total: int, stream: IO[str]) -> None:
        self.total, self.stream = max(total, 1), stream
        self.tty = stream.isatty()
        self.shown = -1.0
        self.start = time.monotonic()

    def update(self, done: int) -> None:
        fraction = min(done / self.total, 1.0)
        if self.tty and (fraction - self.shown >= 0.005 or fraction == 1.0):
            bar = '#' * int(40 * fraction)
            rate = done / max(time.monotonic() - self.start, 1e-9)
            self.stream.write(f'\rreplay [{bar:40s}] {100 * fraction:5.1f}% {rate:,.0f} msg/s')
            self.stream.flush()
            self.shown = fraction
        elif not self.tty and math.floor(4 * fraction) > math.floor(4 * max(self.shown, 0)):
            self.stream.write(f'replay: {100 * fraction:.0f}% of {self.total} messages\n')
            self.shown = fraction

    def close(self) -> None:
        if self.tty and self.shown >= 0:  # end the bar's line
            self.stream.write('\n')


class _CsvWriter:
    """One row per cycle: stamp, lengths, actuator forces, every reaction component."""

    AXES = ('force_u', 'force_v', 'force_w', 'torque_u', 'torque_v', 'torque_w')

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream
        self.writer = csv.writer(stream)
        header = ['stamp_s'] + [f'limb{i}_length_m' for i in (1, 2, 3)]
        header += [f'limb{i}_actuator_force_N' for i in (1, 2, 3)]
        for i in (1, 2, 3):
            header += [f'limb{i}_spherical_{a}' for a in self.AXES[:3]]
            header += [f'limb{i}_prismatic_{a}' for a in self.AXES]
            header += [f'limb{i}_revolute_{a}' for a in self.AXES]
        header += ['condition_number', 'status']
        self.columns = len(header)
        self.writer.writerow(header)

    def row(self, outcome: Outcome, lengths: Sequence[float] | None) -> None:
        seconds, nanoseconds = divmod(abs(outcome.stamp_ns), 1_000_000_000)
        stamp = f'{"-" if outcome.stamp_ns < 0 else ""}{seconds}.{nanoseconds:09d}'
        if isinstance(outcome, Refused):  # the lengths when they were readable, no numbers
            cells = [stamp] + ([f'{x:.12g}' for x in lengths] if lengths else [''] * 3)
            self.writer.writerow(cells + [''] * (self.columns - len(cells) - 1)
                                 + [outcome.reason.value])
            return
        s = outcome.solution
        values = list(s.lengths) + list(s.actuator_forces)
        for k in range(3):
            values += list(s.spherical[k]) + list(s.prismatic[k]) + list(s.revolute[k])
        self.writer.writerow([stamp] + [f'{float(v):.12g}' for v in values]
                             + [f'{s.condition_number:.6g}', 'ok'])


def replay(input_path: Path, output_path: Path, *, params: dict[str, Any],
           joint_topic: str = '/joint_states', wrench_topic: str = '/platform_wrench',
           storage: str | None = None, csv_stream: IO[str] | None = None,
           progress: IO[str] | None = None, namespace: str = '') -> ReplaySummary:
    """
    Replay a bag through the monitoring cycle into a new bag; return what happened.

    Raises :class:`~rps_force_monitor.bag.storage.BagError` for an unusable bag (and then
    leaves no output behind) and :class:`~rps_force_monitor.errors.ConfigError` for bad
    parameters. A bag without the platform wrench topic is replayed when
    ``platform_wrench_required`` is false: every cycle with gravity alone.
    """
    mechanism_config = MechanismConfig.from_params(params)
    monitor_config = MonitorConfig.from_params(params)
    cycle = MonitorCycle(Mechanism(mechanism_config), monitor_config)
    summary = ReplaySummary()
    started = time.monotonic()
    with InputBag(input_path, joint_topic, wrench_topic,
                  wrench_required=monitor_config.platform_wrench_required) as source:
        if source.wrench_missing:
            summary.wrench_missing = (f'no {wrench_topic} {source.wrench_missing} in the bag: '
                                      'solved with gravity alone')
        topics = dict(REPLAY_TYPES)
        if not monitor_config.publish_tf:
            del topics['tf']
        if not monitor_config.publish_markers:
            del topics['reaction_markers']
        output = OutputBag(output_path, storage or source.storage, namespace, topics)
        meter = _Progress(source.message_count, progress) if progress is not None else None
        try:
            _run(source, output, cycle, mechanism_config, monitor_config, summary,
                 csv_stream, meter, f'{absolute_namespace(namespace).rstrip("/")}/{NODE_NAME}')
            output.close()
        except BaseException:
            output.abort()
            raise
        finally:
            if meter is not None:  # ends the bar's line, so that an ERROR gets its own
                meter.close()
        summary.written = {output_topic(topic, namespace): n
                           for topic, n in output.counts.items()}
    summary.time_jumps = cycle.time_jumps
    summary.seconds = time.monotonic() - started
    return summary


def _run(source: InputBag, output: OutputBag, cycle: MonitorCycle,
         mechanism_config: MechanismConfig, monitor_config: MonitorConfig,
         summary: ReplaySummary, csv_stream: IO[str] | None, progress: _Progress | None,
         node_name: str) -> None:
    types = message_types()
    geometry = cycle.mechanism.geometry
    prefix, base = monitor_config.frame_prefix, monitor_config.base_frame
    error_fraction = monitor_config.load_error_fraction
    # The node's templates, built from rosbags' serialiser: the bytes of the messages
    # output_messages, load_messages and tf_message build, written without building them.
    wire = OutputWire(types, serialise, deserialise, monitor_config.actuator_joints, prefix,
                      base_frame=base)
    loads = LoadWire(types, serialise, deserialise)
    tf, tf_wire = None, None
    if monitor_config.publish_tf:
        tf = TfSchedule(monitor_config.tf_period)
        tf_wire = TfWire(types, serialise, deserialise,
                         *transform_frames(prefix, base, monitor_config.platform_frame))
    table = _CsvWriter(csv_stream) if csv_stream is not None else None
    diagnostics: MonitorDiagnostics | None = None
    period = int(round(monitor_config.diagnostics_period * 1e9))
    next_report = 0
    # Events of the current batch in bag order: ('wrench', problem, t, jumps) or ('joint',
    # k, t, jumps), replayed into the diagnostics once the batch is solved; jumps is the
    # cycle's count of time jumps then, as the live node reports it.
    events: list[tuple[str, Any, int, int]] = []
    prepared: list[Prepared] = []
    outcomes: list[Outcome | None] = []
    lengths: list[Sequence[float] | None] = []

    def flush() -> None:
        nonlocal diagnostics, next_report
        solved = iter(cycle.solve_many(prepared))
        final = [outcome if outcome is not None else next(solved) for outcome in outcomes]
        for kind, value, log_time, jumps in events:
            if diagnostics is None:
                diagnostics = MonitorDiagnostics(
                    monitor_config, name=node_name, start_ns=log_time,
                    condition_number_limit=mechanism_config.condition_number_limit)
                next_report = log_time + period
            while log_time >= next_report:
                output.write('diagnostics', next_report, diagnostics_message(
                    types, next_report, diagnostics.report(next_report)))
                next_report += period
            if kind == 'wrench':
                diagnostics.record_wrench(value, log_time)
                continue
            outcome = final[value]
            diagnostics.time_jumps = jumps
            diagnostics.record_cycle(outcome, log_time)
            _account(summary, outcome)
            if table is not None:
                table.row(outcome, lengths[value])
            if isinstance(outcome, Solved):
                try:
                    write_solved(outcome, log_time)
                except ValueError as err:  # a stamp whose seconds do not fit the int32 field
                    raise BagError(f'output bag {str(output.path)!r} cannot be written: the '
                                   f'cycle at {log_time} ns: {err}') from err
        events.clear()
        prepared.clear()
        outcomes.clear()
        lengths.clear()

    def write_solved(outcome: Solved, log_time: int) -> None:
        """Write the outputs of one solved cycle, logged at ``log_time``."""
        solution = outcome.solution
        summary.actuator_series.append(
            (outcome.stamp_ns, *solution.actuator_forces.tolist()))  # type: ignore
        octets, spans = wire.fill(outcome)
        for index, first, end in spans:
            output.write_raw(OUTPUT_TOPICS[index], log_time, octets[first:end])
        overload, fraction = loads.encode(
            peak_load_fraction(load_magnitudes(solution), monitor_config), error_fraction)
        output.write_raw('overload', log_time, overload)
        output.write_raw('peak_load_fraction', log_time, fraction)
        if tf is not None and tf_wire is not None and tf.due(outcome.stamp_ns):
            output.write_raw('tf', log_time, tf_wire.encode(
                outcome.stamp_ns, transform_values(geometry, solution)))
        if monitor_config.publish_markers:  # as the node draws them; serialised one by one
            output.write('reaction_markers', log_time, marker_array(
                types, outcome.stamp_ns, pose_frame(prefix, base),
                marker_contents(geometry, outcome, monitor_config.marker_scale)))

    count = 0
    last_log_time = 0
    for topic, log_time, message in source.messages():
        count += 1
        last_log_time = log_time
        if topic == source.wrench_topic:
            summary.wrenches += 1
            problem = cycle.on_wrench(wrench_input(message))
            if problem is not None:
                summary.wrenches_rejected[problem.value] += 1
            events.append(('wrench', problem, log_time, cycle.time_jumps))
        else:
            summary.joint_states += 1
            item = cycle.prepare(joint_state_input(message))
            if isinstance(item, Prepared):
                prepared.append(item)
                outcomes.append(None)
                lengths.append(item.lengths)
            else:
                outcomes.append(item)
                lengths.append(None)
            events.append(('joint', len(outcomes) - 1, log_time, cycle.time_jumps))
            if len(prepared) >= BATCH:
                flush()
        if progress is not None and count % 500 == 0:
            progress.update(count)
    flush()
    if diagnostics is not None:  # the last, partial period
        output.write('diagnostics', last_log_time, diagnostics_message(
            types, last_log_time, diagnostics.report(last_log_time)))
        summary.peaks = dict(diagnostics.peak_loads)
    if progress is not None:
        progress.update(count)


def _account(summary: ReplaySummary, outcome: Outcome) -> None:
    if isinstance(outcome, Refused):
        summary.refused[outcome.reason.value] += 1
    else:
        summary.solved += 1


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
               'cycles were refused or time went backwards (see the summary); 2 bad arguments, '
               'parameters or bag (nothing written); 130 / 143 stopped by SIGINT / SIGTERM '
               '(nothing written).')
    parser.add_argument('input', metavar='INPUT_BAG', type=Path)
    parser.add_argument('--output', required=True, metavar='OUTPUT_BAG', type=Path,
                        help='the new bag to write (must not exist, unless --force)')
    parser.add_argument('--params-file', metavar='FILE', type=Path,
                        help='ROS 2 parameters file (default: the installed paper_3rps.yaml)')
    parser.add_argument('--joint-states-topic', default='/joint_states', metavar='TOPIC')
    parser.add_argument('--platform-wrench-topic', default='/platform_wrench', metavar='TOPIC')
    parser.add_argument('--storage', choices=sorted(STORAGES),
                        help="output storage (default: the input's)")
    parser.add_argument('--namespace', default='', help='prefix of the output topics')
    parser.add_argument('--csv', metavar='FILE.csv', type=Path, help='one row per cycle')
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
    try:
        with stop_on_signals():
            return _main(argv)
    except Terminated as err:
        return report_terminated(PROG, err)


def _main(argv: Sequence[str] | None) -> int:
    try:
        args = _parser().parse_args(argv)
        params_file = args.params_file or share_directory() / 'config' / 'paper_3rps.yaml'
        params = read_params_file(params_file)
        _check_outputs(args, params_file)
        with contextlib.ExitStack() as stack:
            bag = stack.enter_context(StagedOutput(args.output))
            table, picture = (None if path is None else stack.enter_context(StagedOutput(path))
                              for path in (args.csv, args.plot))
            csv_stream = (None if table is None else stack.enter_context(
                table.temporary.open('x', newline='', encoding='utf-8')))
            summary = replay(args.input, bag.temporary, params=params,
                             joint_topic=args.joint_states_topic,
                             wrench_topic=args.platform_wrench_topic, storage=args.storage,
                             csv_stream=csv_stream, progress=None if args.quiet else sys.stderr,
                             namespace=args.namespace)
            if csv_stream is not None:
                csv_stream.close()  # flushed now: a full disk is an error before the commit
            if picture is not None:
                from rps_force_monitor.bag.plot import plot_replay
                plot_replay(summary, picture.temporary)
            commit_all([bag, table, picture])  # last: SIGINT and SIGTERM are ignored now
    except (UsageError, RpsForceMonitorError, OSError) as err:  # BagError, ConfigError too
        text = ' '.join(str(err).splitlines())  # one line, whatever a library put in it
        print(f'ERROR: {text}', file=sys.stderr)
        return EXIT_FAILED
    _print_summary(summary, args.quiet)
    if summary.refused or summary.time_jumps:
        print(f'WARNING: {sum(summary.refused.values())} cycles refused, time went backwards '
              f'{summary.time_jumps} times', file=sys.stderr)
        return EXIT_REFUSED
    return EXIT_OK


def _check_outputs(args: Any, params_file: Path) -> None:
    """Refuse, before any work, every output that could destroy an input or fail late."""
    inputs = [args.input, params_file]
    if args.input.is_file() and (args.input.parent / 'metadata.yaml').is_file():
        inputs.append(args.input.parent)  # a bag's storage file: its folder is the bag
    check_output(args.output, option='--output', inputs=inputs, force=args.force)
    if args.output.exists() and not _is_bag_folder(args.output):  # what --force may replace
        raise UsageError(f'--output {str(args.output)!r} exists and is not a bag (no '
                         'metadata.yaml): not replacing it, --force or not')
    if args.csv is not None:
        check_output(args.csv, option='--csv', inputs=inputs, force=args.force,
                     suffixes=('.csv',))
    if args.plot is not None:
        from rps_force_monitor.bag.plot import formats
        check_output(args.plot, option='--plot', inputs=inputs, force=args.force,
                     suffixes=formats())
    check_apart({'--output': args.output, '--csv': args.csv, '--plot': args.plot})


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
