"""
The cycle's input step, compiled: wrenches conditioned and held, joint_states checked and paired.

ROS-free and message-free. :class:`~rps_force_monitor.monitoring.cycle.MonitorCycle`
turns each message into an *event* row and runs :func:`run_events` over one event (the
live node) or a whole chunk of a bag (the replay): one source for both, so a live run
and a replay of the same messages hold the same wrench and pair the same cycles.

An event is three integers, ``(kind, stamp ns, code)``, and six floats:

- a platform wrench (kind :data:`WRENCH`): ``code`` is its frame's index in the frame
  table (-1 unknown), the floats its force and torque as they arrived;
- a joint_states (kind :data:`JOINTS` without velocities, :data:`JOINTS_WITH_VELOCITIES`
  with): ``code`` a refusal the message's names already decided (:data:`MISSING_JOINT`,
  :data:`MISMATCHED_ARRAYS`, :data:`DUPLICATE_JOINT`) or 0, the floats the actuator
  joints' positions then their velocities.

For each event the kernel writes its verdict (a joint_states: :data:`PREPARED` or a
refusal; a wrench: :data:`TAKEN` or a problem), the frame of the wrench a prepared cycle
takes (:data:`FRAME_BASE`, :data:`FRAME_PLATFORM`, :data:`FRAME_NONE` for gravity alone)
and whether time went backwards at it; and, for a prepared cycle, its leg lengths, the
wrench and the leg rates and accelerations.

A wrench reading, in the frame it came in, loses ``wrench_bias`` when it came in
``wrench_bias_frame``, then goes through the first-order low-pass of time constant
``wrench_filter_time_constant`` (0: none), the exact discrete update of a continuous
first-order lag ``y += (1 - exp(-dt / tau)) (x - y)``, ``dt`` from the header stamps;
the filter restarts from the reading (``y = x``) at its first reading, when the frame
changes and when time goes backwards. Only then is a sensor's wrench moved onto the
platform (``f_P = R f_S``, ``m_P = R m_S + t x f_P``), so that a bias and a filter act
in the sensor's own axes. A joint_states stamp earlier than the last one is a time
jump: the leg rates restart and a held wrench from the abandoned future is dropped.
"""

from __future__ import annotations

import math
import time

import numpy as np

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.screws import FloatArray

__all__ = ['EVENT_FLOATS', 'FRAME_BASE', 'FRAME_NONE', 'FRAME_PLATFORM', 'JOINTS',
           'DUPLICATE_JOINT', 'JOINTS_WITH_VELOCITIES', 'MISMATCHED_ARRAYS', 'MISSING_JOINT',
           'NO_WRENCH',
           'NON_FINITE', 'NON_FINITE_INPUT', 'OUT_FLOATS', 'PREPARED', 'STALE_WRENCH', 'TAKEN',
           'UNKNOWN_FRAME', 'WRENCH', 'FRAME_COLUMNS', 'InputState', 'run_events', 'warm_up']

# Event kinds.
WRENCH = 0
JOINTS = 1
JOINTS_WITH_VELOCITIES = 2
EVENT_FLOATS = 6
# Verdicts on a joint_states: 0 prepared, else a refusal (cycle.Refusal by these codes).
PREPARED = 0
NON_FINITE_INPUT = 1
MISSING_JOINT = 2
MISMATCHED_ARRAYS = 3
NO_WRENCH = 4
STALE_WRENCH = 5
DUPLICATE_JOINT = 6
# Verdicts on a platform wrench.
TAKEN = 0
NON_FINITE = 1
UNKNOWN_FRAME = 2
# The frame a prepared cycle's wrench is in: the solver's two, or none (gravity alone).
FRAME_BASE = 0
FRAME_PLATFORM = 1
FRAME_NONE = 2
# A frame table row: the solver frame it maps to, 1 if a sensor (moved to the platform),
# the sensor's rotation (row-major) and its origin on the platform.
FRAME_COLUMNS = 14
# Output floats of an event: lengths (3), wrench (6), leg rates (3), accelerations (3).
OUT_FLOATS = 15

# The settings vector: floats, then integers (as floats: small, exact).
_TAU, _RATE_TAU, _OFFSETS, _BIAS, _TIMEOUT, _REQUIRED, _INERTIA, _BIAS_FRAME = (
    0, 1, 2, 5, 11, 12, 13, 14)
SETTINGS = 15
# The integer state: the held wrench, the last stamp, the filter, the rate estimator.
(_HELD, _HELD_STAMP, _HELD_FRAME, _LAST, _LAST_STAMP, _FILTERED, _FILTERED_FRAME,
 _FILTERED_STAMP, _RATED, _RATED_STAMP, _JUMPS) = range(11)
STATE_INTS = 11
# The float state: the held wrench, the filter's output, the last lengths, rates and
# accelerations.
_HELD_WRENCH, _FILTER_OUT, _RATE_LENGTHS, _RATES, _ACCELERATIONS = 0, 6, 12, 15, 18
STATE_FLOATS = 21


