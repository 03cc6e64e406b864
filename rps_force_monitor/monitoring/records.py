"""
The records and refusals every module of the monitoring layer shares: its ground.

The input records built from ``joint_states`` and ``platform_wrench`` messages, a cycle's
outcome (:class:`Solved` or :class:`Refused`), why a cycle or a wrench was refused, and
the refusals by the input step's and the solver's codes. It imports no other module of
the layer but the input step's codes (:mod:`~rps_force_monitor.monitoring.inputs`), so
the cycle, the node's cycle, the wire, the messages and the diagnostics all build on it.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import enum
from typing import Any, NamedTuple, Union

from rps_force_monitor.core.effort_step import UNOBSERVABLE
from rps_force_monitor.core.results import SampleStatus, Solution
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.monitoring import inputs

__all__ = ['EFFORT_REFUSALS', 'INPUT_REFUSALS', 'NO_EFFORT_STATUS', 'JointStateInput', 'Outcome',
           'Prepared', 'Refusal', 'Refused', 'SAMPLE_REFUSALS', 'Solved', 'WrenchInput',
           'WrenchProblem', 'stamp_ns']


class Refusal(enum.Enum):
    """Why a cycle published no numbers (the value names it in diagnostics)."""

    NON_FINITE_INPUT = 'non_finite_input'
    MISSING_JOINT = 'missing_joint'
    MISMATCHED_ARRAYS = 'mismatched_arrays'
    NO_WRENCH = 'no_wrench'
    STALE_WRENCH = 'stale_wrench'
    UNREACHABLE = 'unreachable'
    OTHER_ASSEMBLY_MODE = 'other_assembly_mode'
    SINGULAR = 'singular'
    BEYOND_STROKE = 'beyond_stroke'
    NO_EFFORT = 'no_effort'
    UNOBSERVABLE = 'unobservable'
    DUPLICATE_JOINT = 'duplicate_joint'


class WrenchProblem(enum.Enum):
    """Why a platform wrench message was not taken."""

    NON_FINITE = 'non_finite'
    UNKNOWN_FRAME = 'unknown_frame'


def stamp_ns(stamp: Any) -> int:
    """Nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# The input records and Solved are named tuples, built per message (the live node
# builds a Solved only for what needs more than bytes), at a third of the cost of a
# frozen dataclass.
class JointStateInput(NamedTuple):
    """The fields of a sensor_msgs/JointState the cycle reads."""

    stamp_ns: int
    names: Sequence[str]
    positions: Sequence[float]
    velocities: Sequence[float] = ()
    efforts: Sequence[float] = ()


class WrenchInput(NamedTuple):
    """The fields of a geometry_msgs/WrenchStamped the cycle reads."""

    stamp_ns: int
    frame_id: str
    force: Sequence[float]
    torque: Sequence[float]


@dataclasses.dataclass(frozen=True)
class Prepared:
    """A cycle that passed every input check, ready to solve."""

    stamp_ns: int
    lengths: tuple[float, float, float]
    positions: tuple[float, float, float]  # the actuator joints' positions as received
    velocities: tuple[float, float, float] | None
    platform_wrench: tuple[float, ...] | None
    platform_wrench_frame: str
    leg_rates: tuple[float, float, float] | None = None  # with rates_estimated
    leg_accelerations: tuple[float, float, float] | None = None


class Solved(NamedTuple):
    """A cycle that produced numbers (``loads``: its load magnitudes, when it measured them)."""

    stamp_ns: int
    positions: tuple[float, float, float]
    velocities: tuple[float, float, float] | None
    solution: Solution
    loads: FloatArray | None = None


@dataclasses.dataclass(frozen=True)
class Refused:
    """A cycle that produced no numbers, and why."""

    stamp_ns: int
    reason: Refusal
    detail: str


Outcome = Union[Solved, Refused]

# The input step's refusals by code.
INPUT_REFUSALS = {
    inputs.NON_FINITE_INPUT: Refusal.NON_FINITE_INPUT,
    inputs.MISSING_JOINT: Refusal.MISSING_JOINT,
    inputs.MISMATCHED_ARRAYS: Refusal.MISMATCHED_ARRAYS,
    inputs.NO_WRENCH: Refusal.NO_WRENCH,
    inputs.STALE_WRENCH: Refusal.STALE_WRENCH,
    inputs.DUPLICATE_JOINT: Refusal.DUPLICATE_JOINT,
}

SAMPLE_REFUSALS = {
    SampleStatus.NON_FINITE_INPUT: Refusal.NON_FINITE_INPUT,
    SampleStatus.UNREACHABLE: Refusal.UNREACHABLE,
    SampleStatus.OTHER_ASSEMBLY_MODE: Refusal.OTHER_ASSEMBLY_MODE,
    SampleStatus.SINGULAR: Refusal.SINGULAR,
    SampleStatus.BEYOND_STROKE: Refusal.BEYOND_STROKE,
}

# The efforts' refusals of a prepared cycle, by the status codes a replay's chunk gives
# them beside SampleStatus's (effort_step's UNOBSERVABLE, and one for efforts absent).
NO_EFFORT_STATUS = UNOBSERVABLE + 1
EFFORT_REFUSALS = {
    UNOBSERVABLE: Refusal.UNOBSERVABLE,
    NO_EFFORT_STATUS: Refusal.NO_EFFORT,
}
