"""
The replay of ``wrench_source: efforts``: a chunk through the live node's own cycle.

The effort observer and the contact detector carry state from cycle to cycle, and the
estimate decides the pose's wrench, so a chunk is not solved in a batch here: each
message goes, in bag order, through the very calls the live node makes
(:meth:`MonitorCycle.on_wrench
<rps_force_monitor.monitoring.cycle.MonitorCycle.on_wrench>` and
:meth:`EffortCycle.on_joint_state
<rps_force_monitor.monitoring.effort_cycle.EffortCycle.on_joint_state>`), so that a
replay and a live node fed the same messages give the same numbers. What they give is
laid out as the batch path's :class:`~rps_force_monitor.bag.chunk_writer.Chunk`, so the
writers, the CSV, the summary and the reports take it as they take any chunk, with the
bytes of ``estimated_wrench``, ``effort_residual`` and ``contact`` of every
``joint_states`` beside it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rps_force_monitor.bag.chunk_writer import Chunk, IntArray
from rps_force_monitor.bag.storage import BagError, RawChunk
from rps_force_monitor.core.effort_step import UNOBSERVABLE
from rps_force_monitor.core.results import ROW, SampleStatus
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.monitoring import inputs
from rps_force_monitor.monitoring.decode import JointStateRun, WrenchRun
from rps_force_monitor.monitoring.effort_cycle import EffortCycle
from rps_force_monitor.monitoring.efforts import EffortMonitor
from rps_force_monitor.monitoring.messages import EFFORT_TOPICS
from rps_force_monitor.monitoring.records import (
    INPUT_REFUSALS, JointStateInput, NO_EFFORT_STATUS, Refusal, Refused, Solved, WrenchInput,
    WrenchProblem)
from rps_force_monitor.monitoring.wire import EffortWire

__all__ = ['cross_check_chunk', 'effort_chunk']

_INPUT_CODES = {refusal: code for code, refusal in INPUT_REFUSALS.items()}
_PROBLEM_CODES = {None: inputs.TAKEN, WrenchProblem.NON_FINITE: inputs.NON_FINITE,
                  WrenchProblem.UNKNOWN_FRAME: inputs.UNKNOWN_FRAME}
# A prepared cycle's refusal as the status code the chunk gives it.
_STATUS_CODES = {Refusal.NON_FINITE_INPUT: int(SampleStatus.NON_FINITE_INPUT),
                 Refusal.UNREACHABLE: int(SampleStatus.UNREACHABLE),
                 Refusal.OTHER_ASSEMBLY_MODE: int(SampleStatus.OTHER_ASSEMBLY_MODE),
                 Refusal.SINGULAR: int(SampleStatus.SINGULAR),
                 Refusal.BEYOND_STROKE: int(SampleStatus.BEYOND_STROKE),
                 Refusal.UNOBSERVABLE: UNOBSERVABLE, Refusal.NO_EFFORT: NO_EFFORT_STATUS}


def effort_chunk(efforts: EffortCycle, chunk: RawChunk, events: IntArray, values: FloatArray,
                 wrench_runs: list[WrenchRun], joint_runs: list[JointStateRun],
                 wire: EffortWire) -> Chunk:
    """
    Run a decoded chunk through the efforts' cycle, message by message; return its Chunk.

    ``events`` and ``values`` are the chunk's events as the batch path lays them out
    (their kinds, stamps, positions and velocities name what the outputs carry); the
    runs are what they were decoded from. The three efforts' outputs are encoded by
    the node's ``wire`` for every ``joint_states`` (``contact`` for each, the estimate
    and the residual when the cycle has them), stamped as the node stamps them.
    """
    cycle = efforts.cycle
    n = len(events)
    # The messages again, as the live node's records, in bag order.
    messages: list[Any] = [None] * n
    wrench_rows = np.flatnonzero(~chunk.is_joint)
    for run in wrench_runs:
        for k, stamp, row in zip(wrench_rows[run.index].tolist(), run.stamp_ns.tolist(),
                                 run.values.tolist()):
            messages[k] = WrenchInput(stamp, run.frame_id, row[:3], row[3:])
    joint_rows = np.flatnonzero(chunk.is_joint)
    for joint_run in joint_runs:
        for k, stamp, q, qd, e in zip(
                joint_rows[joint_run.index].tolist(), joint_run.stamp_ns.tolist(),
                joint_run.positions.tolist(), joint_run.velocities.tolist(),
                joint_run.efforts.tolist()):
            messages[k] = JointStateInput(stamp, joint_run.names, q, qd, e)
    verdicts = np.zeros((n, 3), dtype=np.int64)
    out = np.zeros((n, inputs.OUT_FLOATS))
    prepared: list[int] = []
    rows: list[FloatArray] = []
    status: list[int] = []
    outputs: dict[str, list[bytes | None]] = {topic: [None] * n for topic in EFFORT_TOPICS}
    jumps_before = jumps = cycle.time_jumps
    for k, message in enumerate(messages):
        if isinstance(message, WrenchInput):
            verdicts[k, 0] = _PROBLEM_CODES[cycle.on_wrench(message)]
            continue
        result = efforts.on_joint_state(message)
        outcome = result.outcome
        if cycle.time_jumps != jumps:
            jumps = cycle.time_jumps
            verdicts[k, 2] = 1
        if efforts.prepared is None:  # the input step refused it
            assert isinstance(outcome, Refused)
            verdicts[k, 0] = _INPUT_CODES[outcome.reason]
        else:
            out[k, :3] = efforts.prepared.lengths
            prepared.append(k)
            if isinstance(outcome, Solved):
                rows.append(outcome.solution.row)
                status.append(int(SampleStatus.OK))
            else:
                rows.append(_NO_ROW)  # a refused cycle's row: never read
                status.append(_STATUS_CODES[outcome.reason])
        try:
            encoded = wire.encode(outcome.stamp_ns, result.residual, result.wrench,
                                  result.contact)
        except ValueError as err:  # a stamp whose seconds do not fit the int32 field
            raise BagError(f'the efforts of the cycle stamped {outcome.stamp_ns} ns cannot be '
                           f'written: {err}') from err
        for topic, data in encoded:
            outputs[topic][k] = data
    done = Chunk(chunk.log_times, events, values, verdicts, out,
                 np.array(prepared, dtype=np.intp),
                 np.array(rows).reshape(len(rows), ROW),
                 np.array(status, dtype=np.intp), jumps_before)
    done.efforts = outputs
    return done


def cross_check_chunk(monitor: EffortMonitor, chunk: Chunk, efforts: FloatArray,
                      wire: EffortWire) -> None:
    """
    Give a sensor-fed chunk the residual of each solved cycle against its efforts (Eq. E7).

    ``efforts`` (N, 3): each event's actuator efforts, NaN where it had none to take;
    the cross-check of the live node (``consistency_threshold`` > 0): r = e - offset -
    friction(L') - A for each solved cycle whose efforts are finite, as
    ``effort_residual`` (the leg rates are the input step's, as the node's).
    """
    solved = chunk.solved
    taken = np.isfinite(efforts[solved]).all(axis=1)
    residuals = monitor.cross_check(efforts[solved[taken]], chunk.out[solved[taken], 9:12],
                                    chunk.rows[taken, :3])
    column: list[bytes | None] = [None] * len(chunk.events)
    stamps = chunk.events[solved[taken], 1].tolist()
    for k, stamp, residual in zip(solved[taken].tolist(), stamps, residuals):
        column[k] = wire.encode(stamp, residual, None, None)[0][1]
    chunk.efforts = {'effort_residual': column}


_NO_ROW = np.full(ROW, np.nan)
