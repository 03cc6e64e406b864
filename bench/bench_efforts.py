#!/usr/bin/env python3
"""
Benchmark the estimate from the drives' efforts: cost per cycle, detection delay, false alarms.

- Cost: the effort monitor's cycle (the terms of the efforts' model at the pose, the
  observer or the direct residual, the 3 x 3 estimate and the pose solved under it)
  against the sensor's cycle of the same pose (``Mechanism.solve``), interleaved sample
  by sample along a 1 kHz path, in Python and as the two kernels alone; ``--runs``
  rounds.
- Detection: a step of ``--step`` N on one drive, ``--noise`` N of effort noise at 1 kHz,
  ``--trials`` onsets: the delay in cycles from the step's stamp to ``contact``.
- False alarms: ``--free-seconds`` of motion with the same noise: contacts counted.

Prints medians with the machine's core count. Run it with the project's environment:
``.venv/bin/python bench/bench_efforts.py``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
from rps_force_monitor import Mechanism, MechanismConfig
from rps_force_monitor.core.effort_step import effort_step, RESULT_FLOATS, WORK_INPUTS
from rps_force_monitor.core.kinematics import WARM
from rps_force_monitor.core.loads import PLATFORM_WRENCH_FRAMES
from rps_force_monitor.core.results import ROW
from rps_force_monitor.core.sample import IN_LENGTHS, IN_WRENCH, INPUTS, solve_one
from rps_force_monitor.monitoring.cycle import JointStateInput, MonitorCycle, Solved
from rps_force_monitor.monitoring.effort_cycle import EffortCycle
from rps_force_monitor.monitoring.efforts import EffortMonitor, warm_up
from rps_force_monitor.params.records import MonitorConfig

MECHANISM = MechanismConfig(
    base_radius=0.4, platform_radius=0.3, link_s_length=0.4, link_t_length=0.3,
    platform_mass=4.0, link_s_mass=(1.0,) * 3, link_t_mass=(0.8,) * 3,
    platform_inertia=(0.06, 0.0, 0.0, 0.06, 0.0, 0.11),
    link_s_inertia=((0.01, 0.0, 0.0, 0.01, 0.0, 0.002),) * 3,
    link_t_inertia=((0.008, 0.0, 0.0, 0.008, 0.0, 0.001),) * 3)
JOINTS = ('limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic')


def path(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leg lengths, rates and accelerations of a smooth 1 kHz-like motion."""
    amp, freq = np.array([0.02, 0.025, 0.015]), np.array([2.0, 3.1, 2.6])
    arg = np.outer(t, freq) + np.array([0.0, 1.0, 2.0])
    return (np.array([0.36, 0.37, 0.35]) + amp * np.sin(arg), amp * freq * np.cos(arg),
            -amp * freq ** 2 * np.sin(arg))


