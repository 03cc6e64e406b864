"""Fleets of small bags the fleet tests write, and each bag's row as replay() gives it."""

from __future__ import annotations

import math
from pathlib import Path
import statistics

from bag_helpers import JOINT_STATE, joint_state, MS, REPLAY_PARAMS, T0, WRENCH, wrench, write_bag
import numpy as np
from rps_force_monitor import Mechanism
from rps_force_monitor.bag.replay import replay
from rps_force_monitor.monitoring.diagnostics import LOAD_KEYS

# The replay tests' mechanism with two ratings, so that fractions and times above exist.
RATINGS = {'actuator_force_rating': 150.0, 'revolute_moment_rating': 60.0}
FLEET_PARAMS = REPLAY_PARAMS + ''.join(f'    {k}: {v}\n' for k, v in RATINGS.items())
WARN, ERROR = 0.8, 1.0  # the defaults
_RATED = {'actuator_force': RATINGS['actuator_force_rating'],
          'revolute_moment': RATINGS['revolute_moment_rating']}


def rating(key: str) -> float:
    """Return a LOAD_KEYS key's rating in FLEET_PARAMS, 0 when it has none."""
    return _RATED.get(key.split('_', 1)[1], 0.0)


def scenario(mechanism: Mechanism, n: int, seed: int, *, bad=(), namespace: str = ''):
    """Return a bag's messages: cycles at 1 kHz, wrenches 0.2 ms ahead, ``bad`` unreachable."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    poses = mechanism.inverse_kinematics(0.33 + 0.05 * np.sin(3 * t), 2 * t,
                                         0.2 * np.abs(np.sin(5 * t)))
    messages = []
    for k in range(n):
        stamp = T0 + k * MS
        load = rng.normal(0, [20, 20, 40, 2, 2, 2]) * (1 + 0.4 * seed)
        messages.append((f'{namespace}/platform_wrench', stamp - MS // 5,
                         wrench(stamp - MS // 5, load)))
        # (0.1, 0.5, 0.5) m: within the stroke, closing no pose
        positions = [-0.2, 0.2, 0.2] if k in bad else poses.lengths[k] - 0.3
        messages.append((f'{namespace}/joint_states', stamp + MS // 10,
                         joint_state(stamp, positions)))
    return messages


def write_fleet(root: Path, mechanism: Mechanism, n: int = 200) -> dict[str, Path]:
    """
    Write three bags under ``root``; return them by expected machine name.

    robot0: sqlite3, every cycle solved; robot1: mcap, two refused; robot7: its topics
    in namespace /robot7, in a folder named ``cell``.
    """
    bags = {
        'robot0': write_bag(root / 'robot0' / 'shift1', scenario(mechanism, n, 0)),
        'robot1': write_bag(root / 'robot1' / 'shift1', scenario(mechanism, n, 1, bad=(5, 40)),
                            storage='mcap'),
        'robot7': write_bag(root / 'cell' / 'shift1', scenario(mechanism, n, 2,
                                                               namespace='/robot7'),
                            types={'/robot7/joint_states': JOINT_STATE,
                                   '/robot7/platform_wrench': WRENCH}),
    }
    return bags


def expected_row(bag: Path, params: dict, namespace: str = '') -> dict:
    """Return what replay() of the bag on its own gives, in the table's terms."""
    summary = replay(bag, None, params=params, joint_topic=f'{namespace}/joint_states',
                     wrench_topic=f'{namespace}/platform_wrench')
    series = summary.series
    row = {'cycles': summary.joint_states, 'solved': summary.solved,
           'refused': sum(summary.refused.values()), 'time_jumps': summary.time_jumps,
           'condition_number_max': summary.condition_number_max,
           'status': 'refusals' if summary.refused or summary.time_jumps else 'ok'}
    # Every cycle holds until the next one (solved or refused), the last for the median.
    cycles = sorted([(t, k) for k, t in enumerate(series.solved_t.tolist())]
                    + [(t, None) for t in series.refused_t.tolist()], key=lambda c: c[0])
    periods = [b[0] - a[0] for a, b in zip(cycles, cycles[1:])]
    holds = {}
    for i, (t, k) in enumerate(cycles):
        if k is not None:
            holds[k] = periods[i] if i < len(periods) else statistics.median(periods)
    loads = series.loads.astype(np.float64)
    for j, key in enumerate(LOAD_KEYS):
        value, stamp, _ = summary.peaks[key]
        row[f'{key}_peak'] = value
        row[f'{key}_peak_stamp_ns'] = stamp
        r = rating(key)
        row[f'{key}_peak_fraction'] = value / r if r else None
        for name, fraction in (('warn', WARN), ('error', ERROR)):
            row[f'{key}_above_{name}_s'] = (
                math.fsum(h for k, h in holds.items() if loads[k, j] > fraction * r)
                if r else None)
    return row


def assert_row(got: dict, want: dict) -> None:
    """Compare a table row with expected_row's: counts and stamps exactly, times to 1e-9 s."""
    for name, value in want.items():
        if name.endswith('_above_warn_s') or name.endswith('_above_error_s'):
            assert (got[name] is None) == (value is None), name
            if value is not None:
                assert abs(got[name] - value) < 1e-9, (name, got[name], value)
        else:
            assert got[name] == value, (name, got[name], value)
