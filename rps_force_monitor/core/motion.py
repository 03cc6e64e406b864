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

Compiled kernels (:mod:`rps_force_monitor.core.compiled`), written out limb by limb in
each limb's plane: this form costs about a fifth of a static solve.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.geometry import (
    BASE_RADIUS, COS_THETA, Geometry, LINK_S_CENTRE, LINK_S_COLUMN, LINK_S_MASS, LINK_T_CENTRE,
    LINK_T_COLUMN, LINK_T_MASS, PLATFORM_INERTIA, PLATFORM_MASS, PLATFORM_MASS_CENTRE,
    PLATFORM_RADIUS, SIDE_COS, SIN_THETA)
from rps_force_monitor.core.kinematics import COS_PSI, LegState, LENGTHS, NORMAL, POSITION, SIN_PSI
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.vectors import Vec

__all__ = ['MOTION_ROWS', 'Motion', 'inertia_loads', 'leg_motion', 'motion_of']

Wrench = tuple[float, float, float, float, float, float]


# The rows of a motion array (MOTION_ROWS, 3), limb i in column i - 1: leg rates dL/dt
# and accelerations; the leg angles' (the leg's angular velocity is psi_dot u_i); the
# sphere centres' radial and height rates and accelerations, a_i = (rho_i cos theta_i,
# rho_i sin theta_i, h_i) moving in its limb's plane; then c's acceleration and the
# platform's angular velocity and acceleration, as 3-vectors.
LEG_RATES, LEG_ACCELERATIONS, ANGLE_RATES, ANGLE_ACCELERATIONS = 0, 1, 2, 3
RADIAL_RATES, HEIGHT_RATES, RADIAL_ACCELERATIONS, HEIGHT_ACCELERATIONS = 4, 5, 6, 7
PLATFORM_ACCELERATION, ANGULAR_VELOCITY, ANGULAR_ACCELERATION = 8, 9, 10
MOTION_ROWS = 11


@dataclasses.dataclass(frozen=True, eq=False)
class Motion:
    """Rates and accelerations of one configuration, base frame: a motion array, named."""

    geometry: Geometry
    array: FloatArray  # (MOTION_ROWS, 3)

    @property
    def leg_angle_rates(self) -> FloatArray:
        return self.array[ANGLE_RATES]

    @property
    def leg_angle_accelerations(self) -> FloatArray:
        return self.array[ANGLE_ACCELERATIONS]

    @property
    def platform_acceleration(self) -> FloatArray:
        """d^2 c/dt^2."""
        return self.array[PLATFORM_ACCELERATION]

    @property
    def platform_angular_velocity(self) -> FloatArray:
        return self.array[ANGULAR_VELOCITY]

    @property
    def platform_angular_acceleration(self) -> FloatArray:
        return self.array[ANGULAR_ACCELERATION]

    @property
    def sphere_velocities(self) -> FloatArray:
        """da_i/dt, (3, 3)."""
        return self._in_planes(RADIAL_RATES, HEIGHT_RATES)

    @property
    def sphere_accelerations(self) -> FloatArray:
        """d^2 a_i/dt^2, (3, 3)."""
        return self._in_planes(RADIAL_ACCELERATIONS, HEIGHT_ACCELERATIONS)

    @property
    def platform_velocity(self) -> FloatArray:
        """dc/dt, c the centroid of the a_i."""
        return np.mean(self.sphere_velocities, axis=0)

    def _in_planes(self, radial: int, height: int) -> FloatArray:
        g = self.geometry
        return np.stack((self.array[radial] * g.cos_theta, self.array[radial] * g.sin_theta,
                         self.array[height]), axis=1)


def motion_of(geometry: Geometry, state: LegState, leg_rates: ArrayLike,
              leg_accelerations: ArrayLike) -> Motion:
    """Return the :class:`Motion` of a state from its legs' rates and accelerations."""
    motion = np.zeros((MOTION_ROWS, 3))
    leg_motion(geometry.kernel, state.array, np.array(leg_rates, dtype=float),
               np.array(leg_accelerations, dtype=float), motion)
    return Motion(geometry, motion)


