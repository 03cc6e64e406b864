"""``rps-force-solve``: solve one pose from the command line (docs/interfaces.md)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
import json
import math
import os
import sys
from typing import Any

from rps_force_monitor.cli.arguments import (
    add_params_files, ArgumentParser, params_files, UsageError)
from rps_force_monitor.cli.outputs import (
    load_kernels, report_terminated, stop_on_signals, Terminated)
from rps_force_monitor.cli.progress import announce_compiling
from rps_force_monitor.core.loads import BODY_NAMES
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.core.results import Solution
from rps_force_monitor.errors import ConfigError, InputError, RpsForceMonitorError
from rps_force_monitor.params.records import MechanismConfig

__all__ = ['main', 'solution_to_json']

EXIT_UNSOLVABLE = 1
EXIT_USAGE = 2
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE: what a shell reports for a reader that went away


def _parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog='rps-force-solve',
        description='Actuator forces and joint reactions of a 3-RPS parallel mechanism at one '
                    'pose, by the screw-theory force-decoupling method (Zhao, Liu and Huang).',
        epilog="Loads are in base axes (N, N m), each force through its body's reference "
               'point: c for the platform, the link middles for links s and t. Exit status: 0 '
               'solved; 1 unsolvable pose (unreachable, beyond the stroke, singular, below '
               'the base, outside the parametrisation); 2 bad arguments or parameters file; '
               '141 the reader of the output went away (| head).')
    add_params_files(parser, 'the mechanism')
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument('--lengths', nargs=3, type=float, metavar=('L1', 'L2', 'L3'),
                       help='leg lengths (m), within leg_length_range')
    where.add_argument('--pose', nargs=3, type=float, metavar=('Z', 'AZIMUTH', 'TILT'),
                       help='platform height (m), tilt azimuth (deg) and tilt (deg, 0 to '
                            'below 90) instead of lengths: that very pose is solved, or '
                            'refused')
    parser.add_argument('--platform-wrench', nargs=6, type=float,
                        metavar=('FX', 'FY', 'FZ', 'MX', 'MY', 'MZ'),
                        help='wrench on the platform, force through its centre c')
    parser.add_argument('--body-wrench', nargs=7, action='append', default=[],
                        metavar=('BODY', 'FX', 'FY', 'FZ', 'MX', 'MY', 'MZ'),
                        help=f'wrench on one body ({", ".join(BODY_NAMES)}); repeatable')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--digits', type=int, default=2, metavar='N',
                        help='decimals in the table (default 2, as the paper prints)')
    return parser


def _body_wrenches(entries: list[list[str]]) -> dict[str, list[float]]:
    bodies: dict[str, list[float]] = {}
    for body, *values in entries:
        if body not in BODY_NAMES:
            raise UsageError(f'--body-wrench: unknown body {body!r}; expected one of '
                             f'{", ".join(BODY_NAMES)}')
        try:
            wrench = [float(x) for x in values]
        except ValueError as err:
            raise UsageError(f'--body-wrench {body}: {err}') from err
        previous = bodies.get(body, [0.0] * 6)
        bodies[body] = [a + b for a, b in zip(previous, wrench)]
    return bodies


def _plain(values: Iterable[Any]) -> list[float]:
    """Return floats with no negative zero (``x + 0.0`` turns -0.0 into 0.0)."""
    return [float(x) + 0.0 for x in values]


def solution_to_json(solution: Solution) -> dict[str, Any]:
    """Build the docs/interfaces.md JSON object of one solution."""
    reactions: dict[str, Any] = {}
    for k in range(3):
        limb = f'limb{k + 1}'
        reactions[f'{limb}_spherical'] = {'frame_id': f'{limb}_leg_top',
                                          'force': _plain(solution.spherical[k]),
                                          'torque': [0.0, 0.0, 0.0]}
        for name, wrench in (('prismatic', solution.prismatic[k]),
                             ('revolute', solution.revolute[k])):
            reactions[f'{limb}_{name}'] = {'frame_id': f'{limb}_leg_base',
                                           'force': _plain(wrench[:3]),
                                           'torque': _plain(wrench[3:])}
    return {
        'pose': {'position': _plain(solution.position),
                 'orientation_xyzw': _plain(solution.orientation_xyzw)},
        'leg_lengths': _plain(solution.lengths),
        'actuator_forces': {f'limb{k + 1}_prismatic': float(solution.actuator_forces[k]) + 0.0
                            for k in range(3)},
        'reactions': reactions,
        'condition_number': solution.condition_number,
        'residual': solution.residual,
    }


def format_table(solution: Solution, digits: int = 2) -> str:
    """Lay the solution out as the paper's Table I: rows A, S, P, R per limb."""
    width = max(8, digits + 6)
    dash = '-'.rjust(width)

    def cell(x: float) -> str:
        return f'{round(float(x), digits) + 0.0:{width}.{digits}f}'  # + 0.0: no '-0.00'

    header = '    ' + ''.join(h.rjust(width) for h in ('f_u', 'f_v', 'f_w', 'm_u', 'm_v', 'm_w'))

    def row(values: Any) -> str:
        return '  '.join(f'{round(float(x), 6) + 0.0:.6f}' for x in values)

    lines = [f'leg lengths (m): {row(solution.lengths)}',
             f'platform position (m): {row(solution.position)}   orientation (x y z w): '
             f'{row(solution.orientation_xyzw)}',
             '', header]
    for k in range(3):
        i = k + 1
        p, r, s = solution.prismatic[k], solution.revolute[k], solution.spherical[k]
        lines += [
            f'A{i}  ' + dash + dash + cell(solution.actuator_forces[k]) + dash * 3,
            f'S{i}  ' + ''.join(cell(x) for x in s) + dash * 3,
            f'P{i}  ' + cell(p[0]) + cell(p[1]) + dash + ''.join(cell(x) for x in p[3:]),
            f'R{i}  ' + ''.join(cell(x) for x in r[:3]) + dash + cell(r[4]) + cell(r[5]),
        ]
    lines += ['', 'forces in N, moments in N m; S in limb{i}_leg_top axes, P and R in '
              'limb{i}_leg_base axes about A_i',
              f'condition number {solution.condition_number:.4g}, '
              f'equilibrium residual {solution.residual:.2g}']
    return '\n'.join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; return its exit status."""
    try:
        args = _parser().parse_args(argv)
        bodies = _body_wrenches(args.body_wrench)
        if args.digits < 0 or args.digits > 12:
            raise UsageError(f'--digits {args.digits}: expected 0 to 12')
        from rps_force_monitor.params.file import read_params_files  # YAML only here
        params = read_params_files(params_files(args))
        mechanism = Mechanism(MechanismConfig.from_params(params))
        announce_compiling('rps-force-solve')
        with stop_on_signals():
            load_kernels(lambda: mechanism.warm_up(batch=False))
        if args.pose is not None:
            if not all(math.isfinite(x) for x in args.pose):
                raise UsageError(f'--pose {" ".join(f"{x:g}" for x in args.pose)}: Z, AZIMUTH '
                                 'and TILT must be finite numbers')
            z, azimuth, tilt = args.pose
            solution = mechanism.solve_pose(z, math.radians(azimuth), math.radians(tilt),
                                            args.platform_wrench, bodies)
        else:
            solution = mechanism.solve(args.lengths, args.platform_wrench, bodies)
    except Terminated as err:  # while the kernels load: nothing printed yet
        return report_terminated('rps-force-solve', err)
    except (UsageError, RpsForceMonitorError) as err:
        print(f'ERROR: {err}', file=sys.stderr)
        # Bad arguments and parameters are 2; a pose that cannot be solved (unreachable,
        # beyond the stroke, singular, ...) is 1.
        usage = isinstance(err, (UsageError, ConfigError, InputError))
        return EXIT_USAGE if usage else EXIT_UNSOLVABLE
    text = json.dumps(solution_to_json(solution)) if args.json else format_table(
        solution, args.digits)
    try:
        print(text)
        sys.stdout.flush()
    except BrokenPipeError:
        # The reader went away (``| head``): say nothing more, and keep the interpreter's
        # own flush at exit from failing again on the closed pipe.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
