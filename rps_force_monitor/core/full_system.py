"""
The traditional method, kept as the reference: all 42 unknowns in one 42 x 42 solve.

Every joint's reaction is unknown in full (paper, Sec. 3: 3 R x 5 + 3 P x 5 +
3 S x 3 + 3 actuator forces = 42) and the seven moving bodies give 7 x 6 = 42
equilibrium equations, all written in base axes with moments about the origin O.
Nothing of the decoupled method is reused -- not even its load handling: gravity
and the load reference points are computed here again, with arrays.

Unknowns of limb i, 14 each: S force (x, y, z) on link t from the platform; P
forces along u_i, v_i and P couples along u_i, v_i, w_i on link t from link s; the
actuator force along w_i; R forces (x, y, z) and couples along v_i, w_i on link s
from the base.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from rps_force_monitor.core.decoupled import Reactions
from rps_force_monitor.core.geometry import Geometry
from rps_force_monitor.core.kinematics import Poses
from rps_force_monitor.core.screws import cross, FloatArray

__all__ = ['assemble_full_system', 'solve_full_system']

_EYE = np.eye(3)


def _lines(directions: FloatArray, point: FloatArray) -> FloatArray:
    """Build unit forces along ``directions`` (N, k, 3) through ``point`` (N, 3): (N, 6, k)."""
    moments = cross(np.broadcast_to(point[:, None, :], directions.shape), directions)
    return np.swapaxes(np.concatenate((directions, moments), axis=-1), -1, -2)


def _couples(directions: FloatArray) -> FloatArray:
    """Build unit couples along ``directions`` (N, k, 3): (N, 6, k)."""
    return np.swapaxes(np.concatenate((np.zeros_like(directions), directions), axis=-1), -1, -2)


def _known_loads(geometry: Geometry, poses: Poses, platform_wrench: FloatArray | None,
                 body_wrenches: Mapping[str, FloatArray]) -> FloatArray:
    """
    Sum applied loads and gravity of each body as wrenches about O: (N, 7, 6).

    Body order: platform, then limb by limb link t, link s.
    """
    cfg = geometry.config
    n = len(poses)
    g = np.asarray(cfg.gravity)
    frames = np.stack((np.broadcast_to(geometry.revolute_axis, poses.leg_axis.shape),
                       poses.leg_normal, poses.leg_axis), axis=-1)  # columns u, v, w
    points = np.empty((n, 7, 3))
    points[:, 0] = poses.position + poses.rotation @ np.asarray(cfg.platform_mass_centre)
    points[:, 1::2] = poses.sphere_centres + np.einsum(
        'nlij,lj->nli', frames, np.asarray(cfg.link_t_mass_centre))
    points[:, 2::2] = geometry.base_joints + np.einsum(
        'nlij,lj->nli', frames, np.asarray(cfg.link_s_mass_centre))
    wrenches = np.zeros((n, 7, 6))
    masses = [cfg.platform_mass]
    for k in range(3):
        masses += [cfg.link_t_mass[k], cfg.link_s_mass[k]]
    wrenches[..., :3] = np.asarray(masses)[:, None] * g
    for name, wrench in body_wrenches.items():
        if name == 'platform':
            index = 0
        else:
            limb, link = int(name[4]) - 1, name[6]
            index = 1 + 2 * limb + (0 if link == 't' else 1)
        wrenches[:, index] += wrench
    wrenches[..., 3:] += cross(points, wrenches[..., :3])
    if platform_wrench is not None:
        wrenches[:, 0, :3] += platform_wrench[:, :3]
        wrenches[:, 0, 3:] += (platform_wrench[:, 3:]
                               + cross(poses.position, platform_wrench[:, :3]))
    return wrenches


def assemble_full_system(geometry: Geometry, poses: Poses,
                         platform_wrench: FloatArray | None = None,
                         body_wrenches: Mapping[str, FloatArray] | None = None,
                         ) -> tuple[FloatArray, FloatArray]:
    """Assemble the equilibrium equations ``M x = b`` of the seven bodies: (N, 42, 42), (N, 42)."""
    n = len(poses)
    matrix = np.zeros((n, 42, 42))
    u = np.broadcast_to(geometry.revolute_axis, poses.leg_axis.shape)
    v, w, a = poses.leg_normal, poses.leg_axis, poses.sphere_centres
    axes = np.broadcast_to(_EYE, (n, 3, 3))
    for k in range(3):
        col = 14 * k
        t_rows = slice(6 + 12 * k, 12 + 12 * k)
        s_rows = slice(12 + 12 * k, 18 + 12 * k)
        base_joint = np.broadcast_to(geometry.base_joints[k], (n, 3))
        leg = np.stack((u[:, k], v[:, k], w[:, k]), axis=1)  # (N, 3, 3) rows u, v, w
        spherical = _lines(axes, a[:, k])
        prismatic = np.concatenate((_lines(leg[:, :2], base_joint), _couples(leg)), axis=-1)
        actuator = _lines(leg[:, 2:], base_joint)
        revolute = np.concatenate((_lines(axes, base_joint), _couples(leg[:, 1:])), axis=-1)
        matrix[:, 0:6, col:col + 3] = -spherical
        matrix[:, t_rows, col:col + 3] = spherical
        matrix[:, t_rows, col + 3:col + 8] = prismatic
        matrix[:, t_rows, col + 8:col + 9] = actuator
        matrix[:, s_rows, col + 3:col + 8] = -prismatic
        matrix[:, s_rows, col + 8:col + 9] = -actuator
        matrix[:, s_rows, col + 9:col + 14] = revolute
    loads = _known_loads(geometry, poses, platform_wrench, body_wrenches or {})
    return matrix, -loads.reshape(n, 42)


def solve_full_system(geometry: Geometry, poses: Poses,
                      platform_wrench: FloatArray | None = None,
                      body_wrenches: Mapping[str, FloatArray] | None = None) -> Reactions:
    """
    Solve the 42 x 42 system and report it in docs/conventions.md's frames.

    ``platform_wrench`` (N, 6) acts through c, ``body_wrenches`` (N, 6) through each
    body's reference point, all in base axes. ``residual`` is ``max |M x - b|``;
    ``condition_number`` is NaN: the reference has no main-pair system.
    """
    matrix, rhs = assemble_full_system(geometry, poses, platform_wrench, body_wrenches)
    x = np.linalg.solve(matrix, rhs[..., None])[..., 0]
    residual = np.abs((matrix @ x[..., None])[..., 0] - rhs).max(axis=-1)
    x = x.reshape(-1, 3, 14)
    u = np.broadcast_to(geometry.revolute_axis, poses.leg_axis.shape)
    frames = np.stack((u, poses.leg_normal, poses.leg_axis), axis=-2)  # rows u, v, w

    def to_leg(vectors: FloatArray) -> FloatArray:
        return (frames @ vectors[..., None])[..., 0]

    spherical = to_leg(x[..., 0:3])
    # P: forces through A_i, so their moments about A_i vanish; couples as they are.
    prismatic = np.concatenate((x[..., 3:5], np.zeros_like(x[..., :1]), x[..., 5:8]), axis=-1)
    revolute = np.concatenate((to_leg(x[..., 9:12]), np.zeros_like(x[..., :1]), x[..., 12:14]),
                              axis=-1)
    return Reactions(actuator_forces=x[..., 8], spherical=spherical, prismatic=prismatic,
                     revolute=revolute, condition_number=np.full(x.shape[0], np.nan),
                     residual=residual)
