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

The internal :class:`LegState` holds components that are floats (one sample) or
(N,) arrays (a batch), see :mod:`rps_force_monitor.core.vectors`; :class:`Poses` is the
array form the API returns.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import enum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.geometry import Geometry
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.vectors import ARRAY, Backend, cross, FLOAT, pack, Scalar, Vec
from rps_force_monitor.errors import ForwardKinematicsError, UnreachableLengthsError

__all__ = [
    'FkStatus',
    'LegState',
    'Poses',
    'forward_kinematics',
    'forward_kinematics_single',
    'inverse_kinematics',
    'leg_state_from_poses',
]

_MAX_STEP = 0.3  # rad: Newton steps are clipped so a poor start cannot jump assembly modes
# rad: how far a warm-started solution may move from its start and still count as the
# continuation of the previous pose; a 1 kHz cycle moves a leg far less.
WARM_START_RADIUS = 0.05
# The home guess raises each leg at least this fraction of its length above the base
# plane (sqrt(0.01) = 0.1 rad), so a leg shorter than R - r still starts upwards.
_HOME_MIN_RISE_SQUARED = 0.01


class FkStatus(enum.IntEnum):
    """Outcome of forward kinematics for one sample."""

    OK = 0
    NOT_CONVERGED = 1
    OTHER_ASSEMBLY_MODE = 2
    INVALID_LENGTHS = 3


@dataclasses.dataclass(eq=False, slots=True)  # not frozen: built every cycle
class LegState:
    """
    A solved configuration in component form: lists over the three limbs.

    ``normal`` is the platform z axis in base axes; ``position`` the platform
    centre c; everything in the base frame.
    """

    backend: Backend
    cos_theta: tuple[float, float, float]
    sin_theta: tuple[float, float, float]
    lengths: list[Any]
    leg_angles: list[Any]
    cos_psi: list[Any]
    sin_psi: list[Any]
    sphere_centres: list[Vec]
    leg_axis: list[Vec]
    leg_normal: list[Vec]
    position: Vec
    normal: Vec

    def to_leg(self, limb: int, vector: Any) -> list[Any]:
        """Project a base-axes vector on limb ``limb``'s leg axes (u, v, w)."""
        ct, st = self.cos_theta[limb], self.sin_theta[limb]
        cp, sp = self.cos_psi[limb], self.sin_psi[limb]
        x, y, z = vector
        radial = x * ct + y * st  # along n_i; u = (st, -ct, 0), v = sp n - cp z, w = cp n + sp z
        return [x * st - y * ct, sp * radial - cp * z, cp * radial + sp * z]

    def from_leg(self, limb: int, along_u: Any, along_v: Any, along_w: Any) -> Vec:
        """Return the base-axes vector ``along_u u + along_v v + along_w w`` of one limb."""
        ct, st = self.cos_theta[limb], self.sin_theta[limb]
        cp, sp = self.cos_psi[limb], self.sin_psi[limb]
        radial = along_v * sp + along_w * cp
        return (along_u * st + radial * ct, radial * st - along_u * ct,
                along_w * sp - along_v * cp)

    def rotation(self) -> list[list[Scalar]]:
        """R_base_platform: the shortest-arc rotation from z to ``normal`` (zero torsion)."""
        nx, ny, nz = self.normal
        k = 1.0 / (1.0 + nz)
        return [[1.0 - k * nx * nx, -k * nx * ny, nx],
                [-k * nx * ny, 1.0 - k * ny * ny, ny],
                [-nx, -ny, nz]]

    def orientation_xyzw(self) -> list[Scalar]:
        """Return the quaternion of :meth:`rotation`: ``(-n_y, n_x, 0, 1 + n_z) / |...|``."""
        nx, ny, nz = self.normal
        k = 1.0 / self.backend.sqrt(2.0 * (1.0 + nz))
        return [-ny * k, nx * k, 0.0 * nx, (1.0 + nz) * k]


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


