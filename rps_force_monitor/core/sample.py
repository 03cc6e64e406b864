"""
One sample from leg lengths to joint reactions, and a batch of them over all the cores.

The whole per-sample path as one compiled kernel: forward kinematics with its warm
start, the stroke, gravity and the applied loads, the motion and inertia terms, the
decoupled solve with its condition number and residual. It writes its numbers into a
row of ``ROW`` floats (laid out in :mod:`rps_force_monitor.core.results`) and returns a
:class:`~rps_force_monitor.core.results.SampleStatus` code; the records and the
exceptions are the Python layer's, :class:`~rps_force_monitor.core.mechanism.Mechanism`.
"""

from __future__ import annotations

import math

import numpy as np

from rps_force_monitor.core.compiled import as_int64, kernel, parallel_kernel, parallel_range
from rps_force_monitor.core.decoupled import solve_reactions, SOLVE_VECTORS
from rps_force_monitor.core.geometry import CONDITION_LIMIT, LONGEST, SHORTEST
from rps_force_monitor.core.kinematics import (
    COLD, FIXED, FkStatus, forward_kinematics, LEG_ANGLES as STATE_LEG_ANGLES,
    NORMAL as STATE_NORMAL, orientation_of, POSITION as STATE_POSITION, rotation_of,
    STATE_ROWS, WARM)
from rps_force_monitor.core.loads import applied_loads
from rps_force_monitor.core.motion import inertia_loads, leg_motion, MOTION_ROWS
from rps_force_monitor.core.results import (
    CONDITION, LEG_ANGLES, NORMAL, ORIENTATION, POSITION, RESIDUAL, SampleStatus)
from rps_force_monitor.core.screws import FloatArray

__all__ = ['IN_ACCELERATIONS', 'IN_BODIES', 'IN_LENGTHS', 'IN_RATES', 'IN_WRENCH', 'INPUTS',
           'SCRATCH_FLOATS', 'all_finite', 'new_scratch', 'scratch_views', 'solve_one',
           'solve_sample', 'solve_samples']

# The packed inputs of solve_one: lengths, platform wrench, rates, accelerations, and the
# body wrenches (7, 6) row by row.
IN_LENGTHS = slice(0, 3)
IN_WRENCH = slice(3, 9)
IN_RATES = slice(9, 12)
IN_ACCELERATIONS = slice(12, 15)
IN_BODIES = slice(15, 57)
INPUTS = 57

_CHUNK = 256  # samples solved one after another by a thread of solve_samples

_OK, _NON_FINITE, _UNREACHABLE, _OTHER_MODE, _SINGULAR, _BEYOND_STROKE = (
    int(SampleStatus.OK), int(SampleStatus.NON_FINITE_INPUT), int(SampleStatus.UNREACHABLE),
    int(SampleStatus.OTHER_ASSEMBLY_MODE), int(SampleStatus.SINGULAR),
    int(SampleStatus.BEYOND_STROKE))
_FK_OK, _FK_OTHER_MODE = int(FkStatus.OK), int(FkStatus.OTHER_ASSEMBLY_MODE)


@kernel
def all_finite(values: FloatArray) -> bool:
    """Return whether every element of ``values`` is finite."""
    for x in values.flat:  # no view, unlike ravel
        if not math.isfinite(x):
            return False
    return True


@kernel
def new_scratch() -> tuple[FloatArray, ...]:
    """
    Allocate the scratch space of one sample, an array for each thing the kernels fill.

    Separate arrays rather than views of one: every view a kernel makes costs a
    reference count and a reshape, about a tenth of a sample in all. In order:
    forward kinematics' (6,), the state, the rotation, the platform's and the links'
    loads, the motion, and :func:`~rps_force_monitor.core.decoupled.solve_reactions`'.
    """
    return (np.empty(6), np.empty((STATE_ROWS, 3)), np.empty((3, 3)), np.empty(6),
            np.empty((2, 3, 6)), np.empty((MOTION_ROWS, 3)), np.empty((6, 6)),
            np.empty((6, 6)), np.empty((SOLVE_VECTORS, 6)))


# The same scratch as views of one flat array of SCRATCH_FLOATS (scratch_views), for a
# caller that keeps its work in one array: a view costs a fifth of an allocation.
_SCRATCH_SIZES = (6, 3 * STATE_ROWS, 9, 6, 36, 3 * MOTION_ROWS, 36, 36, 6 * SOLVE_VECTORS)
SCRATCH_FLOATS = sum(_SCRATCH_SIZES)
_SCRATCH_STARTS = tuple(sum(_SCRATCH_SIZES[:k]) for k in range(len(_SCRATCH_SIZES)))


@kernel
def scratch_views(array: FloatArray) -> tuple[FloatArray, ...]:
    """Return :func:`new_scratch`'s arrays cut from ``array`` (:data:`SCRATCH_FLOATS`,)."""
    s = _SCRATCH_STARTS
    return (array[s[0]:s[0] + 6], array[s[1]:s[1] + 3 * STATE_ROWS].reshape(STATE_ROWS, 3),
            array[s[2]:s[2] + 9].reshape(3, 3), array[s[3]:s[3] + 6],
            array[s[4]:s[4] + 36].reshape(2, 3, 6),
            array[s[5]:s[5] + 3 * MOTION_ROWS].reshape(MOTION_ROWS, 3),
            array[s[6]:s[6] + 36].reshape(6, 6), array[s[7]:s[7] + 36].reshape(6, 6),
            array[s[8]:s[8] + 6 * SOLVE_VECTORS].reshape(SOLVE_VECTORS, 6))


