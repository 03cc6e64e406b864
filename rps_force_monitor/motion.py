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

from rps_force_monitor.geometry import Geometry
from rps_force_monitor.kinematics import LegState, solve_cyclic
from rps_force_monitor.loads import Wrench, ZERO_WRENCH
from rps_force_monitor.vectors import add, cross, dot, scale, sub, Vec

__all__ = ['Motion', 'inertia_loads', 'motion_of']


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


def motion_of(geometry: Geometry, state: LegState, leg_rates: list[Any],
              leg_accelerations: list[Any]) -> Motion:
    """
    Differentiate the closure |a_i - a_j|^2 = d^2 along the motion, and move the platform.

    Once: (a_i - a_j) . (da_i - da_j) = 0; twice: |da_i - da_j|^2 + (a_i - a_j) .
    (dda_i - dda_j) = 0, with dda = (L_ddot - L psi_dot^2) w - (2 L_dot psi_dot +
    L psi_ddot) v (dv/dpsi = w). Both are linear in the unknown rates with the cyclic
    matrix of forward kinematics. The platform follows from its three points.
    """
    # Written out component by component: this runs every cycle of a 1 kHz monitor, and
    # the helper calls of vectors.py would cost as much as the arithmetic.
    a, v, w = state.sphere_centres, state.leg_normal, state.leg_axis
    lengths, rates, accels = state.lengths, leg_rates, leg_accelerations
    nxt = (1, 2, 0)
    sides = [(a[k][0] - a[j][0], a[k][1] - a[j][1], a[k][2] - a[j][2])
             for k, j in zip(range(3), nxt)]
    # Side k's closure, differentiated, in the leg angles: alpha_k psi_k + beta_k psi_j.
    alpha = [-lengths[k] * (s[0] * v[k][0] + s[1] * v[k][1] + s[2] * v[k][2])
             for k, s in enumerate(sides)]
    beta = [lengths[j] * (s[0] * v[j][0] + s[1] * v[j][1] + s[2] * v[j][2])
            for j, s in zip(nxt, sides)]
    psi_dot = solve_cyclic(alpha, beta, [
        -(s[0] * (rates[k] * w[k][0] - rates[j] * w[j][0])
          + s[1] * (rates[k] * w[k][1] - rates[j] * w[j][1])
          + s[2] * (rates[k] * w[k][2] - rates[j] * w[j][2]))
        for k, j, s in zip(range(3), nxt, sides)])
    velocity = []
    part = []  # the accelerations of the a_i less their psi_ddot term
    for k in range(3):
        lpd = lengths[k] * psi_dot[k]
        velocity.append((rates[k] * w[k][0] - lpd * v[k][0], rates[k] * w[k][1] - lpd * v[k][1],
                         rates[k] * w[k][2] - lpd * v[k][2]))
        along = accels[k] - lpd * psi_dot[k]
        across = 2.0 * rates[k] * psi_dot[k]
        part.append((along * w[k][0] - across * v[k][0], along * w[k][1] - across * v[k][1],
                     along * w[k][2] - across * v[k][2]))
    rhs = []
    for k, j, s in zip(range(3), nxt, sides):
        dx, dy, dz = (velocity[k][0] - velocity[j][0], velocity[k][1] - velocity[j][1],
                      velocity[k][2] - velocity[j][2])
        rhs.append(-(dx * dx + dy * dy + dz * dz)
                   - (s[0] * (part[k][0] - part[j][0]) + s[1] * (part[k][1] - part[j][1])
                      + s[2] * (part[k][2] - part[j][2])))
    psi_ddot = solve_cyclic(alpha, beta, rhs)
    acceleration = []
    for k in range(3):
        lpdd = lengths[k] * psi_ddot[k]
        acceleration.append((part[k][0] - lpdd * v[k][0], part[k][1] - lpdd * v[k][1],
                             part[k][2] - lpdd * v[k][2]))

    third = 1.0 / 3.0
    v0, v1, v2 = velocity
    c_dot = ((v0[0] + v1[0] + v2[0]) * third, (v0[1] + v1[1] + v2[1]) * third,
             (v0[2] + v1[2] + v2[2]) * third)
    q0, q1, q2 = acceleration
    c_ddot = ((q0[0] + q1[0] + q2[0]) * third, (q0[1] + q1[1] + q2[1]) * third,
              (q0[2] + q1[2] + q2[2]) * third)
    # r_i = a_i - c sum to zero, so sum r_i x (da_i - dc) = sum r_i x da_i: no dc needed.
    c = state.position
    arms = [(p[0] - c[0], p[1] - c[1], p[2] - c[2]) for p in a]
    omega = _solve_rigid(geometry, state, [cross(r, q) for r, q in zip(arms, velocity)])
    # sum r_i x (omega x (omega x r_i)) = -omega x (S omega), S = sum r_i r_i^T =
    # (3 r^2 / 2)(I - n n^T): that is (3 r^2 / 2)(n . omega)(omega x n).
    n = state.normal
    centripetal = scale(1.5 * geometry.config.platform_radius ** 2 * dot(n, omega),
                        cross(omega, n))
    alpha_p = _solve_rigid(geometry, state, [cross(r, q) for r, q in zip(arms, acceleration)]
                           + [scale(-1.0, centripetal)])
    return Motion(leg_rates=list(leg_rates), leg_accelerations=list(leg_accelerations),
                  leg_angle_rates=psi_dot, leg_angle_accelerations=psi_ddot,
                  sphere_velocities=velocity, sphere_accelerations=acceleration,
                  platform_velocity=c_dot, platform_angular_velocity=omega,
                  platform_acceleration=c_ddot,
                  platform_angular_acceleration=alpha_p)


