"""
``rps-force-replay --fatigue``: the rainflow counts of the API's cycles, in a CSV per signal.

The reference solves every cycle with :meth:`Mechanism.solve` and counts each signal's
whole history with the ``rainflow`` package directly, never through the replay.
"""

from __future__ import annotations

import csv
import math
import subprocess

from bag_helpers import joint_state, MS, T0, wrench, write_bag
from fatigue_helpers import api_histories
from helpers import installed_command, pip_only
import numpy as np
import pytest
from rps_force_monitor.bag.replay import replay
from rps_force_monitor.monitoring.fatigue import SIGNALS
from rps_force_monitor.params.file import read_params_file

rainflow = pip_only('rainflow')


def _messages(mechanism, n=600, seed=11):
    """Cycles at 1 kHz, a slow sine of height and tilt, a noisy wrench, a few refused."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    poses = mechanism.inverse_kinematics(0.33 + 0.05 * np.sin(40 * t), 9 * t,
                                         0.2 * np.abs(np.sin(25 * t)))
    messages = []
    for k in range(n):
        stamp = T0 + k * MS
        load = rng.normal(0, [20, 20, 40, 2, 2, 2]) + [0, 0, -30 * np.sin(60 * t[k]), 0, 0, 0]
        messages.append(('/platform_wrench', stamp - MS // 5, wrench(stamp - MS // 5, load)))
        positions = poses.lengths[k] - 0.3
        if k in (100, 101, 350):
            positions = [math.nan, 0.1, 0.1]  # refused: absent from every history
        messages.append(('/joint_states', stamp + MS // 10, joint_state(stamp, positions)))
    return messages


def _counts(history, exponents):
    cycles = [(s, n) for s, n in rainflow.count_cycles(history.tolist()) if s > 0]
    return (sum(n for _, n in cycles), max((s for s, _ in cycles), default=0.0),
            [math.fsum(n * s**m for s, n in cycles) for m in exponents])


def test_fatigue_csv_equals_rainflow_of_the_api_cycles(tmp_path, params_file, mechanism):
    messages = _messages(mechanism)
    bag = write_bag(tmp_path / 'in', messages)
    histories = api_histories(mechanism, messages)
    assert len(histories) == 597
    exponents = (3.0, 4.5, 10.0)
    run = subprocess.run([installed_command('rps-force-replay'), str(bag), '--output',
                          str(tmp_path / 'out'), '--params-file', str(params_file),
                          '--fatigue', str(tmp_path / 'fatigue.csv'),
                          '--wohler-exponents', '3', '4.5', '10'],
                         capture_output=True, text=True, timeout=300, check=False)
    assert run.returncode == 3, run.stderr  # the refused cycles
    assert b'\r' not in (tmp_path / 'fatigue.csv').read_bytes()  # LF line ends, for awk
    with (tmp_path / 'fatigue.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert list(rows[0]) == ['signal', 'unit', 'cycles', 'max_range', 'damage_sum_m3',
                             'del_m3', 'damage_sum_m4.5', 'del_m4.5', 'damage_sum_m10',
                             'del_m10']
    assert [r['signal'] for r in rows] == [s.name for s in SIGNALS]
    counted = 0
    for j, row in enumerate(rows):
        assert row['unit'] == SIGNALS[j].unit
        scale = float(np.abs(histories[:, j]).max())
        if scale < 1e-9:  # zero but for rounding here (on-axis masses, link s massless)
            assert float(row['max_range']) < 1e-9, row
            continue
        counted += 1
        cycles, largest, damage = _counts(histories[:, j], exponents)
        assert float(row['cycles']) == cycles >= 1, row['signal']  # S_v: smooth (link loads)
        assert float(row['max_range']) == pytest.approx(largest, rel=0, abs=1e-8 * scale)
        for m, d in zip(exponents, damage):
            label = f'{m:g}'
            assert float(row[f'damage_sum_m{label}']) == pytest.approx(d, rel=1e-6)
            assert float(row[f'del_m{label}']) == pytest.approx((d / 1e6) ** (1 / m),
                                                                rel=1e-6)
    assert counted == 33  # P and R w moments, P u moment: zero here (no link s mass)
    # The summary names the worst DEL of each joint load.
    assert 'fatigue (rainflow, ASTM E1049-85' in run.stdout
    for kind in ('actuator_force', 'spherical_force', 'revolute_torque'):
        assert f'  {kind} ' in run.stdout
    # The API gives the same counts as the command, without an output bag.
    summary = replay(bag, None, params=read_params_file(params_file),
                     wohler_exponents=exponents)
    assert [float(r['cycles']) for r in rows] == [s.cycles for s in summary.fatigue]


def test_fatigue_outputs_are_checked_and_staged(tmp_path, params_file, mechanism):
    bag = write_bag(tmp_path / 'in', _messages(mechanism, n=60))
    command = [installed_command('rps-force-replay'), str(bag), '--output',
               str(tmp_path / 'out'), '--params-file', str(params_file)]
    for extra, message in ((['--fatigue', str(tmp_path / 'f.txt')], '--fatigue'),
                           (['--fatigue', str(tmp_path / 'f.csv'), '--csv',
                             str(tmp_path / 'f.csv')], 'same path'),
                           (['--wohler-exponents', '0'], 'not a positive number')):
        run = subprocess.run(command + extra, capture_output=True, text=True, timeout=120,
                             check=False)
        assert run.returncode == 2 and message in run.stderr, run.stderr
        assert not (tmp_path / 'out').exists() and not (tmp_path / 'f.csv').exists()
    # A bad bag: no fatigue file either.
    (tmp_path / 'broken').mkdir()
    run = subprocess.run([installed_command('rps-force-replay'), str(tmp_path / 'broken'),
                          '--output', str(tmp_path / 'out'), '--fatigue',
                          str(tmp_path / 'f.csv')], capture_output=True, text=True,
                         timeout=120, check=False)
    assert run.returncode == 2 and not (tmp_path / 'f.csv').exists()
    assert not list(tmp_path.glob('.f.csv.partial-*'))