@kernel
def leg_motion(g: FloatArray, state: FloatArray, leg_rates: FloatArray,
               leg_accelerations: FloatArray, motion: FloatArray) -> None:
    """
    Differentiate the closure |a_k - a_j|^2 = d_k^2 along the motion, and move the platform.

    In each limb's plane a_i is (rho, h) = (R + L cos psi, L sin psi), and side k reads
    ``rho_k^2 + rho_j^2 - 2 c_k rho_k rho_j + (h_k - h_j)^2 = d_k^2``. Once: ``P rho_k'
    + Q rho_j' + D (h_k' - h_j') = 0`` with ``P = rho_k - c_k rho_j``, ``Q = rho_j - c_k
    rho_k``, ``D = h_k - h_j``; twice: the same in the second derivatives plus ``rho_k'^2
    + rho_j'^2 - 2 c_k rho_k' rho_j' + (h_k' - h_j')^2``. With ``rho' = L' cos psi - L psi'
    sin psi`` and ``h' = L' sin psi + L psi' cos psi`` both are linear in the leg angles'
    rates with the cyclic matrix of forward kinematics. The platform follows from its
    three points. Fills ``motion`` (MOTION_ROWS, 3).
    """
    radius = g[BASE_RADIUS]
    l0, l1, l2 = state[LENGTHS, 0], state[LENGTHS, 1], state[LENGTHS, 2]
    ld0, ld1, ld2 = leg_rates[0], leg_rates[1], leg_rates[2]
    ldd0, ldd1, ldd2 = leg_accelerations[0], leg_accelerations[1], leg_accelerations[2]
    c0, c1, c2 = state[COS_PSI, 0], state[COS_PSI, 1], state[COS_PSI, 2]
    s0, s1, s2 = state[SIN_PSI, 0], state[SIN_PSI, 1], state[SIN_PSI, 2]
    k0, k1, k2 = g[SIDE_COS], g[SIDE_COS + 1], g[SIDE_COS + 2]
    h0, h1, h2 = l0 * s0, l1 * s1, l2 * s2
    lc0, lc1, lc2 = l0 * c0, l1 * c1, l2 * c2
    rho0, rho1, rho2 = radius + lc0, radius + lc1, radius + lc2
    # The sides' coefficients: P, Q, D, and the cyclic matrix [[a0, b0, 0], [0, a1, b1],
    # [b2, 0, a2]] of the leg angles' rates (alpha_k, beta_k of forward kinematics, halved).
    p0, q0, d0 = rho0 - k0 * rho1, rho1 - k0 * rho0, h0 - h1
    p1, q1, d1 = rho1 - k1 * rho2, rho2 - k1 * rho1, h1 - h2
    p2, q2, d2 = rho2 - k2 * rho0, rho0 - k2 * rho2, h2 - h0
    a0, a1, a2 = d0 * lc0 - p0 * h0, d1 * lc1 - p1 * h1, d2 * lc2 - p2 * h2
    b0, b1, b2 = -(q0 * h1 + d0 * lc1), -(q1 * h2 + d1 * lc2), -(q2 * h0 + d2 * lc0)
    det = a0 * a1 * a2 + b0 * b1 * b2  # Cramer's rule, as close_platform
    # A singular closure (never at a converged pose) spreads NaN, not an exception.
    det = 1.0 / det if det != 0.0 else math.nan
    m00, m01, m02 = a1 * a2 * det, -b0 * a2 * det, b0 * b1 * det
    m10, m11, m12 = b1 * b2 * det, a0 * a2 * det, -a0 * b1 * det
    m20, m21, m22 = -a1 * b2 * det, b0 * b2 * det, a0 * a1 * det
    # rho' and h' less their psi' terms (rdp, hdp); the first derivative of the closure.
    rdp0, rdp1, rdp2 = ld0 * c0, ld1 * c1, ld2 * c2
    hdp0, hdp1, hdp2 = ld0 * s0, ld1 * s1, ld2 * s2
    g0 = -(p0 * rdp0 + q0 * rdp1 + d0 * (hdp0 - hdp1))
    g1 = -(p1 * rdp1 + q1 * rdp2 + d1 * (hdp1 - hdp2))
    g2 = -(p2 * rdp2 + q2 * rdp0 + d2 * (hdp2 - hdp0))
    pd0 = m00 * g0 + m01 * g1 + m02 * g2
    pd1 = m10 * g0 + m11 * g1 + m12 * g2
    pd2 = m20 * g0 + m21 * g1 + m22 * g2
    rd0, rd1, rd2 = rdp0 - pd0 * h0, rdp1 - pd1 * h1, rdp2 - pd2 * h2
    hd0, hd1, hd2 = hdp0 + pd0 * lc0, hdp1 + pd1 * lc1, hdp2 + pd2 * lc2
    # rho'' and h'' less their psi'' terms (rddp, hddp); the second derivative.
    rddp0 = ldd0 * c0 - pd0 * (2.0 * hdp0 + pd0 * lc0)
    rddp1 = ldd1 * c1 - pd1 * (2.0 * hdp1 + pd1 * lc1)
    rddp2 = ldd2 * c2 - pd2 * (2.0 * hdp2 + pd2 * lc2)
    hddp0 = ldd0 * s0 + pd0 * (2.0 * rdp0 - pd0 * h0)
    hddp1 = ldd1 * s1 + pd1 * (2.0 * rdp1 - pd1 * h1)
    hddp2 = ldd2 * s2 + pd2 * (2.0 * rdp2 - pd2 * h2)
    dh0, dh1, dh2 = hd0 - hd1, hd1 - hd2, hd2 - hd0
    g0 = -(rd0 * rd0 + rd1 * rd1 - 2.0 * k0 * rd0 * rd1 + dh0 * dh0
           + p0 * rddp0 + q0 * rddp1 + d0 * (hddp0 - hddp1))
    g1 = -(rd1 * rd1 + rd2 * rd2 - 2.0 * k1 * rd1 * rd2 + dh1 * dh1
           + p1 * rddp1 + q1 * rddp2 + d1 * (hddp1 - hddp2))
    g2 = -(rd2 * rd2 + rd0 * rd0 - 2.0 * k2 * rd2 * rd0 + dh2 * dh2
           + p2 * rddp2 + q2 * rddp0 + d2 * (hddp2 - hddp0))
    pdd0 = m00 * g0 + m01 * g1 + m02 * g2
    pdd1 = m10 * g0 + m11 * g1 + m12 * g2
    pdd2 = m20 * g0 + m21 * g1 + m22 * g2
    rdd0, rdd1, rdd2 = rddp0 - pdd0 * h0, rddp1 - pdd1 * h1, rddp2 - pdd2 * h2
    hdd0, hdd1, hdd2 = hddp0 + pdd0 * lc0, hddp1 + pdd1 * lc1, hddp2 + pdd2 * lc2

    # The platform: c is the centroid of the a_i; with r_i = a_i - c summing to zero,
    # sum r_i x (da_i - dc) = sum r_i x da_i, so omega and alpha need no dc. With
    # da_i = (rho' cos theta_i, rho' sin theta_i, h'), r_i x da_i has the z component
    # rho' r_i . u_i = rho' (c_y cos theta_i - c_x sin theta_i): ru_i.
    ct0, ct1, ct2 = g[COS_THETA], g[COS_THETA + 1], g[COS_THETA + 2]
    st0, st1, st2 = g[SIN_THETA], g[SIN_THETA + 1], g[SIN_THETA + 2]
    third = 1.0 / 3.0
    c_ddot = ((rdd0 * ct0 + rdd1 * ct1 + rdd2 * ct2) * third,
              (rdd0 * st0 + rdd1 * st1 + rdd2 * st2) * third, (hdd0 + hdd1 + hdd2) * third)
    cx, cy, cz = state[POSITION, 0], state[POSITION, 1], state[POSITION, 2]
    rx0, ry0, rz0 = rho0 * ct0 - cx, rho0 * st0 - cy, h0 - cz
    rx1, ry1, rz1 = rho1 * ct1 - cx, rho1 * st1 - cy, h1 - cz
    rx2, ry2, rz2 = rho2 * ct2 - cx, rho2 * st2 - cy, h2 - cz
    ru0, ru1, ru2 = cy * ct0 - cx * st0, cy * ct1 - cx * st1, cy * ct2 - cx * st2
    tx = ry0 * hd0 - rz0 * rd0 * st0 + ry1 * hd1 - rz1 * rd1 * st1 + ry2 * hd2 - rz2 * rd2 * st2
    ty = rz0 * rd0 * ct0 - rx0 * hd0 + rz1 * rd1 * ct1 - rx1 * hd1 + rz2 * rd2 * ct2 - rx2 * hd2
    tz = rd0 * ru0 + rd1 * ru1 + rd2 * ru2
    ax = (ry0 * hdd0 - rz0 * rdd0 * st0 + ry1 * hdd1 - rz1 * rdd1 * st1 + ry2 * hdd2
          - rz2 * rdd2 * st2)
    ay = (rz0 * rdd0 * ct0 - rx0 * hdd0 + rz1 * rdd1 * ct1 - rx1 * hdd1 + rz2 * rdd2 * ct2
          - rx2 * hdd2)
    az = rdd0 * ru0 + rdd1 * ru1 + rdd2 * ru2
    n = (state[NORMAL, 0], state[NORMAL, 1], state[NORMAL, 2])
    k_rigid = 2.0 / (3.0 * g[PLATFORM_RADIUS] * g[PLATFORM_RADIUS])
    omega = _rigid(k_rigid, n, tx, ty, tz)
    # sum r_i x (omega x (omega x r_i)) = -omega x (S omega), S = sum r_i r_i^T =
    # (3 r^2 / 2)(I - n n^T): that is (3 r^2 / 2)(n . omega)(omega x n), moved right.
    spin = (n[0] * omega[0] + n[1] * omega[1] + n[2] * omega[2]) / k_rigid
    alpha_p = _rigid(k_rigid, n, ax - spin * (omega[1] * n[2] - omega[2] * n[1]),
                     ay - spin * (omega[2] * n[0] - omega[0] * n[2]),
                     az - spin * (omega[0] * n[1] - omega[1] * n[0]))
    per_limb = ((ld0, ld1, ld2), (ldd0, ldd1, ldd2), (pd0, pd1, pd2), (pdd0, pdd1, pdd2),
                (rd0, rd1, rd2), (hd0, hd1, hd2), (rdd0, rdd1, rdd2), (hdd0, hdd1, hdd2),
                c_ddot, omega, alpha_p)  # in row order, LEG_RATES to ANGULAR_ACCELERATION
    for row in range(MOTION_ROWS):
        for j in range(3):
            motion[row, j] = per_limb[row][j]


