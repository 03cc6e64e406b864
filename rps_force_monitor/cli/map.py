"""``rps-force-map``: worst-case load maps over a grid of poses (docs/interfaces.md, 3.7)."""

from __future__ import annotations

from collections.abc import Sequence
import contextlib
import math
from pathlib import Path
import sys
import time
from typing import Any, IO

import numpy as np

from rps_force_monitor.analysis.load_map import (
    JOINT_NAMES, load_map, LoadMap, pose_grid, PoseStatus, ratings_of)
from rps_force_monitor.analysis.load_map import warm_up as warm_up_load_map
from rps_force_monitor.cli.arguments import ArgumentParser, UsageError
from rps_force_monitor.cli.outputs import (
    check_apart, check_output, commit_all, load_kernels, raise_if_stopped, report_terminated,
    StagedOutput, stop_on_signals, Terminated)
from rps_force_monitor.cli.progress import announce_compiling, duration
from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.params.records import MechanismConfig, MonitorConfig
from rps_force_monitor.params.share import paper_params_file

__all__ = ['MAX_POSES', 'main']

PROG = 'rps-force-map'
EXIT_FAILED = 1
EXIT_USAGE = 2
# About 350 bytes a pose in memory and in the file: 3.5 GB at this many.
MAX_POSES = 10_000_000
_WRENCH = ('FX', 'FY', 'FZ', 'MX', 'MY', 'MZ')


def _parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description='Worst-case actuator forces and joint reactions of a 3-RPS parallel '
                    'mechanism over a grid of poses, the process wrench anywhere in a box: '
                    'each load as a fraction of its rating, and the condition number.',
        epilog='Poses: every height, tilt and tilt azimuth of the grid, no torsion. Loads: '
               'the configured gravity on the configured masses, the payload at the '
               "platform's mass centre, and the process wrench on the platform (base axes, "
               'force through the platform centre c, moment about c) anywhere in the box '
               'CENTRE +- HALF-WIDTHS. Poses below the base, beyond the stroke or singular '
               '(condition number above condition_number_limit) are marked unreachable, '
               'with NaN numbers. Exit status: 0 done; 1 an output could not be written; 2 '
               'bad arguments or parameters file; 130/143 stopped by SIGINT/SIGTERM, nothing '
               'written.')
    parser.add_argument('--params-file', metavar='FILE', type=Path,
                        help='ROS 2 parameters file: the mechanism, its ratings and '
                             'condition_number_warn (default: the installed paper_3rps.yaml, '
                             "the paper's mechanism, unrated)")
    parser.add_argument('--output', metavar='OUT.npz', type=Path, required=True,
                        help='the map (NumPy .npz, docs/interfaces.md 3.7)')
    parser.add_argument('--plot', metavar='OUT.png', type=Path,
                        help='also draw a polar map per height (PNG; needs matplotlib)')
    parser.add_argument('--force', action='store_true', help='replace existing outputs')
    parser.add_argument('--height', nargs=3, metavar=('MIN', 'MAX', 'N'), required=True,
                        help='N platform-centre heights from MIN to MAX (m), both included')
    parser.add_argument('--tilt', nargs=2, metavar=('MAX_DEG', 'N'), required=True,
                        help='N tilts from 0 to MAX_DEG (deg, below 90), both included')
    parser.add_argument('--azimuth', metavar='N', required=True,
                        help='N tilt azimuths, 360/N deg apart from 0')
    parser.add_argument('--payload', metavar='KG', default='0',
                        help="mass at the platform's mass centre, under the configured "
                             'gravity (kg, default 0)')
    parser.add_argument('--wrench-box', nargs=6, metavar=_WRENCH, default=['0'] * 6,
                        help='half-widths of the process wrench (N, N m, >= 0; default 0)')
    parser.add_argument('--wrench-centre', nargs=6, metavar=_WRENCH, default=['0'] * 6,
                        help='centre of the box (N, N m; default 0)')
    parser.add_argument('--quiet', action='store_true', help='no progress on stderr')
    return parser


def _number(option: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f'{option}: {text!r} is not a number') from None
    if not math.isfinite(value):
        raise UsageError(f'{option}: {text!r} must be finite')
    return value


def _count(option: str, text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f'{option}: N {text!r} is not a whole number') from None
    if value < 1:
        raise UsageError(f'{option}: N {value} must be at least 1')
    return value


