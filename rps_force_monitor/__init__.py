"""
Runtime force monitoring of a 3-RPS parallel mechanism by screw-theory force decoupling.

The sub-packages are layers; each imports only those above it in this list:

- :mod:`.params`: the parameters, as data, validated (YAML only to read a file);
- :mod:`.core`: the pure mechanics and the solver (NumPy only);
- :mod:`.monitoring`: the ROS-free monitoring cycle the node and the replay share;
- :mod:`.analysis`: ROS-free analyses over many poses (the load map of ``rps-force-map``);
- :mod:`.cli`: what every command shares (one-line errors, atomic outputs, signals)
  and the front ends that need no adapter, ``rps-force-solve`` and ``rps-force-map``;
- :mod:`.ros` (rclpy) and :mod:`.bag` (rosbags): the adapters and their commands,
  neither importing the other;
- :mod:`.bridge`: bags in and out of a live graph, the one place with both.

:mod:`.errors` is the exception family of every layer.
"""

from __future__ import annotations

import importlib

TYPE_CHECKING = False  # as typing's, without importing typing before the entry points

if TYPE_CHECKING:  # the names below, imported when first used: see __getattr__
    from typing import Any  # noqa: I300 (the plugin takes TYPE_CHECKING for typing's)

    from rps_force_monitor.core.mechanism import Mechanism
    from rps_force_monitor.core.results import BatchSolution, SampleStatus, Solution
    from rps_force_monitor.errors import (
        BelowBaseError,
        BeyondStrokeError,
        ConfigError,
        ForwardKinematicsError,
        InputError,
        KinematicsError,
        PoseOutOfRangeError,
        RpsForceMonitorError,
        SingularPoseError,
        UnreachableLengthsError,
        UnreachablePoseError,
    )
    from rps_force_monitor.params.records import MechanismConfig

# Where each public name lives. They are imported on first use (PEP 562), so that a
# command's entry point (rps_force_monitor.entry) can take its signals before NumPy and
# the compiled kernels load, and `import rps_force_monitor.cli.outputs` stays light.
_HOMES = {
    'Mechanism': 'rps_force_monitor.core.mechanism',
    'BatchSolution': 'rps_force_monitor.core.results',
    'SampleStatus': 'rps_force_monitor.core.results',
    'Solution': 'rps_force_monitor.core.results',
    'MechanismConfig': 'rps_force_monitor.params.records',
}


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        value = getattr(importlib.import_module(_HOMES[name]), name)
    elif name in __all__:
        value = getattr(importlib.import_module('rps_force_monitor.errors'), name)
    else:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    globals()[name] = value
    return value


__all__ = [
    'BatchSolution',
    'BelowBaseError',
    'BeyondStrokeError',
    'ConfigError',
    'ForwardKinematicsError',
    'InputError',
    'KinematicsError',
    'Mechanism',
    'MechanismConfig',
    'PoseOutOfRangeError',
    'RpsForceMonitorError',
    'SampleStatus',
    'SingularPoseError',
    'Solution',
    'UnreachableLengthsError',
    'UnreachablePoseError',
]
