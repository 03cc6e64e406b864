"""
Position kinematics of the 3-RPS: inverse (tilt -> pose) and forward (leg lengths -> pose).

Each sphere centre a_i moves in the plane through A_i normal to the revolute axis
u_i, so the leg length L_i and the leg angle psi_i, measured from the outward
radial direction n_i towards the base z axis, fix it::

    a_i = A_i + L_i w_i,   w_i = cos(psi_i) n_i + sin(psi_i) z,
    v_i = w_i x u_i = sin(psi_i) n_i - cos(psi_i) z

Forward kinematics closes the platform triangle, ``|a_i - a_j| = |p_i - p_j|``, by
Newton's method on the three leg angles. With the limbs 120 deg apart the
platform has zero torsion (the constraints u_i . a_i = 0 force it; see
:func:`inverse_kinematics`), so its orientation is the rotation that takes the base
z axis to the platform normal by the shortest arc, and c is the centroid of the a_i.

Forward kinematics is a compiled kernel (:mod:`rps_force_monitor.core.compiled`), one
sample at a time, into a state array (``STATE_ROWS``, 3); inverse kinematics is NumPy
over whole arrays, and :class:`Poses` is the array form the API returns.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.geometry import (
    BASE_RADIUS, COS_THETA, FK_MAX_ITERATIONS, FK_TOLERANCE, Geometry, HOME_OFFSET, NORMAL_SIGN,
    SIDE_COS, SIDE_ERROR_SCALE, SIDE_SQUARED, SIN_THETA, WARM_RADIUS, WARM_START_RADIUS)
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.vectors import cross, sub, Vec
from rps_force_monitor.errors import ForwardKinematicsError, UnreachableLengthsError

__all__ = [
    'COLD', 'FIXED', 'GIVEN', 'WARM', 'WARM_START_RADIUS', 'FkStatus', 'LegState', 'Poses',
    'complete_leg_state', 'fk_error', 'forward_kinematics', 'forward_kinematics_single',
    'from_leg', 'inverse_kinematics', 'orientation_of', 'rotation_of', 'to_leg',
]

_MAX_STEP = 0.3  # rad: Newton steps are clipped so a poor start cannot jump assembly modes
# The home guess raises each leg at least this fraction of its length above the base
# plane (sqrt(0.01) = 0.1 rad), so a leg shorter than R - r still starts upwards.
_HOME_MIN_RISE_SQUARED = 0.01

# Where forward kinematics starts (the kernels' ``mode``): from the home assembly
# mode's guess; from the last solutions (extrapolated), then from home; from the given
# leg angles only; or not at all, the given leg angles being the solution.
COLD, WARM, GIVEN, FIXED = 0, 1, 2, 3


class FkStatus(enum.IntEnum):
    """Outcome of forward kinematics for one sample."""

    OK = 0
    NOT_CONVERGED = 1
    OTHER_ASSEMBLY_MODE = 2
    INVALID_LENGTHS = 3


# As plain ints for the kernels.
_OK, _NOT_CONVERGED, _OTHER_ASSEMBLY_MODE, _INVALID_LENGTHS = (int(x) for x in FkStatus)


# The rows of a state array (STATE_ROWS, 3), the kernels' form of a configuration in
# the base frame: limb i's scalars in column i - 1; its sphere centre a_i, leg axis w_i
# and leg normal v_i in row SPHERE + i - 1 (LEG_AXIS, LEG_NORMAL); c and the platform's
# z axis in POSITION and NORMAL.
LENGTHS, LEG_ANGLES, COS_PSI, SIN_PSI = 0, 1, 2, 3
SPHERE, LEG_AXIS, LEG_NORMAL = 4, 7, 10
POSITION, NORMAL = 13, 14
STATE_ROWS = 15


@dataclasses.dataclass(frozen=True, eq=False)
class LegState:
    """One configuration, as arrays: what :func:`forward_kinematics_single` returns."""

    array: FloatArray  # (STATE_ROWS, 3)

    @property
    def lengths(self) -> FloatArray:
        return self.array[LENGTHS]

    @property
    def leg_angles(self) -> FloatArray:
        return self.array[LEG_ANGLES]

    @property
    def sphere_centres(self) -> FloatArray:
        return self.array[SPHERE:SPHERE + 3]

    @property
    def leg_axis(self) -> FloatArray:
        return self.array[LEG_AXIS:LEG_AXIS + 3]

    @property
    def leg_normal(self) -> FloatArray:
        return self.array[LEG_NORMAL:LEG_NORMAL + 3]

    @property
    def position(self) -> FloatArray:
        return self.array[POSITION]

    @property
    def normal(self) -> FloatArray:
        return self.array[NORMAL]

    def orientation_xyzw(self) -> FloatArray:
        """Return the platform's quaternion: the shortest-arc rotation from z to the normal."""
        quaternion = np.empty(4)
        orientation_of(self.array, quaternion)
        return quaternion


