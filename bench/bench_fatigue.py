#!/usr/bin/env python3
"""
Benchmark ``rps-force-replay --fatigue``: the replay with and without the rainflow counts.

Writes bench_replay's input bag of ``--cycles`` cycles (a smooth motion, a constant
wrench; not timed), then times ``--repeat`` times, interleaved, the whole installed
``rps-force-replay INPUT --output OUT --quiet`` with and without ``--fatigue F.csv``
(spawn to exit, peak RSS, as bench_replay does), and prints the medians and the
overhead. It also times the counter alone (``FatigueCounter``, in this process) on the
same number of cycles of white noise in all 42 signals, the worst case: two thirds of
the samples are turning points. Run with the project's environment:
``.venv/bin/python bench/bench_fatigue.py``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import shutil
import statistics
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_replay  # noqa: E402, I100 (beside this file)


def counter_alone(cycles: int) -> None:
    """Time FatigueCounter alone: on the input's rows (from the API), with 1 % noise, on noise."""
    from rps_force_monitor.core.mechanism import Mechanism
    from rps_force_monitor.monitoring.fatigue import FatigueCounter, SIGNALS
    from rps_force_monitor.params.share import share_directory

    mechanism = Mechanism.from_params_file(share_directory() / 'config' / 'paper_3rps.yaml')
    t = np.arange(cycles) * 1e-3  # bench_replay.make_input's motion and wrench
    lengths = mechanism.inverse_kinematics(0.35 + 0.04 * np.sin(1.1 * t), 0.8 * t,
                                           np.radians(10.0) * np.abs(np.sin(0.5 * t))).lengths
    batch = mechanism.solve_batch(lengths, np.array([1.0, 2.0, -60.0, 0, 0, 0.1]),
                                  platform_wrench_frame='base')
    rows = batch.rows[batch.ok.astype(bool)]
    rng = np.random.default_rng(0)
    noisy = rows * (1 + 0.01 * rng.normal(size=rows.shape))
    noise = np.zeros_like(rows)
    noise[:, [s.column for s in SIGNALS]] = rng.normal(size=(len(rows), len(SIGNALS)))
    for label, data in (("the input's rows", rows), ('the same with 1 % noise', noisy),
                        ('white noise in all 42 signals (the worst case)', noise)):
        counter = FatigueCounter()
        started = time.perf_counter()
        for first in range(0, len(data), 8192):
            counter.add_rows(data[first:first + 8192])
        results = counter.results()
        seconds = time.perf_counter() - started
        print(f'the counter alone, {len(data):,} cycles of {label}: {seconds:.3f} s '
              f'({len(data) / seconds:,.0f} cycles/s; a median of '
              f'{statistics.median(r.cycles for r in results):,.1f} rainflow cycles a signal)')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--cycles', type=int, default=100_000)
    parser.add_argument('--storage', choices=sorted(bench_replay.PLUGINS), default='mcap')
    parser.add_argument('--repeat', type=int, default=3, help='runs of each; medians')
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix='bench_fatigue_'))
    bench_replay.SPAWN = bench_replay.Spawner()
    try:
        source = work / 'input'
        written = bench_replay.make_input(source, args.cycles, args.storage)
        print(f'input: {args.cycles:,} cycles ({args.storage}) written in {written:.1f} s',
              file=sys.stderr)
        command = [bench_replay.replay_command(), str(source), '--quiet']
        runs: dict[str, list[tuple[float, float]]] = {'plain': [], 'fatigue': []}
        for k in range(args.repeat):
            for name in runs:
                out = work / f'out_{name}'
                extra = ['--fatigue', str(work / 'fatigue.csv')] if name == 'fatigue' else []
                runs[name].append(bench_replay.timed(command + ['--output', str(out)] + extra,
                                                     work / f'{name}.log'))
                shutil.rmtree(out)
                (work / 'fatigue.csv').unlink(missing_ok=True)
        median = {name: statistics.median(s for s, _ in samples)
                  for name, samples in runs.items()}
        rss = {name: max(r for _, r in samples) for name, samples in runs.items()}
        print(f'replay of {args.cycles:,} cycles ({args.storage}), whole process, medians of '
              f'{args.repeat}: without --fatigue {median["plain"]:.2f} s (peak RSS '
              f'{rss["plain"]:.0f} MB), with --fatigue {median["fatigue"]:.2f} s (peak RSS '
              f'{rss["fatigue"]:.0f} MB): overhead {median["fatigue"] - median["plain"]:+.2f} s '
              f'({100 * (median["fatigue"] / median["plain"] - 1):+.1f} %)')
        print('  samples (s): ' + '; '.join(
            f'{name} ' + ', '.join(f'{s:.2f}' for s, _ in samples)
            for name, samples in runs.items()))
        counter_alone(args.cycles)
    finally:
        bench_replay.SPAWN.close()
        shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    main()
