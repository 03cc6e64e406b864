"""
Kinematics of motion and the bodies' inertia wrenches (d'Alembert, paper Secs. 1 and 3).

From the leg lengths, rates and accelerations: the leg angles' rates and
accelerations (the closure equations differentiated once and twice: the same
cyclic matrix as forward kinematics), the sphere centres' velocities and
accelerations, the platform twist and acceleration (parasitic motions included),
each leg's angular velocity and acceleration (about its fixed R axis u_i) and every
mass centre's acceleration. The inertia wrench of each body, ``(-m a_G;
-(I alpha + omega x I omega))`` with its force through the mass centre, then joins
the applied loads.

Written once over component tuples (:mod:`rps_force_monitor.vectors`), like the
solver: floats for one sample, (N,) arrays for a batch.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from rps_force_monitor.config import inertia_matrix
from rps_force_monitor.geometry import Geometry
from rps_force_monitor.kinematics import LegState, solve_cyclic
from rps_force_monitor.vectors import add, cross, dot, scale, sub, Vec

__all__ = ['Motion', 'inertia_wrenches', 'motion_of']


@dataclasses.dataclass(eq=False, slots=True)
class Motion:
    """Rates and accelerations of one configuration, base frame, lists over the limbs."""

    leg_rates: list[Any]  # dL/dt
    leg_accelerations: list[Any]
    leg_angle_rates: list[Any]  # dpsi/dt: the leg's angular velocity is psi_dot u_i
    leg_angle_accelerations: list[Any]
    sphere_velocities: list[Vec]
    sphere_accelerations: list[Vec]
    platform_velocity: Vec  # of c
    platform_angular_velocity: Vec
    platform_acceleration: Vec
    platform_angular_acceleration: Vec


def _sphere_rates(state: LegState, rates: list[Any], angle_rates: list[Any]) -> list[Vec]:
    """a_i = A_i + L w(psi): da/dt = L_dot w - L psi_dot v (dw/dpsi = -v)."""
    return [sub(scale(rates[k], state.leg_axis[k]),
                scale(state.lengths[k] * angle_rates[k], state.leg_normal[k])) for k in range(3)]


def motion_of(geometry: Geometry, state: LegState, leg_rates: list[Any],
              leg_accelerations: list[Any]) -> Motion:
    """
    Differentiate the closure |a_i - a_j|^2 = d^2 along the motion, and move the platform.

    Once: (a_i - a_j) . (da_i - da_j) = 0; twice: |da_i - da_j|^2 + (a_i - a_j) .
    (dda_i - dda_j) = 0, with dda = (L_ddot - L psi_dot^2) w - (2 L_dot psi_dot +
    L psi_ddot) v (dv/dpsi = w). Both are linear in the unknown rates with the cyclic
    matrix of forward kinematics. The platform follows from its three points.
    """
    a, v, w = state.sphere_centres, state.leg_normal, state.leg_axis
    lengths = state.lengths
    sides = [sub(a[k], a[(k + 1) % 3]) for k in range(3)]
    alpha = [-lengths[k] * dot(sides[k], v[k]) for k in range(3)]
    beta = [lengths[(k + 1) % 3] * dot(sides[k], v[(k + 1) % 3]) for k in range(3)]

    known = [scale(leg_rates[k], w[k]) for k in range(3)]
    psi_dot = solve_cyclic(alpha, beta, [
        -dot(sides[k], sub(known[k], known[(k + 1) % 3])) for k in range(3)])
    velocity = _sphere_rates(state, leg_rates, psi_dot)

    part = [sub(scale(leg_accelerations[k] - lengths[k] * psi_dot[k] * psi_dot[k], w[k]),
                scale(2.0 * leg_rates[k] * psi_dot[k], v[k])) for k in range(3)]
    rhs = []
    for k in range(3):
        j = (k + 1) % 3
        relative = sub(velocity[k], velocity[j])
        rhs.append(-dot(relative, relative) - dot(sides[k], sub(part[k], part[j])))
    psi_ddot = solve_cyclic(alpha, beta, rhs)
    acceleration = [sub(part[k], scale(lengths[k] * psi_ddot[k], v[k])) for k in range(3)]

    c_dot = scale(1.0 / 3.0, add(add(velocity[0], velocity[1]), velocity[2]))
    c_ddot = scale(1.0 / 3.0, add(add(acceleration[0], acceleration[1]), acceleration[2]))
    arms = [sub(a[k], state.position) for k in range(3)]
    omega = _solve_rigid(geometry, state, [
        cross(arms[k], sub(velocity[k], c_dot)) for k in range(3)])
    alpha_p = _solve_rigid(geometry, state, [
        cross(arms[k], sub(sub(acceleration[k], c_ddot), cross(omega, cross(omega, arms[k]))))
        for k in range(3)])
    return Motion(leg_rates=list(leg_rates), leg_accelerations=list(leg_accelerations),
                  leg_angle_rates=psi_dot, leg_angle_accelerations=psi_ddot,
                  sphere_velocities=velocity, sphere_accelerations=acceleration,
                  platform_velocity=c_dot, platform_angular_velocity=omega,
                  platform_acceleration=c_ddot, platform_angular_acceleration=alpha_p)


def _solve_rigid(geometry: Geometry, state: LegState, moments: list[Vec]) -> Vec:
    """
    Solve sum_i r_i x (x x r_i) = sum of ``moments`` for x (omega or alpha).

    For three points at 120 deg on a circle of radius r with normal n, the matrix is
    sum(|r_i|^2 I - r_i r_i^T) = (3 r^2 / 2)(I + n n^T), whose inverse is
    (2 / (3 r^2))(I - n n^T / 2).
    """
    total = add(add(moments[0], moments[1]), moments[2])
    n = state.normal
    k = 2.0 / (3.0 * geometry.config.platform_radius ** 2)
    along = 0.5 * dot(n, total)
    return (k * (total[0] - along * n[0]), k * (total[1] - along * n[1]),
            k * (total[2] - along * n[2]))


def _transposed(rotation: list[list[Any]], x: Vec) -> Vec:
    """R^T x: a base-axes vector in the rotated frame's axes."""
    return (rotation[0][0] * x[0] + rotation[1][0] * x[1] + rotation[2][0] * x[2],
            rotation[0][1] * x[0] + rotation[1][1] * x[1] + rotation[2][1] * x[2],
            rotation[0][2] * x[0] + rotation[1][2] * x[1] + rotation[2][2] * x[2])


