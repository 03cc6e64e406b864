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
    JointStateInput, MonitorCycle, Outcome, Refusal, Refused, SAMPLE_REFUSALS, Solved)
from rps_force_monitor.monitoring.diagnostics import load_magnitudes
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

    def retune(self, config: MonitorConfig) -> None:
        """Take settings changed while running."""
        self.monitor.retune(config)
        self.contact.retune(config)
        self.consistency.retune(config)

    def restart(self) -> None:
        """Forget the observer (the cycle's restart forgets the rest)."""
        self.monitor.restart()

    def on_joint_state(self, message: JointStateInput) -> EffortOutcome:
        """Run one cycle of ``wrench_source: efforts`` on a joint_states."""
        cycle = self.cycle
        prepared = cycle.prepare(message)
        if cycle.time_jumps != self._time_jumps:  # time went backwards: a new observer
            self._time_jumps = cycle.time_jumps
            self.monitor.restart()
        if isinstance(prepared, Refused):
            return EffortOutcome(prepared, None, None, self.contact.active)
        stamp = prepared.stamp_ns
        efforts = efforts_of(message.names, message.efforts, cycle.picked)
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
        return EffortOutcome(solved, residual, None, False, None, flagged)
