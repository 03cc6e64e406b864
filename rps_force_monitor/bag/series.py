"""What a replay keeps of every cycle for its picture: load magnitudes and refusals over time."""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

from rps_force_monitor.monitoring.diagnostics import JOINT_LOADS, LOAD_KEYS
from rps_force_monitor.params.records import MonitorConfig

__all__ = ['ReplaySeries']


@dataclasses.dataclass
class ReplaySeries:
    """
    The load magnitudes of every solved cycle and the time of every refused one.

    Times are seconds of log time since the bag's start (``start_ns``), as a bag viewer
    shows them. Loads are :data:`~rps_force_monitor.monitoring.diagnostics.LOAD_KEYS`
    in order, and the signed actuator forces, as float32: with the times, 92 bytes a
    solved cycle (92 MB for a million). Chunks are appended as the replay streams and
    joined once, when read.
    """

    start_ns: int = 0
    # Each load's rating by LOAD_KEYS key (0: none), and the fractions that warn and err.
    ratings: dict[str, float] = dataclasses.field(default_factory=dict)
    warn_fraction: float = 1.0
    error_fraction: float = 1.0
    _solved_t: list[npt.NDArray[np.float64]] = dataclasses.field(default_factory=list)
    _loads: list[npt.NDArray[np.float32]] = dataclasses.field(default_factory=list)
    _actuator_forces: list[npt.NDArray[np.float32]] = dataclasses.field(default_factory=list)
    _refused_t: list[npt.NDArray[np.float64]] = dataclasses.field(default_factory=list)
    _refused_reason: list[npt.NDArray[np.str_]] = dataclasses.field(default_factory=list)

    @classmethod
    def for_config(cls, config: MonitorConfig, start_ns: int) -> ReplaySeries:
        """Return an empty series with the ratings and fractions of ``config``."""
        ratings = dict(JOINT_LOADS)
        return cls(start_ns=start_ns,
                   ratings={key: float(getattr(config, ratings[key.split('_', 1)[1]]))
                            for key in LOAD_KEYS},
                   warn_fraction=config.load_warn_fraction,
                   error_fraction=config.load_error_fraction)

    def add_solved(self, log_times_ns: npt.NDArray[np.int64], loads: npt.NDArray[np.float64],
                   actuator_forces: npt.NDArray[np.float64]) -> None:
        """Append solved cycles: log times (n,), load magnitudes (n, 18), signed A_i (n, 3)."""
        if len(log_times_ns):
            self._solved_t.append((np.asarray(log_times_ns) - self.start_ns) * np.float64(1e-9))
            self._loads.append(np.asarray(loads, dtype=np.float32))
            self._actuator_forces.append(np.asarray(actuator_forces, dtype=np.float32))

    def add_refused(self, log_times_ns: npt.NDArray[np.int64], reasons: list[str]) -> None:
        """Append refused cycles: their log times (n,) and reasons (Refusal values)."""
        if len(log_times_ns):
            self._refused_t.append((np.asarray(log_times_ns) - self.start_ns) * np.float64(1e-9))
            self._refused_reason.append(np.asarray(reasons, dtype=np.str_))

    @property
    def solved_t(self) -> npt.NDArray[np.float64]:
        """Return the solved cycles' times, s since the bag's start, (n,)."""
        return self._joined(self._solved_t, np.float64, (0,))

    @property
    def loads(self) -> npt.NDArray[np.float32]:
        """Return the solved cycles' load magnitudes (n, 18), LOAD_KEYS in order."""
        return self._joined(self._loads, np.float32, (0, len(LOAD_KEYS)))

    @property
    def actuator_forces(self) -> npt.NDArray[np.float32]:
        """Return the solved cycles' actuator forces A_i, signed (n, 3)."""
        return self._joined(self._actuator_forces, np.float32, (0, 3))

    @property
    def refused_t(self) -> npt.NDArray[np.float64]:
        """Return the refused cycles' times, s since the bag's start, (m,)."""
        return self._joined(self._refused_t, np.float64, (0,))

    @property
    def refused_reason(self) -> npt.NDArray[np.str_]:
        """Return the refused cycles' reasons (m,), as Refusal values name them."""
        return self._joined(self._refused_reason, np.str_, (0,))

    @staticmethod
    def _joined(chunks: list, dtype: type, empty: tuple[int, ...]) -> np.ndarray:
        if not chunks:
            return np.zeros(empty, dtype=dtype)
        if len(chunks) > 1:  # join once, keep the one array
            chunks[:] = [np.concatenate(chunks)]
        joined: np.ndarray = chunks[0]
        return joined
