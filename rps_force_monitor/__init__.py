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
