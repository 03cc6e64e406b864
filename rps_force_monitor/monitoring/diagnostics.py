"""
Health of the monitor, as diagnostic statuses: inputs, kinematics and loads.

ROS-free: the node (and the replay tool) record every cycle here and turn each
:class:`StatusReport` into a ``diagnostic_msgs/DiagnosticStatus``. Numbers go into
the key-value strings so that PlotJuggler and Foxglove can plot them.
"""

from __future__ import annotations

from collections import Counter
import dataclasses
import enum
import math

import numpy as np
import numpy.typing as npt

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.results import Solution
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.monitoring.live import load_magnitudes_of, LOADS
from rps_force_monitor.monitoring.records import Outcome, Refusal, Refused, WrenchProblem
from rps_force_monitor.params.records import MonitorConfig

__all__ = ['JOINT_LOADS', 'LOAD_KEYS', 'Level', 'MonitorDiagnostics', 'StatusReport',
           'joint_loads', 'load_magnitudes', 'load_magnitudes_many', 'peak_load_fraction',
           'peak_load_fractions', 'peak_fraction_of', 'peak_fractions_of', 'raise_peaks',
           'rating_inverses']

IntArray = npt.NDArray[np.int64]

_INPUT_REFUSALS = (Refusal.NON_FINITE_INPUT, Refusal.MISSING_JOINT, Refusal.MISMATCHED_ARRAYS,
                   Refusal.NO_WRENCH, Refusal.STALE_WRENCH, Refusal.NO_EFFORT,
                   Refusal.DUPLICATE_JOINT)
# Every other refusal but the estimate's (the efforts' status reports it) is the pose's:
# unreachable, other assembly mode, singular, beyond stroke.
_KINEMATIC_REFUSALS = tuple(r for r in Refusal
                            if r not in _INPUT_REFUSALS and r is not Refusal.UNOBSERVABLE)

# (load name, rating parameter): the magnitudes the loads status watches, limb by limb.
JOINT_LOADS = (
    ('actuator_force', 'actuator_force_rating'),
    ('spherical_force', 'spherical_force_rating'),
    ('prismatic_force', 'prismatic_force_rating'),
    ('prismatic_moment', 'prismatic_moment_rating'),
    ('revolute_force', 'revolute_force_rating'),
    ('revolute_moment', 'revolute_moment_rating'),
)


_LIMB_KEYS = tuple(tuple(f'limb{i}_{load}' for load, _ in JOINT_LOADS) for i in (1, 2, 3))


class Level(enum.IntEnum):
    """diagnostic_msgs/DiagnosticStatus levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclasses.dataclass(frozen=True)
class StatusReport:
    """One diagnostic status, message-free."""

    level: Level
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]


# The loads in the order load_magnitudes gives them: the actuators, the S forces, then
# limb by limb the P force and moment, and the R force and moment.
LOAD_KEYS = (tuple(f'limb{i}_actuator_force' for i in (1, 2, 3))
             + tuple(f'limb{i}_spherical_force' for i in (1, 2, 3))
             + tuple(f'limb{i}_{joint}_{kind}' for joint in ('prismatic', 'revolute')
                     for i in (1, 2, 3) for kind in ('force', 'moment')))
_RATING_OF = {key: rating for limb in _LIMB_KEYS for key, (_, rating) in zip(limb, JOINT_LOADS)}


def load_magnitudes(solution: Solution) -> list[float]:
    """
    Return the load magnitudes of one cycle, 18 in :data:`LOAD_KEYS` order.

    Forces and moments are vector norms, ``sqrt(x*x + y*y + z*z)`` in that order (the
    actuator force its absolute value); the P force has no w component and the R
    moment no u component. The live cycle's own arithmetic
    (:func:`~rps_force_monitor.monitoring.live.load_magnitudes_of`), as plain floats;
    the same as :func:`load_magnitudes_many`, so that the node and the replay agree to
    the bit.
    """
    loads = np.empty(LOADS)
    load_magnitudes_of(solution.row, loads)
    return loads.tolist()  # type: ignore[no-any-return]


@kernel
def raise_peaks(loads: FloatArray, period: FloatArray, peaks: FloatArray,
                peak_stamps: npt.NDArray[np.int64], peak_times: npt.NDArray[np.int64],
                stamp: int, now: int) -> None:
    """Raise the period's and the run's peaks to one cycle's loads; note when each came."""
    for k in range(loads.shape[0]):
        value = loads[k]
        if value > period[k]:
            period[k] = value
        if value > peaks[k]:
            peaks[k] = value
            peak_stamps[k] = stamp
            peak_times[k] = now