@dataclasses.dataclass(frozen=True, eq=False)
class Poses:
    """
    N poses of the mechanism in the base frame, as arrays.

    ``rotation`` is R_base_platform (p_base = position + rotation @ p_platform);
    ``sphere_centres`` a_i, ``leg_axis`` w_i and ``leg_normal`` v_i have one limb a
    row: shape (N, 3, 3). ``orientation_xyzw`` (N, 4) is the rotation's quaternion.
    """

    lengths: FloatArray
    leg_angles: FloatArray
    position: FloatArray
    rotation: FloatArray
    orientation_xyzw: FloatArray
    sphere_centres: FloatArray
    leg_axis: FloatArray
    leg_normal: FloatArray

    def __len__(self) -> int:
        return int(self.lengths.shape[0])


@kernel
def complete_leg_state(g: FloatArray, lengths: FloatArray, psi: FloatArray,
                       state: FloatArray) -> None:
    """Fill ``state`` from lengths and leg angles: sphere centres, leg frames, c, normal."""
    for k in range(3):
        length, c, s = lengths[k], math.cos(psi[k]), math.sin(psi[k])
        ct, st = g[COS_THETA + k], g[SIN_THETA + k]
        rho = g[BASE_RADIUS] + length * c
        state[LENGTHS, k], state[LEG_ANGLES, k] = length, psi[k]
        state[COS_PSI, k], state[SIN_PSI, k] = c, s
        state[SPHERE + k, 0], state[SPHERE + k, 1], state[SPHERE + k, 2] = (
            rho * ct, rho * st, length * s)
        state[LEG_AXIS + k, 0], state[LEG_AXIS + k, 1], state[LEG_AXIS + k, 2] = (
            c * ct, c * st, s)
        state[LEG_NORMAL + k, 0], state[LEG_NORMAL + k, 1], state[LEG_NORMAL + k, 2] = (
            s * ct, s * st, -c)
    for j in range(3):
        state[POSITION, j] = (state[SPHERE, j] + state[SPHERE + 1, j]
                              + state[SPHERE + 2, j]) * (1.0 / 3.0)
    a0 = (state[SPHERE, 0], state[SPHERE, 1], state[SPHERE, 2])
    n = cross(sub((state[SPHERE + 1, 0], state[SPHERE + 1, 1], state[SPHERE + 1, 2]), a0),
              sub((state[SPHERE + 2, 0], state[SPHERE + 2, 1], state[SPHERE + 2, 2]), a0))
    norm_squared = n[0] * n[0] + n[1] * n[1] + n[2] * n[2]
    # Collinear sphere centres have no normal: zero, which no home pose has.
    inv_norm = g[NORMAL_SIGN] / math.sqrt(norm_squared) if norm_squared > 0.0 else 0.0
    for j in range(3):
        state[NORMAL, j] = n[j] * inv_norm


@kernel
def rotation_of(state: FloatArray, rotation: FloatArray) -> None:
    """Fill R_base_platform (3, 3): the shortest-arc rotation from z to the normal."""
    nx, ny, nz = state[NORMAL, 0], state[NORMAL, 1], state[NORMAL, 2]
    k = 1.0 / (1.0 + nz)  # nz > 0 in the home assembly mode
    rotation[0, 0], rotation[0, 1], rotation[0, 2] = 1.0 - k * nx * nx, -k * nx * ny, nx
    rotation[1, 0], rotation[1, 1], rotation[1, 2] = -k * nx * ny, 1.0 - k * ny * ny, ny
    rotation[2, 0], rotation[2, 1], rotation[2, 2] = -nx, -ny, nz


@kernel
def orientation_of(state: FloatArray, quaternion: FloatArray) -> None:
    """Fill the quaternion (x, y, z, w) of :func:`rotation_of`: ``(-n_y, n_x, 0, 1 + n_z)``."""
    nx, ny, nz = state[NORMAL, 0], state[NORMAL, 1], state[NORMAL, 2]
    k = 1.0 / math.sqrt(2.0 * (1.0 + nz))
    quaternion[0], quaternion[1], quaternion[2], quaternion[3] = (
        -ny * k, nx * k, 0.0, (1.0 + nz) * k)


