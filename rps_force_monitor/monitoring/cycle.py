"""
The monitoring cycle shared by the live node and the replay tool (docs/interfaces.md).

ROS-free: it takes plain records built from ``joint_states`` and ``platform_wrench``
messages and returns either a solved cycle or the reason it was refused. Pairing,
freshness (judged by header stamps only, never by arrival time), refusal and the
time-jump reset live here once, so a live run and a replay of the same messages
compute the same thing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from rps_force_monitor.core.loads import PLATFORM_WRENCH_FRAMES
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.core.results import ROW, SampleStatus, Solution
from rps_force_monitor.core.screws import FloatArray, rotation_from_quaternion
from rps_force_monitor.errors import (
    BeyondStrokeError, ForwardKinematicsError, InputError, SingularPoseError,
    UnreachableLengthsError)
from rps_force_monitor.monitoring import inputs, live
from rps_force_monitor.monitoring.conditioning import WrenchConditioner
from rps_force_monitor.monitoring.records import (
    INPUT_REFUSALS, JointStateInput, Outcome, Prepared, Refusal, Refused, SAMPLE_REFUSALS,
    Solved, stamp_ns, WrenchInput, WrenchProblem)
from rps_force_monitor.params.records import MonitorConfig

# The records and refusals are monitoring.records' (the layer's ground); re-exported here,
# where the cycle's users have always found them.
__all__ = ['INPUT_REFUSALS', 'JointStateInput', 'MonitorCycle', 'Outcome', 'Prepared', 'Refusal',
           'Refused', 'SAMPLE_REFUSALS', 'Solved', 'WrenchInput', 'WrenchProblem', 'stamp_ns']


# The input step's wrench frames by code as the solver names them.
_SOLVER_FRAMES = {inputs.FRAME_BASE: 'base', inputs.FRAME_PLATFORM: 'platform',
                  inputs.FRAME_NONE: 'base_axes_at_c'}
# The solver's index of each (live_cycle); FRAME_NONE's wrench is zero in any frame.
_SOLVER_FRAME_INDEX = np.array([PLATFORM_WRENCH_FRAMES.index(_SOLVER_FRAMES[code])
                                for code in range(len(_SOLVER_FRAMES))], dtype=np.int64)
_SOLVED = int(SampleStatus.OK)


class MonitorCycle:
    """
    Turn input messages into solved cycles or refusals, one joint_states at a time.

    ``platform_wrench`` messages are held as they come; each ``joint_states``
    message starts a cycle that uses the last wrench held if it is fresh (its stamp
    no older than ``wrench_timeout`` before the cycle's). A ``joint_states`` stamp
    earlier than the last one means time went backwards (a bag restarted): the
    cycle resets its warm start and its leg-rate estimator and drops wrenches from
    the abandoned future, then goes on. The checks, the pairing, the wrench's bias and
    filter and the leg rates are the compiled input step of
    :mod:`~rps_force_monitor.monitoring.inputs`: :meth:`on_wrench` and :meth:`prepare`
    run it on one message, :meth:`prepare_events` on a chunk of a bag.
    """

    def __init__(self, mechanism: Mechanism, config: MonitorConfig) -> None:
        self.mechanism = mechanism
        prefix = config.frame_prefix
        # The frame table of the input step: base and platform, then each sensor with
        # its pose on the platform, its rotation built once here rather than from the
        # quaternion at every wrench message. Every accepted frame id, with and without
        # the prefix, maps to its row.
        names = [config.base_frame, config.platform_frame, *config.sensor_frames]
        table = np.zeros((len(names), inputs.FRAME_COLUMNS))
        table[1, 0] = inputs.FRAME_PLATFORM
        for row, frame in zip(table[2:], config.sensor_frames.values()):
            row[:2] = inputs.FRAME_PLATFORM, 1.0
            row[2:11] = rotation_from_quaternion(frame.rotation_xyzw).ravel()
            row[11:14] = frame.translation
        self._frame_names = names
        self._codes = {key: code for code, name in enumerate(names)
                       for key in (name, prefix + name)}
        canonical = {key: names[code] for key, code in self._codes.items()}
        self.wrench_conditioner = WrenchConditioner(config, canonical)
        self._inputs = inputs.InputState(table)
        # One event's arrays, for the live node's message-by-message calls.
        self._event = np.zeros((1, 3), dtype=np.int64)
        self._values = np.zeros((1, inputs.EVENT_FLOATS))
        self._verdict = np.zeros((1, 3), dtype=np.int64)
        self._out = np.zeros((1, inputs.OUT_FLOATS))
        self._row, self._loads = np.zeros(ROW), np.zeros(live.LOADS)
        self._last_out = self._out[0]
        # The events of on_cycle: the wrenches held since the last joint_states, then it.
        self._held_events = np.zeros((0, 3), dtype=np.int64)
        self._grow(8)
        self.retune(config)
        # Compiled (or loaded) now, not at the first message.
        inputs.warm_up()
        live.warm_up(mechanism.geometry.kernel)
        # The joint names of the last joint_states that had them all, and where they were.
        self._names_seen: Sequence[str] | None = None
        self._picked: list[int] = []
        # The last cycle's stamp, joint positions and velocities, for solved_cycle.
        self._last: tuple[int, tuple[float, float, float],
                          tuple[float, float, float] | None] = (0, (0.0, 0.0, 0.0), None)

    @property
    def time_jumps(self) -> int:
        """Return how many times time went backwards."""
        return self._inputs.time_jumps

    @property
    def held_wrench(self) -> tuple[str, tuple[float, ...]] | None:
        """Return the wrench the next cycles take (after bias and filter) and its frame."""
        held = self._inputs.held
        return None if held is None else (_SOLVER_FRAMES[held[1]], tuple(held[2].tolist()))

    def retune(self, config: MonitorConfig) -> None:
        """
        Take settings changed while running (:meth:`MonitorConfig.retuned`).

        The frames, joints and offsets it was built with stay: those are read-only.
        """
        self.config = config
        if self.wrench_conditioner.retune(config):
            self._inputs.restart_filter()
        bias, bias_frame = self.wrench_conditioner.bias, self.wrench_conditioner.bias_frame
        self._inputs.configure(
            filter_time_constant=config.wrench_filter_time_constant,
            rate_time_constant=config.acceleration_filter_time_constant,
            length_offsets=config.length_offsets, bias=bias,
            bias_frame=self._frame_names.index(bias_frame)
            if bias_frame in self._frame_names else -1,
            # At most 2**62 ns (146 years): stamp - timeout stays within int64.
            timeout_ns=min(int(round(config.wrench_timeout * 1e9)), 2**62),
            wrench_required=config.platform_wrench_required and not self.efforts_source,
            inertia=self.rates_estimated)

    @property
    def efforts_source(self) -> bool:
        """Return whether the cycle's wrench comes from the efforts (``wrench_source``)."""
        return self.config.wrench_source == 'efforts'

    @property
    def rates_estimated(self) -> bool:
        """
        Return whether the input step gives leg rates and accelerations.

        For the inertia terms, and for the efforts' friction and residual (the estimate,
        or the cross-check of the sensor).
        """
        c = self.config
        return c.inertia_enabled or self.efforts_source or c.consistency_threshold > 0.0

    @property
    def picked(self) -> list[int]:
        """Return where the actuator joints were in the last joint_states that had them."""
        return self._picked

    @property
    def last_leg_rates(self) -> tuple[float, float, float]:
        """Return the leg rates the input step gave the last prepared cycle (m/s)."""
        rates = self._last_out[9:12].tolist()
        return rates[0], rates[1], rates[2]

    def reset(self) -> None:
        """Forget the held wrench, the last stamp, the filter, the warm start and the rates."""
        self._inputs.forget_wrench()
        self.restart()

    def restart(self) -> None:
        """Forget the warm start and the leg rates: the next cycle starts afresh."""
        self.mechanism.reset()
        self._inputs.restart_rates()

    def frame_code(self, frame_id: str) -> int:
        """Return the input step's code of a wrench's frame id, -1 when not accepted."""
        return self._codes.get(frame_id.lstrip('/'), -1)

    def pick(self, names: Sequence[str], positions: int,
             velocities: int) -> tuple[int, list[int], str]:
        """
        Return where the actuator joints are in a joint_states of these names and lengths.

        ``(code, indices, detail)``: code 0 and the indices of the actuator joints, or
        the refusal the names and array lengths decide and why.
        """
        if positions != len(names) or (velocities and velocities != len(names)):
            return inputs.MISMATCHED_ARRAYS, [], (
                f'{len(names)} names, {positions} positions, {velocities} velocities')
        if names == self._names_seen:  # a driver sends the same names every time
            return inputs.PREPARED, self._picked, ''
        index = {name: k for k, name in enumerate(names)}
        missing = [j for j in self.config.actuator_joints if j not in index]
        if missing:
            return inputs.MISSING_JOINT, [], f'no {", ".join(missing)} in joint_states'
        if len(index) < len(names):  # which of two positions is the leg's? Neither is taken.
            twice = [j for j in self.config.actuator_joints if list(names).count(j) > 1]
            if twice:
                return inputs.DUPLICATE_JOINT, [], (
                    f'{", ".join(twice)} more than once in joint_states')
        picked = [index[j] for j in self.config.actuator_joints]
        # A copy of the same type: a tuple never equals a list, and the next call compares.
        self._names_seen, self._picked = names[:], picked
        return inputs.PREPARED, picked, ''

    def prepare_events(self, events: npt.NDArray[np.int64], values: FloatArray,
                       ) -> tuple[npt.NDArray[np.int64], FloatArray]:
        """
        Run the input step over a chunk of events in bag order (the replay's way).

        ``events`` (N, 3) and ``values`` (N, 6) as :mod:`~rps_force_monitor.monitoring.inputs`
        lays them out; returns its verdicts (N, 3) and numbers (N, 15). Each event
        gets what :meth:`on_wrench` or :meth:`prepare` would give it, in the same order.
        """
        verdicts = np.empty((len(events), 3), dtype=np.int64)
        out = np.empty((len(events), inputs.OUT_FLOATS))
        self._inputs.run(events, values, verdicts, out)
        if verdicts[:, 2].any():
            self.mechanism.reset()
        taken = np.flatnonzero((events[:, 0] == inputs.WRENCH) & (verdicts[:, 0] == inputs.TAKEN))
        taken = taken[-self.config.zero_wrench_samples:]  # all the deque keeps
        self.wrench_conditioner.record_many([self._frame_names[c] for c in events[taken, 2]],
                                            [tuple(r) for r in values[taken].tolist()])
        return verdicts, out

    def solve_events(self, events: npt.NDArray[np.int64], verdicts: npt.NDArray[np.int64],
                     out: FloatArray) -> tuple[npt.NDArray[np.intp], FloatArray,
                                               npt.NDArray[np.intp]]:
        """
        Solve the prepared cycles of :meth:`prepare_events` with the vectorised batch path.

        Returns the prepared events' indices (K,), their kernel rows (K, ROW) and their
        :class:`SampleStatus` codes (K,); the batch is split by the frame of the wrench.
        Each agrees with :meth:`solve` to rounding: both end forward kinematics at the
        same pose.
        """
        prepared = np.flatnonzero((events[:, 0] != inputs.WRENCH)
                                  & (verdicts[:, 0] == inputs.PREPARED))
        rows = np.empty((len(prepared), ROW))
        status = np.empty(len(prepared), dtype=np.intp)
        frames = verdicts[prepared, 1]
        moving = self.config.inertia_enabled
        for frame in np.unique(frames):
            members = np.flatnonzero(frames == frame)
            chosen = out[prepared[members]]

            def column(start: int, chosen: FloatArray = chosen) -> FloatArray:
                # Contiguous, as the kernels are compiled for (a strided view would
                # compile another specialisation at run time).
                return np.ascontiguousarray(chosen[:, start:start + (6 if start == 3 else 3)])

            batch = self.mechanism.solve_batch(
                column(0), None if frame == inputs.FRAME_NONE else column(3),
                platform_wrench_frame=_SOLVER_FRAMES[int(frame)],
                leg_rates=column(9) if moving else None,
                leg_accelerations=column(12) if moving else None)
            rows[members] = batch.rows
            status[members] = batch.status
        return prepared, rows, status

    def on_wrench(self, message: WrenchInput) -> WrenchProblem | None:
        """Hold a platform wrench for the cycles to come; say why if it is not taken."""
        checked = self._reading(message)
        if isinstance(checked, WrenchProblem):
            return checked
        code, reading = checked
        self._event[0] = inputs.WRENCH, message.stamp_ns, code
        self._values[0] = reading
        self._inputs.run(self._event, self._values, self._verdict, self._out)
        return self._taken(code, reading, int(self._verdict[0, 0]))

    def _reading(self, message: WrenchInput) -> tuple[int, tuple[float, ...]] | WrenchProblem:
        """Return a wrench's frame code and six numbers for the input step, or why not."""
        code = self.frame_code(message.frame_id)
        if code < 0:
            return WrenchProblem.UNKNOWN_FRAME
        force, torque = message.force, message.torque
        if len(force) != 3 or len(torque) != 3:
            return WrenchProblem.NON_FINITE
        return code, (*force, *torque)

    def prepare(self, message: JointStateInput) -> Prepared | Refused:
        """Check a joint_states message and pair it with the held wrench."""
        stamp = message.stamp_ns
        names, positions, velocities = message.names, message.positions, message.velocities
        event, values = self._event, self._values
        code, picked, detail = self.pick(names, len(positions), len(velocities))
        measured = bool(len(velocities))
        if code == inputs.PREPARED:
            values[0, :3] = [positions[k] for k in picked]
            values[0, 3:] = [velocities[k] for k in picked] if measured else (0.0, 0.0, 0.0)
        event[0, 0] = inputs.JOINTS_WITH_VELOCITIES if measured else inputs.JOINTS
        event[0, 1], event[0, 2] = stamp, code
        verdict, out = self._verdict, self._out
        self._inputs.run(event, values, verdict, out)
        if verdict[0, 2]:
            self.mechanism.reset()  # time went backwards: no warm start from the future
        result = int(verdict[0, 0])
        if result == inputs.PREPARED:
            self._last_out = out[0]
            o = out[0].tolist()
            v = values[0].tolist()
            frame = int(verdict[0, 1])
            return Prepared(stamp, (o[0], o[1], o[2]), (v[0], v[1], v[2]),
                            (v[3], v[4], v[5]) if measured else None,
                            None if frame == inputs.FRAME_NONE else tuple(o[3:9]),
                            _SOLVER_FRAMES[frame],
                            *(((o[9], o[10], o[11]), (o[12], o[13], o[14]))
                              if self.rates_estimated else (None, None)))
        return self._refused(result, stamp, detail, measured, values[0])

    def _refused(self, result: int, stamp: int, detail: str, measured: bool,
                 values: FloatArray) -> Refused:
        """Return the refusal of an input step's verdict, with what the verdict leaves to say."""
        if result == inputs.NON_FINITE_INPUT:
            q, qd = tuple(values[:3].tolist()), tuple(values[3:].tolist())
            detail = f'positions {q}, velocities {qd if measured else None}'
        elif result == inputs.STALE_WRENCH:
            held = self._inputs.held
            age = (stamp - held[0]) * 1e-9 if held is not None else math.inf
            detail = f'platform wrench {age:.3f} s older than joint_states'
        elif result == inputs.NO_WRENCH:
            detail = 'no platform wrench received yet'
        return Refused(stamp, INPUT_REFUSALS[result], detail)

    def solve(self, prepared: Prepared) -> Outcome:
        """Solve one prepared cycle with the warm-started single-sample path."""
        moving = self.config.inertia_enabled  # rates estimated for the efforts alone stay out
        return _outcome(prepared.stamp_ns, prepared.positions, prepared.velocities,
                        lambda: self.mechanism.solve(
                            prepared.lengths, prepared.platform_wrench,
                            platform_wrench_frame=prepared.platform_wrench_frame,
                            leg_rates=prepared.leg_rates if moving else None,
                            leg_accelerations=prepared.leg_accelerations if moving else None))

    def on_joint_state(self, message: JointStateInput) -> Outcome:
        """
        Run one whole cycle: check, pair, solve; what :meth:`prepare` then :meth:`solve` do.

        In one compiled call (:func:`~rps_force_monitor.monitoring.live.live_cycle`), as
        the live node wants it; a solved cycle carries its load magnitudes.
        """
        return self.on_cycle((), message)[1]

    def on_cycle(self, wrenches: Sequence[WrenchInput], message: JointStateInput,
                 kernel: Callable[..., int] = live.live_cycle, extra: tuple[Any, ...] = ()
                 ) -> tuple[list[WrenchProblem | None], Outcome]:
        """
        Take the wrenches that came since the last joint_states, in order, then run its cycle.

        What :meth:`on_wrench` for each and then :meth:`on_joint_state` give, in one
        compiled call: the live node holds its wrench messages until the next
        joint_states, the one cycle that uses them. Returns each wrench's problem (None
        when taken) and the cycle's outcome. ``kernel`` is
        :func:`~rps_force_monitor.monitoring.live.live_cycle`, or a kernel that calls it
        with its arguments and then does more with ``extra`` after them
        (:func:`~rps_force_monitor.monitoring.node_cycle.node_cycle`).
        """
        events, values = self._events_for(len(wrenches) + 1)
        problems: list[WrenchProblem | None] = []
        given: list[tuple[int, int, tuple[float, ...]]] = []  # (in problems, code, reading)
        for wrench in wrenches:
            checked = self._reading(wrench)
            if isinstance(checked, WrenchProblem):
                problems.append(checked)
                continue
            event = events[len(given)]
            event[0], event[1], event[2] = inputs.WRENCH, wrench.stamp_ns, checked[0]
            values[len(given)] = checked[1]
            given.append((len(problems), *checked))
            problems.append(None)
        refused = self._run(given, problems, message.stamp_ns, message.names,
                            message.positions, message.velocities, kernel, extra)
        return problems, refused or self.solved_cycle()

    def on_messages(self, wrenches: Sequence[Any], message: Any,
                    kernel: Callable[..., int] = live.live_cycle, extra: tuple[Any, ...] = ()
                    ) -> tuple[list[WrenchProblem | None], Refused | None]:
        """
        Do what :meth:`on_cycle` does, from the messages themselves; build no Solved.

        ``wrenches`` are geometry_msgs/WrenchStamped and ``message`` a
        sensor_msgs/JointState, rclpy's or rosbags' (what :func:`wrench_input
        <rps_force_monitor.monitoring.messages.wrench_input>` and :func:`joint_state_input
        <rps_force_monitor.monitoring.messages.joint_state_input>` read, read here
        without building those records): the live node's call, at 1 kHz. Returns each
        wrench's problem and the cycle's refusal, or None when it solved: then
        :meth:`solved_cycle` builds its Solved, until the next cycle.
        """
        events, values = self._events_for(len(wrenches) + 1)
        problems: list[WrenchProblem | None] = []
        given: list[tuple[int, int, tuple[float, ...]]] = []
        codes = self._codes
        for wrench in wrenches:
            header = wrench.header
            code = codes.get(header.frame_id.lstrip('/'), -1)
            if code < 0:
                problems.append(WrenchProblem.UNKNOWN_FRAME)
                continue
            force, torque = wrench.wrench.force, wrench.wrench.torque
            reading = force.x, force.y, force.z, torque.x, torque.y, torque.z
            event = events[len(given)]
            event[0], event[1], event[2] = inputs.WRENCH, stamp_ns(header.stamp), code
            values[len(given)] = reading
            given.append((len(problems), code, reading))
            problems.append(None)
        refused = self._run(given, problems, stamp_ns(message.header.stamp), message.name,
                            message.position, message.velocity, kernel, extra)
        return problems, refused

    def _events_for(self, rows: int) -> tuple[npt.NDArray[np.int64], FloatArray]:
        """Return the event buffers of a cycle, grown to ``rows`` events if they are fewer."""
        if rows > len(self._held_events):
            self._grow(rows)
        return self._held_events, self._held_values

    def _run(self, given: list[tuple[int, int, tuple[float, ...]]],
             problems: list[WrenchProblem | None], stamp: int, names: Sequence[str],
             positions: Sequence[float], velocities: Sequence[float],
             kernel: Callable[..., int], extra: tuple[Any, ...]) -> Refused | None:
        """
        Run the cycle of the wrench events laid out and the joint_states read; its refusal.

        The wrenches ``given`` (their index in ``problems``, frame code and reading) are
        the buffers' first events. Their problems and the conditioner's readings are
        written; when the cycle solved, the row, the loads and the cycle's joint values
        wait in the buffers for :meth:`solved_cycle`.
        """
        taken = len(given)
        measured = bool(len(velocities))
        code, picked, detail = self.pick(names, len(positions), len(velocities))
        joints: tuple[float, float, float] = (0.0, 0.0, 0.0)
        rates = joints
        if code == inputs.PREPARED:
            a, b, c = picked
            # Floats, whatever the sequence held: an int would compile the kernel afresh.
            joints = float(positions[a]), float(positions[b]), float(positions[c])
            if measured:
                rates = float(velocities[a]), float(velocities[b]), float(velocities[c])
        state, mechanism = self._inputs, self.mechanism
        g, solve_inputs, warm, count = mechanism.warm_start()
        verdicts = self._held_verdicts
        status = kernel(
            self._held_events, self._held_values, taken,
            inputs.JOINTS_WITH_VELOCITIES if measured else inputs.JOINTS, stamp, code,
            *joints, *rates, state.settings, state.frames, state.state, state.memory, verdicts,
            self._held_outs, g, solve_inputs, warm, count, _SOLVER_FRAME_INDEX,
            self.config.inertia_enabled, self._row, self._loads, *extra)
        self._last_out = self._held_outs[taken]
        for k, (index, wrench_code, reading) in enumerate(given):
            problems[index] = self._taken(wrench_code, reading, int(verdicts[k, 0]))
        if verdicts[taken, 2]:
            mechanism.reset()  # time went backwards: no warm start from the future
        self._last = stamp, joints, rates if measured else None
        if status == _SOLVED:  # the usual case, without the error path's calls
            mechanism.remember(status)
            return None
        if status == live.NOT_PREPARED:
            return self._refused(int(verdicts[taken, 0]), stamp, detail, measured,
                                 self._held_values[taken])
        outcome = _outcome(stamp, joints, rates if measured else None,
                           lambda: mechanism.solved(status, self._row.copy()))
        assert isinstance(outcome, Refused), 'only SampleStatus.OK solves'
        return outcome

    @property
    def last_stamp_ns(self) -> int:
        """Return the stamp of the last joint_states cycle run (0 before the first)."""
        return self._last[0]

    @property
    def row(self) -> FloatArray:
        """Return the last cycle's kernel row: the buffer the next cycle writes over."""
        return self._row

    @property
    def loads(self) -> FloatArray:
        """Return the last solved cycle's 18 load magnitudes: the buffer the next one writes."""
        return self._loads

    def solved_cycle(self) -> Solved:
        """Return the last cycle's Solved, with numbers of its own (valid until the next cycle)."""
        stamp, joints, rates = self._last
        return Solved(stamp, joints, rates,
                      Solution(self.mechanism.last_lengths(), self._row.copy()),
                      self._loads.copy())

    def _taken(self, code: int, reading: tuple[float, ...], verdict: int
               ) -> WrenchProblem | None:
        """Record a wrench the input step took (as on_wrench does), or say why it did not."""
        if verdict != inputs.TAKEN:
            return WrenchProblem.NON_FINITE
        self.wrench_conditioner.record(self._frame_names[code], reading)  # type: ignore[arg-type]
        return None

    def _grow(self, rows: int) -> None:
        """Make the event buffers of :meth:`on_cycle` hold ``rows`` events at least."""
        rows = max(rows, 2 * len(self._held_events))
        self._held_events = np.zeros((rows, 3), dtype=np.int64)
        self._held_values = np.zeros((rows, inputs.EVENT_FLOATS))
        self._held_verdicts = np.zeros((rows, 3), dtype=np.int64)
        self._held_outs = np.zeros((rows, inputs.OUT_FLOATS))


def _outcome(stamp: int, positions: tuple[float, float, float],
             velocities: tuple[float, float, float] | None, solution_of: Callable[[], Solution]
             ) -> Outcome:
    """Solved with ``solution_of()``, or Refused with the reason its error gives."""
    try:
        solution = solution_of()
    except UnreachableLengthsError as err:
        return Refused(stamp, Refusal.UNREACHABLE, str(err))
    except ForwardKinematicsError as err:
        return Refused(stamp, Refusal.OTHER_ASSEMBLY_MODE, str(err))
    except BeyondStrokeError as err:
        return Refused(stamp, Refusal.BEYOND_STROKE, str(err))
    except SingularPoseError as err:
        return Refused(stamp, Refusal.SINGULAR, str(err))
    except InputError as err:  # validated above; kept so a cycle can never raise
        return Refused(stamp, Refusal.NON_FINITE_INPUT, str(err))
    return Solved(stamp, positions, velocities, solution)