def load_magnitudes_many(rows: FloatArray) -> FloatArray:
    """Return :func:`load_magnitudes` of N kernel rows at once, (N, 18), LOAD_KEYS in order."""
    loads = np.empty((len(rows), len(LOAD_KEYS)))
    loads[:, :3] = np.abs(rows[:, :3])
    vectors = rows[:, 3:48].reshape(len(rows), 15, 3)
    x, y, z = vectors[:, :, 0], vectors[:, :, 1], vectors[:, :, 2]
    loads[:, 3:] = np.sqrt(x * x + y * y + z * z)
    return loads


def peak_load_fractions(loads: FloatArray, config: MonitorConfig) -> FloatArray:
    """Return :func:`peak_load_fraction` of N cycles' :func:`load_magnitudes_many` at once."""
    return peak_fractions_of(loads, rating_inverses(config))


def peak_fractions_of(loads: FloatArray, inverses: list[float]) -> FloatArray:
    """Return :func:`peak_load_fractions` with the configuration's :func:`rating_inverses`."""
    if not len(loads):
        return np.zeros(0)
    fractions: FloatArray = np.maximum(0.0, np.max(loads * np.asarray(inverses), axis=1))
    return fractions


def joint_loads(solution: Solution) -> dict[str, float]:
    """Return the load magnitudes of one cycle by name, ``limb{i}_<load>`` (JOINT_LOADS)."""
    return dict(zip(LOAD_KEYS, load_magnitudes(solution)))


def rating_inverses(config: MonitorConfig) -> list[float]:
    """
    Return 1 / rating for each of :data:`LOAD_KEYS`, 0 where no rating is set.

    Computed when a configuration is taken (the node's configure and retune, a replay's
    start), not every cycle: :func:`peak_fraction_of` takes them.
    """
    ratings = [getattr(config, _RATING_OF[key]) for key in LOAD_KEYS]
    return [1.0 / rating if rating > 0.0 else 0.0 for rating in ratings]


def peak_load_fraction(loads: dict[str, float] | list[float] | FloatArray,
                       config: MonitorConfig) -> float:
    """
    Return the largest fraction of its rating any rated load reaches.

    ``loads`` as :func:`joint_loads` or :func:`load_magnitudes` gives them; 0 when no
    rating is configured. A cycle is overloaded when this exceeds
    ``load_error_fraction``: what the ``overload`` output says, cycle by cycle.
    """
    return peak_fraction_of(loads, rating_inverses(config))


def peak_fraction_of(loads: dict[str, float] | list[float] | FloatArray,
                     inverses: list[float]) -> float:
    """Return :func:`peak_load_fraction` with the configuration's :func:`rating_inverses`."""
    values = [loads[key] for key in LOAD_KEYS] if isinstance(loads, dict) else loads
    return float(max(0.0, max(v * inverse for v, inverse in zip(values, inverses))))


def _number(x: float) -> str:
    return f'{x + 0.0:.6g}'  # + 0.0: never '-0'


