"""
The external-force residual of the drives: direct, or by a generalised-momentum observer.

With the drives' forces ``f = e - F(q')`` (efforts less friction) and the terms of
:mod:`~rps_force_monitor.core.leg_dynamics`, the equation of motion in leg coordinates
reads ``f = g + c + M q'' + r``: ``r = G W`` is what the drives spend on the platform
wrench (docs/method.md, section 22). Two ways to get r:

- **direct** (gain 0): ``r = f - g - c - M q''`` (Eq. E3), with the rate estimator's
  accelerations: as good as they are, and as noisy.
- **observer** (gain K > 0): De Luca's generalised-momentum residual,
  ``r = K (p - p_0 - integral(f - g + C^T q' - r) dt)`` with ``p = M q'`` (Eq. E4),
  whose output follows the true r as a first-order lag of time constant 1/K
  (``dr/dt = K (r_true - r)``) and needs no acceleration. With ``C^T q' = M' q' - c``
  the integrand is ``f - g - c + M' q'``; over one step of the cycle the momentum's
  balance with the trapezoid rule and M' by the secant gives the step's mean
  ``r_step = (f_k + f_(k-1))/2 - (M_k + M_(k-1))/2 (q'_k - q'_(k-1)) / dt`` (Eq. E5),
  and the lag held over the step is exact: ``r_k = r_(k-1) + (1 - exp(-K dt))
  (r_step - r_(k-1))``. The observer starts at the first cycle from ``f - g - c`` (the
  legs taken as not accelerating), not from zero, so that a monitor started under a
  load does not take 5/K to see it.

The state is a small array the caller holds (as :func:`scipy.signal.lfilter` carries
``zi``), advanced in place by the compiled :func:`observer_update`; :func:`observe`
is the same on a record, for notebooks and tests.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.leg_dynamics import (
    GRAVITY_COLUMN, LegDynamics, MASS_COLUMNS, VELOCITY_COLUMN)
from rps_force_monitor.core.screws import FloatArray

__all__ = ['OBSERVER_FLOATS', 'OBSERVER_RESIDUAL', 'ObserverState', 'direct_residual', 'observe',
           'observer_update', 'residual_of', 'start_observer']

# The observer's state array: last rates, M (row-major), f - g - c, the residual r and
# whether it has started; its last stamp (ns) is an int64 array of one of its own.
_RATES, _MASS, _LEFT, _RESIDUAL, _STARTED = 0, 3, 12, 15, 18
OBSERVER_FLOATS = 19
OBSERVER_RESIDUAL = _RESIDUAL


class ObserverState(NamedTuple):
    """What the observer keeps from the last cycle (stamp in ns, the rest in N, kg, m/s)."""

    stamp_ns: int
    rates: FloatArray  # q' (3,)
    mass_matrix: FloatArray  # M (3, 3)
    forces: FloatArray  # f - g - c (3,): the drives' force left for M q'' + r
    residual: FloatArray  # r (3,)


@kernel
def residual_of(terms: FloatArray, forces: FloatArray, accelerations: FloatArray,
                residual: FloatArray) -> None:
    """Write r = f - g - c - M q'' (Eq. E3) of a terms array (3, TERM_COLUMNS)."""
    for i in range(3):
        value = forces[i] - terms[i, GRAVITY_COLUMN] - terms[i, VELOCITY_COLUMN]
        for j in range(3):
            value -= terms[i, MASS_COLUMNS.start + j] * accelerations[j]
        residual[i] = value


@kernel
def observer_update(state: FloatArray, last_stamp: npt.NDArray[np.int64], stamp_ns: int,
                    terms: FloatArray, forces: FloatArray, rates: FloatArray,
                    gain: float) -> None:
    """
    Advance the observer's state array to the cycle at ``stamp_ns`` (Eq. E5), in place.

    An unstarted state, or a stamp not after the last one (a repeated or reordered
    message: no step of zero or negative length can be balanced), starts it afresh at
    r = f - g - c. ``last_stamp`` (1,) holds the last cycle's stamp. ``terms`` as
    :func:`~rps_force_monitor.core.leg_dynamics.leg_terms` writes them; the residual is
    ``state[OBSERVER_RESIDUAL:OBSERVER_RESIDUAL + 3]``.
    """
    started = state[_STARTED] != 0.0
    dt = (stamp_ns - last_stamp[0]) * 1e-9 if started else 0.0
    blend = -math.expm1(-gain * dt)
    for i in range(3):
        left = forces[i] - terms[i, GRAVITY_COLUMN] - terms[i, VELOCITY_COLUMN]
        if dt > 0.0:
            inertia = 0.0
            for j in range(3):
                mean_mass = 0.5 * (terms[i, MASS_COLUMNS.start + j] + state[_MASS + 3 * i + j])
                inertia += mean_mass * (rates[j] - state[_RATES + j])
            step = 0.5 * (left + state[_LEFT + i]) - inertia / dt
            state[_RESIDUAL + i] += blend * (step - state[_RESIDUAL + i])
        else:
            state[_RESIDUAL + i] = left
        state[_LEFT + i] = left
    for i in range(3):
        state[_RATES + i] = rates[i]
        for j in range(3):
            state[_MASS + 3 * i + j] = terms[i, MASS_COLUMNS.start + j]
    state[_STARTED] = 1.0
    last_stamp[0] = stamp_ns


def _terms(dynamics: LegDynamics) -> FloatArray:
    terms = np.zeros((3, MASS_COLUMNS.stop))
    terms[:, GRAVITY_COLUMN], terms[:, VELOCITY_COLUMN] = dynamics.gravity, dynamics.velocity
    terms[:, MASS_COLUMNS] = dynamics.mass_matrix
    return terms


def direct_residual(dynamics: LegDynamics, forces: FloatArray,
                    accelerations: FloatArray) -> FloatArray:
    """Return r = f - g - c - M q'' (Eq. E3): ``forces`` f, ``accelerations`` q'' (3,)."""
    residual = np.empty(3)
    residual_of(_terms(dynamics), np.asarray(forces, dtype=float),
                np.asarray(accelerations, dtype=float), residual)
    return residual


def _record(state: FloatArray, stamp_ns: int) -> ObserverState:
    return ObserverState(stamp_ns, state[_RATES:_MASS].copy(),
                         state[_MASS:_LEFT].reshape(3, 3).copy(),
                         state[_LEFT:_RESIDUAL].copy(), state[_RESIDUAL:_STARTED].copy())


def start_observer(stamp_ns: int, dynamics: LegDynamics, forces: FloatArray,
                   rates: FloatArray) -> ObserverState:
    """Start the observer at a cycle, at r = f - g - c (no acceleration assumed)."""
    state = np.zeros(OBSERVER_FLOATS)
    observer_update(state, np.zeros(1, dtype=np.int64), stamp_ns, _terms(dynamics),
                    np.asarray(forces, dtype=float), np.asarray(rates, dtype=float), 0.0)
    return _record(state, stamp_ns)


def observe(state: ObserverState, stamp_ns: int, dynamics: LegDynamics, forces: FloatArray,
            rates: FloatArray, gain: float) -> ObserverState:
    """Advance the observer to the cycle at ``stamp_ns``; its residual is the new r (Eq. E5)."""
    array = np.zeros(OBSERVER_FLOATS)
    array[_RATES:_MASS], array[_MASS:_LEFT] = state.rates, np.ravel(state.mass_matrix)
    array[_LEFT:_RESIDUAL], array[_RESIDUAL:_STARTED] = state.forces, state.residual
    array[_STARTED] = 1.0
    observer_update(array, np.array([state.stamp_ns], dtype=np.int64), stamp_ns,
                    _terms(dynamics), np.asarray(forces, dtype=float),
                    np.asarray(rates, dtype=float), gain)
    return _record(array, stamp_ns)
