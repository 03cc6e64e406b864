"""
Force monitoring from the actuators' efforts: the residual, the estimate, contact, cross-check.

ROS-free, the state the core's pure functions leave to their caller (docs/method.md,
section 9; docs/interfaces.md for the parameters and outputs):

- :class:`EffortMonitor` turns a prepared cycle (lengths, leg rates and accelerations
  from the input step) and the actuators' efforts into the residual r = G W of the
  drives (direct or observed), the estimated platform wrench of ``effort_model`` and a
  solved cycle under it (``wrench_source: efforts``), or into the residual against the
  sensor's own solve (``wrench_source: sensor``, the cross-check).
- :class:`ContactDetector`: ``contact`` with hysteresis, each contact's onset, peak and
  end.
- :class:`ConsistencyCheck`: the sensor and the drives disagreeing for long enough.

The live node and the replay hold one of each per monitor and feed them the same
messages in the same order, so that live and offline give the same numbers.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import time
from typing import NamedTuple, Sequence

import numpy as np

from rps_force_monitor.core.effort_step import (
    effort_step, RESULT_CONDITION, RESULT_FLOATS, RESULT_LENGTHS, RESULT_RESIDUAL, RESULT_ROW,
    RESULT_UNKNOWNS, RESULT_WRENCH, SETTING_COULOMB, SETTING_DEADBAND, SETTING_GAIN,
    SETTING_LIMIT, SETTING_MOVING, SETTING_OFFSETS, SETTING_VISCOUS, SETTINGS, UNOBSERVABLE,
    WORK_BASIS, WORK_FLOATS, WORK_INPUTS, WORK_OBSERVER, WORK_SETTINGS)
from rps_force_monitor.core.kinematics import WARM
from rps_force_monitor.core.leg_dynamics import friction_force
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.core.observer import OBSERVER_FLOATS
from rps_force_monitor.core.results import SampleStatus, Solution
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.wrench_estimate import contact_basis, ContactModel, WrenchEstimate
from rps_force_monitor.params.records import MonitorConfig, per_actuator

__all__ = ['ConsistencyCheck', 'Contact', 'ContactDetector', 'EffortMonitor', 'EffortStep',
           'efforts_of', 'warm_up']

_OK, _SINGULAR = int(SampleStatus.OK), int(SampleStatus.SINGULAR)
_INPUTS = struct.Struct(f'{WORK_INPUTS}d')  # a cycle's inputs, the work array's first floats
_RESIDUAL = slice(RESULT_RESIDUAL, RESULT_RESIDUAL + 3)
_WRENCH = slice(RESULT_WRENCH, RESULT_WRENCH + 6)
_UNKNOWNS = slice(RESULT_UNKNOWNS, RESULT_UNKNOWNS + 3)
_LENGTHS = slice(RESULT_LENGTHS, RESULT_LENGTHS + 3)


def efforts_of(names: Sequence[str], efforts: Sequence[float], picked: Sequence[int]
               ) -> tuple[float, float, float] | str:
    """
    Return the actuator joints' efforts of a joint_states, or why there are none to take.

    ``picked``: where the actuator joints are among ``names`` (the cycle found them).
    The reason is a sentence for the refusal ``no_effort`` (missing or short) or the
    string ``'non_finite'``.
    """
    if not len(efforts):
        return 'joint_states has no efforts'
    if len(efforts) != len(names):
        return f'{len(names)} names, {len(efforts)} efforts'
    a, b, c = (float(efforts[k]) for k in picked)
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        return 'non_finite'
    return a, b, c


class EffortStep(NamedTuple):
    """One cycle of the effort monitor: the residual, and the estimate when asked for."""

    status: int  # effort_step's: a SampleStatus code of the pose, or UNOBSERVABLE
    residual: FloatArray | None  # r (3,), N
    estimate: WrenchEstimate | None  # None at a singular pose
    solution: Solution | None  # the cycle solved under the estimate (efforts, observable)


class EffortMonitor:
    """
    The residual of the drives and the estimate from it, cycle after cycle (Eqs. E1-E6).

    ``step`` for ``wrench_source: efforts``: the compiled
    :func:`~rps_force_monitor.core.effort_step.effort_step` (the terms at the pose from a
    warm-started forward kinematics, as the sensor's cycle does; f = e - offset -
    friction; r by the observer, ``observer_gain`` > 0, or directly; the estimate; the
    pose solved under it), with the observer's state held here. ``cross_check`` for
    ``wrench_source: sensor``: r = f - A with A the actuator forces the cycle solved from
    the sensor's wrench.
    """

    def __init__(self, mechanism: Mechanism, config: MonitorConfig) -> None:
        self.mechanism = mechanism
        self._work = np.zeros(WORK_FLOATS)
        self._inputs = self._work.data  # struct packs a cycle's floats in at 0.4 us
        self._observer_stamp = np.zeros(1, dtype=np.int64)
        self.retune(config)

    def retune(self, config: MonitorConfig) -> None:
        """Take changed settings; a change of model or point rebuilds the basis only."""
        self.config = config
        basis = contact_basis(ContactModel(config.effort_model), config.tool_point,
                              self.mechanism.config.platform_radius)
        self._work[WORK_BASIS:WORK_BASIS + basis.size] = basis.ravel()
        s = self._work[WORK_SETTINGS:WORK_SETTINGS + SETTINGS]
        s[SETTING_OFFSETS:SETTING_OFFSETS + 3] = config.actuator_effort_offsets
        s[SETTING_COULOMB:SETTING_COULOMB + 3] = config.actuator_friction_coulomb
        s[SETTING_VISCOUS:SETTING_VISCOUS + 3] = config.actuator_friction_viscous
        s[SETTING_DEADBAND] = config.friction_velocity_deadband
        s[SETTING_GAIN] = config.observer_gain
        s[SETTING_LIMIT] = config.estimate_condition_limit
        s[SETTING_MOVING] = float(config.inertia_enabled)

    def restart(self) -> None:
        """Forget the observer: the next cycle starts it afresh (a time jump, a reset)."""
        self._work[WORK_OBSERVER:WORK_OBSERVER + OBSERVER_FLOATS] = 0.0

    def forces(self, efforts: Sequence[float] | FloatArray, rates: Sequence[float] | FloatArray
               ) -> FloatArray:
        """
        Return f = e - offset - friction(L') (Eq. E2), the drives' force on the legs.

        One cycle's (3,), or a chunk's (n, 3) row by row.
        """
        c = self.config
        friction = friction_force(rates, c.actuator_friction_coulomb,
                                  c.actuator_friction_viscous, c.friction_velocity_deadband)
        forces: FloatArray = np.array(efforts, dtype=float) - self._offsets() - friction
        return forces

    def _offsets(self) -> FloatArray:
        return self._work[WORK_SETTINGS + SETTING_OFFSETS:WORK_SETTINGS + SETTING_OFFSETS + 3]

    def step(self, stamp_ns: int, lengths: Sequence[float], rates: Sequence[float],
             accelerations: Sequence[float], efforts: Sequence[float]) -> EffortStep:
        """Run one cycle of ``wrench_source: efforts``."""
        mechanism = self.mechanism
        g, _, memory, count = mechanism.warm_start()
        _INPUTS.pack_into(self._inputs, 0, *lengths, *rates, *accelerations, *efforts)
        results = np.empty(RESULT_FLOATS)  # the records' arrays are views of it
        status = int(effort_step(g, WARM, memory, count, self._work, self._observer_stamp,
                                 stamp_ns, results))
        # The pose's own status decides the warm start: a refused estimate is no bad pose.
        mechanism.remember(_OK if status == UNOBSERVABLE else status)
        if status != _OK and status != _SINGULAR and status != UNOBSERVABLE:
            self.restart()
            return EffortStep(status, None, None, None)
        residual = results[_RESIDUAL]
        if status == _SINGULAR:
            return EffortStep(status, residual, None, None)
        estimate = WrenchEstimate(results[_WRENCH], results[_UNKNOWNS],
                                  float(results[RESULT_CONDITION]), status != UNOBSERVABLE)
        if status == UNOBSERVABLE:
            return EffortStep(status, residual, estimate, None)
        return EffortStep(status, residual, estimate,
                          Solution(results[_LENGTHS], results[RESULT_ROW:]))

    def cross_check(self, efforts: Sequence[float] | FloatArray,
                    rates: Sequence[float] | FloatArray, actuator_forces: FloatArray
                    ) -> FloatArray:
        """Return r = f - A (Eq. E7): the efforts less what the sensor's wrench needs."""
        residual: FloatArray = self.forces(efforts, rates) - actuator_forces
        return residual


@dataclasses.dataclass
class Contact:
    """One contact: from the cycle the residual crossed the threshold to its release."""

    start_ns: int
    actuator: int  # the first over its threshold (0-based)
    peak_force: float = 0.0  # N, the largest |estimated force| (or residual) seen
    peak_direction: tuple[float, float, float] = (0.0, 0.0, 0.0)  # unit, platform frame
    peak_ns: int = 0
    end_ns: int | None = None

    @property
    def duration(self) -> float | None:
        """Seconds from onset to release (None while it lasts)."""
        return None if self.end_ns is None else (self.end_ns - self.start_ns) * 1e-9


class ContactDetector:
    """
    ``contact``: true once a residual exceeds its threshold, false when all are under release.

    The hysteresis keeps noise about one level from chattering the flag. Each contact's
    onset stamp, peak estimated force (its magnitude and direction) and end are kept in
    :attr:`contacts` (the replay's summary lists them) and :attr:`current`.
    """

    def __init__(self, config: MonitorConfig) -> None:
        self.contacts: list[Contact] = []
        self.current: Contact | None = None
        self.retune(config)

    def retune(self, config: MonitorConfig) -> None:
        """Take changed thresholds."""
        # Python floats: three comparisons a cycle cost less than one NumPy call.
        self._threshold = tuple(float(x) for x in per_actuator(config.contact_threshold))
        self._release = tuple(float(x) for x in per_actuator(config.contact_release))

    @property
    def active(self) -> bool:
        """Return whether a contact is on."""
        return self.current is not None

    def update(self, stamp_ns: int, residual: FloatArray,
               force: FloatArray | None = None) -> Contact | None:
        """
        Take one cycle's residual (and the estimated force, when there is one).

        Returns the contact that began at this cycle, else None.
        """
        a, b, c = (abs(x) for x in residual.tolist())
        began = None
        if self.current is None:
            ta, tb, tc = self._threshold
            if a > ta or b > tb or c > tc:
                first = 0 if a > ta else 1 if b > tb else 2
                self.current = began = Contact(stamp_ns, first)
                self.contacts.append(began)
            else:
                return None
        else:
            ra, rb, rc = self._release
            if a < ra and b < rb and c < rc:
                self.current.end_ns = stamp_ns
                self.current = None
                return None
        contact = self.current
        x, y, z = (force if force is not None else residual).tolist()[:3]
        magnitude = math.sqrt(x * x + y * y + z * z)
        if magnitude > contact.peak_force:
            contact.peak_force, contact.peak_ns = magnitude, stamp_ns
            contact.peak_direction = (x / magnitude, y / magnitude, z / magnitude)
        return began


class ConsistencyCheck:
    """
    The sensor against the drives: which actuators disagree, held for how long (Eq. E7).

    An actuator whose residual |r_i| stays above ``consistency_threshold`` for
    ``consistency_duration`` (by the cycles' stamps) is :attr:`flagged` until it comes
    back under; 0 as the threshold turns the check off.
    """

    def __init__(self, config: MonitorConfig) -> None:
        self._since: list[int | None] = [None, None, None]
        self.flagged: tuple[int, ...] = ()
        self.largest = np.zeros(3)
        self.retune(config)

    def retune(self, config: MonitorConfig) -> None:
        """Take changed settings."""
        self._threshold = config.consistency_threshold
        self._duration_ns = int(round(config.consistency_duration * 1e9))

    @property
    def enabled(self) -> bool:
        """Return whether the check runs (a threshold above 0)."""
        return self._threshold > 0.0

    def update(self, stamp_ns: int, residual: FloatArray) -> tuple[int, ...]:
        """Take one cycle's residual; return the actuators (0-based) flagged now."""
        flagged = []
        for k in range(3):
            if abs(residual[k]) > self._threshold:
                since = self._since[k]
                if since is None or stamp_ns < since:
                    self._since[k] = since = stamp_ns
                if stamp_ns - since >= self._duration_ns:
                    flagged.append(k)
            else:
                self._since[k] = None
        self.largest = np.maximum(self.largest, np.abs(residual))
        self.flagged = tuple(flagged)
        return self.flagged


def warm_up(mechanism: Mechanism) -> float:
    """Compile the effort kernels (or load them from the cache); return the seconds."""
    start = time.perf_counter()
    monitor = EffortMonitor(Mechanism(mechanism.config), MonitorConfig())
    length = mechanism.config.link_s_length
    monitor.step(1, (length,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    return time.perf_counter() - start
