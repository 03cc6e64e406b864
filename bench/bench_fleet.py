#!/usr/bin/env python3
"""
Benchmark rps-force-fleet: ``--bags`` bags of ``--cycles`` cycles, local workers and Ray.

Writes one bag of ``--cycles`` joint_states with a platform_wrench each (as
bench_replay.py writes its input, not timed) and copies it ``--bags`` times into an
archive of one folder per machine, then times the installed ``rps-force-fleet ARCHIVE
--output OUT --quiet`` from spawn to exit, into a new OUT each time, with ``--jobs 1``,
``--jobs 2`` and ``--ray auto`` (a local Ray started by the command itself: ray.init()
with this machine's cores). Each run's time includes the interpreter, the workers'
start (and Ray's), writing every output bag (unless ``--summaries-only``) and the
table. Prints the seconds, bags/s and cycles/s of each. The full figures: 40 bags of
20,000 cycles (the defaults); ``--bags 4 --cycles 2000`` is a smoke run. Run with the
project's environment: ``.venv/bin/python bench/bench_fleet.py``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import platform
import shutil
import subprocess
import sys
import tempfile
import time

from bench_replay import make_input


def fleet_command() -> str:
    """Return the installed rps-force-fleet beside this interpreter."""
    command = Path(sys.executable).parent / 'rps-force-fleet'
    if not command.exists():
        sys.exit(f'{command} is not installed: pip install ".[fleet]" into this environment')
    return str(command)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--bags', type=int, default=40)
    parser.add_argument('--cycles', type=int, default=20_000)
    parser.add_argument('--storage', choices=('sqlite3', 'mcap'), default='mcap')
    parser.add_argument('--modes', nargs='+', default=['jobs1', 'jobs2', 'ray'],
                        choices=('jobs1', 'jobs2', 'ray'))
    parser.add_argument('--summaries-only', action='store_true',
                        help='write no output bags (the table only)')
    args = parser.parse_args()
    command = fleet_command()
    flags = {'jobs1': ['--jobs', '1'], 'jobs2': ['--jobs', '2'], 'ray': ['--ray', 'auto']}
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED='0')
    print(f'{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python '
          f'{platform.python_version()}; {args.bags} bags x {args.cycles:,} cycles '
          f'({args.storage}), {"no output bags" if args.summaries_only else "output bags"}')
    with tempfile.TemporaryDirectory(prefix='bench_fleet_') as folder:
        work = Path(folder)
        one = work / 'one'
        seconds = make_input(one, args.cycles, args.storage)
        archive = work / 'archive'
        for k in range(args.bags):
            shutil.copytree(one, archive / f'robot{k % 8}' / f'shift{k:04d}')
        print(f'input written in {seconds:.1f} s (not timed)')
        print(f'{"mode":8s} {"seconds":>8s} {"bags/s":>8s} {"cycles/s":>10s}  exit')
        for mode in args.modes:
            out = work / f'out-{mode}'
            started = time.perf_counter()
            run = subprocess.run([command, str(archive), '--output', str(out), '--quiet',
                                  *flags[mode]] + (['--summaries-only'] * args.summaries_only),
                                 capture_output=True, text=True, env=env, check=False)
            elapsed = time.perf_counter() - started
            print(f'{mode:8s} {elapsed:8.2f} {args.bags / elapsed:8.2f} '
                  f'{args.bags * args.cycles / elapsed:10,.0f}  {run.returncode}', flush=True)
            if run.returncode not in (0, 3):
                print(run.stderr[-2000:], file=sys.stderr)
            shutil.rmtree(out, ignore_errors=True)


if __name__ == '__main__':
    main()
