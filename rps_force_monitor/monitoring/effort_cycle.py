"""
The cycle with the actuators' efforts, shared by the live node and the replay tool.

``wrench_source: efforts``: each joint_states goes through the input step of
:class:`~rps_force_monitor.monitoring.cycle.MonitorCycle` (checks, offsets, leg rates and
accelerations), then :class:`~rps_force_monitor.monitoring.efforts.EffortMonitor` (the
residual, the estimate, the pose solved under it), then the contact detector. With
``wrench_source: sensor`` and a ``consistency_threshold``, the sensor's own cycle runs as
ever and :meth:`EffortCycle.cross_check` compares its actuator forces with the efforts.
ROS-free: records in, records out.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.core.results import SampleStatus
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.monitoring.cycle import (
    JointStateInput, MonitorCycle, Outcome, Prepared, Refusal, Refused, SAMPLE_REFUSALS, Solved)
from rps_force_monitor.monitoring.diagnostics import Level, load_magnitudes, StatusReport
from rps_force_monitor.monitoring.efforts import (
    ConsistencyCheck, Contact, ContactDetector, EffortMonitor, efforts_of)
from rps_force_monitor.params.records import MonitorConfig

__all__ = ['EffortCycle', 'EffortOutcome']


class EffortOutcome(NamedTuple):
    """One cycle with efforts: its outcome, the residual and estimate, the contact flag."""

    outcome: Outcome
    residual: FloatArray | None  # r (3,), N: effort_residual
    wrench: FloatArray | None  # the estimated wrench (6,), platform frame: estimated_wrench
    contact: bool
    contact_began: Contact | None = None
    inconsistent: tuple[int, ...] = ()  # the actuators the cross-check flags now (0-based)


class EffortCycle:
    """The efforts' side of a monitor: one per :class:`MonitorCycle`, fed the same messages."""

    def __init__(self, cycle: MonitorCycle, mechanism: Mechanism, config: MonitorConfig
                 ) -> None:
        self.cycle = cycle
        self.monitor = EffortMonitor(mechanism, config)
        self.contact = ContactDetector(config)
        self.consistency = ConsistencyCheck(config)
        self._time_jumps = cycle.time_jumps
        self.last: EffortOutcome | None = None  # the last cycle's, for the report
        self.prepared: Prepared | None = None  # the last joint_states' input step
        self.unobservable = 0  # cycles refused as unobservable, in all
        self._unobservable_period = 0  # and since the last report

    def retune(self, config: MonitorConfig) -> None:
        """Take settings changed while running."""
        self.monitor.retune(config)
        self.contact.retune(config)
        self.consistency.retune(config)

    def restart(self) -> None:
        """Forget the observer (the cycle's restart forgets the rest)."""
        self.monitor.restart()

    def on_joint_state(self, message: JointStateInput) -> EffortOutcome:
        """
        Run one cycle of ``wrench_source: efforts`` on a joint_states.

        :attr:`prepared` is then its input step's cycle, or None when it refused it.
        """
        cycle = self.cycle
        prepared = cycle.prepare(message)
        if cycle.time_jumps != self._time_jumps:  # time went backwards: a new observer
            self._time_jumps = cycle.time_jumps
            self.monitor.restart()
        if isinstance(prepared, Refused):
            self.prepared = None
            result = EffortOutcome(prepared, None, None, self.contact.active)
        else:
            self.prepared = prepared
            result = self._estimate(prepared, efforts_of(message.names, message.efforts,
                                                         cycle.picked))
        self.last = result
        if isinstance(result.outcome, Refused) and result.outcome.reason is Refusal.UNOBSERVABLE:
            self.unobservable += 1
            self._unobservable_period += 1
        return result

    def _estimate(self, prepared: Prepared, efforts: tuple[float, float, float] | str
                  ) -> EffortOutcome:
        """Return the residual, the estimate and the pose under it, of a prepared cycle."""
        stamp = prepared.stamp_ns
        if isinstance(efforts, str):
            reason = Refusal.NON_FINITE_INPUT if efforts == 'non_finite' else Refusal.NO_EFFORT
            detail = ('efforts of the actuator joints not finite' if efforts == 'non_finite'
                      else efforts)
            return EffortOutcome(Refused(stamp, reason, detail), None, None, self.contact.active)
        assert prepared.leg_rates is not None and prepared.leg_accelerations is not None
        step = self.monitor.step(stamp, prepared.lengths, prepared.leg_rates,
                                 prepared.leg_accelerations, efforts)
        if step.residual is None:
            status = SampleStatus(step.status)
            return EffortOutcome(
                Refused(stamp, SAMPLE_REFUSALS[status],
                        f'leg lengths {list(prepared.lengths)}: {status.name.lower()}'),
                None, None, self.contact.active)
        estimate = step.estimate
        force = estimate.wrench[:3] if estimate is not None and estimate.observable else None
        began = self.contact.update(stamp, step.residual, force)
        if estimate is None:  # singular: the residual holds, no estimate
            return EffortOutcome(
                Refused(stamp, Refusal.SINGULAR, f'leg lengths {list(prepared.lengths)}: the '
                        'main-pair system is above condition_number_limit'),
                step.residual, None, self.contact.active, began)
        if step.solution is None:
            model = self.monitor.config.effort_model
            return EffortOutcome(
                Refused(stamp, Refusal.UNOBSERVABLE,
                        f'the {model} model at this pose: condition number '
                        f'{estimate.condition_number:.4g} above estimate_condition_limit '
                        f'{self.monitor.config.estimate_condition_limit:g}'),
                step.residual, None, self.contact.active, began)
        solution = step.solution
        loads = np.array(load_magnitudes(solution))
        solved = Solved(stamp, prepared.positions, prepared.velocities, solution, loads)
        return EffortOutcome(solved, step.residual, estimate.wrench, self.contact.active, began)

    def cross_check(self, message: JointStateInput, solved: Solved) -> EffortOutcome | None:
        """
        Compare the sensor's solved cycle with the efforts (``consistency_threshold`` > 0).

        None when the check is off or the joint_states has no usable efforts: the
        sensor's cycle stands as it is either way.
        """
        if not self.consistency.enabled:
            return None
        efforts = efforts_of(message.names, message.efforts, self.cycle.picked)
        if isinstance(efforts, str):
            return None
        residual = self.monitor.cross_check(efforts, self.cycle.last_leg_rates,
                                            solved.solution.actuator_forces)
        flagged = self.consistency.update(solved.stamp_ns, residual)
        self.last = EffortOutcome(solved, residual, None, False, None, flagged)
        return self.last

    def report(self, name: str, hardware_id: str) -> StatusReport:
        """
        Return the efforts' diagnostic status: contact, the estimate, the cross-check.

        WARN while the cross-check flags an actuator (naming it), or when cycles were
        refused as unobservable; a contact is reported with its onset stamp, peak force
        and direction, at OK: a contact is what the monitor is there to see.
        """
        config = self.monitor.config
        last = self.last
        values = [('wrench_source', config.wrench_source), ('effort_model', config.effort_model),
                  ('contact', str(self.contact.active).lower()),
                  ('contacts', str(len(self.contact.contacts))),
                  ('cycles_unobservable', str(self.unobservable))]
        if last is not None and last.residual is not None:
            values += [(f'limb{i + 1}_effort_residual', f'{last.residual[i] + 0.0:.6g}')
                       for i in range(3)]
        contact = self.contact.current or (
            self.contact.contacts[-1] if self.contact.contacts else None)
        if contact is not None:
            values += [('contact_onset_stamp_ns', str(contact.start_ns)),
                       ('contact_actuator', f'limb{contact.actuator + 1}'),
                       ('contact_peak_force', f'{contact.peak_force + 0.0:.6g}'),
                       ('contact_peak_direction',
                        ' '.join(f'{x + 0.0:.6g}' for x in contact.peak_direction))]
        level, message = Level.OK, ('no contact' if self.contact.current is None else
                                    f'contact since stamp {self.contact.current.start_ns} ns, '
                                    f'peak {self.contact.current.peak_force:.1f} N')
        if self.consistency.enabled:
            values.append(('consistency_largest_residual',
                           ' '.join(f'{x + 0.0:.6g}' for x in self.consistency.largest)))
            self.consistency.largest[:] = 0.0
            if self.consistency.flagged:
                names = ', '.join(config.actuator_joints[k] for k in self.consistency.flagged)
                level, message = Level.WARN, (
                    f'the sensor and the efforts disagree on {names}: more than '
                    f'{config.consistency_threshold:g} N for {config.consistency_duration:g} s '
                    '(a drifting or mis-mounted sensor, an unmodelled payload or a jammed '
                    'drive)')
        if level is Level.OK and self._unobservable_period:
            level, message = Level.WARN, (f'{self._unobservable_period} cycles unobservable for '
                                          f'the {config.effort_model} model at tool_point '
                                          f'{list(config.tool_point)}')
        self._unobservable_period = 0
        return StatusReport(level, f'{name}: efforts', message, hardware_id, tuple(values))
