"""
The replay's reports: its summary, its fatigue table and its ``/diagnostics``.

:class:`ReplaySummary` is what a replay read, solved and refused (the command's summary
lines); :func:`write_fatigue_csv` writes the ``--fatigue`` table; :class:`DiagnosticsReports`
writes ``/diagnostics`` into the output bag every ``diagnostics_period`` of log time, as a
live node on the bag's ``/clock`` would publish it.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator, Sequence
import csv
import dataclasses
import math
from typing import Any, IO

import numpy as np

from rps_force_monitor.bag.chunk_writer import Chunk, NoOutput, REFUSALS
from rps_force_monitor.bag.series import ReplaySeries
from rps_force_monitor.bag.storage import OutputBag
from rps_force_monitor.core.results import CONDITION
from rps_force_monitor.monitoring import inputs
from rps_force_monitor.monitoring.diagnostics import MonitorDiagnostics
from rps_force_monitor.monitoring.efforts import Contact
from rps_force_monitor.monitoring.fatigue import (
    DEFAULT_EXPONENTS, exponent_label, KINDS, SignalFatigue)
from rps_force_monitor.monitoring.messages import diagnostics_message
from rps_force_monitor.monitoring.records import WrenchProblem
from rps_force_monitor.params.records import MechanismConfig, MonitorConfig

__all__ = ['DiagnosticsReports', 'PROBLEMS', 'ReplaySummary', 'account', 'contact_lines',
           'fatigue_lines', 'write_fatigue_csv']

PROBLEMS = {inputs.NON_FINITE: WrenchProblem.NON_FINITE,
            inputs.UNKNOWN_FRAME: WrenchProblem.UNKNOWN_FRAME}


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
    # Set when the bag was unfinished and its intact part replayed (the WARNING line).
    salvaged: str = ''
    # With wohler_exponents: every signal's rainflow count and damage sums (fatigue).
    fatigue: list[SignalFatigue] = dataclasses.field(default_factory=list)
    # With wrench_source efforts: every contact detected, in bag order (None: not looked for).
    contacts: list[Contact] | None = None
    # What the parameters did not accept, for wrong_setup: the wrenches of each frame id
    # no parameter names, and the joint_states refused by their names, by the reason.
    unknown_frames: Counter[str] = dataclasses.field(default_factory=Counter)
    joint_problems: Counter[str] = dataclasses.field(default_factory=Counter)
    # Set when most wrenches or joint_states were refused for one reason of the setup.
    wrong_setup: str = ''

    @property
    def complete(self) -> bool:
        """Return whether every cycle solved, time never jumped and the bag was whole."""
        return not (self.refused or self.time_jumps or self.salvaged)

    @property
    def nothing_solved(self) -> bool:
        """Return whether no cycle solved: every number of the replay is missing."""
        return self.solved == 0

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
               'largest condition number ' + (
                   'none (no cycle solved)' if self.nothing_solved
                   else f'{self.condition_number_max:.4g}'),
               f'messages written {sum(self.written.values())} in {self.seconds:.2f} s '
               f'({self.joint_states / max(self.seconds, 1e-9):,.0f} cycles/s)']
        if self.written:
            out.append('  ' + ', '.join(f'{topic} {n}' for topic, n in self._by_topic()))
        if self.wrench_missing:
            out.insert(0, self.wrench_missing)
        if self.wrong_setup:
            out.insert(0, f'wrong setup? {self.wrong_setup}')
        if self.peaks:
            out.append("peak loads (N, N m), the stamp (s) and the time since the bag's start "
                       '(s) they came at:')
            for key in sorted(self.peaks):
                value, stamp, since = self.peaks[key]
                out.append(f'  {key:24s} {value:10.3f}  at {stamp * 1e-9:.6f}  '
                           f'(+{since:.3f} s)')
        if self.fatigue and self.nothing_solved:
            out.append('fatigue: no cycle solved, nothing to count')
        else:
            out += fatigue_lines(self.fatigue)
        return out + contact_lines(self.contacts)

    def _by_topic(self) -> list[tuple[str, int]]:
        """Return (topic, messages) written, the nine reaction topics as one."""
        grouped: dict[str, int] = {}
        for topic, count in self.written.items():
            head, found, _ = topic.rpartition('/reactions/')
            key = f'{head}/reactions/* (9 topics)' if found else topic
            grouped[key] = grouped.get(key, 0) + count
        return list(grouped.items())


def contact_lines(contacts: Sequence[Contact] | None) -> list[str]:
    """Return the summary's contact lines: each contact's start, duration and peak."""
    if contacts is None:
        return []
    out = [f'contacts {len(contacts)} (from the efforts)' + (':' if contacts else '')]
    for contact in contacts:
        lasted = ('until the end' if contact.duration is None
                  else f'for {contact.duration:.3f} s')
        direction = ' '.join(f'{x:.3f}' for x in contact.peak_direction)
        out.append(f'  at {contact.start_ns * 1e-9:.6f} {lasted}, limb{contact.actuator + 1} '
                   f'first, peak {contact.peak_force:.1f} N along ({direction}) at '
                   f'{contact.peak_ns * 1e-9:.6f}')
    return out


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
    writer = csv.writer(stream, lineterminator='\n')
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


class DiagnosticsReports:
    """/diagnostics every diagnostics_period of log time, as a node on the bag's /clock."""

    def __init__(self, output: OutputBag | NoOutput, types: Any, monitor_config: MonitorConfig,
                 mechanism_config: MechanismConfig, node_name: str, period: int) -> None:
        self.output, self.types, self.period = output, types, period
        self.config, self.limit = monitor_config, mechanism_config.condition_number_limit
        self.name = node_name
        self.diagnostics: MonitorDiagnostics | None = None
        self.next_report = 0
        self.last_time = 0

    def periods(self, chunk: Chunk) -> Iterator[tuple[int, int, int | None]]:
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

    def _record(self, chunk: Chunk, first: int, end: int) -> None:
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
            refusals=Counter(REFUSALS[k] for k in reasons[reasons >= 0].tolist()),
            solved_stamps=chunk.events[solved, 1], solved_times=chunk.log_times[solved],
            conditions=chunk.rows[lo:hi, CONDITION], loads=chunk.loads[lo:hi],
            wrench_times=chunk.log_times[wrenches],
            wrench_problems=Counter(PROBLEMS[c] for c in codes[codes != 0].tolist()),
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


