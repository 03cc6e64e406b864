"""The fatigue tests' independent reference: the signals of each cycle from the core API."""

from __future__ import annotations

import numpy as np
from rps_force_monitor import Mechanism
from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.monitoring.fatigue import SIGNALS

# ASTM E1049-85, 5.4.4 and its figure: the load history and its rainflow counts.
ASTM_HISTORY = [-2, 1, -3, 5, -1, 3, -4, 4, -2]
ASTM_COUNTS = {3: 0.5, 4: 1.5, 6: 0.5, 8: 1.0, 9: 0.5}

_OFFSET = {'force': 0, 'torque': 3}
_AXIS = {'u': 0, 'v': 1, 'w': 2}


def signal_value(result, name: str) -> float:
    """Return one signal of :data:`SIGNALS` from a :meth:`Mechanism.solve` result, by name."""
    parts = name.split('_')
    limb = int(parts[0][len('limb'):]) - 1
    if parts[1] == 'actuator':
        return float(result.actuator_forces[limb])
    joint, quantity, axis = parts[1], parts[2], parts[3]
    return float(getattr(result, joint)[limb][_OFFSET[quantity] + _AXIS[axis]])


def api_histories(mechanism: Mechanism, messages, offset: float = 0.3,
                  namespace: str = '') -> np.ndarray:
    """
    Return every signal's history (cycles, 42) of a bag's messages, solved one by one.

    Each joint_states message is solved with the wrench logged before it (the bags of
    these tests log each wrench just before its cycle, in the base frame) and lengths =
    positions + ``offset``; a cycle the API refuses is left out, as the replay leaves
    out a refused cycle.
    """
    rows, load = [], None
    for topic, _, message in messages:
        if topic == f'{namespace}/platform_wrench':
            f, t = message.wrench.force, message.wrench.torque
            load = [f.x, f.y, f.z, t.x, t.y, t.z]
            continue
        lengths = np.asarray(message.position) + offset
        try:
            result = mechanism.solve(lengths, load, platform_wrench_frame='base')
        except RpsForceMonitorError:  # refused: absent from the history, as in the replay
            mechanism.reset()
            continue
        rows.append([signal_value(result, s.name) for s in SIGNALS])
    return np.asarray(rows)