def bench_cost(n: int) -> dict[str, float]:
    """
    Median microseconds a cycle, interleaved sample by sample along the path.

    In Python: the sensor's ``Mechanism.solve`` and ``EffortMonitor.step``; their
    kernels alone, called as those methods call them (``solve_one``, ``effort_step``);
    and the estimate's cost beside the solve as the median of the per-sample
    differences, which holds while the host's speed drifts within the run.
    """
    mechanism, kernel_mechanism, reference = (Mechanism(MECHANISM) for _ in range(3))
    mechanism.warm_up(batch=False)
    warm_up(mechanism)
    config = MonitorConfig(wrench_source='efforts', tool_point=(0.0, 0.0, 0.15))
    monitor, kernel_monitor = EffortMonitor(mechanism, config), EffortMonitor(
        kernel_mechanism, config)
    lengths, rates, accels = path(np.arange(n) * 1e-3)
    efforts = [reference.solve(row).actuator_forces.tolist() for row in lengths]
    wrench = [0.0, 0.0, -20.0, 0.0, 0.0, 0.0]
    g = mechanism.geometry.kernel
    inputs, solve_memory = np.zeros(INPUTS), np.zeros((2, 3))
    inputs[IN_WRENCH] = wrench
    frame = PLATFORM_WRENCH_FRAMES.index('platform')
    work, stamp = kernel_monitor._work, kernel_monitor._observer_stamp
    effort_memory, results, out = np.zeros((2, 3)), np.empty(RESULT_FLOATS), np.empty(ROW)
    names = ('sensor_solve', 'effort_step', 'solve_kernel', 'effort_kernel')
    times: dict[str, list[float]] = {name: [] for name in names}
    for k in range(n):
        row, rate, accel = lengths[k].tolist(), rates[k].tolist(), accels[k].tolist()
        inputs[IN_LENGTHS] = row
        work[:WORK_INPUTS] = (*row, *rate, *accel, *efforts[k])
        count = min(k, 2)
        t0 = time.perf_counter()
        reference.solve(row, wrench, platform_wrench_frame='platform')
        t1 = time.perf_counter()
        monitor.step((k + 1) * 1_000_000, row, rate, accel, efforts[k])
        t2 = time.perf_counter()
        solve_one(g, inputs, WARM, solve_memory, count, frame, False, out)
        t3 = time.perf_counter()
        effort_step(g, WARM, effort_memory, count, work, stamp, (k + 1) * 1_000_000, results)
        t4 = time.perf_counter()
        for name, seconds in zip(names, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            times[name].append(seconds * 1e6)
    figures = {name: statistics.median(x) for name, x in times.items()}
    figures['step_beside_solve'] = statistics.median(
        np.subtract(times['effort_step'], times['sensor_solve']))
    figures['kernel_beside_solve'] = statistics.median(
        np.subtract(times['effort_kernel'], times['solve_kernel']))
    return figures


def _cycle(threshold: float, release: float) -> tuple[Mechanism, EffortCycle]:
    mechanism = Mechanism(MECHANISM)
    config = MonitorConfig(wrench_source='efforts', tool_point=(0.0, 0.0, 0.15),
                           contact_threshold=(threshold,), contact_release=(release,))
    return mechanism, EffortCycle(MonitorCycle(mechanism, config), mechanism, config)


def bench_detection(step: float, noise: float, trials: int, threshold: float,
                    release: float) -> list[int]:
    """Delay in cycles from each step's first cycle to contact, one onset a trial."""
    rng = np.random.default_rng(1)
    delays = []
    for trial in range(trials):
        mechanism, cycle = _cycle(threshold, release)
        lengths = mechanism.solve_pose(0.35, 0.3 * trial, 0.1).lengths
        rest = mechanism.solve(lengths).actuator_forces.copy()
        onset = 200 + int(rng.integers(0, 50))
        drive = trial % 3
        for k in range(onset + 200):
            efforts = rest + rng.normal(scale=noise, size=3)
            if k >= onset:
                efforts[drive] += step
            result = cycle.on_joint_state(JointStateInput(
                (k + 1) * 1_000_000, JOINTS, tuple(lengths), (0.0, 0.0, 0.0),
                tuple(efforts)))
            if result.contact:
                delays.append(k - onset)
                break
        else:
            delays.append(-1)  # missed
    return delays


def bench_false_alarms(seconds: float, noise: float, threshold: float,
                       release: float) -> tuple[int, int]:
    """Contacts seen over free motion with noisy efforts; the cycles run."""
    mechanism, cycle = _cycle(threshold, release)
    reference = Mechanism(MECHANISM)
    rng = np.random.default_rng(2)
    n = int(seconds * 1000)
    lengths, rates, accels = path(np.arange(n) * 1e-3)
    batch = reference.solve_batch(lengths, leg_rates=rates, leg_accelerations=accels)
    for k in range(n):
        efforts = batch.actuator_forces[k] + rng.normal(scale=noise, size=3)
        result = cycle.on_joint_state(JointStateInput(
            (k + 1) * 1_000_000, JOINTS, tuple(lengths[k]), tuple(rates[k]), tuple(efforts)))
        assert isinstance(result.outcome, Solved), result.outcome
    return len(cycle.contact.contacts), n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--cycles', type=int, default=5000)
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--step', type=float, default=25.0)
    parser.add_argument('--noise', type=float, default=0.5)
    parser.add_argument('--threshold', type=float, default=10.0)
    parser.add_argument('--release', type=float, default=5.0)
    parser.add_argument('--trials', type=int, default=30)
    parser.add_argument('--free-seconds', type=float, default=60.0)
    args = parser.parse_args()
    print(f'machine: {os.cpu_count()} cores, {platform.machine()}, Python '
          f'{platform.python_version()}; observer_gain 50 /s, 1 kHz')
    for run in range(args.runs):
        cost = bench_cost(args.cycles)
        print(f'run {run + 1}, medians of {args.cycles} cycles: sensor solve '
              f'{cost["sensor_solve"]:.1f} us, EffortMonitor.step '
              f'{cost["effort_step"]:.1f} us: the estimate beside the solve '
              f'{cost["step_beside_solve"]:.1f} us; kernels alone: solve_one '
              f'{cost["solve_kernel"]:.1f} us, effort_step {cost["effort_kernel"]:.1f} us, '
              f'beside {cost["kernel_beside_solve"]:.1f} us')
    delays = bench_detection(args.step, args.noise, args.trials, args.threshold, args.release)
    caught = [d for d in delays if d >= 0]
    print(f'detection of a {args.step:g} N step, noise {args.noise:g} N, threshold '
          f'{args.threshold:g} N: {len(caught)} of {len(delays)} caught, delay median '
          f'{statistics.median(caught):.0f} cycles, max {max(caught)} cycles')
    contacts, cycles = bench_false_alarms(args.free_seconds, args.noise, args.threshold,
                                          args.release)
    print(f'false alarms over {args.free_seconds:g} s of free motion ({cycles} cycles): '
          f'{contacts}')


if __name__ == '__main__':
    main()