def complete_leg_state(geometry: Geometry, lengths: list[Any], leg_angles: list[Any],
                       backend: Backend) -> LegState:
    """Sphere centres, leg frames, platform centre and normal from lengths and leg angles."""
    radius = geometry.config.base_radius
    cos_psi = [backend.cos(x) for x in leg_angles]
    sin_psi = [backend.sin(x) for x in leg_angles]
    a: list[Vec] = []
    w: list[Vec] = []
    v: list[Vec] = []
    for k in range(3):
        ct, st = geometry.cos_theta[k], geometry.sin_theta[k]
        cp, sp = cos_psi[k], sin_psi[k]
        rho = radius + lengths[k] * cp
        a.append((rho * ct, rho * st, lengths[k] * sp))
        w.append((cp * ct, cp * st, sp))
        v.append((sp * ct, sp * st, -cp))
    position = tuple((a[0][j] + a[1][j] + a[2][j]) * (1.0 / 3.0) for j in range(3))
    e1 = tuple(a[1][j] - a[0][j] for j in range(3))
    e2 = tuple(a[2][j] - a[0][j] for j in range(3))
    n = cross(e1, e2)  # type: ignore[arg-type]
    inv_norm = geometry.normal_sign / backend.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    normal = (n[0] * inv_norm, n[1] * inv_norm, n[2] * inv_norm)
    return LegState(backend=backend, cos_theta=geometry.cos_theta, sin_theta=geometry.sin_theta,
                    lengths=list(lengths), leg_angles=list(leg_angles),
                    cos_psi=cos_psi, sin_psi=sin_psi, sphere_centres=a, leg_axis=w,
                    leg_normal=v, position=position, normal=normal)  # type: ignore[arg-type]


def to_poses(state: LegState) -> Poses:
    """Convert a :class:`LegState` to its array form."""
    b = state.backend
    return Poses(
        lengths=pack(state.lengths, b),
        leg_angles=pack(state.leg_angles, b),
        position=pack(list(state.position), b),
        rotation=pack(state.rotation(), b),
        orientation_xyzw=pack(state.orientation_xyzw(), b),
        sphere_centres=pack([list(x) for x in state.sphere_centres], b),
        leg_axis=pack([list(x) for x in state.leg_axis], b),
        leg_normal=pack([list(x) for x in state.leg_normal], b),
    )


def leg_state_from_poses(geometry: Geometry, poses: Poses) -> LegState:
    """Component form of array poses (from :func:`inverse_kinematics`, say)."""
    lengths = list(np.ascontiguousarray(poses.lengths.T))
    angles = list(np.ascontiguousarray(poses.leg_angles.T))
    return complete_leg_state(geometry, lengths, angles, ARRAY)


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
    state = complete_leg_state(geometry, list(lengths.T), list(leg_angles.T), ARRAY)
    half = 0.5 * beta
    quaternion = np.stack((-sp * np.sin(half), cp * np.sin(half), 0.0 * half, np.cos(half)),
                          axis=-1)
    return Poses(lengths=lengths, leg_angles=leg_angles, position=position, rotation=rotation,
                 orientation_xyzw=quaternion, sphere_centres=sphere_centres,
                 leg_axis=pack([list(x) for x in state.leg_axis], ARRAY),
                 leg_normal=pack([list(x) for x in state.leg_normal], ARRAY))


def home_leg_angles(geometry: Geometry, lengths: list[Any], backend: Backend) -> list[Any]:
    """Cold-start guess: each sphere centre straight above its platform point's radius r."""
    cfg = geometry.config
    offset = cfg.platform_radius - cfg.base_radius
    guesses = []
    for length in lengths:
        rise = backend.sqrt(np.maximum(length * length - offset * offset,
                                       _HOME_MIN_RISE_SQUARED * length * length))
        guess = np.arctan2(rise, offset)
        guesses.append(guess if backend.batched else float(guess))
    return guesses


