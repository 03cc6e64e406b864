"""
One cycle of the estimate from the drives' efforts, compiled (docs/method.md, section 22).

The terms of the efforts' model at the pose (Eq. E1), the drives' forces less friction
(Eq. E2), the residual (Eq. E3, or the observer's Eq. E5), the estimate of the contact
model (Eq. E6) and the pose solved under it, in one call: the Python around it would
cost ten times the arithmetic. Each step is a kernel of its own module, which the
records-and-arrays functions there call too.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from rps_force_monitor.core.compiled import as_int64, kernel
from rps_force_monitor.core.leg_dynamics import (
    inertia_forces, PLATFORM_FRAME, solve_at, static_pose, wrench_map_at)
from rps_force_monitor.core.observer import (
    OBSERVER_FLOATS, OBSERVER_RESIDUAL, observer_update, secant_acceleration)
from rps_force_monitor.core.results import ROW, SampleStatus
from rps_force_monitor.core.sample import SCRATCH_FLOATS, scratch_views
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.wrench_estimate import solve_contact

__all__ = ['RESULT_CONDITION', 'RESULT_FLOATS', 'RESULT_LENGTHS', 'RESULT_RESIDUAL',
           'RESULT_ROW', 'RESULT_UNKNOWNS', 'RESULT_WRENCH', 'SETTINGS', 'SETTING_COULOMB',
           'SETTING_DEADBAND',
           'SETTING_GAIN', 'SETTING_LIMIT', 'SETTING_MOVING', 'SETTING_OFFSETS',
           'SETTING_VISCOUS', 'UNOBSERVABLE', 'WORK_ACCELERATIONS', 'WORK_BASIS',
           'WORK_EFFORTS', 'WORK_FLOATS', 'WORK_INPUTS', 'WORK_LENGTHS', 'WORK_OBSERVER',
           'WORK_RATES', 'WORK_SETTINGS', 'effort_step']

# The settings: effort offsets, Coulomb and viscous friction (3 each), the deadband,
# the observer's gain, the condition limit, 1.0 to add the inertia terms.
SETTING_OFFSETS, SETTING_COULOMB, SETTING_VISCOUS = 0, 3, 6
SETTING_DEADBAND, SETTING_GAIN, SETTING_LIMIT, SETTING_MOVING = 9, 10, 11, 12
SETTINGS = 13
# The results effort_step writes into an array of the caller's, of RESULT_FLOATS: the
# residual r, the wrench W, the model's unknowns x, G B's condition number, the cycle's
# lengths and the row of the pose solved under the estimate (the records' arrays are
# views of it: one allocation a cycle, no copies).
RESULT_RESIDUAL, RESULT_WRENCH, RESULT_UNKNOWNS, RESULT_CONDITION = 0, 3, 9, 12
RESULT_LENGTHS, RESULT_ROW = 13, 16
RESULT_FLOATS = RESULT_ROW + ROW
# The work array effort_step reads and writes, one array rather than a dozen: each
# argument of a compiled call costs about 0.2 us to pass, more than the residual's
# arithmetic. The cycle's inputs (lengths, rates, accelerations, efforts: 3 each), the
# settings, the contact basis B (6, 3), the observer's state; then the kernel's own
# scratch (the static row,
# the drives' forces, f - g - c, the inertia's share, the secant acceleration, G, G B
# and its inverse, the solve's).
WORK_LENGTHS, WORK_RATES, WORK_ACCELERATIONS, WORK_EFFORTS = 0, 3, 6, 9
WORK_INPUTS = 12
WORK_SETTINGS = WORK_INPUTS
WORK_BASIS = WORK_SETTINGS + SETTINGS
WORK_OBSERVER = WORK_BASIS + 18
_ROW = WORK_OBSERVER + OBSERVER_FLOATS
_FORCES = _ROW + ROW
_LEFT = _FORCES + 3
_INERTIA = _LEFT + 3
_SECANT = _INERTIA + 3
_WRENCH_MAP = _SECANT + 3
_MATRIX = _WRENCH_MAP + 18
_INVERSE = _MATRIX + 9
_SCRATCH = _INVERSE + 9
WORK_FLOATS = _SCRATCH + SCRATCH_FLOATS
# effort_step's status when the pose solved but the contact model is not observable.
UNOBSERVABLE = 100

_OK, _SINGULAR = int(SampleStatus.OK), int(SampleStatus.SINGULAR)


@kernel
def effort_step(g: FloatArray, mode: int, memory: FloatArray, count: int, work: FloatArray,
                observer_stamp: npt.NDArray[np.int64], stamp_ns: int,
                results: FloatArray) -> int:
    """
    Run one cycle from the efforts; return its SampleStatus code, or :data:`UNOBSERVABLE`.

    ``mode``, ``memory``, ``count``: the warm start of forward kinematics (as
    :func:`~rps_force_monitor.core.sample.solve_sample`). ``work`` (:data:`WORK_FLOATS`,)
    holds the cycle's lengths, leg rates and accelerations and measured efforts, the
    settings, the basis and the observer's state (with its last stamp in
    ``observer_stamp``), advanced when the gain is above 0; with gain 0 the direct form
    uses the accelerations. Writes the residual of ``results`` (:data:`RESULT_FLOATS`,)
    when the pose solved (OK or SINGULAR), the estimate when the pose is not singular,
    the lengths and the row of the pose under the estimated wrench when the estimate is
    observable (the pose's own status then). A pose that did not solve leaves the
    observer alone.

    The static solve gives the pose, g and the main-pair inverse; the inertia's share
    of the actuator forces is one more pass through that inverse
    (:func:`~rps_force_monitor.core.leg_dynamics.inertia_forces`): c + M q'' for the
    direct form, c and then M_k times the secant acceleration for the observer. M is
    never formed.
    """
    rates = work[WORK_RATES:WORK_RATES + 3]
    accelerations = work[WORK_ACCELERATIONS:WORK_ACCELERATIONS + 3]
    settings = work[WORK_SETTINGS:WORK_SETTINGS + SETTINGS]
    row = work[_ROW:_ROW + ROW]
    scratch = scratch_views(work[_SCRATCH:_SCRATCH + SCRATCH_FLOATS])
    status = static_pose(g, work[WORK_LENGTHS:WORK_LENGTHS + 3], mode, memory, count, row,
                         scratch)
    if status != _OK and status != _SINGULAR:
        return status
    # f - g (Eqs. E1, E2); inertia: the inertia's share of the actuator forces.
    forces, inertia = work[_FORCES:_FORCES + 3], work[_INERTIA:_INERTIA + 3]
    deadband = settings[SETTING_DEADBAND]
    for i in range(3):  # Eq. E2
        v = rates[i]
        if deadband > 0.0:
            sign = min(1.0, max(-1.0, v / deadband))
        else:
            sign = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        forces[i] = (work[WORK_EFFORTS + i] - settings[SETTING_OFFSETS + i]
                     - settings[SETTING_COULOMB + i] * sign - settings[SETTING_VISCOUS + i] * v
                     - row[i])  # less g
    residual = results[RESULT_RESIDUAL:RESULT_RESIDUAL + 3]
    gain = settings[SETTING_GAIN]
    if gain > 0.0:  # Eq. E5
        observer = work[WORK_OBSERVER:WORK_OBSERVER + OBSERVER_FLOATS]
        left, secant = work[_LEFT:_LEFT + 3], work[_SECANT:_SECANT + 3]
        inertia_forces(g, rates, np.zeros(3), scratch, inertia)  # c
        for i in range(3):
            left[i] = forces[i] - inertia[i]
        dt = secant_acceleration(observer, observer_stamp, stamp_ns, rates, secant)
        if dt > 0.0:
            inertia_forces(g, np.zeros(3), secant, scratch, inertia)  # M_k q''_secant
        observer_update(observer, observer_stamp, stamp_ns, dt, left, inertia, rates, gain)
        for i in range(3):
            residual[i] = observer[OBSERVER_RESIDUAL + i]
    else:  # Eq. E3
        inertia_forces(g, rates, accelerations, scratch, inertia)  # c + M q''
        for i in range(3):
            residual[i] = forces[i] - inertia[i]
    if status == _SINGULAR:  # the residual holds; no estimate near a singularity
        return status
    wrench_map = work[_WRENCH_MAP:_WRENCH_MAP + 18].reshape(3, 6)
    wrench_map_at(g, scratch, wrench_map, as_int64(0))
    condition = solve_contact(wrench_map, residual,
                              work[WORK_BASIS:WORK_BASIS + 18].reshape(6, 3),
                              settings[SETTING_LIMIT],
                              work[_MATRIX:_MATRIX + 9].reshape(3, 3),
                              work[_INVERSE:_INVERSE + 9].reshape(3, 3),
                              results[RESULT_WRENCH:RESULT_WRENCH + 6],
                              results[RESULT_UNKNOWNS:RESULT_UNKNOWNS + 3])
    results[RESULT_CONDITION] = condition
    if not condition <= settings[SETTING_LIMIT]:
        return UNOBSERVABLE
    for i in range(3):
        results[RESULT_LENGTHS + i] = work[WORK_LENGTHS + i]
    return solve_at(g, row, results[RESULT_WRENCH:RESULT_WRENCH + 6], as_int64(PLATFORM_FRAME),
                    rates, accelerations, settings[SETTING_MOVING] != 0.0,
                    results[RESULT_ROW:RESULT_ROW + ROW], scratch)
