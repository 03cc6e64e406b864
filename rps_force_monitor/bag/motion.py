"""
A bag's free motion as samples for the identification (docs/method.md, section 23).

Each bag is read as the replay reads it (:func:`~rps_force_monitor.bag.events.chunk_events`
and the cycle's input step: the same joints, offsets and refusals), and each
``joint_states`` the input step prepared and that carries finite efforts of the
actuator joints becomes a sample: its leg lengths, its efforts, and its leg rates and
accelerations by central differences in time (the bag's velocities as the rates when
every message has them). Central differences have no lag: the accelerations line up
with the efforts, as a causal estimator's would not. Each run of strictly increasing
stamps is differentiated on its own (a bag restarted, or the next bag, is a new run).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rps_force_monitor.analysis.identification import MotionSamples
from rps_force_monitor.bag.events import bag_deserialiser, chunk_events
from rps_force_monitor.bag.storage import BagError, InputBag
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.monitoring import inputs
from rps_force_monitor.monitoring.cycle import MonitorCycle
from rps_force_monitor.params.records import MechanismConfig, MonitorConfig

__all__ = ['read_motion']

_MIN_RUN = 5  # samples a run needs to be differentiated


def read_motion(paths: Sequence[Path], params: dict[str, Any], *,
                joint_topic: str = '/joint_states',
                progress: Callable[[str], None] | None = None,
                warn: Callable[[str], None] | None = None) -> tuple[MotionSamples, int]:
    """
    Return the samples of every bag, in order, and how many joint_states were skipped.

    Skipped: a message whose positions the input step refuses (non-finite, unreachable)
    or whose actuator efforts are missing, short or non-finite, and the samples of a
    run of increasing stamps too short (under five) to differentiate. BagError for an unusable
    bag, or when no message at all has the actuator joints' efforts. ``warn`` is told of
    each unfinished bag whose intact part alone was read.
    """
    mechanism_config = MechanismConfig.from_params(params)
    monitor_config = MonitorConfig.from_params({**params, 'platform_wrench_required': False})
    parts, skipped = [], 0
    for path in paths:
        cycle = MonitorCycle(Mechanism(mechanism_config), monitor_config)
        part, passed = _read(path, cycle, joint_topic, warn)
        skipped += passed
        if progress is not None:
            progress(f'{path}: {len(part)} samples with efforts'
                     + (f', {passed} joint_states skipped' if passed else ''))
        parts.append(part)
    if not any(len(p) for p in parts):
        joints = ', '.join(monitor_config.actuator_joints)
        raise BagError(f'no joint_states with the efforts of {joints} on {joint_topic} in '
                       f'{len(paths)} bag(s): nothing to identify from')
    return MotionSamples(*(np.concatenate([getattr(p, f) for p in parts])
                           for f in ('stamps_ns', 'lengths', 'rates', 'accelerations',
                                     'efforts'))), skipped


def _read(path: Path, cycle: MonitorCycle, joint_topic: str,
          warn: Callable[[str], None] | None) -> tuple[MotionSamples, int]:
    stamps, lengths, velocities, efforts = [], [], [], []
    skipped = 0
    with InputBag(path, joint_topic, '/platform_wrench', wrench_required=False) as source:
        decoded = bag_deserialiser(source.path)
        for chunk in source.chunks(8192):
            events, values, _, _, chunk_efforts = chunk_events(cycle, chunk, decoded)
            verdicts, out = cycle.prepare_events(events, values)
            joints = events[:, 0] != inputs.WRENCH
            taken = np.flatnonzero(joints & (verdicts[:, 0] == inputs.PREPARED)
                                   & np.isfinite(chunk_efforts).all(axis=1))
            skipped += int(np.count_nonzero(joints)) - len(taken)
            stamps.append(events[taken, 1])
            lengths.append(out[taken, :3])
            measured = events[taken, 0] == inputs.JOINTS_WITH_VELOCITIES
            velocity = values[taken, 3:].copy()
            velocity[~measured] = np.nan
            velocities.append(velocity)
            efforts.append(chunk_efforts[taken])
    if source.salvaged and warn is not None:
        warn(source.salvaged)
    samples = _differentiated(np.concatenate(stamps), np.concatenate(lengths),
                              np.concatenate(velocities), np.concatenate(efforts))
    read = sum(len(part) for part in stamps)
    return samples, skipped + read - len(samples)  # runs too short to differentiate


def _differentiated(stamps: np.ndarray, lengths: np.ndarray, velocities: np.ndarray,
                    efforts: np.ndarray) -> MotionSamples:
    """Return the samples with rates and accelerations, run by run of increasing stamps."""
    breaks = np.flatnonzero(np.diff(stamps) <= 0) + 1
    keep, rates, accelerations = [], [], []
    for run in np.split(np.arange(len(stamps)), breaks):
        if len(run) < _MIN_RUN:
            continue
        t = (stamps[run] - stamps[run[0]]) * 1e-9
        measured = velocities[run]
        rate = measured if np.isfinite(measured).all() else np.gradient(lengths[run], t, axis=0)
        keep.append(run)
        rates.append(rate)
        accelerations.append(np.gradient(rate, t, axis=0))
    if not keep:
        empty = np.zeros((0, 3))
        return MotionSamples(np.zeros(0, dtype=np.int64), empty, empty, empty, empty)
    rows = np.concatenate(keep)
    return MotionSamples(stamps[rows], lengths[rows], np.concatenate(rates),
                         np.concatenate(accelerations), efforts[rows])
