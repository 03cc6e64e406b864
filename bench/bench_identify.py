#!/usr/bin/env python3
"""
Benchmark ``rps-force-identify``: fit time for 20 s and 10 min of 1 kHz data, and accuracy.

For each duration, the demo's exciting motion (``rps-force-demo --bag OUT --excite``:
the paper's machine carrying a payload its file does not hold, with friction, offsets
and 0.3 N of effort noise) is written to a bag once; then the installed command is run
on it as a user runs it (``--inertia --json``), ``--repeat`` times: the wall time of the
whole command (start-up, reading the bag, the fit, the file), and in process the read
and the fit apart. The accuracy is each fitted parameter against the demo's truth.

Prints medians with the machine's core count. Run it with the project's environment:
``.venv/bin/python bench/bench_identify.py``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from rps_force_monitor import Mechanism
from rps_force_monitor.analysis.identification import fit
from rps_force_monitor.bag.demo_bag import EXCITE_TRUTH, write_excite_bag
from rps_force_monitor.bag.motion import read_motion
from rps_force_monitor.params.file import read_params_file
from rps_force_monitor.params.share import paper_params_file


def _command(name: str) -> str:
    here = Path(sys.executable).parent / name
    return str(here) if here.exists() else name


def _accuracy(fitted: dict) -> list[str]:
    lines = []
    for key, true in EXCITE_TRUTH.items():
        if key == 'platform_inertia':
            continue  # fitted about c and moved: compared as the mass properties below
        got = np.atleast_1d(fitted[key])
        true = np.atleast_1d(true)
        lines.append(f'    {key:28s} truth {np.array2string(true, precision=4)}  fitted '
                     f'{np.array2string(got, precision=4)}  max error '
                     f'{np.abs(got - true).max():.2g}')
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--durations', type=float, nargs='+', default=[20.0, 600.0],
                        metavar='SECONDS', help='bag lengths, s (default 20 600)')
    parser.add_argument('--rate', type=float, default=1000.0, help='Hz (default 1000)')
    parser.add_argument('--repeat', type=int, default=3, help='runs per duration (default 3)')
    args = parser.parse_args()
    print(f'bench_identify: {os.cpu_count()} cores, {platform.processor() or platform.machine()}'
          f', Python {platform.python_version()}; --inertia, {args.rate:g} Hz')
    mechanism = Mechanism.from_params_file(paper_params_file())
    params = read_params_file(paper_params_file())
    work = Path(tempfile.mkdtemp(prefix='bench_identify_'))
    try:
        for seconds in args.durations:
            bag = work / f'excite_{seconds:g}s'
            start = time.perf_counter()
            cycles = write_excite_bag(bag, mechanism, duration=seconds, rate=args.rate)
            print(f'{seconds:g} s ({cycles} joint_states): bag written in '
                  f'{time.perf_counter() - start:.1f} s')
            walls, reads, fits, fitted = [], [], [], {}
            for k in range(args.repeat):
                output = work / f'fit_{k}.yaml'
                start = time.perf_counter()
                run = subprocess.run(
                    [_command('rps-force-identify'), str(bag), '--inertia', '--json', '--quiet',
                     '--output', str(output), '--force'], capture_output=True, text=True,
                    check=False, cwd=work)
                walls.append(time.perf_counter() - start)
                if run.returncode != 0:
                    print(run.stderr, file=sys.stderr)
                    return 1
                fitted = json.loads(run.stdout)['parameters']
                start = time.perf_counter()
                samples, _ = read_motion([bag], params)
                reads.append(time.perf_counter() - start)
                start = time.perf_counter()
                fit(mechanism.config, samples, inertia=True, window=11)
                fits.append(time.perf_counter() - start)
            print(f'  the command, median of {args.repeat}: {statistics.median(walls):.2f} s '
                  f'(in process: reading {statistics.median(reads):.2f} s, fitting '
                  f'{statistics.median(fits):.2f} s)')
            print('\n'.join(_accuracy(fitted)))
            shutil.rmtree(bag)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
