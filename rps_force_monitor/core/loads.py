"""
Loads on the seven moving bodies: applied wrenches and gravity, gathered for the solver.

A load is a wrench ``(force; couple)`` in base axes whose force acts through the
body's reference point (docs/conventions.md): its mass centre, by default the
platform centre c, the middle of link t (a_i - l_t/2 w_i) and the middle of link s
(A_i + l_s/2 w_i). Per d'Alembert (paper, Sec. 3) gravity and inertia are such
loads too.

The solver takes them as :class:`BodyLoads`, every wrench in base axes as six
components: the platform's moment about c, each link's about its limb's A_i.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
import re
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.geometry import Geometry
from rps_force_monitor.core.kinematics import LegState
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.vectors import add, cross, scale, sub, Vec
from rps_force_monitor.errors import InputError

__all__ = ['BODY_NAMES', 'PLATFORM_WRENCH_FRAMES', 'ZERO_WRENCH', 'BodyLoads', 'check_wrenches',
           'gather_loads', 'platform_wrench_in_base']

PLATFORM_WRENCH_FRAMES = ('base_axes_at_c', 'base', 'platform')
BODY_NAMES = ('platform',) + tuple(f'limb{i}_{link}' for i in (1, 2, 3) for link in ('s', 't'))
_LINK_BODY = re.compile(r'^limb([123])_([st])$')
Wrench = tuple[Any, Any, Any, Any, Any, Any]
ZERO_WRENCH: Wrench = (0.0,) * 6  # type: ignore[assignment]


@dataclasses.dataclass(eq=False, slots=True)  # not frozen: built every cycle
class BodyLoads:
    """
    Total known wrench on each moving body: base axes, six components each.

    ``platform`` has its moment about the platform centre c; ``link_t[i]`` and
    ``link_s[i]`` have theirs about limb i's base joint centre A_i. ``link_t_leg`` and
    ``link_s_leg``, when given, are more link loads about A_i in the limb's leg axes
    (u, v, w), the axes the solver works the links in: the inertia terms come so.
    """

    platform: Wrench
    link_t: list[Wrench]
    link_s: list[Wrench]
    link_t_leg: list[Wrench] | None = None
    link_s_leg: list[Wrench] | None = None


def check_wrenches(name: str, value: ArrayLike, count: int | None) -> FloatArray:
    """Check a wrench argument: a float array (6,) or, with ``count``, (count, 6)."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(f'`{name}` must be numbers, got {value!r}') from err
    if count is None:
        expected: tuple[int, ...] = (6,)
    else:
        expected = (count, 6)
        if array.shape == (6,):
            array = np.broadcast_to(array, expected)
    if array.shape != expected:
        raise InputError(f'Expected `{name}` to have shape {"(6,)" if count is None else "(N, 6)"}'
                         f', got {array.shape}.')
    return array


def _offset(state: LegState, limb: int, local: tuple[float, ...]) -> Vec:
    """Turn a point in leg-frame axes (u, v, w) of ``limb`` into base axes."""
    return state.from_leg(limb, local[0], local[1], local[2])


def reference_point_platform(geometry: Geometry, state: LegState) -> Vec:
    """Locate the platform's reference point (its mass centre) in the base frame."""
    pc = geometry.config.platform_mass_centre
    if not any(pc):
        return state.position
    rotation = state.rotation()
    return tuple(state.position[j] + rotation[j][0] * pc[0] + rotation[j][1] * pc[1]
                 + rotation[j][2] * pc[2] for j in range(3))  # type: ignore[return-value]


def _moment_about(wrench: Any, arm: Vec) -> Wrench:
    """Move a wrench's moment to a point ``arm`` behind the force's point of action."""
    force = wrench[:3]
    moment = add(wrench[3:], cross(arm, force))  # type: ignore[arg-type]
    return (force[0], force[1], force[2], moment[0], moment[1], moment[2])


