"""
The measured platform wrench before the solver takes it: the bias, and zeroing.

ROS-free and shared by the live node and the replay tool through
:class:`~rps_force_monitor.monitoring.cycle.MonitorCycle`. Each reading taken, in the
frame it came in, is kept as it arrived among the last ``zero_wrench_samples``, for
:meth:`WrenchConditioner.bias_from_readings`; the bias (``wrench_bias`` in
``wrench_bias_frame``) and the low-pass (``wrench_filter_time_constant``) act in the
compiled input step, :mod:`rps_force_monitor.monitoring.inputs`, which documents them.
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
    """Keep the last readings for zeroing, and the bias in the canonical name of its frame."""

    def __init__(self, config: MonitorConfig, canonical: dict[str, str]) -> None:
        # canonical: every accepted frame id (with and without the prefix) -> its name
        # (base_frame, platform_frame or a sensor frame's), the name a bias is kept in.
        self._canonical = canonical
        self._readings: deque[tuple[str, Wrench]] = deque(maxlen=config.zero_wrench_samples)
        self.bias: Wrench | None = None
        self.bias_frame = ''
        self.retune(config)

    def retune(self, config: MonitorConfig) -> bool:
        """
        Take new settings; the readings held carry over. Return whether the bias changed.

        A new bias restarts the filter from the next reading, rather than let it drift
        from the old bias to the new one.
        """
        self.config = config
        if self._readings.maxlen != config.zero_wrench_samples:
            self._readings = deque(self._readings, maxlen=config.zero_wrench_samples)
        bias_frame = config.wrench_bias_frame.lstrip('/')
        bias = (tuple(config.wrench_bias) if any(config.wrench_bias) else None,
                self._canonical.get(bias_frame, bias_frame))
        changed = bias != (self.bias, self.bias_frame)
        self.bias, self.bias_frame = bias  # type: ignore[assignment]
        return changed

    def record(self, frame: str, reading: Wrench) -> None:
        """Keep one reading taken, as it arrived, in canonical ``frame``."""
        self._readings.append((frame, reading))

    def record_many(self, frames: list[str], readings: list[Wrench]) -> None:
        """Keep readings taken, in order: only the last ``zero_wrench_samples`` stay."""
        self._readings.extend(zip(frames, readings))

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