@kernel
def _rigid(k: float, n: Vec, x: float, y: float, z: float) -> Vec:
    """
    Solve sum_i r_i x (omega x r_i) = (x, y, z) for omega (or alpha).

    For three points at 120 deg on a circle of radius r with normal n, the matrix is
    sum(|r_i|^2 I - r_i r_i^T) = (3 r^2 / 2)(I + n n^T), whose inverse is
    k (I - n n^T / 2) with k = 2 / (3 r^2).
    """
    along = 0.5 * (n[0] * x + n[1] * y + n[2] * z)
    return (k * (x - along * n[0]), k * (y - along * n[1]), k * (z - along * n[2]))


@kernel
def _platform_inertia(g: FloatArray, rotation: FloatArray, motion: FloatArray) -> Wrench:
    """Return the platform's inertia wrench in base axes with its moment about c."""
    i00, i01, i02 = g[PLATFORM_INERTIA], g[PLATFORM_INERTIA + 1], g[PLATFORM_INERTIA + 2]
    i10, i11, i12 = g[PLATFORM_INERTIA + 3], g[PLATFORM_INERTIA + 4], g[PLATFORM_INERTIA + 5]
    i20, i21, i22 = g[PLATFORM_INERTIA + 6], g[PLATFORM_INERTIA + 7], g[PLATFORM_INERTIA + 8]
    # The tensor is in platform axes: omega and alpha go there (R^T) and the moment back.
    r00, r01, r02 = rotation[0, 0], rotation[0, 1], rotation[0, 2]
    r10, r11, r12 = rotation[1, 0], rotation[1, 1], rotation[1, 2]
    r20, r21, r22 = rotation[2, 0], rotation[2, 1], rotation[2, 2]
    wx, wy, wz = (motion[ANGULAR_VELOCITY, 0], motion[ANGULAR_VELOCITY, 1],
                  motion[ANGULAR_VELOCITY, 2])
    ax, ay, az = (motion[ANGULAR_ACCELERATION, 0], motion[ANGULAR_ACCELERATION, 1],
                  motion[ANGULAR_ACCELERATION, 2])
    bwx, bwy = r00 * wx + r10 * wy + r20 * wz, r01 * wx + r11 * wy + r21 * wz
    bwz = r02 * wx + r12 * wy + r22 * wz
    bax, bay = r00 * ax + r10 * ay + r20 * az, r01 * ax + r11 * ay + r21 * az
    baz = r02 * ax + r12 * ay + r22 * az
    jx = i00 * bwx + i01 * bwy + i02 * bwz  # I omega
    jy = i10 * bwx + i11 * bwy + i12 * bwz
    jz = i20 * bwx + i21 * bwy + i22 * bwz
    mx = -(i00 * bax + i01 * bay + i02 * baz) - (bwy * jz - bwz * jy)
    my = -(i10 * bax + i11 * bay + i12 * baz) - (bwz * jx - bwx * jz)
    mz = -(i20 * bax + i21 * bay + i22 * baz) - (bwx * jy - bwy * jx)
    moment_x = r00 * mx + r01 * my + r02 * mz
    moment_y = r10 * mx + r11 * my + r12 * mz
    moment_z = r20 * mx + r21 * my + r22 * mz
    gx, gy, gz = (motion[PLATFORM_ACCELERATION, 0], motion[PLATFORM_ACCELERATION, 1],
                  motion[PLATFORM_ACCELERATION, 2])
    mass = g[PLATFORM_MASS]
    px, py, pz = g[PLATFORM_MASS_CENTRE], g[PLATFORM_MASS_CENTRE + 1], g[PLATFORM_MASS_CENTRE + 2]
    ox, oy, oz = (r00 * px + r01 * py + r02 * pz, r10 * px + r11 * py + r12 * pz,
                  r20 * px + r21 * py + r22 * pz)
    # a_G = a_c + alpha x o + omega x (omega x o)
    vx, vy, vz = wy * oz - wz * oy, wz * ox - wx * oz, wx * oy - wy * ox
    fx = -mass * (gx + ay * oz - az * oy + wy * vz - wz * vy)
    fy = -mass * (gy + az * ox - ax * oz + wz * vx - wx * vz)
    fz = -mass * (gz + ax * oy - ay * ox + wx * vy - wy * vx)
    return (fx, fy, fz, moment_x + oy * fz - oz * fy, moment_y + oz * fx - ox * fz,
            moment_z + ox * fy - oy * fx)