def _inertia_moment(tensor: list[list[float]], omega: Vec, alpha: Vec) -> Vec:
    """-(I alpha + omega x I omega), all in the body's axes."""
    i_alpha = tuple(tensor[r][0] * alpha[0] + tensor[r][1] * alpha[1] + tensor[r][2] * alpha[2]
                    for r in range(3))
    i_omega = tuple(tensor[r][0] * omega[0] + tensor[r][1] * omega[1] + tensor[r][2] * omega[2]
                    for r in range(3))
    gyro = cross(omega, i_omega)  # type: ignore[arg-type]
    return (-(i_alpha[0] + gyro[0]), -(i_alpha[1] + gyro[1]), -(i_alpha[2] + gyro[2]))


def inertia_wrenches(geometry: Geometry, state: LegState, motion: Motion) -> dict[str, list[Any]]:
    """
    Return the inertia wrench of every body with mass: base axes, force through the mass centre.

    Keys are the body names of :data:`rps_force_monitor.loads.BODY_NAMES`, so the
    wrenches join the applied ones as they are.
    """
    cfg = geometry.config
    wrenches: dict[str, list[Any]] = {}
    if cfg.platform_mass or any(cfg.platform_inertia):
        rotation = state.rotation()
        offset = tuple(sum(rotation[r][c] * cfg.platform_mass_centre[c] for c in range(3))
                       for r in range(3))
        omega, alpha = motion.platform_angular_velocity, motion.platform_angular_acceleration
        accel = add(add(motion.platform_acceleration, cross(alpha, offset)),  # type: ignore
                    cross(omega, cross(omega, offset)))  # type: ignore[arg-type]
        # Platform axes: R^T x; back to base: R x.
        omega_b, alpha_b = _transposed(rotation, omega), _transposed(rotation, alpha)
        moment_b = _inertia_moment(inertia_matrix(cfg.platform_inertia), omega_b, alpha_b)
        moment = tuple(rotation[r][0] * moment_b[0] + rotation[r][1] * moment_b[1]
                       + rotation[r][2] * moment_b[2] for r in range(3))
        wrenches['platform'] = list(scale(-cfg.platform_mass, accel)) + list(moment)
    for k in range(3):
        psi_dot, psi_ddot = motion.leg_angle_rates[k], motion.leg_angle_accelerations[k]
        u = geometry.revolute_axes[k]
        omega_l, alpha_l = scale(psi_dot, u), scale(psi_ddot, u)
        zero = 0.0 * psi_dot
        # In leg axes the leg turns about x = u: omega = (psi_dot, 0, 0).
        omega_local, alpha_local = (psi_dot, zero, zero), (psi_ddot, zero, zero)
        for link in ('s', 't'):
            mass = (cfg.link_s_mass if link == 's' else cfg.link_t_mass)[k]
            tensor = (cfg.link_s_inertia if link == 's' else cfg.link_t_inertia)[k]
            if not mass and not any(tensor):
                continue
            centre = (cfg.link_s_mass_centre if link == 's' else cfg.link_t_mass_centre)[k]
            arm = state.from_leg(k, centre[0], centre[1], centre[2])  # from A_i (s) or a_i (t)
            accel = add(cross(alpha_l, arm), cross(omega_l, cross(omega_l, arm)))
            if link == 't':  # link t slides along w and turns with the leg: about A_i
                arm_a = add(scale(state.lengths[k], state.leg_axis[k]), arm)
                sliding = scale(motion.leg_rates[k], state.leg_axis[k])
                accel = add(add(scale(motion.leg_accelerations[k], state.leg_axis[k]),
                                scale(2.0, cross(omega_l, sliding))),
                            add(cross(alpha_l, arm_a), cross(omega_l, cross(omega_l, arm_a))))
            moment_local = _inertia_moment(inertia_matrix(tensor), omega_local, alpha_local)
            moment = state.from_leg(k, *moment_local)
            wrenches[f'limb{k + 1}_{link}'] = list(scale(-mass, accel)) + list(moment)
    return wrenches
