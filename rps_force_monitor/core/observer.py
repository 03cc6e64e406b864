"""
The external-force residual of the drives: direct, or by a generalised-momentum observer.

With the drives' forces ``f = e - F(q')`` (efforts less friction) and the terms of
:mod:`~rps_force_monitor.core.leg_dynamics`, the equation of motion in leg coordinates
reads ``f = g + c + M q'' + r``: ``r = G W`` is what the drives spend on the platform
wrench (docs/method.md, section 9). Two ways to get r:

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

Pure functions over a small record: the caller (the monitoring cycle) holds the state,
as :func:`scipy.signal.lfilter` carries ``zi``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from rps_force_monitor.core.leg_dynamics import LegDynamics
from rps_force_monitor.core.screws import FloatArray

__all__ = ['ObserverState', 'direct_residual', 'observe', 'start_observer']


class ObserverState(NamedTuple):
    """What the observer keeps from the last cycle (stamp in ns, the rest in N, kg, m/s)."""

    stamp_ns: int
    rates: FloatArray  # q' (3,)
    mass_matrix: FloatArray  # M (3, 3)
    forces: FloatArray  # f - g - c (3,): the drives' force left for M q'' + r
    residual: FloatArray  # r (3,)


def _left(dynamics: LegDynamics, forces: FloatArray) -> FloatArray:
    return np.asarray(forces, dtype=float) - dynamics.gravity - dynamics.velocity


def direct_residual(dynamics: LegDynamics, forces: FloatArray,
                    accelerations: FloatArray) -> FloatArray:
    """Return r = f - g - c - M q'' (Eq. E3): ``forces`` f, ``accelerations`` q'' (3,)."""
    return _left(dynamics, forces) - dynamics.mass_matrix @ np.asarray(accelerations, float)


def start_observer(stamp_ns: int, dynamics: LegDynamics, forces: FloatArray,
                   rates: FloatArray) -> ObserverState:
    """Start the observer at a cycle, at r = f - g - c (no acceleration assumed)."""
    left = _left(dynamics, forces)
    return ObserverState(stamp_ns, np.array(rates, dtype=float),
                         np.array(dynamics.mass_matrix), left, left.copy())


def observe(state: ObserverState, stamp_ns: int, dynamics: LegDynamics, forces: FloatArray,
            rates: FloatArray, gain: float) -> ObserverState:
    """
    Advance the observer to the cycle at ``stamp_ns``; its residual is the new r (Eq. E5).

    A stamp not after the last one (a repeated or reordered message) restarts it: no
    step of zero or negative length can be balanced.
    """
    dt = (stamp_ns - state.stamp_ns) * 1e-9
    if not dt > 0.0:
        return start_observer(stamp_ns, dynamics, forces, rates)
    rates = np.array(rates, dtype=float)
    mass = np.array(dynamics.mass_matrix)
    left = _left(dynamics, forces)
    step = 0.5 * (left + state.forces) - 0.5 * (mass + state.mass_matrix) @ (
        rates - state.rates) / dt
    blend = -math.expm1(-gain * dt)
    residual = state.residual + blend * (step - state.residual)
    return ObserverState(stamp_ns, rates, mass, left, residual)
