#!/usr/bin/env python3
"""
Benchmark the output bag's chunk compression: the replay's speed and bytes per cycle.

Writes an mcap bag of ``--cycles`` joint_states with a platform_wrench each (as
``bench_replay.py`` does, not timed), then times ``--repeat`` times, interleaved, whole
processes from spawn to exit:

* ``rps-force-replay INPUT --output OUT --quiet --storage mcap --compression C`` for
  each C of ``none``, ``zstd`` (the default) and ``lz4``, every output written (the
  node's 17 topics, /tf, the loads and /diagnostics, as the replay writes them);
* the raw I/O limit of ``bench_replay.py``: the input read without deserialising it and
  the replay's own output bytes written uncompressed, with no arithmetic.

Prints per setting the median seconds, cycles/s, the output's bytes per cycle (its
.mcap file over the cycles), and the ratios to the uncompressed replay and to the raw
limit, beside the targets (<= 600 bytes a cycle, <= 1.15x the uncompressed replay).
Run with the project's environment: ``.venv/bin/python bench/bench_compression.py``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import shutil
import statistics
import sys
import tempfile

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_replay as replay_bench  # noqa: E402 (beside this file)

SETTINGS = ('none', 'zstd', 'lz4')
TARGETS = {'bytes_per_cycle': 600.0, 'per_uncompressed': 1.15}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--cycles', type=int, default=100_000)
    parser.add_argument('--repeat', type=int, default=3, help='runs of each; medians')
    parser.add_argument('--workdir', type=Path, help='where the bags go (default: a temporary '
                                                     'folder, removed at the end)')
    args = parser.parse_args()
    replay_bench.SPAWN = replay_bench.Spawner()  # first, while this process is small
    work = Path(tempfile.mkdtemp(prefix='bench_compression_', dir=args.workdir))
    try:
        source = work / 'input'
        print(f'writing {args.cycles:,} cycles ...', file=sys.stderr, flush=True)
        replay_bench.make_input(source, args.cycles, 'mcap')
        seconds: dict[str, list[float]] = {name: [] for name in (*SETTINGS, 'raw')}
        sizes: dict[str, int] = {}
        me = [sys.executable, replay_bench.__file__]
        for k in range(args.repeat):
            for setting in SETTINGS:
                out = work / f'replay_{setting}'
                wall, _ = replay_bench.timed(
                    [replay_bench.replay_command(), str(source), '--output', str(out),
                     '--quiet', '--storage', 'mcap', '--compression', setting],
                    work / 'replay.log')
                seconds[setting].append(wall)
                (sizes[setting],) = [p.stat().st_size for p in out.glob('*.mcap')]
                if k == 0 and setting == 'none':
                    replay_bench.write_plan(out, work)  # what the raw limit writes
                shutil.rmtree(out)
            target = work / 'raw'
            wall, _ = replay_bench.timed(me + ['--role', 'raw', str(source), str(target),
                                               str(work), '--storage', 'mcap'],
                                         work / 'raw.log')
            seconds['raw'].append(wall)
            shutil.rmtree(target)
            print(f'run {k + 1}/{args.repeat}: '
                  + ', '.join(f'{name} {s[-1]:.2f} s' for name, s in seconds.items()),
                  file=sys.stderr, flush=True)
    finally:
        replay_bench.SPAWN.close()
        shutil.rmtree(work, ignore_errors=True)
    machine = replay_bench.machine()
    median = {name: statistics.median(s) for name, s in seconds.items()}
    print(f'{args.cycles:,} cycles, mcap, medians of {args.repeat} runs; '
          f'{machine["cores"]} cores, Python {machine["python"]}, rosbags {machine["rosbags"]}')
    print(f'{"setting":<8} {"seconds":>8} {"cycles/s":>9} {"B/cycle":>8} {"x none":>7} '
          f'{"x raw":>6}')
    for name in (*SETTINGS, 'raw'):
        size = f'{sizes[name] / args.cycles:8.0f}' if name in sizes else f'{"":8}'
        print(f'{name:<8} {median[name]:8.2f} {args.cycles / median[name]:9.0f} {size} '
              f'{median[name] / median["none"]:7.2f} {median[name] / median["raw"]:6.2f}')
    zstd_bytes = sizes['zstd'] / args.cycles
    zstd_ratio = median['zstd'] / median['none']
    print(f'zstd: {zstd_bytes:.0f} bytes a cycle '
          f'({"met" if zstd_bytes <= TARGETS["bytes_per_cycle"] else "MISSED"}, target <= '
          f'{TARGETS["bytes_per_cycle"]:g}); {zstd_ratio:.2f}x the uncompressed replay '
          f'({"met" if zstd_ratio <= TARGETS["per_uncompressed"] else "MISSED"}, target <= '
          f'{TARGETS["per_uncompressed"]:g})')


if __name__ == '__main__':
    main()
