"""The mechanism's fixed geometry (docs/conventions.md), derived once from its configuration."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.params.records import MechanismConfig
from rps_force_monitor.params.validation import inertia_matrix

__all__ = ['GEOMETRY_SIZE', 'Geometry', 'WARM_START_RADIUS']

# rad: how far a warm-started forward-kinematics solution may move from its start and
# still count as the continuation of the previous pose; a 1 kHz cycle moves a leg far less.
WARM_START_RADIUS = 0.05

# The geometry vector the kernels take (nopython code takes no dataclasses, and an array
# is typed at a call in a fraction of a microsecond): where each quantity starts in it.
# Limb i's values are at offset + i - 1 (a 3-vector per limb at offset + 3 (i - 1)); a
# massless body has zero mass and zero tensors, so its terms vanish exactly.
COS_THETA = 0  # 3
SIN_THETA = 3  # 3
SIDE_COS = 6  # 3: cos(theta_k+1 - theta_k)
SIDE_SQUARED = 9  # 3: |p_k - p_k+1|^2
SIDE_ERROR_SCALE = 12  # 3: 1 / (2 |p_k - p_k+1|), residual -> metres
NORMAL_SIGN = 15
BASE_RADIUS = 16
PLATFORM_RADIUS = 17
HOME_OFFSET = 18  # r - R: the home guess puts a_i straight above radius r
FK_TOLERANCE = 19
FK_MAX_ITERATIONS = 20
WARM_RADIUS = 21  # WARM_START_RADIUS
SHORTEST = 22  # leg_length_range
LONGEST = 23
CONDITION_LIMIT = 24
GRAVITY = 25  # 3
PLATFORM_MASS = 28
PLATFORM_MASS_CENTRE = 29  # 3, platform axes, from c
PLATFORM_INERTIA = 32  # 9, row by row, platform axes, about the mass centre
LINK_S_MASS = 41  # 3
LINK_T_MASS = 44  # 3
LINK_S_CENTRE = 47  # 3 x 3, leg axes, from A_i
LINK_T_CENTRE = 56  # 3 x 3, leg axes, from a_i
LINK_S_COLUMN = 65  # 3 x 3, leg axes: I u of each link's tensor
LINK_T_COLUMN = 74  # 3 x 3
GEOMETRY_SIZE = 83


@dataclasses.dataclass(frozen=True, eq=False)
class Geometry:
    """
    Constants of the 3-RPS, limb i at index i - 1, as arrays and as the kernels' vector.

    ``radial`` n_i = (cos theta_i, sin theta_i, 0); ``revolute_axis`` u_i =
    (sin theta_i, -cos theta_i, 0); ``base_joints`` A_i = R n_i; ``platform_points``
    p_i = r n_i in platform coordinates. ``kernel`` is the geometry vector the
    compiled kernels take (the offsets above).
    """

    config: MechanismConfig
    cos_theta: tuple[float, float, float]
    sin_theta: tuple[float, float, float]
    radial: FloatArray  # (3, 3)
    revolute_axis: FloatArray  # (3, 3)
    base_joints: FloatArray  # (3, 3)
    platform_points: FloatArray  # (3, 3)
    kernel: FloatArray  # (GEOMETRY_SIZE,)

    @classmethod
    def from_config(cls, config: MechanismConfig) -> Geometry:
        theta = [math.radians(a) for a in config.limb_angles_deg]
        cos_t = tuple(math.cos(t) for t in theta)
        sin_t = tuple(math.sin(t) for t in theta)
        side_cos = tuple(math.cos(theta[(k + 1) % 3] - theta[k]) for k in range(3))
        radial = np.array([[c, s, 0.0] for c, s in zip(cos_t, sin_t)])
        p = config.platform_radius * radial
        normal_z = float(np.cross(p[1] - p[0], p[2] - p[0])[2])
        return cls(
            config=config,
            cos_theta=cos_t,  # type: ignore[arg-type]
            sin_theta=sin_t,  # type: ignore[arg-type]
            radial=radial,
            revolute_axis=np.array([[s, -c, 0.0] for c, s in zip(cos_t, sin_t)]),
            base_joints=config.base_radius * radial,
            platform_points=p,
            kernel=_kernel_geometry(config, cos_t, sin_t, side_cos, normal_z),
        )


def _kernel_geometry(config: MechanismConfig, cos_t: tuple[float, ...],
                     sin_t: tuple[float, ...], side_cos: tuple[float, ...],
                     normal_z: float) -> FloatArray:
    r = config.platform_radius
    side_squared = [2.0 * r * r * (1.0 - c) for c in side_cos]
    parts: list[tuple[int, Any]] = [
        (COS_THETA, cos_t), (SIN_THETA, sin_t), (SIDE_COS, side_cos),
        (SIDE_SQUARED, side_squared),
        (SIDE_ERROR_SCALE, [0.5 / math.sqrt(d) for d in side_squared]),
        (NORMAL_SIGN, math.copysign(1.0, normal_z)), (BASE_RADIUS, config.base_radius),
        (PLATFORM_RADIUS, r), (HOME_OFFSET, r - config.base_radius),
        (FK_TOLERANCE, config.fk_tolerance), (FK_MAX_ITERATIONS, config.fk_max_iterations),
        (WARM_RADIUS, WARM_START_RADIUS), (SHORTEST, config.leg_length_range[0]),
        (LONGEST, config.leg_length_range[1]),
        (CONDITION_LIMIT, config.condition_number_limit), (GRAVITY, config.gravity),
        (PLATFORM_MASS, config.platform_mass),
        (PLATFORM_MASS_CENTRE, config.platform_mass_centre),
        (PLATFORM_INERTIA, inertia_matrix(config.platform_inertia)),
        (LINK_S_MASS, config.link_s_mass), (LINK_T_MASS, config.link_t_mass),
        (LINK_S_CENTRE, config.link_s_mass_centre), (LINK_T_CENTRE, config.link_t_mass_centre),
        (LINK_S_COLUMN, [_first_column(x) for x in config.link_s_inertia]),
        (LINK_T_COLUMN, [_first_column(x) for x in config.link_t_inertia]),
    ]
    vector = np.full(GEOMETRY_SIZE, np.nan)
    for offset, values in parts:
        flat = np.ravel(np.asarray(values, dtype=float))
        vector[offset:offset + flat.size] = flat
    assert np.all(np.isfinite(vector)), 'a geometry vector offset is wrong'
    return vector


def _first_column(urdf: tuple[float, ...]) -> tuple[float, float, float]:
    tensor = inertia_matrix(urdf)
    return (tensor[0][0], tensor[1][0], tensor[2][0])
