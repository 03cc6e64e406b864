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

Written once over component tuples (:mod:`rps_force_monitor.core.vectors`): floats for
one sample, (N,) arrays for a batch.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from rps_force_monitor.core.geometry import Geometry
from rps_force_monitor.core.kinematics import LegState
from rps_force_monitor.core.loads import BodyLoads, Wrench, ZERO_WRENCH
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.vectors import cross, largest_abs, pack, scale, sub, unpack

__all__ = ['Reactions', 'main_pair_matrix', 'solve_decoupled']


@dataclasses.dataclass(eq=False, slots=True)  # not frozen: built every cycle
class Reactions:
    """
    Actuator forces and joint reactions (docs/conventions.md frames), with or without batch N.

    ``actuator_forces`` (3,); ``spherical`` (3, 3) forces on link t from the
    platform; ``prismatic`` and ``revolute`` (3, 6) wrenches on link t from link s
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


def main_pair_matrix(geometry: Geometry, state: LegState) -> FloatArray:
    """
    Build the platform's main-pair matrix of Eq. (8): (6, 6), or (N, 6, 6) for a batch.

    Columns, limb by limb: the unit force along u_i through a_i and the unit force
    along w_i through a_i (the reciprocal screws of Eq. (7)), moments about c
    divided by the platform radius r, so that every entry is dimensionless and of
    order one and the condition number depends neither on units nor on where the
    base origin is.
    """
    inv_r = 1.0 / geometry.config.platform_radius
    columns = []
    for k in range(3):
        arm = scale(inv_r, sub(state.sphere_centres[k], state.position))
        for direction in (geometry.revolute_axes[k], state.leg_axis[k]):
            columns.append(direction + cross(arm, direction))
    return pack(list(zip(*columns)), state.backend)


def _inverse(matrix: FloatArray) -> FloatArray:
    """Inverse of one or N matrices; an exactly singular one becomes inf, never an exception."""
    try:
        return np.linalg.inv(matrix)
    except np.linalg.LinAlgError:
        if matrix.ndim == 2:
            return np.full_like(matrix, np.inf)
        return np.stack([_inverse(m) for m in matrix])


def solve_decoupled(geometry: Geometry, state: LegState, loads: BodyLoads) -> Reactions:
    """Actuator forces and all joint reactions by force decoupling (Secs. 3.1 and 3.2)."""
    backend = state.backend
    r = geometry.config.platform_radius
    v = state.leg_normal
    lengths = state.lengths
    arm = [sub(state.sphere_centres[k], state.position) for k in range(3)]

    # Sec. 3.1.2 short cut: limb i's moment balance about its R axis fixes S_i . v_i.
    load_t = [_wrench_to_leg(state, k, loads.link_t[k]) for k in range(3)]
    load_s = [_wrench_to_leg(state, k, loads.link_s[k]) for k in range(3)]
    if loads.link_t_leg is not None:  # loads given in leg axes already (the inertia terms)
        load_t = [_plus(x, y) for x, y in zip(load_t, loads.link_t_leg)]
    if loads.link_s_leg is not None:
        load_s = [_plus(x, y) for x, y in zip(load_s, loads.link_s_leg)]
    s_v = [(load_t[k][3] + load_s[k][3]) / lengths[k] for k in range(3)]  # (M_t + M_s) . u / L

    # Eq. (8): sum_i (-S_i at a_i) + W_platform = 0, with the v parts moved to the right.
    rhs = list(loads.platform)
    for k in range(3):
        force = scale(s_v[k], v[k])
        moment = cross(arm[k], force)
        for j in range(3):
            rhs[j] = rhs[j] - force[j]
            rhs[3 + j] = rhs[3 + j] - moment[j]
    rhs[3:] = [x * (1.0 / r) for x in rhs[3:]]
    matrix = main_pair_matrix(geometry, state)
    inverse = _inverse(matrix)
    magnitudes = unpack((inverse @ pack(rhs, backend)[..., None])[..., 0], backend)
    condition = (np.abs(matrix).sum(axis=-2).max(axis=-1)
                 * np.abs(inverse).sum(axis=-2).max(axis=-1))

    actuator, spherical, prismatic, revolute, residuals = [], [], [], [], []
    platform_residual = list(loads.platform)
    for k in range(3):
        s_u, s_w = magnitudes[2 * k], magnitudes[2 * k + 1]
        s_leg = [s_u, s_v[k], s_w]
        s_base = state.from_leg(k, s_u, s_v[k], s_w)
        s_moment = cross(arm[k], s_base)
        for j in range(3):
            platform_residual[j] = platform_residual[j] - s_base[j]
            platform_residual[3 + j] = platform_residual[3 + j] - s_moment[j]

        # Eq. (20), link t in leg axes about A_i: K = S + W_t; A = -K_w, P = -K, P_fw = 0.
        # S acts at a_i = A_i + L w, so its moment about A_i is L w x S = L (s_u v - s_v u).
        t = load_t[k]
        known = [t[0] + s_u, t[1] + s_v[k], t[2] + s_w,
                 t[3] - lengths[k] * s_v[k], t[4] + lengths[k] * s_u, t[5]]
        force_a = -known[2]
        p = [-known[0], -known[1], 0.0 * force_a, -known[3], -known[4], -known[5]]

        # Eq. (21), link s: R - (P + A w) + W_s = 0. R transmits no moment about u_i.
        s = load_s[k]
        r_full = [p[0] - s[0], p[1] - s[1], force_a - s[2], p[3] - s[3], p[4] - s[4], p[5] - s[5]]
        # The u moment R cannot carry is link s's equilibrium error: it checks the short
        # cut above. Link t and the other five equations of link s close exactly (x - x).
        residuals.append(r_full[3])
        r_full[3] = 0.0 * force_a
        actuator.append(force_a)
        spherical.append(s_leg)
        prismatic.append(p)
        revolute.append(r_full)

    residual = largest_abs(platform_residual + residuals, backend)
    return Reactions(actuator_forces=pack(actuator, backend), spherical=pack(spherical, backend),
                     prismatic=pack(prismatic, backend), revolute=pack(revolute, backend),
                     condition_number=condition, residual=residual)


def _plus(a: list[Any], b: Wrench) -> list[Any]:
    if b is ZERO_WRENCH:
        return a
    return [a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], a[4] + b[4], a[5] + b[5]]


def _wrench_to_leg(state: LegState, limb: int, wrench: Wrench) -> list[Any]:
    """Project a base-axes wrench on one limb's leg axes (u, v, w)."""
    if wrench is ZERO_WRENCH:
        return list(ZERO_WRENCH)
    return state.to_leg(limb, wrench[:3]) + state.to_leg(limb, wrench[3:])