def closure_terms(geometry: Geometry, lengths: list[Any], leg_angles: list[Any],
                  backend: Backend) -> tuple[list[Any], list[Any], list[Any]]:
    """
    Side residuals f_k = |a_k - a_k+1|^2 - d_k^2 and the Jacobian terms of Newton's method.

    ``alpha_k = df_k / dpsi_k`` and ``beta_k = df_k / dpsi_k+1``, from
    ``|a_i - a_j|^2 = rho_i^2 + rho_j^2 - 2 rho_i rho_j cos(theta_j - theta_i)
    + (h_i - h_j)^2`` with radius ``rho = R + L cos psi`` and height ``h = L sin psi``.
    """
    radius = geometry.config.base_radius
    rho = [radius + lengths[k] * backend.cos(leg_angles[k]) for k in range(3)]
    h = [lengths[k] * backend.sin(leg_angles[k]) for k in range(3)]
    residual, alpha, beta = [], [], []
    for k in range(3):
        j = (k + 1) % 3
        c = geometry.side_cos[k]
        dh = h[k] - h[j]
        residual.append(rho[k] * rho[k] + rho[j] * rho[j] - 2.0 * c * rho[k] * rho[j]
                        + dh * dh - geometry.side_squared[k])
        alpha.append(-2.0 * h[k] * (rho[k] - c * rho[j]) + 2.0 * dh * (rho[k] - radius))
        beta.append(-2.0 * h[j] * (rho[j] - c * rho[k]) - 2.0 * dh * (rho[j] - radius))
    return residual, alpha, beta


def solve_cyclic(alpha: list[Any], beta: list[Any], rhs: list[Any]) -> list[Any]:
    """
    Solve the cyclic system [[a0, b0, 0], [0, a1, b1], [b2, 0, a2]] x = rhs by Cramer's rule.

    The structure of the closure equations: side k involves legs k and k + 1 only.
    """
    a0, a1, a2 = alpha
    b0, b1, b2 = beta
    g0, g1, g2 = rhs
    inv_det = 1.0 / (a0 * a1 * a2 + b0 * b1 * b2)
    return [(a1 * a2 * g0 - b0 * a2 * g1 + b0 * b1 * g2) * inv_det,
            (b1 * b2 * g0 + a0 * a2 * g1 - a0 * b1 * g2) * inv_det,
            (-a1 * b2 * g0 + b0 * b2 * g1 + a0 * a1 * g2) * inv_det]


def newton_step(residual: list[Any], alpha: list[Any], beta: list[Any],
                backend: Backend) -> list[Any]:
    """Return the clipped Newton step on the leg angles for the closure residuals."""
    step = solve_cyclic(alpha, beta, [-f for f in residual])
    return [backend.clip(x, _MAX_STEP) for x in step]


def _closure_error(geometry: Geometry, residual: list[Any]) -> Any:
    """Largest side-length error in metres, ``|f_k| / (2 d_k)`` to first order."""
    e0, e1, e2 = (abs(residual[k]) * geometry.side_error_scale[k] for k in range(3))
    if isinstance(e0, np.ndarray):
        return np.maximum(np.maximum(e0, e1), e2)
    return max(e0, e1, e2)


def _is_home(state: LegState) -> Any:
    """Home assembly mode: every sphere centre above the base, the platform facing up."""
    a = state.sphere_centres
    return (a[0][2] > 0.0) & (a[1][2] > 0.0) & (a[2][2] > 0.0) & (state.normal[2] > 0.0)