def _axes(args: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    low, high = (_number('--height', x) for x in args.height[:2])
    heights_n = _count('--height', args.height[2])
    if high < low:
        raise UsageError(f'--height {low:g} {high:g}: MAX must not be below MIN')
    if heights_n == 1 and high != low:
        raise UsageError(f'--height {low:g} {high:g} 1: one height needs MIN = MAX')
    tilt, tilts_n = _number('--tilt', args.tilt[0]), _count('--tilt', args.tilt[1])
    if not 0.0 <= tilt < 90.0:
        raise UsageError(f'--tilt {tilt:g}: MAX_DEG must be in [0, 90) deg (a tilt the other '
                         'way is the same tilt at the azimuth + 180 deg)')
    if tilts_n == 1 and tilt != 0.0:
        raise UsageError(f'--tilt {tilt:g} 1: one tilt is tilt 0 alone; give MAX_DEG 0')
    azimuths_n = _count('--azimuth', args.azimuth)
    total = heights_n * tilts_n * azimuths_n
    if total > MAX_POSES:
        raise UsageError(f'--height, --tilt, --azimuth: {total:,} poses; at most '
                         f'{MAX_POSES:,} (about 350 bytes each in memory and in the file)')
    return (np.linspace(low, high, heights_n), np.radians(np.linspace(0.0, tilt, tilts_n)),
            2.0 * math.pi * np.arange(azimuths_n) / azimuths_n)


class _Progress:
    """Poses done on stderr: a bar on a terminal, a line per quarter otherwise."""

    def __init__(self, stream: IO[str] | None) -> None:
        self.stream = stream
        self.tty = stream is not None and stream.isatty()
        self.start = time.monotonic()
        self.quarter = 0
        self.drawn = False

    def __call__(self, done: int, total: int) -> None:
        raise_if_stopped()  # between chunks: a signal whose exception was swallowed
        if self.stream is None:
            return
        elapsed = max(time.monotonic() - self.start, 1e-9)
        rate = done / elapsed
        left = (total - done) / rate if done else math.inf
        text = f'{done:,}/{total:,} poses, {rate:,.0f} poses/s, {duration(left)} left'
        if self.tty:
            bar = '#' * int(30 * done / max(total, 1))
            self.stream.write(f'\rmap [{bar:30s}] {100 * done / max(total, 1):5.1f}% {text} ')
            self.stream.flush()
            self.drawn = True
        elif 4 * done // max(total, 1) > self.quarter:
            self.quarter = 4 * done // max(total, 1)
            self.stream.write(f'{PROG}: {text}\n')
            self.stream.flush()

    def close(self) -> None:
        if self.tty and self.drawn and self.stream is not None:
            self.stream.write('\n')
            self.stream.flush()


def _save(path: Path, result: LoadMap, inputs: dict[str, Any]) -> None:
    arrays = {
        'poses': result.poses, 'leg_lengths': result.leg_lengths,
        'joint_names': np.array(JOINT_NAMES), 'worst_load': result.worst_load,
        'worst_fraction': result.worst_fraction, 'condition_number': result.condition_number,
        'reachable': result.reachable, 'status': result.status,
        'status_names': np.array([s.name.lower() for s in PoseStatus]),
        'ratings': result.ratings, **inputs}
    with open(path, 'wb') as stream:  # a file object: savez adds no '.npz' to the name
        np.savez(stream, **arrays)


def _where(pose: np.ndarray) -> str:
    return (f'height {pose[0]:.4g} m, tilt {math.degrees(pose[2]):.4g} deg, azimuth '
            f'{math.degrees(pose[1]):.4g} deg')


def _summary(result: LoadMap, seconds: float) -> list[str]:
    n = len(result)
    reachable = int(np.count_nonzero(result.reachable))
    singular = int(np.count_nonzero(result.status == PoseStatus.SINGULAR))
    unreachable = n - reachable - singular
    lines = [f'poses {n:,}: reachable {reachable:,}, singular {singular:,}, unreachable '
             f'{unreachable:,} (outside the parametrisation, below the base or beyond the '
             f'stroke); {seconds:.1f} s, {n / max(seconds, 1e-9):,.0f} poses/s']
    rated = result.ratings > 0.0
    if not np.any(rated):
        lines.append('no load is rated (the *_rating parameters are 0): every fraction is NaN')
        if reachable:
            actuators = result.worst_load[:, :3]
            k = int(np.nanargmax(actuators))
            pose, joint = divmod(k, 3)
            lines.append(f'largest worst-case actuator force: {actuators[pose, joint]:.4g} N, '
                         f'{JOINT_NAMES[joint]} at {_where(result.poses[pose])}')
        return lines
    fractions = np.where(np.isfinite(result.worst_fraction), result.worst_fraction, -np.inf)
    largest = np.max(fractions, axis=1)
    safe = result.reachable & (largest < 1.0)
    lines.append(f'safe (reachable, every rated load below its rating over the whole box): '
                 f'{np.count_nonzero(safe):,} poses, {100.0 * np.count_nonzero(safe) / n:.1f} % '
                 'of the grid')
    if reachable:
        k = int(np.argmax(fractions))
        pose, joint = divmod(k, len(JOINT_NAMES))
        lines.append(f'worst: {JOINT_NAMES[joint]} at {100.0 * fractions[pose, joint]:.1f} % of '
                     f'its rating ({result.worst_load[pose, joint]:.4g} of '
                     f'{result.ratings[joint]:g}) at {_where(result.poses[pose])}')
    return lines


def _run(args: Any) -> int:
    heights, tilts, azimuths = _axes(args)
    payload = _number('--payload', args.payload)
    if payload < 0.0:
        raise UsageError(f'--payload {payload:g}: a mass must not be negative')
    half_widths = np.array([_number('--wrench-box', x) for x in args.wrench_box])
    if np.any(half_widths < 0.0):
        raise UsageError(f'--wrench-box {" ".join(args.wrench_box)}: half-widths must not be '
                         'negative')
    centre = np.array([_number('--wrench-centre', x) for x in args.wrench_centre])
    params_file: Path = args.params_file or paper_params_file()
    for option, path, suffix in (('--output', args.output, '.npz'),
                                 ('--plot', args.plot, '.png')):
        if path is not None:
            check_output(path, option=option, inputs=[params_file], force=args.force,
                         suffixes=(suffix,))
    check_apart({'--output': args.output, '--plot': args.plot})
    if args.plot is not None:
        try:
            import matplotlib  # noqa: F401 (only to know it is there, before the work)
        except ImportError:
            raise UsageError('--plot needs matplotlib: pip install matplotlib (the plot extra '
                             'has it)') from None
    from rps_force_monitor.params.file import read_params_file  # YAML only here
    params = read_params_file(params_file)
    if not args.quiet:
        announce_compiling(PROG)
    params_text = params_file.read_text(encoding='utf-8')  # saved with the map
    mechanism = MechanismConfig.from_params(params)
    monitor = MonitorConfig.from_params(params)
    poses = pose_grid(heights, tilts, azimuths)
    progress = _Progress(None if args.quiet else sys.stderr)
    started = time.monotonic()
    with stop_on_signals():
        load_kernels(warm_up_load_map)
        try:
            result = load_map(mechanism, ratings_of(monitor), poses, payload=payload,
                              wrench_centre=centre, half_widths=half_widths,
                              progress=progress)
        finally:
            progress.close()
        seconds = time.monotonic() - started
        inputs = {
            'heights': heights, 'tilts': tilts, 'azimuths': azimuths,
            'grid_shape': np.array([len(heights), len(tilts), len(azimuths)]),
            'payload': np.float64(payload), 'gravity': np.array(mechanism.gravity),
            'wrench_centre': centre, 'wrench_half_widths': half_widths,
            'condition_number_warn': np.float64(monitor.condition_number_warn),
            'condition_number_limit': np.float64(mechanism.condition_number_limit),
            'leg_length_range': np.array(mechanism.leg_length_range),
            'params_file': np.array(str(params_file.resolve())),
            'params_text': np.array(params_text)}
        with contextlib.ExitStack() as stack:
            npz = stack.enter_context(StagedOutput(args.output))
            png = None if args.plot is None else stack.enter_context(StagedOutput(args.plot))
            _save(npz.temporary, result, inputs)
            if png is not None:
                from rps_force_monitor.analysis.picture import draw_load_map
                draw_load_map(result, (len(heights), len(tilts), len(azimuths)),
                              png.temporary, heights=heights, tilts=tilts, azimuths=azimuths,
                              condition_warn=monitor.condition_number_warn,
                              condition_limit=mechanism.condition_number_limit)
            commit_all([npz, png])
    for line in _summary(result, seconds):
        print(line)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; return its exit status."""
    try:
        return _run(_parser().parse_args(argv))
    except (UsageError, RpsForceMonitorError) as err:
        text = ' '.join(str(err).splitlines())
        print(f'ERROR: {text}', file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:  # writing the outputs: a full disk, say
        print(f'ERROR: {err}', file=sys.stderr)
        return EXIT_FAILED
    except Terminated as err:
        return report_terminated(PROG, err)


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