def _solve_rigid(geometry: Geometry, state: LegState, moments: list[Vec]) -> Vec:
    """
    Solve sum_i r_i x (x x r_i) = sum of ``moments`` for x (omega or alpha).

    For three points at 120 deg on a circle of radius r with normal n, the matrix is
    sum(|r_i|^2 I - r_i r_i^T) = (3 r^2 / 2)(I + n n^T), whose inverse is
    (2 / (3 r^2))(I - n n^T / 2).
    """
    total = moments[0]
    for moment in moments[1:]:
        total = add(total, moment)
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


def _rotated(rotation: list[list[Any]], x: Vec) -> Vec:
    """R x."""
    return (rotation[0][0] * x[0] + rotation[0][1] * x[1] + rotation[0][2] * x[2],
            rotation[1][0] * x[0] + rotation[1][1] * x[1] + rotation[1][2] * x[2],
            rotation[2][0] * x[0] + rotation[2][1] * x[1] + rotation[2][2] * x[2])


def _times(tensor: tuple[tuple[float, ...], ...], x: Vec) -> Vec:
    return (tensor[0][0] * x[0] + tensor[0][1] * x[1] + tensor[0][2] * x[2],
            tensor[1][0] * x[0] + tensor[1][1] * x[1] + tensor[1][2] * x[2],
            tensor[2][0] * x[0] + tensor[2][1] * x[1] + tensor[2][2] * x[2])


def inertia_loads(geometry: Geometry, state: LegState,
                  motion: Motion) -> tuple[Wrench, list[Wrench], list[Wrench]]:
    """
    Return each body's inertia wrench, ``(-m a_G; -(I alpha + omega x I omega))``.

    In the solver's form (:class:`~rps_force_monitor.loads.BodyLoads`): the platform's
    in base axes with its moment about c, each link's in its leg axes (u, v, w) with its
    moment about A_i; a massless body gets :data:`~rps_force_monitor.loads.ZERO_WRENCH`.
    In leg axes the leg turns about x = u: omega = (psi_dot, 0, 0), alpha = (psi_ddot,
    0, 0), and a point at rho from A_i accelerates by (0, -psi_ddot rho_w - psi_dot^2
    rho_v, psi_ddot rho_v - psi_dot^2 rho_w); link t adds its sliding, (0, -2 psi_dot
    L_dot, L_ddot) (Coriolis and the leg's own acceleration).
    """
    cfg = geometry.config
    platform: Wrench = ZERO_WRENCH
    if geometry.platform_inertia is not None:
        mass, platform_tensor = cfg.platform_mass, geometry.platform_inertia
        rotation = state.rotation()
        omega, alpha = motion.platform_angular_velocity, motion.platform_angular_acceleration
        accel = motion.platform_acceleration
        offset = None
        if any(cfg.platform_mass_centre):  # else the mass centre is c: no lever arm
            offset = _rotated(rotation, cfg.platform_mass_centre)
            accel = add(add(accel, cross(alpha, offset)), cross(omega, cross(omega, offset)))
        omega_b, alpha_b = _transposed(rotation, omega), _transposed(rotation, alpha)
        i_omega = _times(platform_tensor, omega_b)
        moment_b = sub(scale(-1.0, _times(platform_tensor, alpha_b)), cross(omega_b, i_omega))
        force = scale(-mass, accel)
        moment = _rotated(rotation, moment_b)
        if offset is not None:  # about c
            moment = add(moment, cross(offset, force))
        platform = force + moment  # type: ignore[assignment]
    loads: dict[str, list[Wrench]] = {'s': [], 't': []}
    for k in range(3):
        psi_dot, psi_ddot = motion.leg_angle_rates[k], motion.leg_angle_accelerations[k]
        spin = psi_dot * psi_dot
        for link, tensors, masses, centres in (
                ('s', geometry.link_s_inertia, cfg.link_s_mass, cfg.link_s_mass_centre),
                ('t', geometry.link_t_inertia, cfg.link_t_mass, cfg.link_t_mass_centre)):
            link_tensor = tensors[k]
            if link_tensor is None:
                loads[link].append(ZERO_WRENCH)
                continue
            tensor = link_tensor
            mass = masses[k]
            ru, rv, rw = centres[k]
            if link == 't':  # from A_i: a_i is L along w
                rw = rw + state.lengths[k]
            au = 0.0 * psi_dot
            av = -psi_ddot * rw - spin * rv
            aw = psi_ddot * rv - spin * rw
            if link == 't':
                av = av - 2.0 * psi_dot * motion.leg_rates[k]
                aw = aw + motion.leg_accelerations[k]
            fu, fv, fw = -mass * au, -mass * av, -mass * aw
            # About the mass centre, then about A_i: M_A = M_G + rho x F.
            mu = -(psi_ddot * tensor[0][0]) + (rv * fw - rw * fv)
            mv = -(psi_ddot * tensor[1][0] - spin * tensor[2][0]) + (rw * fu - ru * fw)
            mw = -(psi_ddot * tensor[2][0] + spin * tensor[1][0]) + (ru * fv - rv * fu)
            loads[link].append((fu, fv, fw, mu, mv, mw))
    return platform, loads['t'], loads['s']
