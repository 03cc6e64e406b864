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
time, as a live node on the bag's ``/clock`` would publish it. With ``wrench_source:
efforts`` the platform wrench of every cycle is the one estimated from the
``joint_states`` efforts, each message through the live node's own calls
(:mod:`rps_force_monitor.bag.effort_chunk`), and ``estimated_wrench``,
``effort_residual`` and ``contact`` are written beside the rest; the summary lists the
contacts.

Its command line is :mod:`rps_force_monitor.cli.replay`.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
from pathlib import Path
import time
from typing import Any, IO

from rps_force_monitor.bag.chunk_writer import Chunk, ChunkWriter, CsvWriter, NoOutput
from rps_force_monitor.bag.effort_chunk import cross_check_chunk, effort_chunk
from rps_force_monitor.bag.events import bag_deserialiser, chunk_events
from rps_force_monitor.bag.reports import (
    account, DiagnosticsReports, fatigue_lines, ReplaySummary, write_fatigue_csv, wrong_setup)
from rps_force_monitor.bag.series import ReplaySeries
from rps_force_monitor.bag.storage import (
    absolute_namespace, deserialise, EFFORT_TYPES, InputBag, message_types, output_topic,
    OutputBag, REPLAY_TYPES, serialise)
from rps_force_monitor.cli.outputs import raise_if_stopped
from rps_force_monitor.cli.progress import duration
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.monitoring.cycle import MonitorCycle
from rps_force_monitor.monitoring.decode import JointStateRun, WrenchRun
from rps_force_monitor.monitoring.effort_cycle import EffortCycle
from rps_force_monitor.monitoring.efforts import EffortMonitor
from rps_force_monitor.monitoring.fatigue import FatigueCounter, N_REF
from rps_force_monitor.monitoring.frames import transform_frames
from rps_force_monitor.monitoring.wire import EffortWire, LoadWire, OutputWire, TfWire
from rps_force_monitor.params.records import MechanismConfig, MonitorConfig
from rps_force_monitor.params.tables import NODE_NAME

# The summary and the fatigue table are bag.reports'; re-exported here, where the replay's
# users have always found them. The command is rps_force_monitor.cli.replay.
__all__ = ['ReplaySummary', 'fatigue_lines', 'replay', 'write_fatigue_csv']

# Messages decoded, solved and written together: bounded memory at NumPy's speed, and at
# least 32 chunks a bag, so that progress moves on a short one.
CHUNK = 8192
CHUNK_MIN = 256


class _Progress:
    """A progress bar of cycles on stderr when it is a terminal, a line per quarter otherwise."""

    def __init__(self, total: int, stream: IO[str]) -> None:
        self.total, self.stream = max(total, 1), stream
        self.tty = stream.isatty()
        self.shown = -1.0
        self.start = time.monotonic()

    def update(self, done: int) -> None:
        fraction = min(done / self.total, 1.0)
        if self.tty and (fraction - self.shown >= 0.005 or fraction == 1.0):
            bar = '#' * int(40 * fraction)
            elapsed = max(time.monotonic() - self.start, 1e-9)
            rate = done / elapsed
            left = (self.total - done) / rate if done else math.inf
            self.stream.write(f'\rreplay [{bar:40s}] {100 * fraction:5.1f}% {done:,}/'
                              f'{self.total:,} cycles, {rate:,.0f} cycles/s, '
                              f'{duration(left)} left ')
            self.stream.flush()
            self.shown = fraction
        elif not self.tty and math.floor(4 * fraction) > math.floor(4 * max(self.shown, 0)):
            self.stream.write(f'replay: {100 * fraction:.0f}% of {self.total} cycles\n')
            self.shown = fraction

    def close(self) -> None:
        if self.tty and self.shown >= 0:  # end the bar's line
            self.stream.write('\n')


