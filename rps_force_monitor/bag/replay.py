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
from collections.abc import Callable, Iterator, Sequence
import contextlib
import csv
import dataclasses
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, IO

import numpy as np
import numpy.typing as npt

from rps_force_monitor.bag.series import ReplaySeries
from rps_force_monitor.bag.storage import (
    absolute_namespace, BagError, deserialise, InputBag, message_types, output_topic, OutputBag,
    RawChunk, REPLAY_TYPES, serialise, STORAGES, typestore, UNREADABLE)
from rps_force_monitor.cli.arguments import ArgumentParser, positive_number, UsageError
from rps_force_monitor.cli.outputs import (
    check_apart, check_output, commit_all, raise_if_stopped, report_terminated, StagedOutput,
    stop_on_signals, Terminated)
from rps_force_monitor.cli.progress import announce_compiling, duration
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.core.results import CONDITION, SampleStatus, Solution
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.monitoring import inputs
from rps_force_monitor.monitoring.cycle import (
    INPUT_REFUSALS, MonitorCycle, Refusal, SAMPLE_REFUSALS, Solved, WrenchProblem)
from rps_force_monitor.monitoring.decode import decode_joint_states, decode_wrenches
from rps_force_monitor.monitoring.diagnostics import (
    load_magnitudes_many, MonitorDiagnostics, peak_load_fractions)
from rps_force_monitor.monitoring.fatigue import (
    DEFAULT_EXPONENTS, exponent_label, FatigueCounter, KINDS, N_REF, SignalFatigue)
from rps_force_monitor.monitoring.frames import (
    TfSchedule, transform_frames, transform_values_many)
from rps_force_monitor.monitoring.messages import (
    diagnostics_message, marker_array, marker_contents, OUTPUT_TOPICS, pose_frame)
from rps_force_monitor.monitoring.wire import LoadWire, OutputWire, TfWire
from rps_force_monitor.params.file import read_params_file
from rps_force_monitor.params.records import MechanismConfig, MonitorConfig
from rps_force_monitor.params.share import paper_params_file
from rps_force_monitor.params.tables import NODE_NAME

__all__ = ['ReplaySummary', 'fatigue_lines', 'main', 'replay', 'write_fatigue_csv']

EXIT_OK = 0
EXIT_REFUSED = 3  # the replay completed, but some cycles were refused or time jumped
EXIT_FAILED = 2
PROG = 'rps-force-replay'
# Messages decoded, solved and written together: bounded memory at NumPy's speed, and at
# least 32 chunks a bag, so that progress moves on a short one.
CHUNK = 8192
CHUNK_MIN = 256
IntArray = npt.NDArray[np.int64]


