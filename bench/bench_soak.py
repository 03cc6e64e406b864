#!/usr/bin/env python3
"""
Soak the live node: an hour at 1 kHz with every output subscribed, as a recorder would.

The real node of ``bench_node.py`` alone (no reference run), started as a user starts
it and pinned to a core of its own, its driver and sink on the other: cycles sent and
lost, the node's CPU over the hour, latency, and its resident memory (VmRSS) minute by
minute, with the growth after the first minute. Not part of the test suite: it takes
``--duration`` seconds (default 3600). Run it with the project's environment::

    .venv/bin/python bench/bench_soak.py                  # an hour, the sensor's cycle
    .venv/bin/python bench/bench_soak.py --efforts        # the drives' efforts instead
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
import tempfile
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_node  # noqa: E402 (the benchmark's own machinery, from its folder)

_SUMMARY = ('cpu_percent', 'cpu_ms_per_cycle', 'cycles_sent', 'focus_lost', 'any_lost',
            'latency_focus_p50_ms', 'latency_focus_p99_ms', 'latency_focus_max_ms',
            'steal_percent', 'rss_start_mb', 'rss_1min_mb', 'rss_end_mb',
            'rss_growth_mb_per_min')


def per_minute(samples: list[list[float]]) -> list[tuple[int, float]]:
    """Return the RSS sample nearest each whole minute of the run (MB), from minute 0."""
    out, minute = [], 0
    for t, mb in samples:
        if t >= minute * 60.0 - bench_node.RSS_PERIOD / 2:
            out.append((minute, mb))
            minute = int(t // 60.0) + 1
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--duration', type=float, default=3600.0,
                        help='seconds the driver sends for (default 3600)')
    parser.add_argument('--rate', type=float, default=1000.0, help='Hz (default 1000)')
    parser.add_argument('--efforts', action='store_true',
                        help='wrench_source efforts, joint_states with efforts')
    options = parser.parse_args()
    args = argparse.Namespace(
        rate=options.rate, duration=options.duration, repeat=1, outputs='all',
        inertia=False, efforts=options.efforts, pin_cores=True, wrench=not options.efforts,
        json=False, namespace=f'/soak_{os.getpid()}', role=None, node_name=None, out=None)
    (real,) = [t for t in bench_node.nodes_under_test(args) if t.label == 'real']
    print(f'soak: the real node, {args.duration:g} s at {args.rate:g} Hz, every output '
          f'subscribed, {os.cpu_count()} cores (node pinned to its own)', file=sys.stderr,
          flush=True)
    with tempfile.TemporaryDirectory(prefix='bench_soak_') as tmp:
        figures: dict[str, Any] = bench_node.measure(args, real, args.namespace, Path(tmp))
    print(f'machine: {os.cpu_count()} cores; {"efforts" if args.efforts else "sensor"} '
          f'cycle, {args.duration:g} s at {args.rate:g} Hz')
    for key in _SUMMARY:
        value = figures.get(key)
        print(f'  {key:28s} {"-" if value is None else round(value, 4)}')
    print('  RSS by minute, MB: ' + ', '.join(
        f'{minute}: {mb:.1f}' for minute, mb in per_minute(figures['rss_samples'])))


if __name__ == '__main__':
    main()
