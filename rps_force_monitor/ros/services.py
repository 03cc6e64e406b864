"""
The live node's services: ``~/reset`` and ``~/zero_wrench`` (docs/interfaces.md).

Each is a function of what the node holds, so that the node's callbacks only pass it on;
a new service is a function here and a ``create_service`` line in the node.
"""

from __future__ import annotations

from typing import Any, Callable

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from rps_force_monitor.monitoring.conditioning import ZeroWrenchError
from rps_force_monitor.monitoring.cycle import MonitorCycle
from rps_force_monitor.monitoring.diagnostics import MonitorDiagnostics
from rps_force_monitor.monitoring.effort_cycle import EffortCycle
from rps_force_monitor.params.records import MonitorConfig
from rps_force_monitor.ros.arguments import yaml_text
from std_srvs.srv import Trigger

__all__ = ['reset', 'zero_wrench']


def reset(response: Trigger.Response, cycle: MonitorCycle | None,
          diagnostics: MonitorDiagnostics | None, take_held_wrenches: Callable[[], None],
          logger: Any, efforts: EffortCycle | None = None) -> Trigger.Response:
    """``~/reset``: forget the warm start, the leg rates, the observer and the load peaks."""
    if cycle is None or diagnostics is None:
        response.success, response.message = False, 'not configured: nothing to reset'
        return response
    take_held_wrenches()
    cycle.restart()
    if efforts is not None:
        efforts.restart()
    diagnostics.reset_peaks()
    response.success = True
    response.message = ('forgot the warm start, the leg rates, the effort observer and the load '
                        'peaks')
    logger.info(f'reset: {response.message}')
    return response


def zero_wrench(response: Trigger.Response, cycle: MonitorCycle | None,
                take_held_wrenches: Callable[[], None],
                set_parameters_atomically: Callable[[list[Parameter]], SetParametersResult],
                config: Callable[[], MonitorConfig | None]) -> Trigger.Response:
    """
    ``~/zero_wrench``: make the mean of the last readings the wrench bias.

    Sets the node's own ``wrench_bias`` and ``wrench_bias_frame`` (both at once),
    through the same checks as any parameter set while running, so that the bias can
    be read, saved and given back at the next start; ``config`` gives the node's
    configuration after the set.
    """
    if cycle is None:
        response.success, response.message = False, 'not configured: no readings held'
        return response
    take_held_wrenches()
    try:
        bias, frame = cycle.wrench_conditioner.bias_from_readings()
    except ZeroWrenchError as err:
        response.success, response.message = False, str(err)
        return response
    result = set_parameters_atomically([
        Parameter('wrench_bias', value=[float(x) for x in bias]),
        Parameter('wrench_bias_frame', value=frame)])
    if not result.successful:
        response.success, response.message = False, result.reason
        return response
    configured = config()
    assert configured is not None
    response.success = True
    response.message = (f'wrench_bias = {yaml_text(list(bias))} in frame {frame!r}: the '
                        f'mean of the last {configured.zero_wrench_samples} readings')
    return response