def wrong_setup(summary: ReplaySummary, config: MonitorConfig) -> str:
    """
    Say what in the setup most refusals come from, and which parameter would accept it.

    When more than half the platform wrenches are in frames no parameter names, or more
    than half the joint_states lack the actuator joints or their arrays' lengths: one
    sentence naming the frame or the joints seen, what is accepted and where it is set;
    else ''.
    """
    rejected = sum(summary.unknown_frames.values())
    if summary.wrenches and 2 * rejected > summary.wrenches:
        frame, n = summary.unknown_frames.most_common(1)[0]
        sensors = list(config.sensor_frames)
        taken = (f'base_frame {config.base_frame!r}, platform_frame {config.platform_frame!r}'
                 + (f', sensor_frame_names {sensors}' if sensors else ''))
        return (f'{n} of {summary.wrenches} platform wrenches are in frame {frame!r}, which '
                f'no parameter names (taken: {taken}); to take it, add {frame!r} to '
                f'sensor_frame_names with its pose on the platform (sensor_frames.{frame}.'
                'translation and .rotation_xyzw)')
    refused = sum(summary.joint_problems.values())
    if summary.joint_states and 2 * refused > summary.joint_states:
        detail, n = summary.joint_problems.most_common(1)[0]
        return (f'{n} of {summary.joint_states} joint_states refused: {detail}; the '
                f'parameter actuator_joints names {list(config.actuator_joints)}')
    return ''


def account(summary: ReplaySummary, chunk: Chunk) -> None:
    """Add a chunk's cycles, wrenches, refusals and largest condition number to the summary."""
    summary.joint_states += int(np.count_nonzero(chunk.is_joint))
    summary.wrenches += len(chunk.wrench_rows)
    summary.solved += len(chunk.solved)
    if len(chunk.rows):
        top = float(np.max(chunk.rows[:, CONDITION]))
        summary.condition_number_max = top if math.isnan(summary.condition_number_max) else max(
            summary.condition_number_max, top)
    summary.refused.update(r.value for r in chunk.refusals)
    summary.wrenches_rejected.update(PROBLEMS[c].value for c in chunk.problems.tolist() if c)