@dataclasses.dataclass
class ReplaySummary:
    """What a replay read, solved and refused, and each joint's peak load."""

    joint_states: int = 0
    wrenches: int = 0
    solved: int = 0
    refused: Counter[str] = dataclasses.field(default_factory=Counter)
    wrenches_rejected: Counter[str] = dataclasses.field(default_factory=Counter)
    time_jumps: int = 0
    condition_number_max: float = math.nan  # over the solved cycles
    # Each load's peak: (value, stamp ns, log time in s since the bag's start).
    peaks: dict[str, tuple[float, int, float]] = dataclasses.field(default_factory=dict)
    # Every solved cycle's loads and every refused cycle's time, for the plot.
    series: ReplaySeries = dataclasses.field(default_factory=ReplaySeries)
    written: dict[str, int] = dataclasses.field(default_factory=dict)  # by full topic name
    seconds: float = 0.0
    # Set when the bag has no platform wrench and the parameters allow it.
    wrench_missing: str = ''
    # With wohler_exponents: every signal's rainflow count and damage sums (fatigue).
    fatigue: list[SignalFatigue] = dataclasses.field(default_factory=list)

    def lines(self) -> list[str]:
        out = [f'cycles read {self.joint_states}, solved {self.solved}, refused '
               f'{sum(self.refused.values())}'
               + (' (' + ', '.join(f'{n} {r}' for r, n in sorted(self.refused.items())) + ')'
                  if self.refused else ''),
               f'platform wrenches read {self.wrenches}, not taken '
               f'{sum(self.wrenches_rejected.values())}'
               + (' (' + ', '.join(f'{n} {r}' for r, n in sorted(self.wrenches_rejected.items()))
                  + ')' if self.wrenches_rejected else ''),
               f'time went backwards {self.time_jumps} times'
               + (' (each time the cycle reset)' if self.time_jumps else ''),
               f'largest condition number {self.condition_number_max:.4g}',
               f'messages written {sum(self.written.values())} in {self.seconds:.2f} s '
               f'({self.joint_states / max(self.seconds, 1e-9):,.0f} cycles/s)']
        if self.written:
            out.append('  ' + ', '.join(f'{topic} {n}' for topic, n in self._by_topic()))
        if self.wrench_missing:
            out.insert(0, self.wrench_missing)
        if self.peaks:
            out.append("peak loads (N, N m), the stamp (s) and the time since the bag's start "
                       '(s) they came at:')
            for key in sorted(self.peaks):
                value, stamp, since = self.peaks[key]
                out.append(f'  {key:24s} {value:10.3f}  at {stamp * 1e-9:.6f}  '
                           f'(+{since:.3f} s)')
        out += fatigue_lines(self.fatigue)
        return out

    def _by_topic(self) -> list[tuple[str, int]]:
        """Return (topic, messages) written, the nine reaction topics as one."""
        grouped: dict[str, int] = {}
        for topic, count in self.written.items():
            head, found, _ = topic.rpartition('/reactions/')
            key = f'{head}/reactions/* (9 topics)' if found else topic
            grouped[key] = grouped.get(key, 0) + count
        return list(grouped.items())


def fatigue_lines(signals: Sequence[SignalFatigue]) -> list[str]:
    """Return the summary's fatigue lines: per joint load, the worst DEL at each exponent."""
    if not signals:
        return []
    exponents = signals[0].exponents
    n_ref = f'{signals[0].n_ref:.0e}'.replace('e+0', 'e').replace('e+', 'e')
    out = [f'fatigue (rainflow, ASTM E1049-85; DEL = (sum n S^m / {n_ref})^(1/m) of the signed '
           'ranges S), the worst signal of each joint load:']
    for kind in KINDS:
        mine = [s for s in signals if s.kind == kind]
        cells = []
        for k, m in enumerate(exponents):
            worst = max(mine, key=lambda s: s.equivalent_loads()[k])
            cells.append(f'm={exponent_label(m)} {worst.equivalent_loads()[k]:9.3f} '
                         f'{worst.unit} ({worst.name})')
        out.append(f'  {kind:16s} ' + ', '.join(cells))
    return out


