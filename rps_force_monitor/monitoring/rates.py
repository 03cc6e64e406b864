"""Leg rates and accelerations for the inertia terms, estimated from successive joint_states."""

from __future__ import annotations

__all__ = ['LegRateEstimator']


class LegRateEstimator:
    """
    Leg rates and accelerations for the inertia terms, from successive joint_states.

    Rates are the messages' velocities when they carry them, otherwise the backward
    difference of successive lengths (half a sample of delay). Accelerations are the
    backward difference of successive rates through a first-order low-pass of time
    constant ``time_constant`` (half a sample plus about ``time_constant`` of delay).
    The first sample after a start or a reset has neither: it counts as at rest.
    """

    def __init__(self, time_constant: float) -> None:
        self.time_constant = time_constant
        self.reset()

    def reset(self) -> None:
        self._stamp: int | None = None
        self._lengths: tuple[float, ...] = ()
        self._rates: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._accelerations: tuple[float, ...] = (0.0, 0.0, 0.0)

    def update(self, stamp_ns: int, lengths: tuple[float, ...],
               velocities: tuple[float, ...] | None,
               ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Take one sample; return its (rates, accelerations)."""
        if self._stamp is None:
            rates = velocities or (0.0, 0.0, 0.0)
            accelerations: tuple[float, ...] = (0.0, 0.0, 0.0)
        elif stamp_ns <= self._stamp:  # a repeated stamp: nothing new to difference
            return self._rates, self._accelerations
        else:
            dt = (stamp_ns - self._stamp) * 1e-9
            rates = velocities or tuple((x - y) / dt for x, y in zip(lengths, self._lengths))
            gain = dt / (self.time_constant + dt)
            accelerations = tuple(a + gain * ((r - r0) / dt - a) for a, r, r0 in
                                  zip(self._accelerations, rates, self._rates))
        self._stamp, self._lengths = stamp_ns, lengths
        self._rates, self._accelerations = rates, accelerations
        return rates, accelerations