def replay(input_path: Path, output_path: Path | None, *, params: dict[str, Any],
           joint_topic: str = '/joint_states', wrench_topic: str = '/platform_wrench',
           storage: str | None = None, csv_stream: IO[str] | None = None,
           progress: IO[str] | None = None, namespace: str = '',
           wohler_exponents: Sequence[float] | None = None,
           compression: str | None = None) -> ReplaySummary:
    """
    Replay a bag through the monitoring cycle into a new bag; return what happened.

    With ``output_path`` None no bag is written: the summary (and the CSV) only.
    Raises :class:`~rps_force_monitor.bag.storage.BagError` for an unusable bag (and then
    leaves no output behind) and :class:`~rps_force_monitor.errors.ConfigError` for bad
    parameters. A bag without the platform wrench topic is replayed when
    ``platform_wrench_required`` is false: every cycle with gravity alone. With
    ``wohler_exponents``, every signal of :mod:`~rps_force_monitor.monitoring.fatigue`
    is counted over the solved cycles in bag order (a refused cycle is absent from the
    histories) into ``summary.fatigue``. ``compression`` is the output's chunk
    compression (:func:`~rps_force_monitor.bag.storage.chunk_compression`).
    """
    mechanism_config = MechanismConfig.from_params(params)
    monitor_config = MonitorConfig.from_params(params)
    mechanism = Mechanism(mechanism_config)
    cycle = MonitorCycle(mechanism, monitor_config)
    efforts = (EffortCycle(cycle, mechanism, monitor_config) if cycle.efforts_source
               else None)
    summary = ReplaySummary()
    fatigue = (None if wohler_exponents is None
               else FatigueCounter(wohler_exponents, n_ref=N_REF))
    started = time.monotonic()
    with InputBag(input_path, joint_topic, wrench_topic,
                  wrench_required=monitor_config.platform_wrench_required and efforts is None
                  ) as source:
        if source.wrench_missing and efforts is None:
            summary.wrench_missing = (f'no {wrench_topic} {source.wrench_missing} in the bag: '
                                      'solved with gravity alone')
        topics = dict(REPLAY_TYPES)
        if not monitor_config.publish_tf:
            del topics['tf']
        if not monitor_config.publish_markers:
            del topics['reaction_markers']
        if efforts is not None:
            topics.update(EFFORT_TYPES)
        elif monitor_config.consistency_threshold > 0.0:  # the sensor's cross-check
            topics['effort_residual'] = EFFORT_TYPES['effort_residual']
        output: OutputBag | NoOutput = (
            NoOutput() if output_path is None
            else OutputBag(output_path, storage or source.storage, namespace, topics,
                           compression))
        meter = _Progress(source.joint_count, progress) if progress is not None else None
        try:
            _run(source, output, cycle, mechanism_config, monitor_config, summary,
                 csv_stream, meter, f'{absolute_namespace(namespace).rstrip("/")}/{NODE_NAME}',
                 fatigue, efforts)
            output.close()
        except BaseException:
            output.abort()
            raise
        finally:
            if meter is not None:  # ends the bar's line, so that an ERROR gets its own
                meter.close()
        summary.written = {output_topic(topic, namespace): n
                           for topic, n in output.counts.items()}
        summary.salvaged = source.salvaged
    summary.time_jumps = cycle.time_jumps
    summary.wrong_setup = wrong_setup(summary, monitor_config)
    if efforts is not None:
        summary.contacts = list(efforts.contact.contacts)
    if fatigue is not None:
        summary.fatigue = fatigue.results()
    summary.seconds = time.monotonic() - started
    return summary


def _note_setup(summary: ReplaySummary, cycle: MonitorCycle, wrench_runs: list[WrenchRun],
                joint_runs: list[JointStateRun]) -> None:
    """Count the wrenches of frames no parameter names and the joint_states refused by name."""
    for wrenches in wrench_runs:
        if cycle.frame_code(wrenches.frame_id) < 0:
            summary.unknown_frames[wrenches.frame_id] += len(wrenches.index)
    for states in joint_runs:
        code, _, detail = cycle.pick(states.names, states.positions.shape[1],
                                     states.velocities.shape[1])
        if detail:
            summary.joint_problems[detail] += len(states.index)


