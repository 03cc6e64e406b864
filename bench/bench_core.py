#!/usr/bin/env python3
"""
Benchmark the core: one monitoring cycle, a 1,000,000-sample batch, decoupled vs 42 unknowns.

The compiled kernels are warmed up (compiled or loaded from their cache) before any
timing; the batch runs on Numba's threads, one per core unless ``NUMBA_NUM_THREADS``
says otherwise. Prints medians. Run it with the project's environment:
``.venv/bin/python bench/bench_core.py``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numba
import numpy as np
from rps_force_monitor import Mechanism, MechanismConfig
from rps_force_monitor.core.full_system import solve_full_system

PAPER = {'base_radius': 0.4, 'platform_radius': 0.3, 'link_s_length': 0.3, 'link_t_length': 0.3}
WITH_MASSES = {**PAPER, 'platform_mass': 4.0, 'link_s_mass': (1.0,) * 3, 'link_t_mass': (0.8,) * 3,
               'platform_inertia': (0.06, 0.0, 0.0, 0.06, 0.0, 0.11),
               'link_s_inertia': ((0.01, 0.0, 0.0, 0.01, 0.0, 0.002),) * 3,
               'link_t_inertia': ((0.008, 0.0, 0.0, 0.008, 0.0, 0.001),) * 3}


def smooth_path(mechanism: Mechanism, n: int) -> np.ndarray:
    """Leg lengths along a 1 kHz-like motion: heave plus a precessing tilt."""
    t = np.linspace(0.0, 20.0, n)
    poses = mechanism.inverse_kinematics(0.35 + 0.05 * np.sin(0.7 * t), 1.3 * t,
                                         np.radians(12.0) * np.abs(np.sin(0.4 * t)))
    return poses.lengths


def median_us(samples: list[float]) -> float:
    return statistics.median(samples) * 1e6


def bench_cycle(config: MechanismConfig, n: int) -> tuple[float, float]:
    """
    Median cycle time without and with the inertia terms, interleaved sample by sample.

    Interleaving makes the ratio robust to the machine's speed drifting during the run.
    """
    static, moving = Mechanism(config), Mechanism(config)
    static.warm_up(batch=False)
    lengths = smooth_path(static, n)
    rates = np.gradient(lengths, 1e-3, axis=0).tolist()
    accelerations = np.gradient(rates, 1e-3, axis=0).tolist()
    wrench = np.array([10.0, 5.0, -78.2, 3.0, 4.0, 2.0])
    times: tuple[list[float], list[float]] = ([], [])
    for k, row in enumerate(lengths):
        start = time.perf_counter()
        static.solve(row, wrench)
        middle = time.perf_counter()
        moving.solve(row, wrench, leg_rates=rates[k], leg_accelerations=accelerations[k])
        times[0].append(middle - start)
        times[1].append(time.perf_counter() - middle)
    return median_us(times[0]), median_us(times[1])


def bench_batch(config: MechanismConfig, n: int, repeats: int,
                moving: bool = False) -> float:
    mechanism = Mechanism(config)
    mechanism.warm_up()
    lengths = smooth_path(mechanism, n)
    motion = {}
    if moving:
        rates = np.gradient(lengths, 1e-3, axis=0)
        motion = {'leg_rates': rates, 'leg_accelerations': np.gradient(rates, 1e-3, axis=0)}
    wrench = np.array([10.0, 5.0, -78.2, 3.0, 4.0, 2.0])
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = mechanism.solve_batch(lengths, wrench, **motion)
        times.append(time.perf_counter() - start)
        assert result.ok.all()
    return statistics.median(times)


def bench_methods(config: MechanismConfig, n_single: int, n_batch: int,
                  repeats: int) -> dict[str, float]:
    """Statics only, at the same poses and loads: decoupled against the 42 x 42 solve."""
    mechanism = Mechanism(config)
    geometry = mechanism.geometry
    rng = np.random.default_rng(3)
    poses = mechanism.inverse_kinematics(rng.uniform(0.25, 0.45, n_batch),
                                         rng.uniform(-np.pi, np.pi, n_batch),
                                         rng.uniform(0.0, 0.3, n_batch))
    platform_wrench = rng.normal(0.0, 20.0, (n_batch, 6))
    link_wrench = rng.normal(0.0, 5.0, (n_batch, 6))
    out: dict[str, float] = {}

    # One sample: the decoupled path and the reference with N = 1, each through its API.
    mechanism.warm_up()
    dec, ref = [], []
    for k in range(n_single):
        one = _take(poses, k)
        start = time.perf_counter()
        mechanism.solve_poses(one, platform_wrench[k], {'limb1_t': link_wrench[k]})
        dec.append(time.perf_counter() - start)
        start = time.perf_counter()
        solve_full_system(geometry, one, platform_wrench[k:k + 1],
                          {'limb1_t': link_wrench[k:k + 1]})
        ref.append(time.perf_counter() - start)
    out['single_decoupled_us'] = median_us(dec)
    out['single_reference_us'] = median_us(ref)

    dec, ref = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        mechanism.solve_poses(poses, platform_wrench, {'limb1_t': link_wrench})
        dec.append(time.perf_counter() - start)
        start = time.perf_counter()
        solve_full_system(geometry, poses, platform_wrench, {'limb1_t': link_wrench})
        ref.append(time.perf_counter() - start)
    out['batch_decoupled_s'] = statistics.median(dec)
    out['batch_reference_s'] = statistics.median(ref)
    return out


def _take(poses, k):  # type: ignore[no-untyped-def]
    import dataclasses
    return type(poses)(**{f.name: getattr(poses, f.name)[k:k + 1]
                          for f in dataclasses.fields(poses)})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--cycles', type=int, default=20000)
    parser.add_argument('--batch', type=int, default=1000000)
    parser.add_argument('--repeats', type=int, default=7)
    parser.add_argument('--method-batch', type=int, default=10000)
    args = parser.parse_args()
    print(f'machine: {os.cpu_count()} cores, {platform.processor() or platform.machine()}, '
          f'Python {platform.python_version()}, NumPy {np.__version__}, Numba '
          f'{numba.__version__} with {numba.get_num_threads()} threads')
    for name, kwargs in (('paper mechanism, platform wrench only', PAPER),
                         ('with masses on all seven bodies', WITH_MASSES)):
        config = MechanismConfig(**kwargs)  # type: ignore[arg-type]
        cycle, moving = bench_cycle(config, args.cycles)
        batch = bench_batch(config, args.batch, args.repeats)
        print(f'[{name}]')
        print(f'  Mechanism.solve along a smooth path (FK warm start + solve + record): '
              f'median {cycle:.1f} us over {args.cycles} cycles')
        print(f'  Mechanism.solve_batch N={args.batch}: median {batch * 1e3:.0f} ms '
              f'= {args.batch / batch:,.0f} samples/s (FK included)')
        if kwargs is WITH_MASSES:
            print(f'  Mechanism.solve with leg rates and accelerations (inertia of all seven '
                  f'bodies), interleaved with the above: median {moving:.1f} us, '
                  f'+{100 * (moving / cycle - 1):.0f} %')
            batch = bench_batch(config, args.batch, args.repeats, moving=True)
            print(f'  Mechanism.solve_batch N={args.batch} with leg rates and accelerations: '
                  f'median {batch * 1e3:.0f} ms = {args.batch / batch:,.0f} samples/s')
    m = bench_methods(MechanismConfig(**WITH_MASSES), 2000, args.method_batch,  # type: ignore
                      args.repeats)
    print('[statics at the same poses and loads: decoupled vs the 42-unknown solve]')
    print(f'  single sample: decoupled {m["single_decoupled_us"]:.1f} us, 42 x 42 '
          f'{m["single_reference_us"]:.1f} us, ratio '
          f'{m["single_reference_us"] / m["single_decoupled_us"]:.1f}x')
    print(f'  batch N={args.method_batch}: decoupled {m["batch_decoupled_s"] * 1e3:.1f} ms, '
          f'42 x 42 {m["batch_reference_s"] * 1e3:.1f} ms, ratio '
          f'{m["batch_reference_s"] / m["batch_decoupled_s"]:.1f}x')


if __name__ == '__main__':
    main()
