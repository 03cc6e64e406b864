"""
The replay's chunks: what the cycle made of one, and the writers of its outputs.

A :class:`Chunk` holds each event's outcome and the solved cycles' kernel rows; the
:class:`ChunkWriter` writes its solved cycles' outputs into the output bag, each topic's
bytes made in bulk by the node's wire templates; the :class:`CsvWriter` writes its row per
``joint_states`` of the ``--csv`` table. :class:`NoOutput` is the bag a replay without an
output writes into.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any, IO

import numpy as np
import numpy.typing as npt

from rps_force_monitor.bag.storage import BagError, message_types, OutputBag, serialise
from rps_force_monitor.core.results import CONDITION, SampleStatus, Solution
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.monitoring import inputs
from rps_force_monitor.monitoring.cycle import MonitorCycle
from rps_force_monitor.monitoring.diagnostics import (
    load_magnitudes_many, peak_fractions_of, rating_inverses)
from rps_force_monitor.monitoring.frames import TfSchedule, transform_values_many
from rps_force_monitor.monitoring.messages import (
    marker_array, marker_contents, OUTPUT_TOPICS, pose_frame)
from rps_force_monitor.monitoring.records import (
    EFFORT_REFUSALS, INPUT_REFUSALS, Refusal, SAMPLE_REFUSALS, Solved)
from rps_force_monitor.monitoring.wire import LoadWire, OutputWire, TfWire
from rps_force_monitor.params.records import MonitorConfig

__all__ = ['Chunk', 'ChunkWriter', 'CsvWriter', 'IntArray', 'NoOutput', 'REFUSALS']

IntArray = npt.NDArray[np.int64]
REFUSALS = tuple(Refusal)


class Chunk:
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
            reason[self.is_joint & (verdicts[:, 0] == code)] = REFUSALS.index(refusal)
        for sample, refusal in (*SAMPLE_REFUSALS.items(), *EFFORT_REFUSALS.items()):
            reason[prepared[status == sample]] = REFUSALS.index(refusal)
        self.reason = reason
        ok = status == SampleStatus.OK
        self.solved = prepared[ok]  # event indices, in bag order
        self.rows = rows[ok]
        self.loads = load_magnitudes_many(self.rows)
        self.refused_rows = np.flatnonzero(reason >= 0)
        self.refusals = [REFUSALS[k] for k in reason[self.refused_rows].tolist()]
        self.wrench_rows = np.flatnonzero(~self.is_joint)
        self.problems = verdicts[self.wrench_rows, 0]
        # Where each event's solved cycle is among self.solved, for the CSV.
        self.solved_index = np.full(len(events), -1, dtype=np.intp)
        self.solved_index[self.solved] = np.arange(len(self.solved))
        self.prepared_mask = np.zeros(len(events), dtype=bool)
        self.prepared_mask[prepared] = True
        # The efforts' outputs a chunk has (wrench_source efforts: all three; the sensor's
        # cross-check: effort_residual), each event's bytes, in EFFORT_TOPICS order.
        self.efforts: dict[str, list[bytes | None]] | None = None


class NoOutput:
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


class ChunkWriter:
    """Write the outputs of a chunk's cycles, each topic's bytes made in bulk."""

    def __init__(self, output: OutputBag | NoOutput, cycle: MonitorCycle, config: MonitorConfig,
                 wire: OutputWire, loads: LoadWire, tf_wire: TfWire | None) -> None:
        self.output, self.cycle, self.config = output, cycle, config
        self.wire, self.loads, self.tf_wire = wire, loads, tf_wire
        self.tf = TfSchedule(config.tf_period) if tf_wire is not None else None
        self.types = message_types() if config.publish_markers else None
        self.inverses = rating_inverses(config)  # a replay's configuration does not change

    def write(self, chunk: Chunk, first: int, end: int) -> None:
        """Write the outputs of the cycles among events ``first`` to ``end``."""
        lo, hi = (int(k) for k in np.searchsorted(chunk.solved, (first, end)))
        solved = chunk.solved[lo:hi]
        efforts = chunk.efforts
        if efforts is None:  # the solved cycles' outputs alone
            if hi > lo:
                self.output.write_cycles(chunk.log_times[solved].tolist(),
                                         self._solved(chunk, lo, hi))
            return
        # With the efforts, every joint_states has its contact: each solved cycle's
        # outputs, then the efforts', at the log time of each joint_states.
        joints = first + np.flatnonzero(chunk.is_joint[first:end])
        at = np.searchsorted(joints, solved).tolist()
        columns = []
        for topic, data in (self._solved(chunk, lo, hi) if hi > lo else []):
            column: list[bytes | None] = [None] * len(joints)
            for j, message in zip(at, data):
                column[j] = message
            columns.append((topic, column))
        picks = joints.tolist()
        columns += [(topic, [column[k] for k in picks]) for topic, column in efforts.items()]
        self.output.write_cycles(chunk.log_times[joints].tolist(), columns)

    def _solved(self, chunk: Chunk, lo: int, hi: int) -> list[tuple[str, list[Any]]]:
        """Return each topic's messages of the chunk's solved cycles ``lo`` to ``hi``."""
        solved = chunk.solved[lo:hi]
        rows = chunk.rows[lo:hi]
        stamps = chunk.events[solved, 1]
        measured = chunk.events[solved, 0] == inputs.JOINTS_WITH_VELOCITIES
        try:
            topics: list[tuple[str, list[Any]]] = self._outputs(  # messages, or None: none
                stamps, chunk.values[solved], measured, rows)
        except ValueError as err:  # a stamp whose seconds do not fit the int32 field
            raise BagError(f'output bag {str(self.output.path)!r} cannot be written: {err}') \
                from err
        fractions = peak_fractions_of(chunk.loads[lo:hi], self.inverses)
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
        return topics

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

    def _markers(self, chunk: Chunk, solved: npt.NDArray[np.intp],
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


class CsvWriter:
    """One row per cycle: stamp, lengths, actuator forces, every reaction component."""

    AXES = ('force_u', 'force_v', 'force_w', 'torque_u', 'torque_v', 'torque_w')

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream
        self.writer = csv.writer(stream, lineterminator='\n')  # not CRLF: awk, cut, diff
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

    def rows(self, chunk: Chunk) -> None:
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
            lines.append(f'{stamp}{lengths}{self.empty}{REFUSALS[chunk.reason[k]].value}\n')
        self.stream.write(''.join(lines))


# The kernel row's columns in the CSV's order: the actuator forces, then limb by limb
# the spherical force, the prismatic and the revolute wrench.
_CSV_COLUMNS = np.array(list(range(3)) + [
    c for k in range(3) for c in (*range(3 + 3 * k, 6 + 3 * k), *range(12 + 6 * k, 18 + 6 * k),
                                  *range(30 + 6 * k, 36 + 6 * k))], dtype=np.intp)
# A solved row after its stamp, as csv.writer ends a row: the lengths, the columns above
# (%.12g, as format's .12g) and the condition number.
_LENGTH_CELLS = ','.join(['%.12g'] * 3)
_SOLVED_CELLS = ','.join(['%.12g'] * (3 + len(_CSV_COLUMNS))) + ',%.6g,ok\n'
