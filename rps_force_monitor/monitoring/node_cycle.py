"""
The live node's cycle in one compiled call: from its messages to the outputs' bytes.

At 1 kHz, with caches the DDS threads have cooled, each Python call and record the
node makes costs more than its arithmetic. :func:`run_node_cycle` reads the rclpy
messages themselves (:meth:`MonitorCycle.on_messages
<rps_force_monitor.monitoring.cycle.MonitorCycle.on_messages>`) and runs
:func:`node_cycle`: one kernel that calls the kernels of ``MonitorCycle.on_cycle``
(:func:`~rps_force_monitor.monitoring.live.live_cycle`), of ``OutputWire.fill``
(:func:`~rps_force_monitor.monitoring.wire.fill_words`) and of
``MonitorDiagnostics.record_cycle``
(:func:`~rps_force_monitor.monitoring.diagnostics.raise_peaks`) on the same arrays, so
that its numbers, bytes and peaks are those three calls', to the bit.
"""

from __future__ import annotations

from collections.abc import Sequence
import time
from typing import Any

import numpy as np

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.core.results import CONDITION, SampleStatus
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.monitoring import inputs, live
from rps_force_monitor.monitoring.cycle import MonitorCycle
from rps_force_monitor.monitoring.diagnostics import MonitorDiagnostics, raise_peaks
from rps_force_monitor.monitoring.inputs import JOINTS_WITH_VELOCITIES
from rps_force_monitor.monitoring.live import live_cycle, LOADS, warm_arguments
from rps_force_monitor.monitoring.records import Refused, WrenchProblem
from rps_force_monitor.monitoring.wire import fill_words, OutputWire, writable

__all__ = ['node_cycle', 'run_node_cycle', 'warm_up', 'warm_up_monitor']

_OK = int(SampleStatus.OK)
_BILLION = 1_000_000_000


@kernel
def node_cycle(events: np.ndarray, values: FloatArray, held: int, kind: int, stamp: int,
               code: int, q0: float, q1: float, q2: float, v0: float, v1: float, v2: float,
               settings: FloatArray, frames: FloatArray, state: np.ndarray, memory: FloatArray,
               verdicts: np.ndarray, prepared: FloatArray, g: FloatArray,
               solve_inputs: FloatArray, warm: FloatArray, count: int,
               solver_frames: np.ndarray, moving: bool, row: FloatArray, loads: FloatArray,
               source: FloatArray, source_words: np.ndarray, buffer: np.ndarray,
               sources: np.ndarray, destinations: np.ndarray, period: FloatArray,
               peaks: FloatArray, peak_stamps: np.ndarray, peak_times: np.ndarray,
               now: int) -> int:
    """
    Run :func:`~rps_force_monitor.monitoring.live.live_cycle`; when it solved, fill and raise.

    Its first 26 arguments are live_cycle's, and it returns what live_cycle returns.
    When the cycle solved (:attr:`SampleStatus.OK`, the only status that is not
    refused), it writes the outputs into the wire's buffer as :meth:`OutputWire.fill`
    does (``source`` to ``destinations``: a
    :attr:`FillPlan.arguments <rps_force_monitor.monitoring.wire.FillPlan.arguments>`,
    and the stamp's seconds and nanoseconds as ``divmod`` gives them) and raises the
    diagnostics' peaks to its loads as :meth:`MonitorDiagnostics.record_cycle` does
    (``period`` to ``peak_times``: :attr:`MonitorDiagnostics.peak_arrays`; ``now`` the
    node's clock).
    """
    status = live_cycle(events, values, held, kind, stamp, code, q0, q1, q2, v0, v1, v2,
                        settings, frames, state, memory, verdicts, prepared, g, solve_inputs,
                        warm, count, solver_frames, moving, row, loads)
    if status == _OK:
        sec = stamp // _BILLION  # floor division, as divmod's
        fill_words(source, source_words, buffer, sources, destinations, row, sec,
                   stamp - sec * _BILLION, (q0, q1, q2), (v0, v1, v2),
                   kind == JOINTS_WITH_VELOCITIES)
        raise_peaks(loads, period, peaks, peak_stamps, peak_times, stamp, now)
    return status


def run_node_cycle(cycle: MonitorCycle, wire: OutputWire, diagnostics: MonitorDiagnostics,
                   wrenches: Sequence[Any], message: Any, wanted: int, now_ns: int
                   ) -> tuple[list[WrenchProblem | None], Refused | None, bytes,
                              tuple[tuple[int, int, int], ...]]:
    """
    Run one joint_states cycle as the node does, from its messages, in one compiled call.

    What ``cycle.on_cycle`` of the messages' records, then ``wire.fill(outcome,
    wanted)`` when it solved, then ``diagnostics.record_cycle(outcome, now_ns,
    outcome.loads)`` give, without building the records or the Solved
    (:meth:`MonitorCycle.solved_cycle` builds it, until the next cycle). Returns each
    wrench's problem, the cycle's refusal (None when it solved), and the filled
    templates' bytes with the spans of the ``wanted`` topics in them (none when refused).
    A stamp whose seconds do not fit a message's int32 cannot be written: ``fill``
    raises for it, as in the three calls.
    """
    plan = wire.plan(bool(len(message.velocity)), wanted)
    problems, refused = cycle.on_messages(
        wrenches, message, node_cycle, (*plan.arguments, *diagnostics.peak_arrays, now_ns))
    if refused is not None:
        diagnostics.count_refused(refused.reason, now_ns)
        return problems, refused, b'', ()
    diagnostics.count_solved(float(cycle.row[CONDITION]), now_ns)
    if not plan.spans:
        return problems, None, b'', ()
    if not writable(cycle.last_stamp_ns):
        wire.fill(cycle.solved_cycle(), wanted)  # raises, as for any stamp it cannot write
    return problems, None, wire.octets(), plan.spans


def warm_up(g: FloatArray) -> float:
    """Compile :func:`node_cycle` for the geometry kernel ``g``, or load it; return the seconds."""
    start = time.perf_counter()
    words, nothing = np.zeros(2, dtype=np.uint64), np.zeros(0, dtype=np.intp)
    arguments: tuple[Any, ...] = (
        *warm_arguments(g), np.zeros(2), words, words.copy(), nothing, nothing,
        np.zeros(LOADS), np.zeros(LOADS), np.zeros(LOADS, dtype=np.int64),
        np.zeros(LOADS, dtype=np.int64), 0)
    node_cycle(*arguments)
    return time.perf_counter() - start


def warm_up_monitor(mechanism: Mechanism, *, api: bool = True) -> float:
    """
    Compile every kernel a monitor runs, or load them from the cache; return the seconds.

    The input step's (:func:`~rps_force_monitor.monitoring.inputs.warm_up`), the live
    cycle's (:func:`~rps_force_monitor.monitoring.live.warm_up`) and the node's
    (:func:`warm_up`); with ``api`` the mechanism's own too (:meth:`Mechanism.warm_up`),
    which the replay's cycle calls and the node's never does.
    """
    return ((mechanism.warm_up() if api else 0.0) + inputs.warm_up()
            + live.warm_up(mechanism.geometry.kernel) + warm_up(mechanism.geometry.kernel))