def _run(source: InputBag, output: OutputBag | NoOutput, cycle: MonitorCycle,
         mechanism_config: MechanismConfig, monitor_config: MonitorConfig,
         summary: ReplaySummary, csv_stream: IO[str] | None, progress: _Progress | None,
         node_name: str, fatigue: FatigueCounter | None = None,
         efforts: EffortCycle | None = None) -> None:
    """
    Stream the bag through the cycle a chunk at a time, and write what each chunk gives.

    With ``efforts`` (``wrench_source: efforts``) each chunk goes through it message by
    message (:mod:`rps_force_monitor.bag.effort_chunk`), else in vectorised batches.
    """
    types = message_types()
    # The node's templates, built from rosbags' serialiser: the bytes of the messages
    # output_messages, load_messages and tf_message build, written without building them.
    wire = OutputWire(types, serialise, deserialise, monitor_config.actuator_joints,
                      monitor_config.frame_prefix, base_frame=monitor_config.base_frame)
    tf_wire = None
    if monitor_config.publish_tf:
        tf_wire = TfWire(types, serialise, deserialise, *transform_frames(
            monitor_config.frame_prefix, monitor_config.base_frame,
            monitor_config.platform_frame))
    writer = ChunkWriter(output, cycle, monitor_config, wire, LoadWire(
        types, serialise, deserialise), tf_wire)
    reports = DiagnosticsReports(output, types, monitor_config, mechanism_config, node_name,
                                 int(round(monitor_config.diagnostics_period * 1e9)))
    table = CsvWriter(csv_stream) if csv_stream is not None else None
    summary.series = ReplaySeries.for_config(monitor_config, source.start_ns)
    decoded = bag_deserialiser(source.path)
    cycles = 0
    # The sensor's cross-check against the efforts, as the live node's (effort_residual).
    cross_check = (EffortMonitor(cycle.mechanism, monitor_config)
                   if efforts is None and monitor_config.consistency_threshold > 0.0 else None)
    effort_wire = None if efforts is None and cross_check is None else EffortWire(
        types, serialise, deserialise, monitor_config.actuator_joints,
        f'{monitor_config.frame_prefix}{monitor_config.platform_frame}')
    for chunk in source.chunks(min(CHUNK, max(CHUNK_MIN, source.message_count // 32))):
        events, values, wrench_runs, joint_runs, efforts_read = chunk_events(
            cycle, chunk, decoded)
        _note_setup(summary, cycle, wrench_runs if efforts is None else [], joint_runs)
        if efforts is not None and effort_wire is not None:  # message by message, as live
            result = effort_chunk(efforts, chunk, events, values, wrench_runs, joint_runs,
                                  effort_wire)
        else:
            jumps_before = cycle.time_jumps
            verdicts, out = cycle.prepare_events(events, values)
            prepared, rows, status = cycle.solve_events(events, verdicts, out)
            result = Chunk(chunk.log_times, events, values, verdicts, out, prepared, rows,
                           status, jumps_before)
            if cross_check is not None and effort_wire is not None:
                cross_check_chunk(cross_check, result, efforts_read, effort_wire)
        account(summary, result)
        summary.series.add_solved(result.log_times[result.solved], result.loads,
                                  result.rows[:, :3])
        summary.series.add_refused(result.log_times[result.refused_rows],
                                   [r.value for r in result.refusals])
        if table is not None:
            table.rows(result)
        if fatigue is not None:  # the solved cycles' rows, in bag order
            fatigue.add_rows(result.rows)
        # Outputs and reports in log-time order: each report before the cycles at its time.
        for first, end, report_at in reports.periods(result):
            writer.write(result, first, end)
            if report_at is not None:
                reports.write(report_at)
        cycles += len(chunk.joint_states)
        raise_if_stopped()  # between chunks: a signal whose exception was swallowed
        if progress is not None:
            progress.update(cycles)
    reports.finish()
    summary.peaks = reports.peaks(source.start_ns)
    if progress is not None:
        progress.update(cycles)