def forward_kinematics_single(geometry: Geometry, lengths: FloatArray,
                              initial_leg_angles: Sequence[float] | None = None, *,
                              warm_start_radius: float = WARM_START_RADIUS,
                              cold_start: bool = True) -> LegState:
    """
    Forward kinematics of one sample (lengths (3,)) in floats; raises on failure.

    Warm-started from ``initial_leg_angles`` when given. A warm start counts only
    if Newton's method ends within ``warm_start_radius`` (rad, every leg) of it:
    from farther away it may have crossed to another of the mechanism's assembly
    modes, several of which have the platform above the base. Otherwise, and when
    the warm start fails, it solves from the home assembly mode's guess, as the
    batch does -- unless ``cold_start`` is False: then only the warm start counts.
    """
    values = [float(x) for x in lengths]
    if not all(x > 0.0 for x in values):  # NaN fails this too
        raise fk_error(geometry, lengths, FkStatus.INVALID_LENGTHS)
    starts: list[list[float] | None] = [None] if cold_start or initial_leg_angles is None else []
    if initial_leg_angles is not None:
        starts.insert(0, [float(x) for x in initial_leg_angles])
    status = FkStatus.NOT_CONVERGED
    for start in starts:
        psi = home_leg_angles(geometry, values, FLOAT) if start is None else start
        status = FkStatus.NOT_CONVERGED
        try:
            for _ in range(geometry.config.fk_max_iterations + 1):
                residual, alpha, beta = closure_terms(geometry, values, psi, FLOAT)
                step = newton_step(residual, alpha, beta, FLOAT)
                psi = [psi[k] + step[k] for k in range(3)]
                if _closure_error(geometry, residual) <= geometry.config.fk_tolerance:
                    # Converged: the step just taken polishes to rounding level, so every
                    # start (warm or cold, one sample or a batch) ends at the same pose.
                    status = FkStatus.OK
                    break
        except (ZeroDivisionError, ValueError, OverflowError):
            continue
        if status == FkStatus.OK and start is not None and max(
                abs(psi[k] - start[k]) for k in range(3)) > warm_start_radius:
            status = FkStatus.NOT_CONVERGED  # a jump, not a continuation: start cold
            continue
        if status == FkStatus.OK:
            state = complete_leg_state(geometry, values, psi, FLOAT)
            if _is_home(state):
                return state
            status = FkStatus.OTHER_ASSEMBLY_MODE
    raise fk_error(geometry, lengths, status)


def forward_kinematics(geometry: Geometry, lengths: ArrayLike) -> tuple[LegState, FloatArray]:
    """
    Forward kinematics of N samples (lengths (N, 3)) from the home guess, vectorised.

    Returns the component-form state and an :class:`FkStatus` code (N,) per sample;
    the state of a failed sample is meaningless. Samples leave the Newton loop as
    they converge, so one bad sample does not slow the rest.
    """
    cfg = geometry.config
    lengths = np.asarray(lengths, dtype=float)
    if lengths.ndim != 2 or lengths.shape[1] != 3:
        raise ValueError(f'Expected `lengths` to have shape (N, 3), got {lengths.shape}.')
    n = lengths.shape[0]
    valid = np.all(lengths > 0.0, axis=1)  # NaN fails this too
    safe = np.where(valid[:, None], lengths, 1.0)
    columns = [np.ascontiguousarray(safe[:, k]) for k in range(3)]
    psi = home_leg_angles(geometry, columns, ARRAY)
    converged = np.zeros(n, dtype=bool)
    work = np.flatnonzero(valid)
    work_lengths = [c[work] for c in columns]
    work_psi = [p[work] for p in psi]
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        for _ in range(cfg.fk_max_iterations + 1):
            residual, alpha, beta = closure_terms(geometry, work_lengths, work_psi, ARRAY)
            step = newton_step(residual, alpha, beta, ARRAY)
            work_psi = [work_psi[k] + step[k] for k in range(3)]  # for the done ones: a polish
            done = _closure_error(geometry, residual) <= cfg.fk_tolerance
            if done.any():
                for k in range(3):
                    psi[k][work[done]] = work_psi[k][done]
                converged[work[done]] = True
                keep = ~done
                work = work[keep]
                work_lengths = [x[keep] for x in work_lengths]
                work_psi = [x[keep] for x in work_psi]
            if work.size == 0:
                break
        state = complete_leg_state(geometry, columns, psi, ARRAY)
    status = np.full(n, FkStatus.OK, dtype=np.int8)
    status[~_is_home(state)] = FkStatus.OTHER_ASSEMBLY_MODE
    status[~converged] = FkStatus.NOT_CONVERGED
    status[~valid] = FkStatus.INVALID_LENGTHS
    return state, status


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
        f'leg lengths ({shown}) m are not reachable: the platform triangle does not close '
        f'within {geometry.config.fk_tolerance:g} m after '
        f'{geometry.config.fk_max_iterations} Newton iterations')