@kernel
def to_leg(g: FloatArray, state: FloatArray, k: int, vector: Vec) -> Vec:
    """Project a base-axes vector on limb ``k``'s leg axes (u, v, w)."""
    ct, st = g[COS_THETA + k], g[SIN_THETA + k]
    cp, sp = state[COS_PSI, k], state[SIN_PSI, k]
    x, y, z = vector
    radial = x * ct + y * st  # along n_i; u = (st, -ct, 0), v = sp n - cp z, w = cp n + sp z
    return (x * st - y * ct, sp * radial - cp * z, cp * radial + sp * z)


@kernel
def from_leg(g: FloatArray, state: FloatArray, k: int, vector: Vec) -> Vec:
    """Return the base-axes vector of limb ``k``'s leg-axes (u, v, w) components."""
    ct, st = g[COS_THETA + k], g[SIN_THETA + k]
    cp, sp = state[COS_PSI, k], state[SIN_PSI, k]
    along_u, along_v, along_w = vector
    radial = along_v * sp + along_w * cp
    return (along_u * st + radial * ct, radial * st - along_u * ct, along_w * sp - along_v * cp)


@kernel
def home_leg_angles(g: FloatArray, lengths: FloatArray, psi: FloatArray) -> None:
    """Cold-start guess: each sphere centre straight above its platform point's radius r."""
    offset = g[HOME_OFFSET]
    for k in range(3):
        length = lengths[k]
        rise = math.sqrt(max(length * length - offset * offset,
                             _HOME_MIN_RISE_SQUARED * length * length))
        psi[k] = math.atan2(rise, offset)


@kernel
def _side(c: float, side_squared: float, radius: float, rho_k: float, rho_j: float,
          h_k: float, h_j: float) -> tuple[float, float, float]:
    """
    Side k's residual f_k = |a_k - a_k+1|^2 - d_k^2 and its Newton terms alpha_k, beta_k.

    ``alpha_k = df_k / dpsi_k`` and ``beta_k = df_k / dpsi_k+1``, from
    ``|a_i - a_j|^2 = rho_i^2 + rho_j^2 - 2 rho_i rho_j cos(theta_j - theta_i)
    + (h_i - h_j)^2`` with radius ``rho = R + L cos psi`` and height ``h = L sin psi``;
    ``c`` is the cosine of the side's angle, ``side_squared`` d_k^2.
    """
    dh = h_k - h_j
    residual = rho_k * rho_k + rho_j * rho_j - 2.0 * c * rho_k * rho_j + dh * dh - side_squared
    alpha = -2.0 * h_k * (rho_k - c * rho_j) + 2.0 * dh * (rho_k - radius)
    beta = -2.0 * h_j * (rho_j - c * rho_k) - 2.0 * dh * (rho_j - radius)
    return residual, alpha, beta


@kernel
def _clip(x: float) -> float:
    return _MAX_STEP if x > _MAX_STEP else -_MAX_STEP if x < -_MAX_STEP else x


@kernel
def close_platform(g: FloatArray, lengths: FloatArray, psi: FloatArray) -> bool:
    """
    Close the platform triangle by Newton's method, from and into leg angles ``psi``.

    Side k involves legs k and k + 1 only, so the Jacobian is cyclic,
    [[a0, b0, 0], [0, a1, b1], [b2, 0, a2]], and Cramer's rule solves it. Steps are
    clipped to 0.3 rad. Returns whether the side-length error fell to
    ``fk_tolerance`` (m): on convergence the step just taken polishes to rounding
    level, so every start ends at the same pose.
    """
    radius = g[BASE_RADIUS]
    l0, l1, l2 = lengths[0], lengths[1], lengths[2]
    p0, p1, p2 = psi[0], psi[1], psi[2]
    converged = False
    for _ in range(int(g[FK_MAX_ITERATIONS]) + 1):
        rho0, rho1, rho2 = (radius + l0 * math.cos(p0), radius + l1 * math.cos(p1),
                            radius + l2 * math.cos(p2))
        h0, h1, h2 = l0 * math.sin(p0), l1 * math.sin(p1), l2 * math.sin(p2)
        f0, a0, b0 = _side(g[SIDE_COS], g[SIDE_SQUARED], radius, rho0, rho1, h0, h1)
        f1, a1, b1 = _side(g[SIDE_COS + 1], g[SIDE_SQUARED + 1], radius, rho1, rho2, h1, h2)
        f2, a2, b2 = _side(g[SIDE_COS + 2], g[SIDE_SQUARED + 2], radius, rho2, rho0, h2, h0)
        det = a0 * a1 * a2 + b0 * b1 * b2
        if not (det != 0.0 and math.isfinite(det)):
            break
        inv_det = 1.0 / det
        p0 += _clip((-a1 * a2 * f0 + b0 * a2 * f1 - b0 * b1 * f2) * inv_det)
        p1 += _clip((-b1 * b2 * f0 - a0 * a2 * f1 + a0 * b1 * f2) * inv_det)
        p2 += _clip((a1 * b2 * f0 - b0 * b2 * f1 - a0 * a1 * f2) * inv_det)
        error = max(abs(f0) * g[SIDE_ERROR_SCALE], abs(f1) * g[SIDE_ERROR_SCALE + 1],
                    abs(f2) * g[SIDE_ERROR_SCALE + 2])
        if error <= g[FK_TOLERANCE]:
            converged = True
            break
    psi[0], psi[1], psi[2] = p0, p1, p2
    return converged


