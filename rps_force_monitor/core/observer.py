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
  the integrand is ``f - g - c + M' q'``; over one step of the cycle, with p exact at
  both ends, ``f~ = f - g - c`` by the trapezoid and ``M' q'`` by the secant of M
  times the step's first rates, the momentum's balance gives the step's mean
  ``r_step = (f~_k + f~_(k-1))/2 - M_k (q'_k - q'_(k-1)) / dt`` (Eq. E5): M enters
  only applied to the secant acceleration, one inertia solve at the pose, never as a
  matrix. The lag held over the step is exact: ``r_k = r_(k-1) + (1 - exp(-K dt))
  (r_step - r_(k-1))``. The observer starts at the first cycle from ``f~`` (the legs
  taken as not accelerating), not from zero, so that a monitor started under a load
  does not take 5/K to see it.

The state is a small array the caller holds (as :func:`scipy.signal.lfilter` carries
``zi``), advanced in place by the compiled :func:`secant_acceleration` and
:func:`observer_update`; :func:`observe` is the same on a record, for notebooks and
tests.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.leg_dynamics import LegDynamics
from rps_force_monitor.core.screws import FloatArray

__all__ = ['OBSERVER_FLOATS', 'OBSERVER_RESIDUAL', 'ObserverState', 'direct_residual', 'observe',
           'observer_update', 'secant_acceleration', 'start_observer']

# The observer's state array: last rates, f - g - c, the residual r and whether it has
# started; its last stamp (ns) is an int64 array of one of its own.
_RATES, _LEFT, _RESIDUAL, _STARTED = 0, 3, 6, 9
OBSERVER_FLOATS = 10
OBSERVER_RESIDUAL = _RESIDUAL


class ObserverState(NamedTuple):
    """What the observer keeps from the last cycle (stamp in ns, the rest in N and m/s)."""

    stamp_ns: int
    rates: FloatArray  # q' (3,)
    forces: FloatArray  # f - g - c (3,): the drives' force left for M q'' + r
    residual: FloatArray  # r (3,)


@kernel
def secant_acceleration(state: FloatArray, last_stamp: npt.NDArray[np.int64], stamp_ns: int,
                        rates: FloatArray, acceleration: FloatArray) -> float:
    """
    Write the step's secant acceleration (q'_k - q'_(k-1)) / dt; return dt (s).

    dt is 0 (and the acceleration zero) when the observer has not started, or when the
    stamp is not after the last one: :func:`observer_update` then starts it afresh.
    """
    dt = (stamp_ns - last_stamp[0]) * 1e-9 if state[_STARTED] != 0.0 else 0.0
    if not dt > 0.0:
        dt = 0.0
    for i in range(3):
        acceleration[i] = (rates[i] - state[_RATES + i]) / dt if dt > 0.0 else 0.0
    return dt


@kernel
def observer_update(state: FloatArray, last_stamp: npt.NDArray[np.int64], stamp_ns: int,
                    dt: float, left: FloatArray, inertia: FloatArray, rates: FloatArray,
                    gain: float) -> None:
    """
    Advance the observer's state array to the cycle at ``stamp_ns`` (Eq. E5), in place.

    ``dt`` is :func:`secant_acceleration`'s, ``left`` f - g - c at this cycle and
    ``inertia`` M_k times the secant acceleration (the actuator forces of that
    acceleration from rest at this pose). With dt 0 (an unstarted state, or a stamp not
    after the last one: a repeated or reordered message, whose step of zero or negative
    length cannot be balanced) the observer starts afresh at r = f - g - c.
    ``last_stamp`` (1,) holds the last cycle's stamp; the residual is
    ``state[OBSERVER_RESIDUAL:OBSERVER_RESIDUAL + 3]``.
    """
    blend = -math.expm1(-gain * dt)
    for i in range(3):
        if dt > 0.0:
            step = 0.5 * (left[i] + state[_LEFT + i]) - inertia[i]
            state[_RESIDUAL + i] += blend * (step - state[_RESIDUAL + i])
        else:
            state[_RESIDUAL + i] = left[i]
        state[_LEFT + i] = left[i]
        state[_RATES + i] = rates[i]
    state[_STARTED] = 1.0
    last_stamp[0] = stamp_ns


def direct_residual(dynamics: LegDynamics, forces: FloatArray,
                    accelerations: FloatArray) -> FloatArray:
    """Return r = f - g - c - M q'' (Eq. E3): ``forces`` f, ``accelerations`` q'' (3,)."""
    residual: FloatArray = (np.asarray(forces, dtype=float) - dynamics.gravity
                            - dynamics.velocity
                            - dynamics.mass_matrix @ np.asarray(accelerations, dtype=float))
    return residual


def _record(state: FloatArray, stamp_ns: int) -> ObserverState:
    return ObserverState(stamp_ns, state[_RATES:_LEFT].copy(), state[_LEFT:_RESIDUAL].copy(),
                         state[_RESIDUAL:_STARTED].copy())


def _advance(array: FloatArray, last_stamp: int, stamp_ns: int, dynamics: LegDynamics,
             forces: FloatArray, rates: FloatArray, gain: float) -> ObserverState:
    stamps = np.array([last_stamp], dtype=np.int64)
    rates = np.asarray(rates, dtype=float)
    acceleration = np.zeros(3)
    dt = secant_acceleration(array, stamps, stamp_ns, rates, acceleration)
    left = np.asarray(forces, dtype=float) - dynamics.gravity - dynamics.velocity
    observer_update(array, stamps, stamp_ns, dt, left, dynamics.mass_matrix @ acceleration,
                    rates, gain)
    return _record(array, stamp_ns)


def start_observer(stamp_ns: int, dynamics: LegDynamics, forces: FloatArray,
                   rates: FloatArray) -> ObserverState:
    """Start the observer at a cycle, at r = f - g - c (no acceleration assumed)."""
    return _advance(np.zeros(OBSERVER_FLOATS), 0, stamp_ns, dynamics, forces, rates, 0.0)


def observe(state: ObserverState, stamp_ns: int, dynamics: LegDynamics, forces: FloatArray,
            rates: FloatArray, gain: float) -> ObserverState:
    """Advance the observer to the cycle at ``stamp_ns``; its residual is the new r (Eq. E5)."""
    array = np.zeros(OBSERVER_FLOATS)
    array[_RATES:_LEFT], array[_LEFT:_RESIDUAL] = state.rates, state.forces
    array[_RESIDUAL:_STARTED] = state.residual
    array[_STARTED] = 1.0
    return _advance(array, state.stamp_ns, stamp_ns, dynamics, forces, rates, gain)
