"""
Worst-case loads over a box of process wrenches, pose by pose (docs/method.md, section 20).

At a fixed pose the statics are linear in the platform wrench: every number of the
kernel's row is ``r(w) = r0 + M (w - w_c)``, with ``r0`` the solve at the box's
centre ``w_c`` with gravity and the payload, and ``M``'s columns the solves of a
weightless copy of the mechanism under unit wrenches. Over the box
``|w_j - w_cj| <= h_j`` an actuator force's worst magnitude is then
``|r0| + sum_j h_j |M_j|``, and a force's or a moment's (a norm, convex in ``w``) is
attained at one of the box's vertices; both are exact. :func:`worst_case_loads` is
the compiled kernel that evaluates the vertices, two at a time (``w`` and its mirror
through the centre), in Gray-code order.

:func:`load_map` runs the whole computation on given poses (height, tilt azimuth,
tilt), in chunks of :data:`CHUNK` poses through the compiled batch that
:meth:`Mechanism.solve_poses` runs (:func:`~rps_force_monitor.core.sample.solve_samples`
at the poses' own leg angles, its rows taken as they are): memory stays bounded
whatever the number of poses. A pose outside
the parametrisation, below the base, beyond the stroke or singular is marked
(:class:`PoseStatus`) and given NaN, never numbers.
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import enum
import math
import time

import numpy as np
from numpy.typing import ArrayLike

from rps_force_monitor.core.compiled import kernel, parallel_kernel, parallel_range
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.core.results import CONDITION, ROW
from rps_force_monitor.core.sample import solve_samples
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.errors import InputError
from rps_force_monitor.monitoring.diagnostics import JOINT_LOADS, LOAD_KEYS
from rps_force_monitor.params.records import MechanismConfig, MonitorConfig

__all__ = ['CHUNK', 'JOINT_NAMES', 'LoadMap', 'PoseStatus', 'load_map', 'pose_grid',
           'ratings_of', 'warm_up', 'worst_case_loads', 'worst_case_loads_by_load']

# Poses solved at once: 7 solves of 63 numbers each, about 60 MB, whatever the grid.
CHUNK = 16384
# The 18 loads, in load_magnitudes' order: three actuator forces, then 15 norms.
JOINT_NAMES = LOAD_KEYS
_BLOCK = 64  # poses a thread of worst_case_loads takes at a time


class PoseStatus(enum.IntEnum):
    """What became of a pose of the map; only OK poses have numbers."""

    OK = 0
    OUTSIDE_PARAMETRISATION = 1  # non-finite, or a tilt outside [0, 90) deg
    BELOW_BASE = 2  # a sphere centre at z <= 0
    BEYOND_STROKE = 3  # a leg length outside leg_length_range
    SINGULAR = 4  # condition number above condition_number_limit (or not finite)


@dataclasses.dataclass(frozen=True, eq=False)
class LoadMap:
    """
    The map of N poses: the arrays ``rps-force-map`` saves, and one for its picture.

    ``poses`` (N, 3) height (m), tilt azimuth (rad), tilt (rad); ``leg_lengths``
    (N, 3); ``worst_load`` and ``worst_fraction`` (N, J) in :data:`JOINT_NAMES`
    order (N, N m; the fraction NaN for an unrated load); ``condition_number`` (N,);
    ``reachable`` (N,) True for the OK poses alone; ``status`` (N,)
    :class:`PoseStatus` codes. Every number of a pose that is not reachable is NaN.
    ``condition_all`` (N,) is the condition number of every pose inverse kinematics
    placed, singular ones included (NaN for the others): the picture's contour of
    ``condition_number_limit`` needs the values beyond it; it is not saved.
    """

    poses: FloatArray
    leg_lengths: FloatArray
    worst_load: FloatArray
    worst_fraction: FloatArray
    condition_number: FloatArray
    reachable: FloatArray
    status: FloatArray
    condition_all: FloatArray
    ratings: FloatArray

    def __len__(self) -> int:
        return int(self.poses.shape[0])


def ratings_of(config: MonitorConfig) -> FloatArray:
    """Return each load's rating, :data:`JOINT_NAMES` order (N or N m; 0 = not rated)."""
    rating_of = dict(JOINT_LOADS)
    return np.array([float(getattr(config, rating_of[key.split('_', 1)[1]]))
                     for key in JOINT_NAMES])