@kernel
def solve_sample(g: FloatArray, lengths: FloatArray, mode: int, memory: FloatArray,
                 count: int, wrench: FloatArray, frame: int, bodies: FloatArray,
                 rates: FloatArray, accelerations: FloatArray, moving: bool,
                 out: FloatArray, scratch: tuple[FloatArray, ...]) -> int:
    """
    Solve one sample into ``out`` (:data:`ROW`,); return its SampleStatus code.

    ``g`` is the geometry vector; ``lengths`` (3,); ``mode``, ``memory`` (2, 3) and
    ``count`` as :func:`~rps_force_monitor.core.kinematics.forward_kinematics` takes
    them (in WARM mode a solved pose, singular or not, becomes the last solution in
    ``memory``); ``wrench`` (6,) the platform wrench in frame ``frame`` (an index of
    PLATFORM_WRENCH_FRAMES); ``bodies`` (7, 6) the body wrenches; with ``moving``,
    ``rates`` and ``accelerations`` (3,) of the legs add the inertia terms. The
    checks come in the order the statuses are reported: non-finite input, the stroke
    (not for FIXED leg angles: a length far outside it, 1e9 m or -0.1 m, is beyond the
    stroke rather than unreachable), forward kinematics, the condition number.
    ``out`` is written in full for a solved or singular sample only. ``scratch`` is
    :func:`new_scratch`'s.
    """
    if not (all_finite(lengths) and all_finite(wrench) and all_finite(bodies)
            and (not moving or (all_finite(rates) and all_finite(accelerations)))):
        return _NON_FINITE
    for k in range(3):  # given leg angles are a pose given, as it is
        if mode != FIXED and not g[SHORTEST] <= lengths[k] <= g[LONGEST]:
            return _BEYOND_STROKE
    fk_work, state, rotation, platform, links, motion, matrix, inverse, vectors = scratch
    fk_status = forward_kinematics(g, lengths, mode, memory, count, state, fk_work)
    if fk_status != _FK_OK:
        return _OTHER_MODE if fk_status == _FK_OTHER_MODE else _UNREACHABLE
    rotation_of(state, rotation)
    applied_loads(g, state, rotation, wrench, frame, bodies, platform, links)
    if moving:  # d'Alembert: the inertia wrenches are loads like any other
        leg_motion(g, state, rates, accelerations, motion)
        inertia_loads(g, state, rotation, motion, platform, links)
    condition, residual = solve_reactions(g, state, platform, links, out, matrix, inverse,
                                          vectors)
    orientation_of(state, out[ORIENTATION])
    for j in range(3):
        out[POSITION.start + j] = state[STATE_POSITION, j]
        out[LEG_ANGLES.start + j] = state[STATE_LEG_ANGLES, j]
        out[NORMAL.start + j] = state[STATE_NORMAL, j]
    out[CONDITION] = condition
    out[RESIDUAL] = residual
    if mode == WARM:
        for j in range(3):
            memory[1, j] = memory[0, j]
            memory[0, j] = state[STATE_LEG_ANGLES, j]
    return _OK if condition <= g[CONDITION_LIMIT] else _SINGULAR


@kernel
def solve_one(g: FloatArray, inputs: FloatArray, mode: int, memory: FloatArray, count: int,
              frame: int, moving: bool, out: FloatArray) -> int:
    """
    Solve one sample whose inputs are packed into one array (:data:`INPUTS`,).

    The single-sample entry point: one array to type at the call instead of five.
    """
    return solve_sample(g, inputs[IN_LENGTHS], mode, memory, count, inputs[IN_WRENCH], frame,
                        inputs[IN_BODIES].reshape(7, 6), inputs[IN_RATES],
                        inputs[IN_ACCELERATIONS], moving, out, new_scratch())


@parallel_kernel
def solve_samples(g: FloatArray, lengths: FloatArray, leg_angles: FloatArray,
                  wrenches: FloatArray, frame: int, bodies: FloatArray, rates: FloatArray,
                  accelerations: FloatArray, moving: bool, out: FloatArray,
                  status: FloatArray) -> None:
    """
    Solve N samples in parallel, each from the home assembly mode (or ``leg_angles``).

    ``lengths`` (N, 3); ``leg_angles`` (N, 3) to solve at given leg angles (no forward
    kinematics), else (0, 3). ``wrenches`` (N or 1, 6), ``bodies`` (N or 1, 7, 6),
    ``rates`` and ``accelerations`` (N or 1, 3): one row is shared by every sample.
    Writes ``out`` (N, :data:`ROW`) and ``status`` (N,); a sample that did not solve
    has NaN numbers, a singular one its numbers and condition number.
    """
    n = lengths.shape[0]
    fixed = leg_angles.shape[0] == n
    mode = FIXED if fixed else COLD
    # Row i of an input, or its only row for all: i times 1 or 0.
    each_wrench, each_body = int(wrenches.shape[0] > 1), int(bodies.shape[0] > 1)
    each_rate, each_acceleration = int(rates.shape[0] > 1), int(accelerations.shape[0] > 1)
    # Chunks of samples, each with its own scratch space: an allocation per sample
    # costs about a tenth of the sample's arithmetic.
    for chunk in parallel_range((n + _CHUNK - 1) // _CHUNK):
        scratch = new_scratch()
        memory = np.zeros((2, 3))
        for i in range(chunk * _CHUNK, min(n, (chunk + 1) * _CHUNK)):
            if fixed:
                for j in range(3):
                    memory[0, j] = leg_angles[i, j]
            code = solve_sample(g, lengths[i], mode, memory, as_int64(0),
                                wrenches[i * each_wrench], frame, bodies[i * each_body],
                                rates[i * each_rate], accelerations[i * each_acceleration],
                                moving, out[i], scratch)
            status[i] = code
            if code != _OK and code != _SINGULAR:
                out[i, :] = math.nan
