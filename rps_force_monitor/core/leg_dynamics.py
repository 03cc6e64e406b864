"""
The actuator forces as a function of the platform wrench and the motion: the efforts' model.

The solver is linear in every load (paper, Eq. 18: superposition), and the inertia
wrenches of the seven bodies are linear in the leg accelerations and quadratic in the
leg rates. So the actuator forces of one pose split as (docs/method.md, section 9)::

    A = g(q) + c(q, q') + M(q) q'' + G(q) W                                   (E1)

in leg coordinates q = (L_1, L_2, L_3): g the gravity share, c = C(q, q') q' the
velocity (Coriolis and centripetal) share, M the leg-space mass matrix and G (3, 6) the
actuator forces per unit platform wrench W in the platform frame (platform axes,
torque about c). Each term is the solver's own answer at the pose: g its static solve,
c and M's columns the actuator forces of the inertia loads alone through the same
main-pair inverse (superposition: what a second solve less the first would give), and
G that inverse itself; so the model is exactly the solver's, whatever the masses or the
geometry.

Compiled kernels (:mod:`rps_force_monitor.core.compiled`) over the one-sample path of
:mod:`rps_force_monitor.core.sample`; the records and the friction model are Python.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.compiled import as_bool, as_int64, kernel
from rps_force_monitor.core.decoupled import (
    actuator_forces_given_inverse, reactions_given_inverse)
from rps_force_monitor.core.geometry import CONDITION_LIMIT, PLATFORM_RADIUS
from rps_force_monitor.core.kinematics import COLD
from rps_force_monitor.core.loads import applied_loads, PLATFORM_WRENCH_FRAMES
from rps_force_monitor.core.motion import inertia_loads, leg_motion
from rps_force_monitor.core.results import CONDITION, POSITION, RESIDUAL, ROW, SampleStatus
from rps_force_monitor.core.sample import all_finite, new_scratch, solve_sample
from rps_force_monitor.core.screws import FloatArray

__all__ = ['GRAVITY_COLUMN', 'LegDynamics', 'MASS_COLUMNS', 'PLATFORM_FRAME', 'TERM_COLUMNS',
           'VELOCITY_COLUMN', 'WRENCH_COLUMNS', 'friction_force', 'inertia_forces',
           'leg_dynamics', 'leg_terms', 'solve_at', 'static_pose', 'terms_record',
           'wrench_map_at']

# The platform frame's index among the solver's wrench frames: G is per unit wrench there.
PLATFORM_FRAME = PLATFORM_WRENCH_FRAMES.index('platform')
# The columns of a terms array (3, TERM_COLUMNS), row i the actuator of limb i: g, c,
# M's three columns, G's six (force; torque about c, platform axes).
GRAVITY_COLUMN = 0
VELOCITY_COLUMN = 1
MASS_COLUMNS = slice(2, 5)
WRENCH_COLUMNS = slice(5, 11)
TERM_COLUMNS = 11

_OK, _SINGULAR = int(SampleStatus.OK), int(SampleStatus.SINGULAR)
_NON_FINITE = int(SampleStatus.NON_FINITE_INPUT)


@kernel
def inertia_forces(g: FloatArray, rates: FloatArray, accelerations: FloatArray,
                   scratch: tuple[FloatArray, ...], forces: FloatArray) -> None:
    """
    Write the actuator forces of the seven bodies' inertia alone at the solved pose.

    The pose, its rotation and its main-pair inverse are those the last solve left in
    ``scratch``; the loads are the inertia wrenches of the motion (``rates``,
    ``accelerations``) and nothing else, so that by superposition (Eq. (18)) they are
    the share of A that the motion adds to the static solve's: c + M q'' (Eq. E1).
    """
    state, rotation, platform, links, motion = (scratch[1], scratch[2], scratch[3],
                                                scratch[4], scratch[5])
    for j in range(6):
        platform[j] = 0.0
        for k in range(3):
            links[0, k, j] = 0.0
            links[1, k, j] = 0.0
    leg_motion(g, state, rates, accelerations, motion)
    inertia_loads(g, state, rotation, motion, platform, links)
    actuator_forces_given_inverse(g, state, platform, links, scratch[7], scratch[8], forces)


@kernel
def wrench_map_at(g: FloatArray, scratch: tuple[FloatArray, ...], wrench_map: FloatArray,
                  column: int) -> None:
    """
    Write G (3, 6) of the solved pose into ``wrench_map[:, column:column + 6]``.

    Under a platform wrench alone, A_i = -(S_i . w_i), and Eq. (8) gives those magnitudes
    as rows 2i + 1 of the main-pair matrix's inverse (moments scaled by 1/r), which the
    solve left in ``scratch``; the platform frame's wrench is (R f; R m) in base axes.
    What the solve under the unit platform wrench e_k would give, without it.
    """
    rotation, inverse = scratch[2], scratch[7]
    inv_r = 1.0 / g[PLATFORM_RADIUS]
    for i in range(3):
        for k in range(3):
            force, moment = 0.0, 0.0
            for j in range(3):
                force -= inverse[2 * i + 1, j] * rotation[j, k]
                moment -= inverse[2 * i + 1, 3 + j] * rotation[j, k]
            wrench_map[i, column + k] = force
            wrench_map[i, column + 3 + k] = moment * inv_r


@kernel
def static_pose(g: FloatArray, lengths: FloatArray, mode: int, memory: FloatArray, count: int,
                row: FloatArray, scratch: tuple[FloatArray, ...]) -> int:
    """
    Solve the pose of ``lengths`` under gravity alone into ``row``; its SampleStatus code.

    Forward kinematics as :func:`solve_sample` runs it (``mode``, ``memory``, ``count``);
    the actuator forces of ``row`` are then g (Eq. E1), and ``scratch`` holds the pose
    and its main-pair inverse for :func:`inertia_forces`, :func:`wrench_map_at` and
    :func:`solve_at`.
    """
    zero3 = np.zeros(3)
    return solve_sample(g, lengths, mode, memory, count, np.zeros(6), as_int64(0),
                        np.zeros((7, 6)), zero3, zero3, as_bool(False), row, scratch)


@kernel
def leg_terms(g: FloatArray, lengths: FloatArray, mode: int, memory: FloatArray, count: int,
              rates: FloatArray, terms: FloatArray, row: FloatArray,
              scratch: tuple[FloatArray, ...]) -> int:
    """
    Write the terms of Eq. (E1) at the pose of ``lengths`` into ``terms`` (3, TERM_COLUMNS).

    ``row`` (ROW,) receives the pose's static solve (:func:`static_pose`), whose
    actuator forces are g. The other columns are the actuator forces of the inertia
    loads alone at that pose (:func:`inertia_forces`, through the static solve's
    main-pair inverse: no second solve): c with the legs moving at ``rates`` (3,) and at
    rest in acceleration; M's column j with the unit acceleration of leg j from rest; G
    off the same inverse (:func:`wrench_map_at`). Returns the static solve's
    SampleStatus code; ``terms`` is written for OK and SINGULAR only.
    """
    status = static_pose(g, lengths, mode, memory, count, row, scratch)
    if status != _OK and status != _SINGULAR:
        return status
    zero3, forces = np.zeros(3), np.empty(3)
    inertia_forces(g, rates, zero3, scratch, forces)
    for i in range(3):
        terms[i, GRAVITY_COLUMN] = row[i]
        terms[i, VELOCITY_COLUMN] = forces[i]
    unit = np.zeros(3)
    for j in range(3):
        unit[j] = 1.0
        inertia_forces(g, zero3, unit, scratch, forces)
        unit[j] = 0.0
        for i in range(3):
            terms[i, MASS_COLUMNS.start + j] = forces[i]
    wrench_map_at(g, scratch, terms, WRENCH_COLUMNS.start)
    return status


@kernel
def solve_at(g: FloatArray, row: FloatArray, wrench: FloatArray, frame: int, rates: FloatArray,
             accelerations: FloatArray, moving: bool, out: FloatArray,
             scratch: tuple[FloatArray, ...]) -> int:
    """
    Solve the pose :func:`static_pose` just solved under a platform wrench, as solve_sample.

    The cycle that estimated a wrench at a pose solves that very pose with it: its state
    and main-pair inverse are still in ``scratch``, so only the loads and the
    back-substitution are new (Eq. (18)); the pose's numbers and condition are ``row``'s.
    Returns the SampleStatus code, NON_FINITE_INPUT for a non-finite wrench.
    """
    if not (all_finite(wrench) and (not moving or (all_finite(rates)
                                                   and all_finite(accelerations)))):
        return _NON_FINITE
    state, rotation, platform, links, motion = (scratch[1], scratch[2], scratch[3],
                                                scratch[4], scratch[5])
    applied_loads(g, state, rotation, wrench, frame, np.zeros((7, 6)), platform, links)
    if moving:
        leg_motion(g, state, rates, accelerations, motion)
        inertia_loads(g, state, rotation, motion, platform, links)
    residual = reactions_given_inverse(g, state, platform, links, out, scratch[7], scratch[8])
    for j in range(POSITION.start, ROW):
        out[j] = row[j]
    out[RESIDUAL] = residual
    return _OK if out[CONDITION] <= g[CONDITION_LIMIT] else _SINGULAR


class LegDynamics(NamedTuple):
    """The terms of Eq. (E1) at one pose and leg rates, leg coordinates, N and m."""

    gravity: FloatArray  # (3,) g(q)
    velocity: FloatArray  # (3,) c(q, q') = C(q, q') q'
    mass_matrix: FloatArray  # (3, 3) M(q)
    wrench_map: FloatArray  # (3, 6) G(q), per unit wrench in the platform frame
    row: FloatArray  # (ROW,) the static solve under gravity alone (the pose, its condition)


def terms_record(terms: FloatArray, row: FloatArray) -> LegDynamics:
    """Name the columns of a terms array (views, not copies)."""
    return LegDynamics(terms[:, GRAVITY_COLUMN], terms[:, VELOCITY_COLUMN],
                       terms[:, MASS_COLUMNS], terms[:, WRENCH_COLUMNS], row)


def leg_dynamics(geometry_kernel: FloatArray, lengths: ArrayLike,
                 leg_rates: ArrayLike | None = None) -> tuple[int, LegDynamics]:
    """
    Return the SampleStatus code and the terms of Eq. (E1) at ``lengths`` (cold start).

    ``geometry_kernel`` is ``Mechanism.geometry.kernel``; ``leg_rates`` (3,) m/s, zero
    by default. The terms are NaN unless the status is OK or SINGULAR.
    """
    terms = np.full((3, TERM_COLUMNS), np.nan)
    row = np.full(ROW, np.nan)
    rates = np.zeros(3) if leg_rates is None else np.array(leg_rates, dtype=float)
    status = leg_terms(geometry_kernel, np.array(lengths, dtype=float), COLD,
                       np.zeros((2, 3)), 0, rates, terms, row, new_scratch())
    return int(status), terms_record(terms, row)


def friction_force(rates: ArrayLike, coulomb: ArrayLike, viscous: ArrayLike,
                   deadband: float) -> FloatArray:
    """
    Return each drive's friction force (N), along its motion: Coulomb plus viscous.

    ``F_i = F_c,i s(L'_i) + F_v,i L'_i`` with the sign made smooth through the deadband:
    ``s(v) = clip(v / deadband, -1, 1)`` (the sign itself when ``deadband`` is 0), so
    that a drive at rest, whose Coulomb force is anything within its static band, gives
    none rather than a full band of noise (docs/method.md, Eq. E2). The drive's effort
    overcomes it: the force left for the mechanism is ``e - F``.
    """
    v = np.asarray(rates, dtype=float)
    sign = np.sign(v) if deadband <= 0.0 else np.clip(v / deadband, -1.0, 1.0)
    return np.asarray(coulomb, dtype=float) * sign + np.asarray(viscous, dtype=float) * v
