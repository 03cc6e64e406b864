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

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.leg_dynamics import (
    leg_terms, PLATFORM_FRAME, solve_at, WRENCH_COLUMNS)
from rps_force_monitor.core.observer import OBSERVER_RESIDUAL, observer_update, residual_of
from rps_force_monitor.core.results import LEG_ANGLES, SampleStatus
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.core.wrench_estimate import solve_contact

__all__ = ['RESULT_CONDITION', 'RESULT_FLOATS', 'RESULT_RESIDUAL', 'RESULT_UNKNOWNS',
           'RESULT_WRENCH', 'SETTINGS', 'SETTING_COULOMB', 'SETTING_DEADBAND',
           'SETTING_GAIN', 'SETTING_LIMIT', 'SETTING_MOVING', 'SETTING_OFFSETS',
           'SETTING_VISCOUS', 'UNOBSERVABLE', 'effort_step']

# The settings array: effort offsets, Coulomb and viscous friction (3 each), the
# deadband, the observer's gain, the condition limit, 1.0 to add the inertia terms.
SETTING_OFFSETS, SETTING_COULOMB, SETTING_VISCOUS = 0, 3, 6
SETTING_DEADBAND, SETTING_GAIN, SETTING_LIMIT, SETTING_MOVING = 9, 10, 11, 12
SETTINGS = 13
# The results array: the residual r, the wrench W, the model's unknowns x, G B's
# condition number.
RESULT_RESIDUAL, RESULT_WRENCH, RESULT_UNKNOWNS, RESULT_CONDITION = 0, 3, 9, 12
RESULT_FLOATS = 13
# effort_step's status when the pose solved but the contact model is not observable.
UNOBSERVABLE = 100

_OK, _SINGULAR = int(SampleStatus.OK), int(SampleStatus.SINGULAR)


@kernel
def effort_step(g: FloatArray, lengths: FloatArray, mode: int, memory: FloatArray, count: int,
                rates: FloatArray, accelerations: FloatArray, efforts: FloatArray,
                settings: FloatArray, basis: FloatArray, observer: FloatArray,
                observer_stamp: npt.NDArray[np.int64], stamp_ns: int, terms: FloatArray,
                row: FloatArray, out: FloatArray, results: FloatArray,
                scratch: tuple[FloatArray, ...]) -> int:
    """
    Run one cycle from the efforts; return its SampleStatus code, or :data:`UNOBSERVABLE`.

    ``mode``, ``memory``, ``count``: the warm start of forward kinematics (as
    :func:`~rps_force_monitor.core.sample.solve_sample`). ``rates`` and
    ``accelerations`` (3,) of the legs, ``efforts`` (3,) as measured. ``observer`` and
    ``observer_stamp`` hold the observer's state (:func:`observer_update`), advanced when
    the gain is above 0; with gain 0 the direct form uses ``accelerations``. Writes the
    terms (3, TERM_COLUMNS) and the static ``row``; the residual of ``results``
    (:data:`RESULT_FLOATS`,) when the pose solved (OK or SINGULAR), the rest of it when
    the pose is not singular; ``out`` (ROW,), the pose under the estimated wrench, when
    the estimate is observable (the pose's own status then). A pose that did not solve
    leaves the observer alone.
    """
    status = leg_terms(g, lengths, mode, memory, count, rates, terms, row, scratch)
    if status != _OK and status != _SINGULAR:
        return status
    forces = np.empty(3)
    deadband = settings[SETTING_DEADBAND]
    for i in range(3):
        v = rates[i]
        if deadband > 0.0:
            sign = min(1.0, max(-1.0, v / deadband))
        else:
            sign = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        forces[i] = (efforts[i] - settings[SETTING_OFFSETS + i]
                     - settings[SETTING_COULOMB + i] * sign - settings[SETTING_VISCOUS + i] * v)
    residual = results[RESULT_RESIDUAL:RESULT_RESIDUAL + 3]
    gain = settings[SETTING_GAIN]
    if gain > 0.0:
        observer_update(observer, observer_stamp, stamp_ns, terms, forces, rates, gain)
        for i in range(3):
            residual[i] = observer[OBSERVER_RESIDUAL + i]
    else:
        residual_of(terms, forces, accelerations, residual)
    if status == _SINGULAR:  # the residual holds; no estimate near a singularity
        return status
    wrench_map = np.ascontiguousarray(terms[:, WRENCH_COLUMNS])
    condition = solve_contact(wrench_map, residual, basis, settings[SETTING_LIMIT],
                              np.empty((3, 3)), np.empty((3, 3)),
                              results[RESULT_WRENCH:RESULT_WRENCH + 6],
                              results[RESULT_UNKNOWNS:RESULT_UNKNOWNS + 3])
    results[RESULT_CONDITION] = condition
    if not condition <= settings[SETTING_LIMIT]:
        return UNOBSERVABLE
    return solve_at(g, lengths, row[LEG_ANGLES], results[RESULT_WRENCH:RESULT_WRENCH + 6],
                    PLATFORM_FRAME, rates, accelerations, settings[SETTING_MOVING] != 0.0, out,
                    scratch)