@kernel
def _wrench_event(stamp: int, code: int, values: FloatArray, settings: FloatArray,
                  frames: FloatArray, state: np.ndarray, memory: FloatArray) -> int:
    """Condition one platform wrench reading and hold it; return its verdict."""
    if code < 0:
        return UNKNOWN_FRAME
    for j in range(6):
        if not math.isfinite(values[j]):
            return NON_FINITE
    x = np.empty(6)
    biased = code == int(settings[_BIAS_FRAME])
    for j in range(6):
        x[j] = values[j] - settings[_BIAS + j] if biased else values[j]
    tau = settings[_TAU]
    if tau <= 0.0:
        state[_FILTERED] = 0
    else:
        if state[_FILTERED] and state[_FILTERED_FRAME] == code and stamp >= state[
                _FILTERED_STAMP]:
            gain = -math.expm1(-(stamp - state[_FILTERED_STAMP]) * 1e-9 / tau)
            for j in range(6):
                last = memory[_FILTER_OUT + j]
                x[j] = last + gain * (x[j] - last)
        state[_FILTERED] = 1
        state[_FILTERED_FRAME] = code
        state[_FILTERED_STAMP] = stamp
        for j in range(6):  # element by element: a slice copy compiles a shape check's message
            memory[_FILTER_OUT + j] = x[j]
    row = frames[code]
    held = memory[_HELD_WRENCH:_HELD_WRENCH + 6]
    if row[1] != 0.0:  # a sensor on the platform: f_P = R f_S, m_P = R m_S + t x f_P
        for i in range(3):
            held[i] = row[2 + 3 * i] * x[0] + row[3 + 3 * i] * x[1] + row[4 + 3 * i] * x[2]
            held[3 + i] = row[2 + 3 * i] * x[3] + row[3 + 3 * i] * x[4] + row[4 + 3 * i] * x[5]
        t0, t1, t2 = row[11], row[12], row[13]
        held[3] += t1 * held[2] - t2 * held[1]
        held[4] += t2 * held[0] - t0 * held[2]
        held[5] += t0 * held[1] - t1 * held[0]
    else:
        for j in range(6):
            held[j] = x[j]
    state[_HELD] = 1
    state[_HELD_STAMP] = stamp
    state[_HELD_FRAME] = int(row[0])
    return TAKEN


@kernel
def _leg_rates(stamp: int, lengths: FloatArray, velocities: FloatArray, measured: bool,
               rate_tau: float, state: np.ndarray, memory: FloatArray, out: FloatArray) -> None:
    """
    Estimate the leg rates and accelerations for the inertia terms; write them to ``out``.

    Rates are the message's velocities when it carries them, otherwise the backward
    difference of successive lengths (half a sample of delay); accelerations the
    backward difference of successive rates through a first-order low-pass of time
    constant ``rate_tau`` (half a sample plus about ``rate_tau`` of delay). The first
    sample after a start or a reset counts as at rest; a repeated stamp repeats the last.
    """
    rates = memory[_RATES:_RATES + 3]
    accelerations = memory[_ACCELERATIONS:_ACCELERATIONS + 3]
    previous = memory[_RATE_LENGTHS:_RATE_LENGTHS + 3]
    if not state[_RATED]:
        for i in range(3):
            rates[i] = velocities[i] if measured else 0.0
            accelerations[i] = 0.0
    elif stamp <= state[_RATED_STAMP]:
        for i in range(3):
            out[i], out[3 + i] = rates[i], accelerations[i]
        return
    else:
        dt = (stamp - state[_RATED_STAMP]) * 1e-9
        gain = dt / (rate_tau + dt)
        for i in range(3):
            rate = velocities[i] if measured else (lengths[i] - previous[i]) / dt
            accelerations[i] += gain * ((rate - rates[i]) / dt - accelerations[i])
            rates[i] = rate
    state[_RATED] = 1
    state[_RATED_STAMP] = stamp
    for i in range(3):
        previous[i] = lengths[i]
        out[i], out[3 + i] = rates[i], accelerations[i]


@kernel
def _joint_event(kind: int, stamp: int, code: int, values: FloatArray, settings: FloatArray,
                 state: np.ndarray, memory: FloatArray, verdict: np.ndarray,
                 out: FloatArray) -> None:
    """Check one joint_states and pair it with the held wrench; write its verdict and numbers."""
    if state[_LAST] and stamp < state[_LAST_STAMP]:  # time went backwards
        state[_JUMPS] += 1
        verdict[2] = 1
        state[_RATED] = 0
        memory[_RATES:_ACCELERATIONS + 3] = 0.0
        if state[_HELD] and state[_HELD_STAMP] > stamp:
            state[_HELD] = 0
    state[_LAST] = 1
    state[_LAST_STAMP] = stamp
    verdict[1] = FRAME_NONE
    if code != PREPARED:
        verdict[0] = code
        return
    measured = kind == JOINTS_WITH_VELOCITIES
    for j in range(6 if measured else 3):
        if not math.isfinite(values[j]):
            verdict[0] = NON_FINITE_INPUT
            return
    for i in range(3):
        out[i] = values[i] + settings[_OFFSETS + i]
    if settings[_INERTIA] != 0.0:
        _leg_rates(stamp, out[0:3], values[3:6], measured, settings[_RATE_TAU], state, memory,
                   out[9:15])
    else:
        out[9:15] = 0.0
    held = state[_HELD] != 0
    if held and state[_HELD_STAMP] < stamp - int(settings[_TIMEOUT]):
        if settings[_REQUIRED] != 0.0:
            verdict[0] = STALE_WRENCH
            return
        held = False
    if not held:
        if settings[_REQUIRED] != 0.0:
            verdict[0] = NO_WRENCH
            return
        out[3:9] = 0.0
    else:
        for j in range(6):
            out[3 + j] = memory[_HELD_WRENCH + j]
        verdict[1] = state[_HELD_FRAME]
    verdict[0] = PREPARED