def platform_wrench_in_base(state: LegState, wrench: list[Any], frame: str) -> list[Any]:
    """
    Express a platform wrench in base axes with its moment about c.

    ``frame`` is one of :data:`PLATFORM_WRENCH_FRAMES`: ``base_axes_at_c`` (already
    so), ``base`` (the ROS base frame: base axes, moment about O) or ``platform``
    (the ROS platform frame: platform axes, moment about c).
    """
    if frame == 'base_axes_at_c':
        return wrench
    if frame == 'base':  # m_c = m_O + (O - c) x f
        shift = cross(state.position, wrench[:3])  # type: ignore[arg-type]
        return list(wrench[:3]) + [wrench[3 + j] - shift[j] for j in range(3)]
    if frame == 'platform':
        rotation = state.rotation()
        return [sum(rotation[i][j] * wrench[offset + j] for j in range(3))
                for offset in (0, 3) for i in range(3)]
    raise InputError(f'unknown platform wrench frame {frame!r}: expected one of '
                     f'{", ".join(PLATFORM_WRENCH_FRAMES)}')


def gather_loads(geometry: Geometry, state: LegState, *,
                 platform_wrench: list[Any] | None = None,
                 platform_wrench_frame: str = 'base_axes_at_c',
                 body_wrenches: Mapping[str, list[Any]] | None = None,
                 inertia: tuple[Wrench, list[Wrench], list[Wrench]] | None = None) -> BodyLoads:
    """
    Sum applied wrenches and gravity into the solver's :class:`BodyLoads`.

    ``platform_wrench`` (six components) is read as ``platform_wrench_frame`` says
    (:data:`PLATFORM_WRENCH_FRAMES`); each entry of ``body_wrenches``, keyed by a name
    of :data:`BODY_NAMES`, is in base axes with its force through that body's reference
    point. ``inertia`` adds the wrenches of
    :func:`rps_force_monitor.core.motion.inertia_loads`, already in the solver's form. An
    unloaded link gets the shared :data:`ZERO_WRENCH`, which the solver skips.
    """
    cfg = geometry.config
    # Loads through each body's reference point: gravity, then applied wrenches.
    platform: Any = geometry.weight_platform
    link_t: list[Any] = list(geometry.weight_link_t)
    link_s: list[Any] = list(geometry.weight_link_s)
    for name, wrench in (body_wrenches or {}).items():
        if name == 'platform':
            platform = [x + y for x, y in zip(platform or [0.0] * 6, wrench)]
            continue
        match = _LINK_BODY.match(name)
        if match is None:
            raise InputError(f'unknown body {name!r}: expected one of {", ".join(BODY_NAMES)}')
        links = link_s if match.group(2) == 's' else link_t
        limb = int(match.group(1)) - 1
        links[limb] = [x + y for x, y in zip(links[limb] or [0.0] * 6, wrench)]

    total: Wrench = ZERO_WRENCH
    if platform is not None:
        total = _moment_about(platform, sub(reference_point_platform(geometry, state),
                                            state.position))
    if platform_wrench is not None:
        applied = platform_wrench_in_base(state, platform_wrench, platform_wrench_frame)
        total = tuple(total[j] + applied[j] for j in range(6))  # type: ignore
    loaded_t: list[Wrench] = []
    loaded_s: list[Wrench] = []
    for k in range(3):
        t_wrench, s_wrench = link_t[k], link_s[k]
        # Moments about A_i: link t's point is a_i + offset = A_i + L w + offset.
        loaded_t.append(ZERO_WRENCH if t_wrench is None else _moment_about(t_wrench, add(
            scale(state.lengths[k], state.leg_axis[k]),
            _offset(state, k, cfg.link_t_mass_centre[k]))))
        loaded_s.append(ZERO_WRENCH if s_wrench is None else _moment_about(
            s_wrench, _offset(state, k, cfg.link_s_mass_centre[k])))
    if inertia is None:
        return BodyLoads(platform=total, link_t=loaded_t, link_s=loaded_s)
    return BodyLoads(platform=_sum(total, inertia[0]), link_t=loaded_t, link_s=loaded_s,
                     link_t_leg=inertia[1], link_s_leg=inertia[2])


def _sum(a: Wrench, b: Wrench) -> Wrench:
    if b is ZERO_WRENCH:
        return a
    if a is ZERO_WRENCH:
        return b
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], a[4] + b[4], a[5] + b[5])
