#!/usr/bin/env python3
"""
Benchmark the load map: a million poses, the worst case over a six-sided wrench box.

By default the grid of the README (``--height 0.30 0.40 10 --tilt 20 100 --azimuth
1000``, 1,000,000 poses) on the paper's geometry with masses and every load rated,
a 5 kg payload and a box of half-widths (20, 20, 40 N, 2, 2, 2 N m): seven solves a
pose and 64 vertices for each of the 15 vector loads. The kernels are warmed up on a
small grid first (compiled or loaded from their cache), so the timing is the
computation alone: :func:`load_map` as ``rps-force-map`` calls it, without writing
the file. Prints poses/s for each repeat and the median; run it with the project's
environment: ``.venv/bin/python bench/bench_map.py``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numba
import numpy as np
from rps_force_monitor import MechanismConfig
from rps_force_monitor.analysis.load_map import CHUNK, load_map, pose_grid, ratings_of
from rps_force_monitor.params.records import MonitorConfig

CONFIG = MechanismConfig(base_radius=0.4, platform_radius=0.3, link_s_length=0.3,
                         link_t_length=0.3, platform_mass=4.0, link_s_mass=(1.0,) * 3,
                         link_t_mass=(0.8,) * 3)
MONITOR = MonitorConfig(actuator_force_rating=300.0, spherical_force_rating=300.0,
                        prismatic_force_rating=300.0, prismatic_moment_rating=60.0,
                        revolute_force_rating=300.0, revolute_moment_rating=60.0)
BOX = np.array([20.0, 20.0, 40.0, 2.0, 2.0, 2.0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--height', nargs=3, type=float, default=[0.30, 0.40, 10],
                        metavar=('MIN', 'MAX', 'N'))
    parser.add_argument('--tilt', nargs=2, type=float, default=[20.0, 100],
                        metavar=('MAX_DEG', 'N'))
    parser.add_argument('--azimuth', type=int, default=1000, metavar='N')
    parser.add_argument('--repeat', type=int, default=1)
    parser.add_argument('--chunk', type=int, default=CHUNK)
    args = parser.parse_args()
    heights = np.linspace(args.height[0], args.height[1], int(args.height[2]))
    tilts = np.radians(np.linspace(0.0, args.tilt[0], int(args.tilt[1])))
    azimuths = 2.0 * np.pi * np.arange(args.azimuth) / args.azimuth
    poses = pose_grid(heights, tilts, azimuths)
    ratings = ratings_of(MONITOR)
    start = time.perf_counter()
    load_map(CONFIG, ratings, poses[:: max(1, len(poses) // 1000)], payload=5.0,
             half_widths=BOX)
    print(f'warm-up (compile or load the kernels): {time.perf_counter() - start:.1f} s')
    print(f'{platform.machine()}, {os.cpu_count()} cores, Numba {numba.__version__} on '
          f'{numba.get_num_threads()} threads; {len(poses):,} poses, chunks of {args.chunk:,}')
    rates = []
    for _ in range(args.repeat):
        start = time.perf_counter()
        result = load_map(CONFIG, ratings, poses, payload=5.0, half_widths=BOX,
                          chunk=args.chunk)
        seconds = time.perf_counter() - start
        rates.append(len(poses) / seconds)
        print(f'  {seconds:.2f} s, {rates[-1]:,.0f} poses/s; reachable '
              f'{np.count_nonzero(result.reachable):,}')
    print(f'median: {statistics.median(rates):,.0f} poses/s')


if __name__ == '__main__':
    main()