@kernel
def run_events(events: np.ndarray, values: FloatArray, settings: FloatArray,
               frames: FloatArray, state: np.ndarray, memory: FloatArray,
               verdicts: np.ndarray, out: FloatArray) -> None:
    """
    Run the input step over ``events`` (N, 3) and ``values`` (N, 6) in order.

    Writes ``verdicts`` (N, 3): the verdict, the wrench frame of a prepared cycle, 1
    where time went backwards; and ``out`` (N, :data:`OUT_FLOATS`) for each prepared
    cycle. ``state`` and ``memory`` carry over from one call to the next.
    """
    for k in range(events.shape[0]):
        kind, stamp, code = events[k, 0], events[k, 1], events[k, 2]
        verdicts[k, 1] = FRAME_NONE
        verdicts[k, 2] = 0
        if kind == WRENCH:
            verdicts[k, 0] = _wrench_event(stamp, code, values[k], settings, frames, state,
                                           memory)
        else:
            _joint_event(kind, stamp, code, values[k], settings, state, memory, verdicts[k],
                         out[k])


def warm_up() -> float:
    """Compile :func:`run_events`, or load it from the cache; return the seconds it took."""
    start = time.perf_counter()
    run_events(np.zeros((0, 3), dtype=np.int64), np.zeros((0, EVENT_FLOATS)),
               np.zeros(SETTINGS), np.zeros((1, FRAME_COLUMNS)),
               np.zeros(STATE_INTS, dtype=np.int64), np.zeros(STATE_FLOATS),
               np.zeros((0, 3), dtype=np.int64), np.zeros((0, OUT_FLOATS)))
    return time.perf_counter() - start


class InputState:
    """The input step's settings and state, as arrays the kernel takes."""

    def __init__(self, frames: FloatArray) -> None:
        self.frames = np.ascontiguousarray(frames, dtype=np.float64).reshape(-1, FRAME_COLUMNS)
        self.settings = np.zeros(SETTINGS)
        self.state = np.zeros(STATE_INTS, dtype=np.int64)
        self.memory = np.zeros(STATE_FLOATS)

    def configure(self, *, filter_time_constant: float, rate_time_constant: float,
                  length_offsets: tuple[float, float, float],
                  bias: tuple[float, ...] | None, bias_frame: int, timeout_ns: int,
                  wrench_required: bool, inertia: bool) -> None:
        """Set the settings; the state carries over."""
        s = self.settings
        s[_TAU], s[_RATE_TAU] = filter_time_constant, rate_time_constant
        s[_OFFSETS:_OFFSETS + 3] = length_offsets
        s[_BIAS:_BIAS + 6] = bias if bias is not None else (0.0,) * 6
        s[_BIAS_FRAME] = bias_frame if bias is not None else -1
        s[_TIMEOUT], s[_REQUIRED], s[_INERTIA] = timeout_ns, wrench_required, inertia

    @property
    def time_jumps(self) -> int:
        """Return how many times time went backwards."""
        return int(self.state[_JUMPS])

    @property
    def held(self) -> tuple[int, int, FloatArray] | None:
        """Return the held wrench (stamp, solver frame, values), or None."""
        if not self.state[_HELD]:
            return None
        return (int(self.state[_HELD_STAMP]), int(self.state[_HELD_FRAME]),
                self.memory[_HELD_WRENCH:_HELD_WRENCH + 6].copy())

    def forget_wrench(self) -> None:
        """Forget the held wrench, the last stamp and the filter; keep the time jumps."""
        self.state[[_HELD, _LAST, _FILTERED]] = 0

    def restart_filter(self) -> None:
        """Make the next reading restart the filter."""
        self.state[_FILTERED] = 0

    def restart_rates(self) -> None:
        """Make the next joint_states restart the leg rates, at rest."""
        self.state[_RATED] = 0
        self.memory[_RATES:_ACCELERATIONS + 3] = 0.0

    def run(self, events: np.ndarray, values: FloatArray, verdicts: np.ndarray,
            out: FloatArray) -> None:
        """Run :func:`run_events` on this state."""
        run_events(events, values, self.settings, self.frames, self.state, self.memory,
                   verdicts, out)