@kernel
def _is_home(state: FloatArray) -> bool:
    """Home assembly mode: every sphere centre above the base, the platform facing up."""
    return (state[SPHERE, 2] > 0.0 and state[SPHERE + 1, 2] > 0.0
            and state[SPHERE + 2, 2] > 0.0 and state[NORMAL, 2] > 0.0)


@kernel
def _warm_start(memory: FloatArray, count: int, radius: float, start: FloatArray) -> None:
    """Start from the last solution, or at a steady rate from the last two extrapolated."""
    steady = count >= 2
    for k in range(3):
        if abs(memory[0, k] - memory[1, k]) >= radius:
            steady = False
    for k in range(3):
        # One Newton iteration closer than the last solution alone.
        start[k] = 2.0 * memory[0, k] - memory[1, k] if steady else memory[0, k]


@kernel
def forward_kinematics(g: FloatArray, lengths: FloatArray, mode: int, memory: FloatArray,
                       count: int, state: FloatArray, work: FloatArray) -> int:
    """
    Forward kinematics of one sample into ``state``; return an :class:`FkStatus` code.

    ``mode`` says where to start (:data:`COLD`, :data:`WARM`, :data:`GIVEN`,
    :data:`FIXED`); ``memory`` (2, 3) holds the last two solutions, ``count`` how
    many of them are set (WARM), or the given leg angles in its first row. A warm
    start counts only if Newton's method ends within ``warm_start_radius`` (rad,
    every leg) of it: from farther away it may have crossed to another of the
    mechanism's assembly modes, several of which have the platform above the base.
    The state of a failed sample is meaningless; ``work`` (6,) is scratch space.
    """
    if not (lengths[0] > 0.0 and lengths[1] > 0.0 and lengths[2] > 0.0):  # NaN fails too
        return _INVALID_LENGTHS
    start, psi = work[:3], work[3:6]  # views: the kernels allocate once per sample
    if mode == FIXED:
        complete_leg_state(g, lengths, memory[0], state)
        return _OK
    warm_first = mode == GIVEN or (mode == WARM and count > 0)
    attempts = 2 if warm_first and mode != GIVEN else 1
    status = _NOT_CONVERGED
    for attempt in range(attempts):
        warm = warm_first and attempt == 0
        if not warm:
            home_leg_angles(g, lengths, start)
        elif mode == GIVEN:
            for k in range(3):
                start[k] = memory[0, k]
        else:
            _warm_start(memory, count, g[WARM_RADIUS], start)
        for k in range(3):  # element by element: a slice copy compiles shape checks
            psi[k] = start[k]
        status = _NOT_CONVERGED
        if not close_platform(g, lengths, psi):
            continue
        if warm and max(abs(psi[0] - start[0]), abs(psi[1] - start[1]),
                        abs(psi[2] - start[2])) > g[WARM_RADIUS]:
            continue  # a jump, not a continuation: start cold
        complete_leg_state(g, lengths, psi, state)
        if _is_home(state):
            return _OK
        status = _OTHER_ASSEMBLY_MODE
    return status