def write_fatigue_csv(stream: IO[str], signals: Sequence[SignalFatigue]) -> None:
    """Write the ``--fatigue`` table: a row per signal, its counts, D_m and DEL_m per m."""
    writer = csv.writer(stream)
    exponents = signals[0].exponents if signals else DEFAULT_EXPONENTS
    header = ['signal', 'unit', 'cycles', 'max_range']
    for m in exponents:
        header += [f'damage_sum_m{exponent_label(m)}', f'del_m{exponent_label(m)}']
    writer.writerow(header)
    for s in signals:
        cells = [s.name, s.unit, repr(s.cycles), repr(s.max_range)]
        for d, e in zip(s.damage, s.equivalent_loads()):
            cells += [repr(d), repr(e)]
        writer.writerow(cells)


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
        # A refused row's empty cells between its lengths and its status.
        self.empty = ',' * (len(header) - 4)
        self.writer.writerow(header)

    def rows(self, chunk: _Chunk) -> None:
        """
        Write a row for every joint_states of a chunk, in the bag's order.

        What ``csv.writer`` would write of the cells (none needs quoting), each
        solved row formatted by one ``%`` of :data:`_SOLVED_CELLS` rather than a
        format and a ``writerow`` per cell; the chunk's rows in one write.
        """
        joints = np.flatnonzero(chunk.is_joint)
        solved = chunk.solved_index[joints]
        ok = solved >= 0
        rows = chunk.rows[solved[ok]]
        numbers = np.concatenate((chunk.out[joints[ok], :3], rows[:, _CSV_COLUMNS],
                                  rows[:, CONDITION, None]), axis=1) + 0.0  # no -0
        cells = map(_SOLVED_CELLS.__mod__, map(tuple, numbers.tolist()))
        lines = []
        for k, stamp_ns, is_ok in zip(joints.tolist(), chunk.events[joints, 1].tolist(),
                                      ok.tolist()):
            seconds, nanoseconds = divmod(abs(stamp_ns), 1_000_000_000)
            stamp = f'{"-" if stamp_ns < 0 else ""}{seconds}.{nanoseconds:09d},'
            if is_ok:
                lines.append(stamp + next(cells))
                continue
            # Refused: the lengths when they were readable, no numbers.
            lengths = (_LENGTH_CELLS % tuple((chunk.out[k, :3] + 0.0).tolist())
                       if chunk.prepared_mask[k] else ',,')
            lines.append(f'{stamp}{lengths}{self.empty}{_REFUSALS[chunk.reason[k]].value}\r\n')
        self.stream.write(''.join(lines))


# The kernel row's columns in the CSV's order: the actuator forces, then limb by limb
# the spherical force, the prismatic and the revolute wrench.
_CSV_COLUMNS = np.array(list(range(3)) + [
    c for k in range(3) for c in (*range(3 + 3 * k, 6 + 3 * k), *range(12 + 6 * k, 18 + 6 * k),
                                  *range(30 + 6 * k, 36 + 6 * k))], dtype=np.intp)
# A solved row after its stamp, as csv.writer ends a row: the lengths, the columns above
# (%.12g, as format's .12g) and the condition number.
_LENGTH_CELLS = ','.join(['%.12g'] * 3)
_SOLVED_CELLS = ','.join(['%.12g'] * (3 + len(_CSV_COLUMNS))) + ',%.6g,ok\r\n'


def replay(input_path: Path, output_path: Path | None, *, params: dict[str, Any],
           joint_topic: str = '/joint_states', wrench_topic: str = '/platform_wrench',
           storage: str | None = None, csv_stream: IO[str] | None = None,
           progress: IO[str] | None = None, namespace: str = '',
           wohler_exponents: Sequence[float] | None = None) -> ReplaySummary:
    """
    Replay a bag through the monitoring cycle into a new bag; return what happened.

    With ``output_path`` None no bag is written: the summary (and the CSV) only.
    Raises :class:`~rps_force_monitor.bag.storage.BagError` for an unusable bag (and then
    leaves no output behind) and :class:`~rps_force_monitor.errors.ConfigError` for bad
    parameters. A bag without the platform wrench topic is replayed when
    ``platform_wrench_required`` is false: every cycle with gravity alone. With
    ``wohler_exponents``, every signal of :mod:`~rps_force_monitor.monitoring.fatigue`
    is counted over the solved cycles in bag order (a refused cycle is absent from the
    histories) into ``summary.fatigue``.
    """
    mechanism_config = MechanismConfig.from_params(params)
    monitor_config = MonitorConfig.from_params(params)
    cycle = MonitorCycle(Mechanism(mechanism_config), monitor_config)
    summary = ReplaySummary()
    fatigue = (None if wohler_exponents is None
               else FatigueCounter(wohler_exponents, n_ref=N_REF))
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
        output: OutputBag | _NoOutput = (
            _NoOutput() if output_path is None
            else OutputBag(output_path, storage or source.storage, namespace, topics))
        meter = _Progress(source.joint_count, progress) if progress is not None else None
        try:
            _run(source, output, cycle, mechanism_config, monitor_config, summary,
                 csv_stream, meter, f'{absolute_namespace(namespace).rstrip("/")}/{NODE_NAME}',
                 fatigue)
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
    if fatigue is not None:
        summary.fatigue = fatigue.results()
    summary.seconds = time.monotonic() - started
    return summary