@kernel
def _link_inertia(mass: float, centre: Vec, first_column: Vec, psi_dot: float,
                  psi_ddot: float, slide: Vec) -> Wrench:
    """
    One link's inertia wrench in leg axes about A_i.

    ``slide`` is (L, L_dot, L_ddot) for link t, which rides at a_i and slides along
    w, and zeros for link s.
    """
    ru, rv, rw = centre
    i_uu, i_vu, i_wu = first_column
    length, rate, acceleration = slide
    spin = psi_dot * psi_dot
    av, aw = -psi_ddot * rw - spin * rv, psi_ddot * rv - spin * rw
    # From A_i: a_i is L along w (Coriolis and the leg's own acceleration with it).
    rw = rw + length
    av = av - psi_ddot * length - 2.0 * psi_dot * rate
    aw = aw - spin * length + acceleration
    fv, fw = -mass * av, -mass * aw
    # About the mass centre, then about A_i: M_A = M_G + rho x F (F_u is zero).
    return (0.0, fv, fw, rv * fw - rw * fv - psi_ddot * i_uu,
            spin * i_wu - psi_ddot * i_vu - ru * fw, ru * fv - psi_ddot * i_wu - spin * i_vu)


@kernel
def inertia_loads(g: FloatArray, state: FloatArray, rotation: FloatArray, motion: FloatArray,
                  platform: FloatArray, links: FloatArray) -> None:
    """
    Add each body's inertia wrench, ``(-m a_G; -(I alpha + omega x I omega))``, to its load.

    In the solver's form (as :func:`~rps_force_monitor.core.loads.applied_loads` fills
    ``platform`` (6,) and ``links`` (2, 3, 6)): the platform's in base axes with its
    moment about c, the links' in their leg axes (u, v, w) with their moments about
    A_i; a massless body's is zero. In leg axes the leg turns about x = u: omega =
    (psi_dot, 0, 0), alpha = (psi_ddot, 0, 0), and a point at rho from A_i
    accelerates by (0, -psi_ddot rho_w - psi_dot^2 rho_v, psi_ddot rho_v - psi_dot^2
    rho_w); link t adds its sliding, (0, -2 psi_dot L_dot, L_ddot) (Coriolis and the
    leg's own acceleration).
    """
    wrench = _platform_inertia(g, rotation, motion)
    for j in range(6):
        platform[j] += wrench[j]
    for link in range(2):  # s, then t
        mass_at = LINK_S_MASS if link == 0 else LINK_T_MASS
        centre_at = LINK_S_CENTRE if link == 0 else LINK_T_CENTRE
        column_at = LINK_S_COLUMN if link == 0 else LINK_T_COLUMN
        for k in range(3):
            slide = (0.0, 0.0, 0.0) if link == 0 else (
                state[LENGTHS, k], motion[LEG_RATES, k], motion[LEG_ACCELERATIONS, k])
            i = 3 * k
            wrench = _link_inertia(
                g[mass_at + k], (g[centre_at + i], g[centre_at + i + 1], g[centre_at + i + 2]),
                (g[column_at + i], g[column_at + i + 1], g[column_at + i + 2]),
                motion[ANGLE_RATES, k], motion[ANGLE_ACCELERATIONS, k], slide)
            for j in range(6):
                links[link, k, j] += wrench[j]
