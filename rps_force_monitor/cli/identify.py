"""
``rps-force-identify``: payload, friction and effort offsets from bags of free motion.

Reads ``joint_states`` (positions, velocities when present, the actuator joints'
efforts) from one or more bags, fits the parameters of
:mod:`rps_force_monitor.analysis.identification` by least squares with the geometry and
the links' mass properties of the parameters file held fixed, and writes them as a ROS 2
parameters file that the node and the replay take beside the machine's own
(docs/interfaces.md 3.8). Outputs are staged and moved into place only when all are done.
"""

from __future__ import annotations

from collections.abc import Sequence
import contextlib
import datetime
import json
import math
from pathlib import Path
import sys
from typing import Any

import numpy as np

from rps_force_monitor.cli.arguments import (
    add_params_files, ArgumentParser, params_files, UsageError)
from rps_force_monitor.cli.outputs import (
    check_apart, check_output, commit_all, load_kernels, run_stopping_on_signals,
    StagedOutput)
from rps_force_monitor.cli.progress import announce_compiling
from rps_force_monitor.errors import RpsForceMonitorError

__all__ = ['main']

PROG = 'rps-force-identify'
EXIT_OK, EXIT_FAILED = 0, 2


def _parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description='Identify a 3-RPS machine from bags of its free motion: the platform '
                    'mass and mass centre as carried (the tool or payload included; with '
                    '--inertia its inertia tensor), and per actuator the Coulomb and viscous '
                    'friction and the effort offset, by linear least squares on the '
                    "joint_states efforts. The geometry and the links' mass properties come "
                    'from the parameters file and are held fixed.',
        epilog='The motion must be free (nothing touching the platform) and must move every '
               'leg both ways at several speeds: a bag at rest cannot give friction, and the '
               'command refuses (exit 2, naming the parameters the motion does not excite) '
               'rather than print numbers. Exit status: 0 fitted and written; 2 bad '
               'arguments, parameters or bags, or a motion that does not excite the '
               'parameters (nothing written); 130 / 143 stopped by SIGINT / SIGTERM.')
    parser.add_argument('bags', nargs='+', metavar='BAG', type=Path,
                        help='bags of free motion (folders or storage files, sqlite3 or mcap)')
    add_params_files(parser, 'the machine (geometry, links, actuator_joints, '
                             'length_offsets)')
    parser.add_argument('--output', metavar='FIT.yaml', type=Path, required=True,
                        help='the fitted parameters, a ROS 2 parameters file')
    parser.add_argument('--report', metavar='FIT.png', type=Path,
                        help='draw measured against predicted efforts per actuator with the '
                             'residual, and the parameters with their error bars (needs '
                             'matplotlib)')
    parser.add_argument('--json', action='store_true',
                        help='print the fit as JSON on stdout instead of the summary')
    parser.add_argument('--inertia', action='store_true',
                        help="also fit the platform's inertia tensor (the motion must excite "
                             'it: tilting at speed)')
    parser.add_argument('--joint-states-topic', default='/joint_states', metavar='TOPIC',
                        help='the sensor_msgs/JointState topic (default /joint_states)')
    parser.add_argument('--smooth', type=float, default=0.01, metavar='SECONDS',
                        help='width of the zero-phase moving average applied alike to the '
                             'regressor and the efforts, rounded to an odd number of '
                             'samples (default 0.01 s; 0: none)')
    parser.add_argument('--force', action='store_true', help='replace existing outputs')
    parser.add_argument('--quiet', action='store_true', help='no progress on stderr')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; return its exit status."""
    return run_stopping_on_signals(PROG, _main, argv)


def _main(argv: Sequence[str] | None) -> int:
    from rps_force_monitor.analysis.identification import (
        fit, fitted_parameters, physical_inertia)
    from rps_force_monitor.bag.motion import read_motion
    from rps_force_monitor.core.mechanism import Mechanism
    from rps_force_monitor.monitoring.node_cycle import warm_up_monitor
    from rps_force_monitor.params.file import read_params_files
    from rps_force_monitor.params.records import MechanismConfig, MonitorConfig

    try:
        args = _parser().parse_args(argv)
        files = params_files(args)
        params = read_params_files(files)
        mechanism_config = MechanismConfig.from_params(params)
        deadband = MonitorConfig.from_params(params).friction_velocity_deadband
        _check(args, files)
        if not args.quiet:
            announce_compiling(PROG)
        load_kernels(lambda: warm_up_monitor(Mechanism(mechanism_config)))
        say = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
        unfinished: list[str] = []  # bags whose recorder died: their intact part read
        samples, skipped = read_motion(args.bags, params, joint_topic=args.joint_states_topic,
                                       progress=say, warn=unfinished.append)
        period = float(np.median(np.diff(samples.stamps_ns))) * 1e-9 if len(samples) > 1 else 0
        window = max(1, int(round(args.smooth / period))) | 1 if period > 0 else 1
        result = fit(mechanism_config, samples, inertia=args.inertia, deadband=deadband,
                     window=window)
        # A friction below zero (its range's floor) is held at 0 and the rest refitted,
        # so that the file written still fits the motion.
        negative = [name for name, value in zip(result.names, result.values)
                    if 'friction' in name and value < 0.0]
        adjusted = [f'{name} fitted {result.value(name):.4g}, below 0: held at 0 and the '
                    'other parameters refitted' for name in negative]
        if negative:
            result = fit(mechanism_config, samples, inertia=args.inertia, deadband=deadband,
                         window=window, zero=negative)
        values = fitted_parameters(result, args.inertia)
        if 'platform_inertia' in values:
            fitted_tensor = values['platform_inertia']
            values['platform_inertia'], moved = physical_inertia(fitted_tensor)
            if moved:
                adjusted.append('platform_inertia = ' + ', '.join(
                    f'{x:.4g}' for x in fitted_tensor) + ' is not a physical tensor (its '
                    'principal moments break the triangle inequality or go below 0: the '
                    'motion excites it too little): written as the nearest physical one')
        with contextlib.ExitStack() as stack:
            output = stack.enter_context(StagedOutput(args.output))
            report = None if args.report is None else stack.enter_context(
                StagedOutput(args.report))
            output.temporary.write_text(_yaml(values, result, args, skipped),
                                        encoding='utf-8')
            if report is not None:
                from rps_force_monitor.analysis.identification_plot import plot_fit
                plot_fit(result, report.temporary)
            commit_all([output, report])
    except (UsageError, RpsForceMonitorError, OSError) as err:
        print(f'ERROR: {" ".join(str(err).splitlines())}', file=sys.stderr)
        return EXIT_FAILED
    for line in unfinished + adjusted:
        print(f'WARNING: {line}', file=sys.stderr)
    if args.json:
        print(json.dumps(_json(result, values, adjusted, skipped, unfinished), indent=2))
    else:
        print('\n'.join(_summary(result, skipped, args.output)))
    return EXIT_OK


def _check(args: Any, files: list[Path]) -> None:
    inputs = [*files, *args.bags]
    check_output(args.output, option='--output', inputs=inputs, force=args.force,
                 suffixes=('.yaml', '.yml'))
    if args.report is not None:
        from rps_force_monitor.bag.plot import formats
        check_output(args.report, option='--report', inputs=inputs, force=args.force,
                     suffixes=formats())
    check_apart({'--output': args.output, '--report': args.report})
    if not math.isfinite(args.smooth) or args.smooth < 0:
        raise UsageError(f'--smooth {args.smooth:g}: expected seconds >= 0')


def _yaml(values: dict[str, Any], result: Any, args: Any, skipped: int) -> str:
    """Return the parameters file: the fitted keys, each with its standard error noted."""
    errors = dict(zip(result.names, result.standard_errors.tolist()))
    when = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')
    rms = ' '.join(f'{x:.3g}' for x in result.rms)
    held = ' '.join(f'{x:.3g}' for x in result.holdout_rms)
    lines = [f'# {PROG}: fitted {when} from {", ".join(str(b) for b in args.bags)}',
             f'# {result.samples} samples ({skipped} joint_states skipped); condition number '
             f'{result.condition_number:.3g}; RMS residual per actuator {rms} N; held out '
             f'{held} N',
             "# Give it after the machine's own file, to the node (rps-force-monitor --ros-args "
             '--params-file machine.yaml --params-file FIT.yaml) or to rps-force-replay, '
             '-solve and -fleet (--params-file machine.yaml --params-file FIT.yaml).',
             '/**:', '  ros__parameters:']
    for key, value in values.items():
        text = (f'{value!r}' if isinstance(value, float)
                else '[' + ', '.join(repr(float(x)) for x in value) + ']')
        lines.append(f'    {key}: {text}')
    lines.append('# standard errors: ' + ', '.join(f'{name} {error:.3g}'
                                                   for name, error in errors.items()))
    return '\n'.join(lines) + '\n'


def _json(result: Any, values: dict[str, Any], adjusted: list[str], skipped: int,
          unfinished: list[str]) -> dict[str, Any]:
    return {'parameters': values, 'samples': result.samples, 'skipped': skipped,
            'condition_number': result.condition_number,
            'fitted': {name: {'value': float(v), 'standard_error': float(e)}
                       for name, v, e in zip(result.names, result.values,
                                             result.standard_errors)},
            'rms_residual': result.rms.tolist(),
            'holdout_rms_residual': result.holdout_rms.tolist(),
            'adjusted': adjusted, 'unfinished': unfinished}


def _summary(result: Any, skipped: int, output: Path) -> list[str]:
    lines = [f'fitted {len(result.names)} parameters to {result.samples} samples; condition '
             f'number {result.condition_number:.3g}']
    if skipped:
        lines.append(f'skipped {skipped} joint_states: positions refused, or efforts of the '
                     'actuator joints missing or non-finite')
    for name, value, error in zip(result.names, result.values, result.standard_errors):
        lines.append(f'  {name:28s} {value:12.5g} +- {error:.3g}')
    lines.append('RMS residual per actuator ' + ', '.join(f'{x:.3g}' for x in result.rms)
                 + ' N; held out (the last fifth predicted from the rest) '
                 + ', '.join(f'{x:.3g}' for x in result.holdout_rms) + ' N')
    lines.append(f'wrote {output}')
    return lines


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
