"""
The actuator forces as a function of the platform wrench and the motion: the efforts' model.

The solver is linear in every load (paper, Eq. 18: superposition), and the inertia
wrenches of the seven bodies are linear in the leg accelerations and quadratic in the
leg rates. So the actuator forces of one pose split as (docs/method.md, section 9)::

    A = g(q) + c(q, q') + M(q) q'' + G(q) W                                   (E1)

in leg coordinates q = (L_1, L_2, L_3): g the gravity share, c = C(q, q') q' the
velocity (Coriolis and centripetal) share, M the leg-space mass matrix and G (3, 6) the
actuator forces per unit platform wrench W in the platform frame (platform axes,
torque about c). Each term is the solver's own answer for a unit load at the pose: the
difference of two solves at the same leg angles, or (G) the solve's own main-pair
inverse, so the model is exactly the solver's, whatever the masses or the geometry.

Compiled kernels (:mod:`rps_force_monitor.core.compiled`) over the one-sample path of
:mod:`rps_force_monitor.core.sample`; the records and the friction model are Python.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.geometry import PLATFORM_RADIUS
from rps_force_monitor.core.kinematics import COLD, FIXED
from rps_force_monitor.core.loads import PLATFORM_WRENCH_FRAMES
from rps_force_monitor.core.results import LEG_ANGLES, ROW, SampleStatus
from rps_force_monitor.core.sample import new_scratch, solve_sample
from rps_force_monitor.core.screws import FloatArray

__all__ = ['GRAVITY_COLUMN', 'LegDynamics', 'MASS_COLUMNS', 'PLATFORM_FRAME', 'TERM_COLUMNS',
           'VELOCITY_COLUMN', 'WRENCH_COLUMNS', 'friction_force', 'leg_dynamics', 'leg_terms',
           'solve_at', 'terms_record']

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


@kernel
def leg_terms(g: FloatArray, lengths: FloatArray, mode: int, memory: FloatArray, count: int,
              rates: FloatArray, terms: FloatArray, row: FloatArray,
              scratch: tuple[FloatArray, ...]) -> int:
    """
    Write the terms of Eq. (E1) at the pose of ``lengths`` into ``terms`` (3, TERM_COLUMNS).

    The pose comes from forward kinematics as :func:`solve_sample` finds it (``mode``,
    ``memory`` and ``count`` as there); ``row`` (ROW,) receives its static solve under
    gravity alone, whose actuator forces are g. The other columns are solves at the same
    leg angles (no second forward kinematics) less g: c with the legs moving at
    ``rates`` (3,) and at rest in acceleration; M's column j with the unit acceleration
    of leg j from rest. G is read off the static solve's main-pair inverse: what the
    solve under the unit platform wrench e_k would give, without it. Returns the
    static solve's SampleStatus code; ``terms`` is written for OK and SINGULAR only.
    """
    zero3, zero6, bodies = np.zeros(3), np.zeros(6), np.zeros((7, 6))
    status = solve_sample(g, lengths, mode, memory, count, zero6, 0, bodies, zero3, zero3,
                          False, row, scratch)
    if status != _OK and status != _SINGULAR:
        return status
    fixed = np.zeros((2, 3))
    for j in range(3):
        fixed[0, j] = row[LEG_ANGLES.start + j]
        terms[j, GRAVITY_COLUMN] = row[j]
    out = np.empty(ROW)
    solve_sample(g, lengths, FIXED, fixed, 0, zero6, 0, bodies, rates, zero3, True, out,
                 scratch)
    for i in range(3):
        terms[i, VELOCITY_COLUMN] = out[i] - row[i]
    unit = np.zeros(3)
    for j in range(3):
        unit[:] = 0.0
        unit[j] = 1.0
        solve_sample(g, lengths, FIXED, fixed, 0, zero6, 0, bodies, zero3, unit, True, out,
                     scratch)
        for i in range(3):
            terms[i, MASS_COLUMNS.start + j] = out[i] - row[i]
    # G without a solve: under a platform wrench alone, A_i = -(S_i . w_i), and Eq. (8)
    # gives those magnitudes as rows 2i + 1 of the main-pair matrix's inverse (moments
    # scaled by 1/r), which the static solve left in its scratch; the platform frame's
    # wrench is (R f; R m) in base axes.
    rotation, inverse = scratch[2], scratch[7]
    inv_r = 1.0 / g[PLATFORM_RADIUS]
    for i in range(3):
        for k in range(3):
            force, moment = 0.0, 0.0
            for j in range(3):
                force -= inverse[2 * i + 1, j] * rotation[j, k]
                moment -= inverse[2 * i + 1, 3 + j] * rotation[j, k]
            terms[i, WRENCH_COLUMNS.start + k] = force
            terms[i, WRENCH_COLUMNS.start + 3 + k] = moment * inv_r
    return status


@kernel
def solve_at(g: FloatArray, lengths: FloatArray, leg_angles: FloatArray, wrench: FloatArray,
             frame: int, rates: FloatArray, accelerations: FloatArray, moving: bool,
             out: FloatArray, scratch: tuple[FloatArray, ...]) -> int:
    """
    Solve the pose of given ``leg_angles`` (3,) under a platform wrench, as solve_sample.

    The cycle that estimated a wrench at a pose solves that very pose with it: no second
    forward kinematics, no warm start disturbed.
    """
    fixed = np.zeros((2, 3))
    for j in range(3):
        fixed[0, j] = leg_angles[j]
    return solve_sample(g, lengths, FIXED, fixed, 0, wrench, frame, np.zeros((7, 6)), rates,
                        accelerations, moving, out, scratch)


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
