"""
The live node's cycle in one compiled call: the input step, the solve, the loads.

At 1 kHz every Python call and every small array the node handles costs more than
the arithmetic. :func:`live_cycle` runs one ``joint_states`` message through the same
compiled pieces :meth:`MonitorCycle.prepare` and :meth:`MonitorCycle.solve` call one
after the other (:func:`~rps_force_monitor.monitoring.inputs.run_events` and
:func:`~rps_force_monitor.core.sample.solve_sample`, warm-started), and measures the
load magnitudes with :func:`load_magnitudes_of`, which
:func:`~rps_force_monitor.monitoring.diagnostics.load_magnitudes` calls too; so its
numbers are those of the two steps, to the bit. The records and the refusals stay in Python,
in :class:`~rps_force_monitor.monitoring.cycle.MonitorCycle`.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from rps_force_monitor.core.compiled import as_int64, kernel
from rps_force_monitor.core.kinematics import WARM
from rps_force_monitor.core.results import ROW, SampleStatus
from rps_force_monitor.core.sample import (
    IN_ACCELERATIONS, IN_BODIES, IN_LENGTHS, IN_RATES, IN_WRENCH, INPUTS, new_scratch,
    solve_sample)
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.monitoring.inputs import (
    EVENT_FLOATS, FRAME_COLUMNS, JOINTS, MISSING_JOINT, OUT_FLOATS, PREPARED, run_events,
    SETTINGS, STATE_FLOATS, STATE_INTS)

__all__ = ['LOADS', 'NOT_PREPARED', 'live_cycle', 'load_magnitudes_of', 'warm_arguments',
           'warm_up']

LOADS = 18  # the actuator forces, then 15 force and moment norms (LOAD_KEYS' order)
NOT_PREPARED = -1  # live_cycle's status when the input step refused the message
_OK = int(SampleStatus.OK)


@kernel
def load_magnitudes_of(row: FloatArray, loads: FloatArray) -> None:
    """Write the 18 load magnitudes of a kernel row: |actuator force|, then vector norms."""
    for k in range(3):
        loads[k] = abs(row[k])
    for j in range(15):
        k = 3 + 3 * j
        loads[3 + j] = math.sqrt(row[k] * row[k] + row[k + 1] * row[k + 1]
                                 + row[k + 2] * row[k + 2])


@kernel
def live_cycle(events: np.ndarray, values: FloatArray, held: int, kind: int, stamp: int,
               code: int, q0: float, q1: float, q2: float, v0: float, v1: float, v2: float,
               settings: FloatArray, frames: FloatArray, state: np.ndarray, memory: FloatArray,
               verdicts: np.ndarray, prepared: FloatArray, g: FloatArray,
               solve_inputs: FloatArray, warm: FloatArray, count: int,
               solver_frames: np.ndarray, moving: bool, row: FloatArray,
               loads: FloatArray) -> int:
    """
    Run ``held`` wrench events, then one joint_states, through the input step; solve it.

    ``events`` and ``values`` hold the wrench events in their first ``held`` rows and
    room for one more, which the joint_states event (``kind``, ``stamp``, ``code``; its
    picked positions ``q`` and velocities ``v``) takes. The input step's arrays as
    :func:`~rps_force_monitor.monitoring.inputs.run_events` takes them (``verdicts``
    and ``prepared`` with as many rows); ``g``, ``solve_inputs`` (packed as
    :func:`~rps_force_monitor.core.sample.solve_one` takes them), ``warm`` and
    ``count`` the mechanism's warm start; ``solver_frames`` the solver's frame index of
    each wrench frame of the input step. Scalars rather than a row to fill: at 1 kHz
    every NumPy call the caller saves counts. Returns :data:`NOT_PREPARED`, or the
    solve's :class:`SampleStatus` code with ``row`` (ROW,) written and, when it solved,
    ``loads`` (18,).
    """
    last = held
    events[last, 0], events[last, 1], events[last, 2] = kind, stamp, code
    joint = values[last]
    joint[0], joint[1], joint[2], joint[3], joint[4], joint[5] = q0, q1, q2, v0, v1, v2
    used = last + 1
    run_events(events[:used], values[:used], settings, frames, state, memory,
               verdicts[:used], prepared[:used])
    if verdicts[last, 0] != PREPARED:
        return NOT_PREPARED
    if verdicts[last, 2] != 0:
        count = 0  # time went backwards: no warm start from the future
    numbers = prepared[last]
    for j in range(9):  # the lengths, then the held wrench (zero when none is held)
        solve_inputs[j] = numbers[j]
    for j in range(9, 15):
        solve_inputs[j] = numbers[j] if moving else 0.0
    status = solve_sample(g, solve_inputs[IN_LENGTHS], as_int64(WARM), warm, count,
                          solve_inputs[IN_WRENCH], solver_frames[verdicts[last, 1]],
                          solve_inputs[IN_BODIES].reshape(7, 6), solve_inputs[IN_RATES],
                          solve_inputs[IN_ACCELERATIONS], moving, row, new_scratch())
    if status == _OK:
        load_magnitudes_of(row, loads)
    return status


def warm_arguments(g: FloatArray) -> tuple[Any, ...]:
    """Return arguments of :func:`live_cycle`'s types, for the geometry kernel ``g``: a refusal."""
    return (np.zeros((1, 3), dtype=np.int64), np.zeros((1, EVENT_FLOATS)), 0, JOINTS, 0,
            MISSING_JOINT, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.zeros(SETTINGS),
            np.zeros((1, FRAME_COLUMNS)), np.zeros(STATE_INTS, dtype=np.int64),
            np.zeros(STATE_FLOATS), np.zeros((1, 3), dtype=np.int64),
            np.zeros((1, OUT_FLOATS)), g, np.zeros(INPUTS), np.zeros((2, 3)), 0,
            np.zeros(3, dtype=np.int64), False, np.zeros(ROW), np.zeros(LOADS))


def warm_up(g: FloatArray) -> float:
    """Compile :func:`live_cycle` for the geometry kernel ``g``, or load it; return the seconds."""
    start = time.perf_counter()
    live_cycle(*warm_arguments(g))
    return time.perf_counter() - start