def pose_grid(heights: ArrayLike, tilts: ArrayLike, azimuths: ArrayLike) -> FloatArray:
    """
    Return the grid's poses (Nh Nt Na, 3): height, tilt azimuth, tilt (m, rad, rad).

    Height varies slowest and azimuth fastest: pose ``(ih Nt + it) Na + ia``.
    """
    h, t, a = np.meshgrid(np.asarray(heights, dtype=float), np.asarray(tilts, dtype=float),
                          np.asarray(azimuths, dtype=float), indexing='ij')
    return np.stack((h.ravel(), a.ravel(), t.ravel()), axis=-1)


@kernel
def _worst_actuators(base: FloatArray, directions: FloatArray, i: int, out: FloatArray) -> None:
    """Write pose i's worst |A_j| over the box: |b| + sum of |d| (the triangle inequality)."""
    for a in range(3):
        total = abs(base[i, a])
        for j in range(directions.shape[0]):
            total += abs(directions[j, i, a])
        out[i, a] = total


@kernel
def _worst_norm(base: FloatArray, directions: FloatArray, i: int, start: int) -> float:
    """
    Return max over the signs s of |b + sum_j s_j d_j|, b and d_j 3-vectors of row i.

    b is ``base[i, start:start + 3]``, d_j ``directions[j, i, start:start + 3]``. The
    2^k vertices come in mirror pairs ``b + u`` and ``b - u``: u runs over the 2^(k-1)
    sums with s_0 = +1, one sign flipped from one to the next (Gray code).
    """
    b0, b1, b2 = base[i, start], base[i, start + 1], base[i, start + 2]
    k = directions.shape[0]
    u0 = u1 = u2 = 0.0
    for j in range(k):
        u0 += directions[j, i, start]
        u1 += directions[j, i, start + 1]
        u2 += directions[j, i, start + 2]
    best = 0.0
    negative = 0  # bit j set: s_j = -1
    for t in range(1 << max(k - 1, 0)):
        if t > 0:  # Gray code: flip the sign whose bit is t's lowest set bit, past s_0
            j, rest = 1, t
            while rest & 1 == 0:
                rest >>= 1
                j += 1
            step = 2.0 if (negative >> j) & 1 == 1 else -2.0
            u0 += step * directions[j, i, start]
            u1 += step * directions[j, i, start + 1]
            u2 += step * directions[j, i, start + 2]
            negative ^= 1 << j
        x, y, z = b0 + u0, b1 + u1, b2 + u2
        plus = x * x + y * y + z * z
        x, y, z = b0 - u0, b1 - u1, b2 - u2
        minus = x * x + y * y + z * z
        if plus > best:
            best = plus
        if minus > best:
            best = minus
    return math.sqrt(best)


@kernel
def _worst_of_pose(base: FloatArray, directions: FloatArray, i: int, b: FloatArray,
                   d: FloatArray, u: FloatArray, best: FloatArray, out: FloatArray) -> None:
    """
    Write pose i's 15 worst norms into ``out[i, 3:]``, the 15 loads side by side.

    :func:`_worst_norm`'s arithmetic for all 15 at once, laid out (component, load) in
    ``b``, ``u`` (3, 16) and ``d`` (k, 3, 16) (the 16th lane zero): each step of the
    Gray code is one contiguous update of u, and the norms of a step run over the loads
    in lanes the compiler vectorises.
    """
    k = directions.shape[0]
    for c in range(3):
        for v in range(15):
            b[c, v] = base[i, 3 + 3 * v + c]
            total = 0.0
            for j in range(k):
                x = directions[j, i, 3 + 3 * v + c]
                d[j, c, v] = x
                total += x
            u[c, v] = total
    for v in range(16):
        best[v] = 0.0
    negative = 0
    for t in range(1 << max(k - 1, 0)):
        if t > 0:
            j, rest = 1, t
            while rest & 1 == 0:
                rest >>= 1
                j += 1
            step = 2.0 if (negative >> j) & 1 == 1 else -2.0
            for c in range(3):
                for v in range(16):
                    u[c, v] += step * d[j, c, v]
            negative ^= 1 << j
        for v in range(16):
            x, y, z = b[0, v] + u[0, v], b[1, v] + u[1, v], b[2, v] + u[2, v]
            plus = x * x + y * y + z * z
            x, y, z = b[0, v] - u[0, v], b[1, v] - u[1, v], b[2, v] - u[2, v]
            minus = x * x + y * y + z * z
            larger = plus if plus > minus else minus
            if larger > best[v]:
                best[v] = larger
    for v in range(15):
        out[i, 3 + v] = math.sqrt(best[v])


