"""
Loads on the seven moving bodies: applied wrenches and gravity, gathered for the solver.

A load is a wrench ``(force; couple)`` in base axes whose force acts through the
body's reference point (docs/conventions.md): its mass centre, by default the
platform centre c, the middle of link t (a_i - l_t/2 w_i) and the middle of link s
(A_i + l_s/2 w_i). Per d'Alembert (paper, Sec. 3) gravity and inertia are such
loads too.

The solver takes them as :func:`applied_loads` returns them: the platform's in base
axes with its moment about c, each link's in its limb's leg axes (u, v, w) with its
moment about A_i, the axes the solver works the links in.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.geometry import (
    GRAVITY, LINK_S_CENTRE, LINK_S_MASS, LINK_T_CENTRE, LINK_T_MASS, PLATFORM_MASS,
    PLATFORM_MASS_CENTRE)
from rps_force_monitor.core.kinematics import LENGTHS, POSITION, to_leg
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.vectors import add, cross, sub, Vec
from rps_force_monitor.errors import InputError

__all__ = ['BODY_NAMES', 'PLATFORM_WRENCH_FRAMES', 'applied_loads', 'check_wrenches']

# How a platform wrench is given (the kernels take the index): base axes with the
# moment about c; the ROS base frame (moment about O); the ROS platform frame.
PLATFORM_WRENCH_FRAMES = ('base_axes_at_c', 'base', 'platform')
# The rows of a body-wrench array (7, 6): limb i's link s at 2 i - 1, link t at 2 i.
BODY_NAMES = ('platform',) + tuple(f'limb{i}_{link}' for i in (1, 2, 3) for link in ('s', 't'))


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


@kernel
def _vector(array: FloatArray, start: int) -> Vec:
    return (array[start], array[start + 1], array[start + 2])


@kernel
def applied_loads(g: FloatArray, state: FloatArray, rotation: FloatArray, wrench: FloatArray,
                  frame: int, bodies: FloatArray, platform: FloatArray,
                  links: FloatArray) -> None:
    """
    Sum the applied wrenches and gravity on every body, in the solver's form.

    ``wrench`` (6,) is the platform wrench, read as ``PLATFORM_WRENCH_FRAMES[frame]``
    says; ``bodies`` (7, 6) the wrenches on the bodies of :data:`BODY_NAMES`, each in
    base axes with its force through the body's mass centre. Fills ``platform`` (6,)
    with the platform's load (base axes, moment about c) and ``links`` (2, 3, 6) with
    those of the links s and the links t, limb by limb (leg axes, moment about A_i).
    """
    mass = g[PLATFORM_MASS]
    body = bodies[0]
    force = (mass * g[GRAVITY] + body[0], mass * g[GRAVITY + 1] + body[1],
             mass * g[GRAVITY + 2] + body[2])
    centre = (g[PLATFORM_MASS_CENTRE], g[PLATFORM_MASS_CENTRE + 1], g[PLATFORM_MASS_CENTRE + 2])
    arm = (rotation[0, 0] * centre[0] + rotation[0, 1] * centre[1] + rotation[0, 2] * centre[2],
           rotation[1, 0] * centre[0] + rotation[1, 1] * centre[1] + rotation[1, 2] * centre[2],
           rotation[2, 0] * centre[0] + rotation[2, 1] * centre[1] + rotation[2, 2] * centre[2])
    moment = add((body[3], body[4], body[5]), cross(arm, force))  # through G, moved to c
    applied_force = (wrench[0], wrench[1], wrench[2])
    applied_moment = (wrench[3], wrench[4], wrench[5])
    if frame == 1:  # the base frame: m_c = m_O + (O - c) x f
        applied_moment = sub(applied_moment, cross(
            (state[POSITION, 0], state[POSITION, 1], state[POSITION, 2]), applied_force))
    elif frame == 2:  # the platform frame: platform axes, about c
        applied_force = _rotated(rotation, applied_force)
        applied_moment = _rotated(rotation, applied_moment)
    for j in range(3):
        platform[j] = force[j] + applied_force[j]
        platform[3 + j] = moment[j] + applied_moment[j]
    for link in range(2):  # s, then t
        for k in range(3):
            body = bodies[1 + 2 * k + link]
            mass = g[LINK_S_MASS + k] if link == 0 else g[LINK_T_MASS + k]
            arm = _vector(g, (LINK_S_CENTRE if link == 0 else LINK_T_CENTRE) + 3 * k)
            if link == 1:  # link t's mass centre is given from a_i = A_i + L w
                arm = (arm[0], arm[1], arm[2] + state[LENGTHS, k])
            force = to_leg(g, state, k, (mass * g[GRAVITY] + body[0],
                                         mass * g[GRAVITY + 1] + body[1],
                                         mass * g[GRAVITY + 2] + body[2]))
            # The cross product is the same in any axes: the moment moves after projection.
            moment = add(to_leg(g, state, k, (body[3], body[4], body[5])), cross(arm, force))
            for j in range(3):
                links[link, k, j] = force[j]
                links[link, k, 3 + j] = moment[j]


@kernel
def _rotated(rotation: FloatArray, v: Vec) -> Vec:
    return (rotation[0, 0] * v[0] + rotation[0, 1] * v[1] + rotation[0, 2] * v[2],
            rotation[1, 0] * v[0] + rotation[1, 1] * v[1] + rotation[1, 2] * v[2],
            rotation[2, 0] * v[0] + rotation[2, 1] * v[1] + rotation[2, 2] * v[2])
