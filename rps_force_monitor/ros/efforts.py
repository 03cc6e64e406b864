"""
The live node's cycles with the actuators' efforts (docs/interfaces.md, docs/method.md 22).

``wrench_source: efforts``: every joint_states goes through
:meth:`EffortCycle.on_joint_state
<rps_force_monitor.monitoring.effort_cycle.EffortCycle.on_joint_state>`, the ROS-free
cycle the replay runs too, instead of the sensor's compiled fast path; what it solved is
published as the sensor's cycle would be, with the three efforts' outputs beside it.
``wrench_source: sensor`` with a ``consistency_threshold``: after each cycle the sensor
solved, :meth:`EffortCycle.cross_check` and ``effort_residual``.
"""

from __future__ import annotations

from typing import Any

from rps_force_monitor.monitoring.diagnostics import MonitorDiagnostics
from rps_force_monitor.monitoring.effort_cycle import EffortCycle
from rps_force_monitor.monitoring.messages import joint_state_input
from rps_force_monitor.monitoring.records import Refused, Solved
from rps_force_monitor.params.records import MonitorConfig
from rps_force_monitor.ros.outputs import NodeOutputs

__all__ = ['run_cross_check', 'run_effort_cycle']


def run_effort_cycle(efforts: EffortCycle, outputs: NodeOutputs,
                     diagnostics: MonitorDiagnostics, message: Any, active: bool,
                     config: MonitorConfig, rated: bool, now_ns: int) -> Refused | None:
    """
    Run one joint_states cycle of ``wrench_source: efforts``; publish it when ``active``.

    Counted on /diagnostics as the sensor's cycle is (its loads raise the peaks);
    ``contact`` goes out every cycle, the estimate and the residual when it has them.
    Returns the refusal, None when it solved.
    """
    result = efforts.on_joint_state(joint_state_input(message))
    outcome = result.outcome
    diagnostics.record_cycle(outcome, now_ns, getattr(outcome, 'loads', None))
    if active:
        if isinstance(outcome, Solved):
            topics = outputs.topics
            octets, spans = topics.wire.fill(outcome, topics.wanted)
            if spans:
                topics.publish(octets, spans)
            outputs.publish_solved(efforts.cycle, config, rated, outcome)
        outputs.efforts.publish(outcome.stamp_ns, result.residual, result.wrench, result.contact)
    return outcome if isinstance(outcome, Refused) else None


def run_cross_check(efforts: EffortCycle, outputs: NodeOutputs, message: Any,
                    active: bool) -> None:
    """Check the cycle the sensor just solved against the efforts; publish the residual."""
    result = efforts.cross_check(joint_state_input(message), efforts.cycle.solved_cycle())
    if result is not None and active:
        outputs.efforts.publish(result.outcome.stamp_ns, result.residual, None, None)