class MonitorDiagnostics:
    """
    Count what the cycles did since the last report and say how healthy that was.

    Times are nanoseconds of the clock the caller reports with (the node's clock,
    or the stamps of a replay).
    """

    def __init__(self, config: MonitorConfig, *, name: str, condition_number_limit: float,
                 start_ns: int) -> None:
        self.config = config
        self.name = name
        self.condition_number_limit = condition_number_limit
        self.refused_total: Counter[Refusal] = Counter()
        self.wrench_problems_total: Counter[WrenchProblem] = Counter()
        self.solved_total = 0
        self.time_jumps = 0
        # Over the whole run: each load's peak and its stamp; -1 for none yet. Arrays, for
        # the kernel that raises them every cycle (raise_peaks).
        self._peaks = np.full(len(LOAD_KEYS), -1.0)
        self._peak_stamps = np.zeros(len(LOAD_KEYS), dtype=np.int64)
        self._peak_times = np.zeros(len(LOAD_KEYS), dtype=np.int64)  # the caller's clock
        self._period_peaks = np.full(len(LOAD_KEYS), -1.0)
        raise_peaks(np.zeros(0), self._period_peaks, self._peaks, self._peak_stamps,
                    self._peak_times, 0, 0)  # compiled (or loaded) now, not at a cycle
        self.retune(config)
        self.changes: list[str] = []  # parameters set while running, for the next report
        self._last_joint_ns: int | None = None
        self._last_wrench_ns: int | None = None
        self._last_condition = math.nan
        self._new_period(start_ns)

    def retune(self, config: MonitorConfig, changed: list[str] | None = None) -> None:
        """Take settings changed while running; ``changed`` ('key = value') go in the report."""
        self.config = config
        self._ratings = {load: getattr(config, rating) for load, rating in JOINT_LOADS}
        if changed:
            self.changes.extend(changed)

    @property
    def peak_loads(self) -> dict[str, tuple[float, int]]:
        """Return the peak of each load over the run, with its stamp: ``{key: (value, stamp)}``."""
        return {key: (value, stamp) for key, value, stamp in zip(
            LOAD_KEYS, self._peaks.tolist(), self._peak_stamps.tolist()) if value >= 0.0}

    @property
    def peak_times(self) -> dict[str, int]:
        """Return when each load's peak came, in the clock the caller records with, ns."""
        return {key: when for key, value, when in zip(
            LOAD_KEYS, self._peaks.tolist(), self._peak_times.tolist()) if value >= 0.0}

    def reset_peaks(self) -> None:
        """Forget the peaks of the run and of the period."""
        self._peaks[:] = -1.0
        self._period_peaks[:] = -1.0

    def _new_period(self, now_ns: int) -> None:
        self._period_start = now_ns
        self._joints = 0
        self._wrenches = 0
        self._solved = 0
        self._refused: Counter[Refusal] = Counter()
        self._wrench_problems: Counter[WrenchProblem] = Counter()
        self._max_condition = math.nan
        self._period_peaks[:] = -1.0

    def record_wrench(self, problem: WrenchProblem | None, now_ns: int) -> None:
        """Count one platform_wrench message and what the cycle made of it."""
        self._wrenches += 1
        self._last_wrench_ns = now_ns
        if problem is not None:
            self._wrench_problems[problem] += 1
            self.wrench_problems_total[problem] += 1

    def record_cycle(self, outcome: Outcome, now_ns: int,
                     loads: FloatArray | list[float] | None = None) -> None:
        """Count one joint_states message and its outcome (``loads``: its load_magnitudes)."""
        if isinstance(outcome, Refused):
            self.count_refused(outcome.reason, now_ns)
            return
        self.count_solved(outcome.solution.condition_number, now_ns)
        if loads is None:
            loads = load_magnitudes(outcome.solution)
        raise_peaks(loads if isinstance(loads, np.ndarray) else np.array(loads),
                    *self.peak_arrays, outcome.stamp_ns, now_ns)

    def count_refused(self, reason: Refusal, now_ns: int) -> None:
        """Count a joint_states message whose cycle was refused for ``reason``."""
        self._joints += 1
        self._last_joint_ns = now_ns
        self._refused[reason] += 1
        self.refused_total[reason] += 1

    def count_solved(self, condition: float, now_ns: int) -> None:
        """
        Count a joint_states message whose cycle solved, with its condition number.

        Not its loads: :meth:`record_cycle` raises their peaks, or a caller that counts
        this way raises them itself, with :func:`raise_peaks` on :attr:`peak_arrays`.
        """
        self._joints += 1
        self._last_joint_ns = now_ns
        self._solved += 1
        self.solved_total += 1
        self._last_condition = condition
        self._max_condition = condition if math.isnan(self._max_condition) else max(
            self._max_condition, condition)

    @property
    def peak_arrays(self) -> tuple[FloatArray, FloatArray, npt.NDArray[np.int64],
                                   npt.NDArray[np.int64]]:
        """Return :func:`raise_peaks`' arrays: the period's peaks, the run's, stamps, times."""
        return self._period_peaks, self._peaks, self._peak_stamps, self._peak_times

    def record_many(self, *, joint_times: IntArray, refusals: Counter[Refusal],
                    solved_stamps: IntArray, solved_times: IntArray, conditions: FloatArray,
                    loads: FloatArray,
                    wrench_times: IntArray, wrench_problems: Counter[WrenchProblem],
                    time_jumps: int) -> None:
        """
        Count a chunk of messages of one report period at once, as one by one would.

        ``joint_times`` and ``wrench_times`` are the messages' times (the caller's clock,
        in order); ``refusals`` and ``wrench_problems`` what was refused and not taken;
        ``solved_stamps``, ``solved_times``, ``conditions`` and ``loads``
        (:func:`load_magnitudes_many`) the solved cycles' in order; ``time_jumps`` the
        count after the chunk.
        """
        self.time_jumps = time_jumps
        if len(wrench_times):
            self._wrenches += len(wrench_times)
            self._last_wrench_ns = int(wrench_times[-1])
            self._wrench_problems.update(wrench_problems)
            self.wrench_problems_total.update(wrench_problems)
        if not len(joint_times):
            return
        self._joints += len(joint_times)
        self._last_joint_ns = int(joint_times[-1])
        self._refused.update(refusals)
        self.refused_total.update(refusals)
        if not len(conditions):
            return
        self._solved += len(conditions)
        self.solved_total += len(conditions)
        self._last_condition = float(conditions[-1])
        top = float(np.max(conditions))
        self._max_condition = top if math.isnan(self._max_condition) else max(
            self._max_condition, top)
        first = np.argmax(loads, axis=0)  # the first cycle at each load's largest value
        highest = loads[first, np.arange(loads.shape[1])].tolist()
        period, peaks = self._period_peaks, self._peaks
        for k, value in enumerate(highest):
            if value > period[k]:
                period[k] = value
            if value > peaks[k]:
                peaks[k] = value
                self._peak_stamps[k] = int(solved_stamps[first[k]])
                self._peak_times[k] = int(solved_times[first[k]])

    def report(self, now_ns: int) -> list[StatusReport]:
        """Return the three statuses for the period ending now, and start a new period."""
        span = max((now_ns - self._period_start) * 1e-9, 1e-9)
        reports = [self._inputs(now_ns, span), self._kinematics(), self._loads()]
        if self.changes:
            reports.append(self._status(
                Level.OK, 'parameters', f'{len(self.changes)} set while running: '
                + '; '.join(self.changes), [('changed', '; '.join(self.changes))]))
            self.changes = []
        self._new_period(now_ns)
        return reports

    def _status(self, level: Level, topic: str, message: str,
                values: list[tuple[str, str]]) -> StatusReport:
        return StatusReport(level, f'{self.name}: {topic}', message, self.config.hardware_id,
                            tuple(values))

    def _inputs(self, now_ns: int, span: float) -> StatusReport:
        age = (math.inf if self._last_joint_ns is None
               else (now_ns - self._last_joint_ns) * 1e-9)
        wrench_age = (math.inf if self._last_wrench_ns is None
                      else (now_ns - self._last_wrench_ns) * 1e-9)
        refused = sum(self._refused[r] for r in _INPUT_REFUSALS)
        values = [('joint_states_rate_hz', _number(self._joints / span)),
                  ('platform_wrench_rate_hz', _number(self._wrenches / span)),
                  ('joint_states_age_s', _number(age)),
                  ('platform_wrench_age_s', _number(wrench_age)),
                  ('cycles_solved', str(self.solved_total)),
                  ('cycles_refused', str(sum(self.refused_total.values()))),
                  ('time_jumps', str(self.time_jumps))]
        values += [(f'refused_{r.value}', str(self.refused_total[r])) for r in Refusal]
        values += [(f'wrench_rejected_{p.value}', str(self.wrench_problems_total[p]))
                   for p in WrenchProblem]
        values += [('wrench_bias', ' '.join(_number(x) for x in self.config.wrench_bias)),
                   ('wrench_bias_frame', self.config.wrench_bias_frame)]
        stale = age > self.config.input_timeout
        silent = ('no joint_states received' if self._last_joint_ns is None
                  else f'no joint_states for {age:.2f} s')
        if refused or sum(self._wrench_problems.values()):
            # A burst of bad input, then silence: its WARN is this period's report, with
            # the silence said beside it; the next period's is STALE. So the reasons are
            # published once, whatever followed them.
            reasons = [f'{n} {r.value}' for r, n in self._refused.items() if r in _INPUT_REFUSALS]
            reasons += [f'{n} wrench {p.value}' for p, n in self._wrench_problems.items()]
            level, message = Level.WARN, 'refused input: ' + ', '.join(reasons) + (
                f'; {silent}' if stale else '')
        elif stale:
            level, message = Level.STALE, silent
        else:
            level, message = Level.OK, f'{self._solved} cycles solved'
        return self._status(level, 'inputs', message, values)

    def _kinematics(self) -> StatusReport:
        refused = [f'{self._refused[r]} {r.value}' for r in _KINEMATIC_REFUSALS
                   if self._refused[r]]
        values = [('condition_number', _number(self._last_condition)),
                  ('condition_number_max', _number(self._max_condition)),
                  ('condition_number_limit', _number(self.condition_number_limit)),
                  ('fk_failures', str(self.refused_total[Refusal.UNREACHABLE]
                                      + self.refused_total[Refusal.OTHER_ASSEMBLY_MODE])),
                  ('singular_poses', str(self.refused_total[Refusal.SINGULAR]))]
        if refused:
            level, message = Level.ERROR, 'refused pose: ' + ', '.join(refused)
        elif self._max_condition > self.config.condition_number_warn:
            level, message = Level.WARN, (f'near a singularity: condition number '
                                          f'{self._max_condition:.3g}')
        else:
            level, message = Level.OK, 'pose well conditioned'
        return self._status(level, 'kinematics', message, values)

    def _loads(self) -> StatusReport:
        values: list[tuple[str, str]] = []
        worst, worst_key = 0.0, ''
        period_peaks = {key: value for key, value in zip(LOAD_KEYS, self._period_peaks.tolist())
                        if value >= 0.0}
        for key in sorted(period_peaks):
            value = period_peaks[key]
            values.append((key, _number(value)))
            rating = self._ratings[key.split('_', 1)[1]]
            if rating > 0.0:
                fraction = value / rating
                values.append((key + '_fraction', _number(fraction)))
                if fraction > worst:
                    worst, worst_key = fraction, key
        if not period_peaks:
            return self._status(Level.OK, 'loads', 'no cycle solved in this period', values)
        if not any(self._ratings.values()):
            return self._status(Level.OK, 'loads', 'no load ratings configured', values)
        if worst > self.config.load_error_fraction:
            level = Level.ERROR
        elif worst > self.config.load_warn_fraction:
            level = Level.WARN
        else:
            level = Level.OK
        return self._status(level, 'loads', f'highest load {worst_key} at {worst:.0%} of rating',
                            values)