def forward_kinematics_single(geometry: Geometry, lengths: ArrayLike,
                              initial_leg_angles: ArrayLike | None = None, *,
                              cold_start: bool = True) -> LegState:
    """
    Forward kinematics of one sample (lengths (3,)); raises on failure.

    Warm-started from ``initial_leg_angles`` when given, then (unless
    ``cold_start`` is False) from the home assembly mode's guess, as
    :func:`forward_kinematics` does.
    """
    values = np.array(lengths, dtype=float).reshape(3)
    memory = np.zeros((2, 3))
    mode = COLD
    if initial_leg_angles is not None:
        memory[0] = initial_leg_angles
        mode = WARM if cold_start else GIVEN
    state = np.zeros((STATE_ROWS, 3))
    status = forward_kinematics(geometry.kernel, values, mode, memory, 1, state, np.empty(6))
    if status != FkStatus.OK:
        raise fk_error(geometry, lengths, FkStatus(status))
    return LegState(state)


def inverse_kinematics(geometry: Geometry, height: ArrayLike, tilt_azimuth: ArrayLike,
                       tilt: ArrayLike) -> Poses:
    """
    Full poses (N,) from the three degrees of freedom: height z, tilt azimuth phi, tilt.

    The platform normal is (cos phi sin tilt, sin phi sin tilt, cos tilt) and its
    orientation ``Rz(phi) Ry(tilt) Rz(-phi)``: a rotation by the tilt about
    k = (-sin phi, cos phi, 0). Then ``u . R p = -(r/2)(1 - cos tilt) sin(2 (theta -
    phi))``, and with the limbs at theta_0 + k 120 deg the three constraints
    u_i . a_i = 0 hold with zero torsion and the parasitic translation
    ``(x, y) = r/2 (cos tilt - 1) (cos g, sin g)``, ``g = 3 theta_0 - 2 phi``.
    """
    z, phi, beta = (np.atleast_1d(x) for x in np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (height, tilt_azimuth, tilt))))
    r = geometry.config.platform_radius
    cp, sp, cb, sb = np.cos(phi), np.sin(phi), np.cos(beta), np.sin(beta)
    rotation = np.stack((
        np.stack((cb * cp ** 2 + sp ** 2, (cb - 1.0) * cp * sp, sb * cp), axis=-1),
        np.stack(((cb - 1.0) * cp * sp, cb * sp ** 2 + cp ** 2, sb * sp), axis=-1),
        np.stack((-sb * cp, -sb * sp, cb), axis=-1)), axis=-2)
    theta0 = np.arctan2(geometry.sin_theta[0], geometry.cos_theta[0])
    angle = 3.0 * theta0 - 2.0 * phi
    position = np.stack((0.5 * r * (cb - 1.0) * np.cos(angle),
                         0.5 * r * (cb - 1.0) * np.sin(angle), z), axis=-1)
    sphere_centres = position[..., None, :] + geometry.platform_points @ np.swapaxes(
        rotation, -1, -2)
    leg = sphere_centres - geometry.base_joints
    lengths = np.linalg.norm(leg, axis=-1)
    leg_angles = np.arctan2(leg[..., 2], np.sum(leg * geometry.radial, axis=-1))
    c, s = np.cos(leg_angles)[..., None], np.sin(leg_angles)[..., None]
    z_axis = np.array([0.0, 0.0, 1.0])
    half = 0.5 * beta
    quaternion = np.stack((-sp * np.sin(half), cp * np.sin(half), 0.0 * half, np.cos(half)),
                          axis=-1)
    return Poses(lengths=lengths, leg_angles=leg_angles, position=position, rotation=rotation,
                 orientation_xyzw=quaternion, sphere_centres=sphere_centres,
                 leg_axis=c * geometry.radial + s * z_axis,
                 leg_normal=s * geometry.radial - c * z_axis)


def fk_error(geometry: Geometry, lengths: ArrayLike, status: FkStatus) -> ForwardKinematicsError:
    """Build the specific exception for a failed forward-kinematics status."""
    shown = ', '.join(f'{float(x):.6g}' for x in np.asarray(lengths).ravel())
    if status == FkStatus.INVALID_LENGTHS:
        return UnreachableLengthsError(
            f'leg lengths ({shown}) m are not reachable: every length must be finite and > 0')
    if status == FkStatus.OTHER_ASSEMBLY_MODE:
        return ForwardKinematicsError(
            f'leg lengths ({shown}) m: forward kinematics converged to an assembly mode other '
            'than the home one (platform above the base, facing up)')
    return UnreachableLengthsError(
        f'leg lengths ({shown}) m are not reachable: forward kinematics finds no pose of the '
        "home assembly mode with them (Newton's method does not close the platform triangle "
        f'to {geometry.config.fk_tolerance:g} m within {geometry.config.fk_max_iterations} '
        'iterations from the last pose or the home guess)')