@parallel_kernel
def worst_case_loads(base: FloatArray, directions: FloatArray, out: FloatArray) -> None:
    """
    Write the 18 worst magnitudes of N poses over a box into ``out`` (N, 18).

    ``base`` (N, 48 or more): each pose's reactions at the box's centre (the kernel
    row's first 48 numbers; a whole row will do); ``directions`` (k, N, same): the
    change along each of the box's
    k half-widths (the response to h_j e_j). Actuator forces: ``|b| + sum_j |d_j|``;
    the 15 forces and moments: the largest norm over the 2^k vertices. Exact both.
    """
    n, k = base.shape[0], directions.shape[0]
    for block in parallel_range((n + _BLOCK - 1) // _BLOCK):
        b, u = np.zeros((3, 16)), np.zeros((3, 16))
        d, best = np.zeros((max(k, 1), 3, 16)), np.zeros(16)
        for i in range(block * _BLOCK, min(n, (block + 1) * _BLOCK)):
            _worst_actuators(base, directions, i, out)
            _worst_of_pose(base, directions, i, b, d, u, best, out)


@parallel_kernel
def worst_case_loads_by_load(base: FloatArray, directions: FloatArray,
                             out: FloatArray) -> None:
    """:func:`worst_case_loads` one load at a time (:func:`_worst_norm`): the reference."""
    n = base.shape[0]
    for block in parallel_range((n + _BLOCK - 1) // _BLOCK):
        for i in range(block * _BLOCK, min(n, (block + 1) * _BLOCK)):
            _worst_actuators(base, directions, i, out)
            for v in range(15):
                out[i, 3 + v] = _worst_norm(base, directions, i, 3 + 3 * v)


def warm_up() -> float:
    """Compile the worst-case kernel (the map's), or load it from the cache; return the seconds."""
    start = time.perf_counter()
    worst_case_loads(np.zeros((1, ROW)), np.zeros((1, 1, ROW)), np.empty((1, len(JOINT_NAMES))))
    return time.perf_counter() - start


def _six(name: str, value: ArrayLike) -> FloatArray:
    array = np.asarray(value, dtype=float)
    if array.shape != (6,) or not np.all(np.isfinite(array)):
        raise InputError(f'`{name}` must be 6 finite numbers, got {np.asarray(value).tolist()}')
    return array


def load_map(config: MechanismConfig, ratings: ArrayLike, poses: ArrayLike, *,
             payload: float = 0.0, wrench_centre: ArrayLike = (0.0,) * 6,
             half_widths: ArrayLike = (0.0,) * 6, chunk: int = CHUNK,
             progress: Callable[[int, int], None] | None = None) -> LoadMap:
    """
    Map the worst case over a wrench box of every load, at every pose of ``poses``.

    ``poses`` (N, 3): height (m), tilt azimuth (rad), tilt (rad). The platform wrench
    ranges over the box ``|w_j - wrench_centre_j| <= half_widths_j`` (base axes,
    force through c, moment about c: N, N m), on top of the configured gravity and
    ``payload`` kg at the platform's mass centre. ``ratings`` (J,) as
    :func:`ratings_of` gives them. ``progress(done, total)`` is called after every
    chunk.
    """
    grid = np.asarray(poses, dtype=float)
    if grid.ndim != 2 or grid.shape[1] != 3:
        raise InputError(f'Expected `poses` to have shape (N, 3), got {grid.shape}.')
    rating = np.asarray(ratings, dtype=float)
    if rating.shape != (len(JOINT_NAMES),):
        raise InputError(f'Expected `ratings` to have shape ({len(JOINT_NAMES)},), got '
                         f'{rating.shape}.')
    centre, widths = _six('wrench_centre', wrench_centre), _six('half_widths', half_widths)
    if np.any(widths < 0.0):
        raise InputError(f'`half_widths` must not be negative, got {widths.tolist()}')
    if not (math.isfinite(payload) and payload >= 0.0):
        raise InputError(f'`payload` must be a finite mass >= 0 kg, got {payload}')
    if chunk < 1:
        raise InputError(f'`chunk` must be at least 1, got {chunk}')
    loaded = Mechanism(config)
    # The box's directions: no gravity, hence no weight of any body or of the payload.
    weightless = Mechanism(dataclasses.replace(config, gravity=(0.0, 0.0, 0.0)))
    # The kernel's inputs, one row shared by every pose: the centre, the payload on the
    # platform (body 0), no motion; and each half-width's wrench h_j e_j.
    centre_row = np.ascontiguousarray(centre[None, :])
    bodies, no_bodies = np.zeros((1, 7, 6)), np.zeros((1, 7, 6))
    bodies[0, 0, :3] = payload * np.asarray(config.gravity)
    no_motion = np.zeros((1, 3))
    units = [width * np.eye(6)[j:j + 1] for j, width in enumerate(widths.tolist())
             if width > 0.0]
    shortest, longest = config.leg_length_range
    limit = config.condition_number_limit

    n, joints = grid.shape[0], len(JOINT_NAMES)
    leg_lengths = np.full((n, 3), np.nan)
    worst = np.full((n, joints), np.nan)
    condition_all = np.full(n, np.nan)
    status = np.zeros(n, dtype=np.int8)
    for start in range(0, n, chunk):
        stop = min(n, start + chunk)
        height, azimuth, tilt = grid[start:stop].T
        inside = (np.isfinite(height) & np.isfinite(azimuth) & np.isfinite(tilt)
                  & (tilt >= 0.0) & (tilt < 0.5 * math.pi))
        codes = np.where(inside, PoseStatus.OK, PoseStatus.OUTSIDE_PARAMETRISATION)
        placed = loaded.inverse_kinematics(np.where(inside, height, 1.0),
                                           np.where(inside, azimuth, 0.0),
                                           np.where(inside, tilt, 0.0))
        above = np.min(placed.sphere_centres[:, :, 2], axis=1) > 0.0
        codes[inside & ~above] = PoseStatus.BELOW_BASE
        lengths = placed.lengths
        within = np.all((lengths >= shortest) & (lengths <= longest), axis=1)
        codes[inside & above & ~within] = PoseStatus.BEYOND_STROKE
        candidates = np.flatnonzero(codes == PoseStatus.OK)
        count = len(candidates)
        if count:
            chosen_lengths = np.ascontiguousarray(lengths[candidates])
            chosen_angles = np.ascontiguousarray(placed.leg_angles[candidates])
            # The batch kernel of Mechanism.solve_poses, at the poses' own leg angles (no
            # forward kinematics), straight into rows: the reactions are their first 48.
            rows, codes_kernel = np.empty((count, ROW)), np.empty(count, dtype=np.int8)
            solve_samples(loaded.geometry.kernel, chosen_lengths, chosen_angles, centre_row,
                          0, bodies, no_motion, no_motion, False, rows, codes_kernel)
            condition = rows[:, CONDITION]
            condition_all[start + candidates] = condition
            regular = condition <= limit  # False for NaN and inf too
            codes[candidates[~regular]] = PoseStatus.SINGULAR
            directions = np.empty((len(units), count, ROW))
            for j, unit in enumerate(units):
                solve_samples(weightless.geometry.kernel, chosen_lengths, chosen_angles, unit,
                              0, no_bodies, no_motion, no_motion, False, directions[j],
                              codes_kernel)
            out = np.empty((count, joints))
            worst_case_loads(rows, directions, out)
            good = start + candidates[regular]
            worst[good] = out[regular]
            leg_lengths[good] = chosen_lengths[regular]
        status[start:stop] = codes
        if progress is not None:
            progress(stop, n)
    reachable = status == PoseStatus.OK
    condition_number = np.where(reachable, condition_all, np.nan)
    fraction = np.divide(worst, rating, out=np.full(worst.shape, np.nan),
                         where=rating > 0.0)
    return LoadMap(poses=grid.copy(), leg_lengths=leg_lengths, worst_load=worst,
                   worst_fraction=fraction, condition_number=condition_number,
                   reachable=reachable, status=status, condition_all=condition_all,
                   ratings=rating)