class _NoOutput:
    """Where a replay without an output bag writes: nowhere."""

    path = Path('(none)')
    counts: dict[str, int] = {}

    def write(self, topic: str, timestamp: int, message: Any) -> None:
        """Write nothing."""

    def write_cycles(self, times: list[int], columns: list[tuple[str, list[Any]]]) -> None:
        """Write nothing."""

    def close(self) -> None:
        """Close nothing."""

    def abort(self) -> None:
        """Delete nothing."""


def _run(source: InputBag, output: OutputBag | _NoOutput, cycle: MonitorCycle,
         mechanism_config: MechanismConfig, monitor_config: MonitorConfig,
         summary: ReplaySummary, csv_stream: IO[str] | None, progress: _Progress | None,
         node_name: str, fatigue: FatigueCounter | None = None) -> None:
    """Stream the bag through the cycle a chunk at a time, and write what each chunk gives."""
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
    writer = _ChunkWriter(output, cycle, monitor_config, wire, LoadWire(
        types, serialise, deserialise), tf_wire, summary)
    reports = _Reports(output, types, monitor_config, mechanism_config, node_name,
                       int(round(monitor_config.diagnostics_period * 1e9)))
    table = _CsvWriter(csv_stream) if csv_stream is not None else None
    summary.series = ReplaySeries.for_config(monitor_config, source.start_ns)
    store = typestore()

    def decoded(raw: bytes, msgtype: str) -> Any:
        try:
            return store.deserialize_cdr(raw, msgtype)
        except UNREADABLE as err:  # the bytes', not the decoder's: the bag is damaged
            raise BagError(f'input bag {str(source.path)!r} is corrupt: '
                           f'{" ".join(str(err).split()) or type(err).__name__}') from err

    cycles = 0
    for chunk in source.chunks(min(CHUNK, max(CHUNK_MIN, source.message_count // 32))):
        events, values = _events(cycle, chunk, decoded)
        jumps_before = cycle.time_jumps
        verdicts, out = cycle.prepare_events(events, values)
        prepared, rows, status = cycle.solve_events(events, verdicts, out)
        result = _Chunk(chunk.log_times, events, values, verdicts, out, prepared, rows, status,
                        jumps_before)
        _account(summary, result)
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


def _events(cycle: MonitorCycle, chunk: RawChunk,
            deserialise: Callable[[bytes, str], Any]) -> tuple[IntArray, FloatArray]:
    """Decode a chunk in bulk and lay it out as the input step's events (monitoring.inputs)."""
    n = len(chunk.log_times)
    events = np.zeros((n, 3), dtype=np.int64)
    values = np.zeros((n, inputs.EVENT_FLOATS))
    joint_rows, wrench_rows = np.flatnonzero(chunk.is_joint), np.flatnonzero(~chunk.is_joint)
    for wrench_run in decode_wrenches(chunk.wrenches, deserialise):
        at = wrench_rows[wrench_run.index]
        events[at, 0] = inputs.WRENCH
        events[at, 1] = wrench_run.stamp_ns
        events[at, 2] = cycle.frame_code(wrench_run.frame_id)
        values[at] = wrench_run.values
    for run in decode_joint_states(chunk.joint_states, deserialise):
        at = joint_rows[run.index]
        velocities = run.velocities.shape[1]
        code, picked, _ = cycle.pick(run.names, run.positions.shape[1], velocities)
        events[at, 0] = inputs.JOINTS_WITH_VELOCITIES if velocities else inputs.JOINTS
        events[at, 1] = run.stamp_ns
        events[at, 2] = code
        if code == inputs.PREPARED:
            values[at, :3] = run.positions[:, picked]
            if velocities:
                values[at, 3:] = run.velocities[:, picked]
    return events, values


_REFUSALS = tuple(Refusal)


class _Chunk:
    """What the cycle made of a chunk: each joint_states' outcome, the solved cycles' numbers."""

    def __init__(self, log_times: IntArray, events: IntArray, values: FloatArray,
                 verdicts: IntArray, out: FloatArray, prepared: npt.NDArray[np.intp],
                 rows: FloatArray, status: npt.NDArray[np.intp], jumps_before: int) -> None:
        self.log_times = log_times
        self.events, self.values, self.out = events, values, out
        self.is_joint = events[:, 0] != inputs.WRENCH
        self.jumps = jumps_before + np.cumsum(verdicts[:, 2])  # the count after each event
        # Each event's refusal as an index in Refusal (-1 none), its solve's row (-1 none).
        reason = np.full(len(events), -1, dtype=np.intp)
        for code, refusal in INPUT_REFUSALS.items():
            reason[self.is_joint & (verdicts[:, 0] == code)] = _REFUSALS.index(refusal)
        for sample, refusal in SAMPLE_REFUSALS.items():
            reason[prepared[status == sample]] = _REFUSALS.index(refusal)
        self.reason = reason
        ok = status == SampleStatus.OK
        self.solved = prepared[ok]  # event indices, in bag order
        self.rows = rows[ok]
        self.loads = load_magnitudes_many(self.rows)
        self.refused_rows = np.flatnonzero(reason >= 0)
        self.refusals = [_REFUSALS[k] for k in reason[self.refused_rows].tolist()]
        self.wrench_rows = np.flatnonzero(~self.is_joint)
        self.problems = verdicts[self.wrench_rows, 0]
        # Where each event's solved cycle is among self.solved, for the CSV.
        self.solved_index = np.full(len(events), -1, dtype=np.intp)
        self.solved_index[self.solved] = np.arange(len(self.solved))
        self.prepared_mask = np.zeros(len(events), dtype=bool)
        self.prepared_mask[prepared] = True


_PROBLEMS = {inputs.NON_FINITE: WrenchProblem.NON_FINITE,
             inputs.UNKNOWN_FRAME: WrenchProblem.UNKNOWN_FRAME}


class _Reports:
    """/diagnostics every diagnostics_period of log time, as a node on the bag's /clock."""

    def __init__(self, output: OutputBag | _NoOutput, types: Any, monitor_config: MonitorConfig,
                 mechanism_config: MechanismConfig, node_name: str, period: int) -> None:
        self.output, self.types, self.period = output, types, period
        self.config, self.limit = monitor_config, mechanism_config.condition_number_limit
        self.name = node_name
        self.diagnostics: MonitorDiagnostics | None = None
        self.next_report = 0
        self.last_time = 0

    def periods(self, chunk: _Chunk) -> Iterator[tuple[int, int, int | None]]:
        """
        Record the chunk period by period; yield (first event, end, report time or None).

        Each span of events lies in one report period; a report time follows a span when
        the next event is at or after it (and with it any report of an empty period).
        """
        times = chunk.log_times
        if not len(times):
            return
        if self.diagnostics is None:
            self.diagnostics = MonitorDiagnostics(self.config, name=self.name,
                                                  start_ns=int(times[0]),
                                                  condition_number_limit=self.limit)
            self.next_report = int(times[0]) + self.period
        first = 0
        while first < len(times):
            end = int(np.searchsorted(times, self.next_report, side='left'))
            self._record(chunk, first, end)
            if end < len(times):
                yield first, end, self.next_report
                self.next_report += self.period
            else:
                yield first, end, None
            first = end
        self.last_time = int(times[-1])

    def _record(self, chunk: _Chunk, first: int, end: int) -> None:
        if end <= first:
            return
        diagnostics = self.diagnostics
        assert diagnostics is not None
        joints = first + np.flatnonzero(chunk.is_joint[first:end])
        lo, hi = np.searchsorted(chunk.solved, (first, end))
        solved = chunk.solved[lo:hi]
        w_lo, w_hi = np.searchsorted(chunk.wrench_rows, (first, end))
        wrenches, codes = chunk.wrench_rows[w_lo:w_hi], chunk.problems[w_lo:w_hi]
        reasons = chunk.reason[joints]
        diagnostics.record_many(
            joint_times=chunk.log_times[joints],
            refusals=Counter(_REFUSALS[k] for k in reasons[reasons >= 0].tolist()),
            solved_stamps=chunk.events[solved, 1], solved_times=chunk.log_times[solved],
            conditions=chunk.rows[lo:hi, CONDITION], loads=chunk.loads[lo:hi],
            wrench_times=chunk.log_times[wrenches],
            wrench_problems=Counter(_PROBLEMS[c] for c in codes[codes != 0].tolist()),
            time_jumps=int(chunk.jumps[joints[-1]]) if len(joints) else diagnostics.time_jumps)

    def write(self, at: int) -> None:
        """Write the report of the period ending at ``at`` (ns of log time), and any empty ones."""
        assert self.diagnostics is not None
        self.output.write('diagnostics', at, diagnostics_message(
            self.types, at, self.diagnostics.report(at)))

    def finish(self) -> None:
        """Write the last, partial period's report."""
        if self.diagnostics is not None:
            self.write(self.last_time)

    def peaks(self, start_ns: int) -> dict[str, tuple[float, int, float]]:
        """Return each load's peak, its stamp and its log time in s since ``start_ns``."""
        if self.diagnostics is None:
            return {}
        times = self.diagnostics.peak_times
        return {key: (value, stamp, (times[key] - start_ns) * 1e-9)
                for key, (value, stamp) in self.diagnostics.peak_loads.items()}


class _ChunkWriter:
    """Write the outputs of a chunk's solved cycles, each topic's bytes made in bulk."""

    def __init__(self, output: OutputBag | _NoOutput, cycle: MonitorCycle, config: MonitorConfig,
                 wire: OutputWire, loads: LoadWire, tf_wire: TfWire | None,
                 summary: ReplaySummary) -> None:
        self.output, self.cycle, self.config = output, cycle, config
        self.wire, self.loads, self.tf_wire = wire, loads, tf_wire
        self.tf = TfSchedule(config.tf_period) if tf_wire is not None else None
        self.summary = summary
        self.types = message_types() if config.publish_markers else None

    def write(self, chunk: _Chunk, first: int, end: int) -> None:
        """Write the outputs of the solved cycles among events ``first`` to ``end``."""
        lo, hi = (int(k) for k in np.searchsorted(chunk.solved, (first, end)))
        if hi <= lo:
            return
        solved = chunk.solved[lo:hi]
        rows = chunk.rows[lo:hi]
        stamps = chunk.events[solved, 1]
        times = chunk.log_times[solved].tolist()
        measured = chunk.events[solved, 0] == inputs.JOINTS_WITH_VELOCITIES
        try:
            topics: list[tuple[str, list[Any]]] = self._outputs(  # messages, or None: none
                stamps, chunk.values[solved], measured, rows)
        except ValueError as err:  # a stamp whose seconds do not fit the int32 field
            raise BagError(f'output bag {str(self.output.path)!r} cannot be written: {err}') \
                from err
        fractions = peak_load_fractions(chunk.loads[lo:hi], self.config)
        overloads, peaks = self.loads.encode_batch(fractions, self.config.load_error_fraction)
        topics += [('overload', overloads), ('peak_load_fraction', peaks)]
        if self.tf is not None and self.tf_wire is not None:
            due = np.array([self.tf.due(s) for s in stamps.tolist()], dtype=bool)
            lengths = chunk.out[solved, :3]
            encoded = iter(self.tf_wire.encode_batch(stamps[due], transform_values_many(
                self.cycle.mechanism.geometry, lengths[due], rows[due])))
            topics.append(('tf', [next(encoded) if d else None for d in due.tolist()]))
        if self.types is not None:  # as the node draws them; serialised one by one
            topics.append(('reaction_markers', self._markers(chunk, solved, rows)))
        self.output.write_cycles(times, topics)

    def _outputs(self, stamps: IntArray, values: FloatArray, measured: npt.NDArray[np.bool_],
                 rows: FloatArray) -> list[tuple[str, list[bytes]]]:
        """Return each output topic's messages, the cycles with and without velocities merged."""
        groups = [(mask, velocities) for mask, velocities in ((measured, True), (~measured, False))
                  if mask.any()]
        if len(groups) == 1:
            mask, velocities = groups[0]
            return [(OUTPUT_TOPICS[t], data) for t, data in self.wire.fill_batch(
                stamps, values[:, :3], values[:, 3:] if velocities else None, rows)]
        parts = [dict(self.wire.fill_batch(stamps[mask], values[mask, :3],
                                           values[mask, 3:] if velocities else None, rows[mask]))
                 for mask, velocities in groups]
        merged = []
        for t in parts[0]:
            picks = [iter(parts[0][t]), iter(parts[1][t])]
            merged.append((OUTPUT_TOPICS[t], [next(picks[0] if m else picks[1])
                                              for m in measured.tolist()]))
        return merged

    def _markers(self, chunk: _Chunk, solved: npt.NDArray[np.intp],
                 rows: FloatArray) -> list[bytes]:
        config, geometry, types = self.config, self.cycle.mechanism.geometry, self.types
        assert types is not None
        frame = pose_frame(config.frame_prefix, config.base_frame)
        markers = []
        for j, k in enumerate(solved.tolist()):
            stamp = int(chunk.events[k, 1])
            v = chunk.values[k].tolist()
            measured = chunk.events[k, 0] == inputs.JOINTS_WITH_VELOCITIES
            outcome = Solved(stamp, (v[0], v[1], v[2]), (v[3], v[4], v[5]) if measured else None,
                             Solution(chunk.out[k, :3], rows[j]))
            markers.append(serialise(marker_array(types, stamp, frame, marker_contents(
                geometry, outcome, config.marker_scale))))
        return markers


def _account(summary: ReplaySummary, chunk: _Chunk) -> None:
    summary.joint_states += int(np.count_nonzero(chunk.is_joint))
    summary.wrenches += len(chunk.wrench_rows)
    summary.solved += len(chunk.solved)
    if len(chunk.rows):
        top = float(np.max(chunk.rows[:, CONDITION]))
        summary.condition_number_max = top if math.isnan(summary.condition_number_max) else max(
            summary.condition_number_max, top)
    summary.refused.update(r.value for r in chunk.refusals)
    summary.wrenches_rejected.update(_PROBLEMS[c].value for c in chunk.problems.tolist() if c)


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
    parser.add_argument('input', metavar='INPUT_BAG', type=Path,
                        help='the bag to replay: its folder (sqlite3 or mcap), or its one '
                             'storage file')
    parser.add_argument('--output', required=True, metavar='OUTPUT_BAG', type=Path,
                        help='the new bag to write (must not exist, unless --force)')
    parser.add_argument('--params-file', metavar='FILE', type=Path,
                        help='ROS 2 parameters file (default: the installed paper_3rps.yaml)')
    parser.add_argument('--joint-states-topic', default='/joint_states', metavar='TOPIC',
                        help='the sensor_msgs/JointState topic (default /joint_states)')
    parser.add_argument('--platform-wrench-topic', default='/platform_wrench', metavar='TOPIC',
                        help='the geometry_msgs/WrenchStamped topic (default /platform_wrench)')
    parser.add_argument('--storage', choices=sorted(STORAGES),
                        help="output storage (default: the input's)")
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
    try:
        with stop_on_signals():
            return _main(argv)
    except Terminated as err:
        return report_terminated(PROG, err)


def _main(argv: Sequence[str] | None) -> int:
    try:
        args = _parser().parse_args(argv)
        params_file = args.params_file or paper_params_file()
        params = read_params_file(params_file)
        _check_outputs(args, params_file)
        if not args.quiet:
            announce_compiling(PROG)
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
                             namespace=args.namespace, wohler_exponents=exponents)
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
