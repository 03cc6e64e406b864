"""
The measured platform wrench before the solver takes it: bias, low-pass, and zeroing.

ROS-free and shared by the live node and the replay tool through
:class:`~rps_force_monitor.monitoring.cycle.MonitorCycle`, so that both compute the
same wrench from the same messages. Each reading, in the frame it came in:

1. is kept as it arrived among the last ``zero_wrench_samples``, for :meth:`bias_from_readings`;
2. loses ``wrench_bias`` when it came in ``wrench_bias_frame``;
3. goes through a first-order low-pass of time constant ``wrench_filter_time_constant``
   (0: none), with the exact discrete update of a continuous first-order lag,
   ``y += (1 - exp(-dt / tau)) (x - y)``, ``dt`` from the header stamps. The filter
   restarts from the reading (``y = x``) at its first reading, when the frame changes
   and when time goes backwards (a bag restarted).

Only then is the wrench moved into the solver's frame, so a bias and a filter act in
the sensor's own axes, as a sensor's offsets are given.
"""

from __future__ import annotations

from collections import deque
import math

from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.params.records import MonitorConfig

__all__ = ['WrenchConditioner', 'ZeroWrenchError']

Wrench = tuple[float, float, float, float, float, float]


class ZeroWrenchError(RpsForceMonitorError):
    """The readings held cannot give a bias: too few, or in more than one frame."""


class WrenchConditioner:
    """Bias and low-pass the platform wrench readings of one frame at a time."""

    def __init__(self, config: MonitorConfig, canonical: dict[str, str]) -> None:
        # canonical: every accepted frame id (with and without the prefix) -> its name
        # (base_frame, platform_frame or a sensor frame's), the name a bias is kept in.
        self._canonical = canonical
        self._readings: deque[tuple[str, Wrench]] = deque(maxlen=config.zero_wrench_samples)
        self._filtered: tuple[str, int, Wrench] | None = None  # frame, stamp, output
        self.retune(config)

    def retune(self, config: MonitorConfig) -> None:
        """
        Take new settings; the readings held and the filter's state carry over.

        But for a new bias: the filter then restarts from the next reading, rather than
        drift from the old bias to the new one.
        """
        self.config = config
        if self._readings.maxlen != config.zero_wrench_samples:
            self._readings = deque(self._readings, maxlen=config.zero_wrench_samples)
        bias_frame = config.wrench_bias_frame.lstrip('/')
        bias = (tuple(config.wrench_bias) if any(config.wrench_bias) else None,
                self._canonical.get(bias_frame, bias_frame))
        if bias != (getattr(self, '_bias', None), getattr(self, '_bias_frame', None)):
            self._filtered = None
        self._bias, self._bias_frame = bias
        self._tau = config.wrench_filter_time_constant

    def reset(self) -> None:
        """Forget the filter's state: the next reading restarts it."""
        self._filtered = None

    def condition(self, frame: str, stamp_ns: int, reading: Wrench) -> Wrench:
        """Return the wrench the solver gets for one reading in canonical ``frame``."""
        self._readings.append((frame, reading))
        x = reading
        if self._bias is not None and frame == self._bias_frame:
            x = tuple(a - b for a, b in zip(x, self._bias))  # type: ignore[assignment]
        if self._tau <= 0.0:
            self._filtered = None
            return x
        last = self._filtered
        if last is None or last[0] != frame or stamp_ns < last[1]:
            y = x
        else:
            gain = -math.expm1(-(stamp_ns - last[1]) * 1e-9 / self._tau)  # 1 - exp(-dt/tau)
            y = tuple(b + gain * (a - b) for a, b in zip(x, last[2]))  # type: ignore[assignment]
        self._filtered = (frame, stamp_ns, y)
        return y

    def bias_from_readings(self) -> tuple[Wrench, str]:
        """
        Return the mean of the last ``zero_wrench_samples`` readings and their frame.

        The readings as they arrived, before any bias: the new bias replaces the old.
        Raises :class:`ZeroWrenchError` with too few readings or more than one frame.
        """
        needed = self.config.zero_wrench_samples
        if len(self._readings) < needed:
            raise ZeroWrenchError(f'{len(self._readings)} platform_wrench readings received, '
                                  f'zero_wrench_samples = {needed} needed')
        frames = sorted({frame for frame, _ in self._readings})
        if len(frames) > 1:
            raise ZeroWrenchError(f'the last {needed} platform_wrench readings came in frames '
                                  f'{", ".join(frames)}: a bias holds in one frame')
        mean = tuple(math.fsum(r[j] for _, r in self._readings) / needed for j in range(6))
        return mean, frames[0]  # type: ignore[return-value]
