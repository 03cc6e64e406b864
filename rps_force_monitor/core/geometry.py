"""The mechanism's fixed geometry (docs/conventions.md), derived once from its configuration."""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.vectors import Vec
from rps_force_monitor.params.records import MechanismConfig
from rps_force_monitor.params.validation import inertia_matrix

__all__ = ['Geometry', 'LinkInertia']


class LinkInertia(NamedTuple):
    """
    What a link's inertia wrench needs, in its leg axes (u, v, w).

    The leg turns about u only, so of the tensor (about the mass centre) only its
    first column ``I u`` enters: ``I alpha = psi_ddot I u`` and ``omega x I omega =
    psi_dot^2 u x I u``. ``centre`` is the configured mass centre (from A_i for link
    s, from a_i for link t).
    """

    mass: float
    centre: tuple[float, float, float]
    first_column: tuple[float, float, float]


@dataclasses.dataclass(frozen=True, eq=False)
class Geometry:
    """
    Constants of the 3-RPS, limb i at index i - 1, as floats and as arrays.

    ``radial`` n_i = (cos theta_i, sin theta_i, 0); ``revolute_axis`` u_i =
    (sin theta_i, -cos theta_i, 0); ``base_joints`` A_i = R n_i; ``platform_points``
    p_i = r n_i in platform coordinates. Side k of the platform joins limb k and
    limb k + 1 (cyclically): ``side_cos`` cos(theta_k+1 - theta_k), ``side_squared``
    |p_k - p_k+1|^2.
    """

    config: MechanismConfig
    cos_theta: tuple[float, float, float]
    sin_theta: tuple[float, float, float]
    side_cos: tuple[float, float, float]
    side_squared: tuple[float, float, float]
    side_error_scale: tuple[float, float, float]  # 1 / (2 |p_k - p_k+1|): residual -> metres
    normal_sign: float  # sign of ((p2 - p1) x (p3 - p1)) . z: the platform's numbering sense
    radial: FloatArray  # (3, 3)
    revolute_axis: FloatArray  # (3, 3)
    revolute_axes: tuple[Vec, Vec, Vec]  # the same rows as component tuples
    base_joints: FloatArray  # (3, 3)
    platform_points: FloatArray  # (3, 3)
    # Weights (force; zero couple) through each body's mass centre; None for no mass.
    weight_platform: tuple[float, ...] | None
    weight_link_t: tuple[tuple[float, ...] | None, ...]
    weight_link_s: tuple[tuple[float, ...] | None, ...]
    # Inertia (body axes, about the mass centre); None for a body with neither mass
    # nor inertia, whose inertia wrench is zero.
    platform_inertia: tuple[tuple[float, ...], ...] | None
    link_s_inertia: tuple[LinkInertia | None, ...]
    link_t_inertia: tuple[LinkInertia | None, ...]

    @classmethod
    def from_config(cls, config: MechanismConfig) -> Geometry:
        theta = [math.radians(a) for a in config.limb_angles_deg]
        cos_t = tuple(math.cos(t) for t in theta)
        sin_t = tuple(math.sin(t) for t in theta)
        side_cos = tuple(math.cos(theta[(k + 1) % 3] - theta[k]) for k in range(3))
        r = config.platform_radius
        radial = np.array([[c, s, 0.0] for c, s in zip(cos_t, sin_t)])
        p = r * radial
        normal_z = float(np.cross(p[1] - p[0], p[2] - p[0])[2])
        return cls(
            config=config,
            cos_theta=cos_t,  # type: ignore[arg-type]
            sin_theta=sin_t,  # type: ignore[arg-type]
            side_cos=side_cos,  # type: ignore[arg-type]
            side_squared=tuple(2.0 * r * r * (1.0 - c) for c in side_cos),  # type: ignore
            side_error_scale=tuple(0.5 / math.sqrt(2.0 * r * r * (1.0 - c))  # type: ignore
                                   for c in side_cos),
            normal_sign=math.copysign(1.0, normal_z),
            radial=radial,
            revolute_axis=np.array([[s, -c, 0.0] for c, s in zip(cos_t, sin_t)]),
            revolute_axes=tuple((s, -c, 0.0) for c, s in zip(cos_t, sin_t)),  # type: ignore
            base_joints=config.base_radius * radial,
            platform_points=p,
            weight_platform=_weight(config.platform_mass, config.gravity),
            weight_link_t=tuple(_weight(m, config.gravity) for m in config.link_t_mass),
            weight_link_s=tuple(_weight(m, config.gravity) for m in config.link_s_mass),
            platform_inertia=_tensor(config.platform_mass, config.platform_inertia),
            link_s_inertia=tuple(map(_link_inertia, config.link_s_mass,
                                     config.link_s_mass_centre, config.link_s_inertia)),
            link_t_inertia=tuple(map(_link_inertia, config.link_t_mass,
                                     config.link_t_mass_centre, config.link_t_inertia)),
        )


def _weight(mass: float, gravity: tuple[float, float, float]) -> tuple[float, ...] | None:
    return tuple(mass * g for g in gravity) + (0.0, 0.0, 0.0) if mass else None


def _tensor(mass: float, urdf: tuple[float, ...]) -> tuple[tuple[float, ...], ...] | None:
    if not mass and not any(urdf):
        return None
    return tuple(tuple(row) for row in inertia_matrix(urdf))


def _link_inertia(mass: float, centre: tuple[float, float, float],
                  urdf: tuple[float, ...]) -> LinkInertia | None:
    tensor = _tensor(mass, urdf)
    if tensor is None:
        return None
    return LinkInertia(mass, centre, (tensor[0][0], tensor[1][0], tensor[2][0]))
