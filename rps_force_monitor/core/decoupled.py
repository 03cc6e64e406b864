"""
The screw-theory force-decoupling solver of Zhao, Liu and Huang (paper, Sec. 3).

Never more than six simultaneous equations:

1. Main-pair (S joint) reactions. The R joint transmits no moment about u_i, so
   limb i's moment balance about its R axis alone gives the v_i component of its
   S force from the loads on its links: the short cut docs/method.md gives for the
   sub-mechanism analysis of Sec. 3.1.2, Eqs. (9)-(15). The other two components
   lie along the limb's two reciprocal screws with the P joint locked, Eq. (7): the
   force along u_i through a_i and the force along w_i through a_i. The platform's
   six equilibrium equations give those six magnitudes at once, Eq. (8). Every
   load case shares that 6x6 matrix, so superposition (Eq. (18)) is one solve.
2. Body by body, top to bottom (Sec. 3.2): link t gives the actuator force and the
   P joint's reactions, Eq. (20); link s gives the R joint's five, Eq. (21).

Output frames are docs/conventions.md's: S in ``limb{i}_leg_top`` axes; P and R as
(force; moment about A_i) in ``limb{i}_leg_base`` axes (u_i, v_i, w_i).

Compiled kernels (:mod:`rps_force_monitor.core.compiled`), one sample at a time. The 6x6
system is solved by Gauss-Jordan elimination written out here rather than by
``np.linalg``: Numba's LAPACK route would make SciPy a run-time dependency and costs
more in call overhead than the arithmetic of a 6x6, and an exactly singular matrix
comes back flagged (an infinite condition number) instead of raised.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.geometry import COS_THETA, PLATFORM_RADIUS, SIN_THETA
from rps_force_monitor.core.kinematics import (
    from_leg, LEG_AXIS, LEG_NORMAL, LENGTHS, POSITION, SPHERE)
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.vectors import cross, scale, sub, Vec

__all__ = ['SOLVE_VECTORS', 'Reactions', 'actuator_forces_given_inverse', 'invert',
           'main_pair_matrix', 'reactions_given_inverse', 'solve_reactions']

# The rows of solve_reactions' scratch vectors (SOLVE_VECTORS, 6).
_PIVOTS, _S_V, _RHS, _MAGNITUDES, _RESIDUAL = range(5)
SOLVE_VECTORS = 5


@dataclasses.dataclass(eq=False, slots=True)
class Reactions:
    """
    Actuator forces and joint reactions (docs/conventions.md frames), with a leading N.

    ``actuator_forces`` (N, 3); ``spherical`` (N, 3, 3) forces on link t from the
    platform; ``prismatic`` and ``revolute`` (N, 3, 6) wrenches on link t from link s
    (actuator force excluded) and on link s from the base. ``condition_number`` is
    the 1-norm condition number of the scaled Eq. (8) matrix; ``residual`` the
    largest equilibrium error (N or N m) over the seven bodies.
    """

    actuator_forces: FloatArray
    spherical: FloatArray
    prismatic: FloatArray
    revolute: FloatArray
    condition_number: Any
    residual: Any


@kernel
def main_pair_matrix(g: FloatArray, state: FloatArray, matrix: FloatArray) -> None:
    """
    Fill ``matrix`` (6, 6) with the platform's main-pair matrix of Eq. (8).

    Columns, limb by limb: the unit force along u_i through a_i and the unit force
    along w_i through a_i (the reciprocal screws of Eq. (7)), moments about c
    divided by the platform radius r, so that every entry is dimensionless and of
    order one and the condition number depends neither on units nor on where the
    base origin is.
    """
    inv_r = 1.0 / g[PLATFORM_RADIUS]
    for k in range(3):
        arm = scale(inv_r, _arm(state, k))
        u = (g[SIN_THETA + k], -g[COS_THETA + k], 0.0)
        w = (state[LEG_AXIS + k, 0], state[LEG_AXIS + k, 1], state[LEG_AXIS + k, 2])
        moment_u, moment_w = cross(arm, u), cross(arm, w)
        for j in range(3):
            matrix[j, 2 * k] = u[j]
            matrix[3 + j, 2 * k] = moment_u[j]
            matrix[j, 2 * k + 1] = w[j]
            matrix[3 + j, 2 * k + 1] = moment_w[j]


@kernel
def _arm(state: FloatArray, k: int) -> Vec:
    """Return a_i - c."""
    return sub((state[SPHERE + k, 0], state[SPHERE + k, 1], state[SPHERE + k, 2]),
               (state[POSITION, 0], state[POSITION, 1], state[POSITION, 2]))


@kernel
def _norm_1(matrix: FloatArray) -> float:
    """Return the 1-norm of a 6 x 6 matrix: its largest column sum of magnitudes."""
    size = 6
    largest = 0.0
    for j in range(size):
        total = 0.0
        for i in range(size):
            total += abs(matrix[i, j])
        largest = max(largest, total)
    return largest


@kernel
def invert(matrix: FloatArray, inverse: FloatArray, pivots: FloatArray) -> float:
    """
    Invert a 6 x 6 ``matrix`` into ``inverse`` by Gauss-Jordan with partial pivoting.

    Returns the 1-norm condition number ``|A|_1 |A^-1|_1``, infinite (and the
    inverse all inf) when a pivot is exactly zero or not finite: a singular matrix
    is flagged, never raised. In place in ``inverse``, n^3 multiply-adds: the column
    an elimination step empties takes the step's column of the inverse, and the row
    swaps of partial pivoting become column swaps of the inverse at the end.
    ``pivots`` (6,) is scratch space. The size is a constant so that the compiler
    unrolls the loops (a third faster than reading it from the matrix).
    """
    size = 6  # a constant, so that the loops unroll
    for i in range(size):  # element by element: a slice copy compiles shape checks
        for j in range(size):
            inverse[i, j] = matrix[i, j]
    for col in range(size):
        pivot, best = col, abs(inverse[col, col])
        for row in range(col + 1, size):
            if abs(inverse[row, col]) > best:
                pivot, best = row, abs(inverse[row, col])
        if not (best > 0.0 and math.isfinite(best)):
            inverse[:, :] = math.inf
            return math.inf
        pivots[col] = pivot
        if pivot != col:
            for j in range(size):
                inverse[col, j], inverse[pivot, j] = inverse[pivot, j], inverse[col, j]
        scale_by = 1.0 / inverse[col, col]
        inverse[col, col] = 1.0
        for j in range(size):
            inverse[col, j] *= scale_by
        for row in range(size):
            if row != col:
                factor = inverse[row, col]
                inverse[row, col] = 0.0
                for j in range(size):
                    inverse[row, j] -= factor * inverse[col, j]
    for col in range(size - 1, -1, -1):
        pivot = int(pivots[col])
        if pivot != col:
            for i in range(size):
                inverse[i, col], inverse[i, pivot] = inverse[i, pivot], inverse[i, col]
    return _norm_1(matrix) * _norm_1(inverse)


@kernel
def solve_reactions(g: FloatArray, state: FloatArray, platform: FloatArray, links: FloatArray,
                    out: FloatArray, matrix: FloatArray, inverse: FloatArray,
                    vectors: FloatArray) -> tuple[float, float]:
    """
    Actuator forces and all joint reactions by force decoupling (Secs. 3.1 and 3.2).

    ``platform`` (6,) is the platform's load (base axes, moment about c); ``links``
    (2, 3, 6) the links' s and t (leg axes, moment about A_i), as
    :func:`~rps_force_monitor.core.loads.applied_loads` gives them. Writes the
    actuator forces (3), then S (3 x 3), P (3 x 6) and R (3 x 6) limb by limb into
    ``out[:48]``; returns the condition number and the largest equilibrium residual.
    ``matrix`` and ``inverse`` (6, 6) and ``vectors`` (:data:`SOLVE_VECTORS`, 6) are
    scratch space, given rather than cut from one array: every view a kernel makes
    costs a reference count, about a tenth of the sample in all.
    """
    main_pair_matrix(g, state, matrix)
    condition = invert(matrix, inverse, vectors[_PIVOTS])
    return condition, reactions_given_inverse(g, state, platform, links, out, inverse, vectors)


@kernel
def _main_pair_rhs(g: FloatArray, state: FloatArray, platform: FloatArray, links: FloatArray,
                   vectors: FloatArray) -> None:
    """
    Fill the S_i . v_i of the short cut and the right-hand side of Eq. (8) into ``vectors``.

    Sec. 3.1.2: limb i's moment balance about its R axis fixes S_i . v_i; Eq. (8) is
    sum_i (-S_i at a_i) + W_platform = 0 with those v parts moved to the right, its
    moments divided by r as the matrix's are.
    """
    r = g[PLATFORM_RADIUS]
    for k in range(3):  # (M_t + M_s) . u / L
        vectors[_S_V, k] = (links[1, k, 3] + links[0, k, 3]) / state[LENGTHS, k]
    for j in range(6):
        vectors[_RHS, j] = platform[j]
    for k in range(3):
        force = scale(vectors[_S_V, k], (state[LEG_NORMAL + k, 0],
                                         state[LEG_NORMAL + k, 1], state[LEG_NORMAL + k, 2]))
        moment = cross(_arm(state, k), force)
        for j in range(3):
            vectors[_RHS, j] -= force[j]
            vectors[_RHS, 3 + j] -= moment[j]
    for j in range(3, 6):
        vectors[_RHS, j] *= 1.0 / r


@kernel
def actuator_forces_given_inverse(g: FloatArray, state: FloatArray, platform: FloatArray,
                                  links: FloatArray, inverse: FloatArray, vectors: FloatArray,
                                  forces: FloatArray) -> None:
    """
    Write the three actuator forces under another load case of a solved pose into ``forces``.

    Superposition (Eq. (18)): every load case of a pose shares its main-pair matrix, so
    with the ``inverse`` that :func:`solve_reactions` left, a load case's actuator forces
    are its Eq. (8) right-hand side times rows 2i + 1 of the inverse (S_i . w_i) and
    Eq. (20)'s A_i = -(W_t,w + S_i . w_i): 18 multiply-adds, no elimination.
    """
    _main_pair_rhs(g, state, platform, links, vectors)
    for k in range(3):
        s_w = 0.0
        for j in range(6):
            s_w += inverse[2 * k + 1, j] * vectors[_RHS, j]
        forces[k] = -(links[1, k, 2] + s_w)


@kernel
def reactions_given_inverse(g: FloatArray, state: FloatArray, platform: FloatArray,
                            links: FloatArray, out: FloatArray, inverse: FloatArray,
                            vectors: FloatArray) -> float:
    """
    :func:`solve_reactions` for a pose whose main-pair ``inverse`` is known; return the residual.

    Another load case of a solved pose (Eq. (18)): the same ``out[:48]``, without
    building or inverting the matrix again.
    """
    _main_pair_rhs(g, state, platform, links, vectors)
    for i in range(6):  # inverse @ rhs, written out: np.dot would need BLAS
        vectors[_MAGNITUDES, i] = 0.0
        for j in range(6):
            vectors[_MAGNITUDES, i] += inverse[i, j] * vectors[_RHS, j]

    for j in range(6):
        vectors[_RESIDUAL, j] = platform[j]
    residual = 0.0
    for k in range(3):
        s_u, s_v = vectors[_MAGNITUDES, 2 * k], vectors[_S_V, k]
        s_w = vectors[_MAGNITUDES, 2 * k + 1]
        s_base = from_leg(g, state, k, (s_u, s_v, s_w))
        s_moment = cross(_arm(state, k), s_base)
        for j in range(3):
            vectors[_RESIDUAL, j] -= s_base[j]
            vectors[_RESIDUAL, 3 + j] -= s_moment[j]
        # Eq. (20), link t in leg axes about A_i: K = S + W_t; A = -K_w, P = -K, P_fw = 0.
        # S acts at a_i = A_i + L w, so its moment about A_i is L w x S = L (s_u v - s_v u).
        length = state[LENGTHS, k]
        force_a = -(links[1, k, 2] + s_w)
        p = (-(links[1, k, 0] + s_u), -(links[1, k, 1] + s_v), 0.0,
             -(links[1, k, 3] - length * s_v), -(links[1, k, 4] + length * s_u),
             -links[1, k, 5])
        # Eq. (21), link s: R - (P + A w) + W_s = 0. R transmits no moment about u_i:
        # the u moment it cannot carry is link s's equilibrium error, the check of the
        # short cut above. Link t and the other five equations of link s close exactly.
        residual = max(residual, abs(p[3] - links[0, k, 3]))
        out[k] = force_a
        out[3 + 3 * k], out[4 + 3 * k], out[5 + 3 * k] = s_u, s_v, s_w
        prismatic, revolute = 12 + 6 * k, 30 + 6 * k
        for j in range(6):
            out[prismatic + j] = p[j]
        out[revolute], out[revolute + 1], out[revolute + 2] = (
            p[0] - links[0, k, 0], p[1] - links[0, k, 1], force_a - links[0, k, 2])
        out[revolute + 3] = 0.0
        out[revolute + 4], out[revolute + 5] = p[4] - links[0, k, 4], p[5] - links[0, k, 5]
    for j in range(6):
        residual = max(residual, abs(vectors[_RESIDUAL, j]))
    return residual
