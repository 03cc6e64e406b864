"""
``rps-force-fleet``'s fatigue: each bag's DELs, each machine's total and its Miner sums.

The machine totals are checked against the bags' damage sums added by hand (never
their DELs averaged), and the Miner sums against sum n / N(S) over the rainflow
cycles of the API's cycles, counted by the ``rainflow`` package directly.
"""

from __future__ import annotations

from decimal import Decimal
import math
import os
import subprocess

from bag_helpers import write_bag
from fatigue_helpers import api_histories
from fleet_helpers import scenario
from helpers import installed_command, pip_only
import pytest
from rosbags.rosbag2 import Reader
from rps_force_monitor.bag.replay import replay
from rps_force_monitor.fleet.table import machine_columns, read_csv
from rps_force_monitor.monitoring.fatigue import SIGNALS
from rps_force_monitor.params.file import read_params_file

rainflow = pip_only('rainflow')

CURVES = """\
revolute_torque: {s_ref: 4.0, m: 4}
limb2_actuator_force: {s_ref: 60.0, m: 3, n_ref: 2.0e6}
"""


def test_machine_totals_add_the_bags_damage_sums_and_give_miner_sums(
        tmp_path, mechanism, params_file):
    messages = {('robotA', 'shift1'): scenario(mechanism, 150, 0),
                ('robotA', 'shift2'): scenario(mechanism, 150, 1, bad=(7,)),
                ('robotB', 'shift1'): scenario(mechanism, 150, 2)}
    bags = {key: write_bag(tmp_path / 'archive' / key[0] / key[1], m)
            for key, m in messages.items()}
    (tmp_path / 'curves.yaml').write_text(CURVES)
    out = tmp_path / 'out'
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED='0')
    run = subprocess.run([installed_command('rps-force-fleet'), str(tmp_path / 'archive'),
                          '--output', str(out), '--params-file', str(params_file),
                          '--summaries-only', '--jobs', '2', '--wohler-exponents', '3', '5',
                          '--sn-curve', str(tmp_path / 'curves.yaml')],
                         capture_output=True, text=True, timeout=300, env=env, check=False)
    assert run.returncode == 3, run.stderr + run.stdout  # robotA/shift2 has a refused cycle
    assert 'most damaged: machine' in run.stdout
    params = read_params_file(params_file)
    exponents = (3.0, 5.0, 4.0)  # --wohler-exponents, then the curves' own
    summaries = {key: replay(bag, None, params=params, wohler_exponents=exponents)
                 for key, bag in bags.items()}
    fleet = {row['bag']: row for row in read_csv(out / 'fleet.csv')}
    for key, bag in bags.items():  # each bag's DELs: its own replay's
        row = fleet[str(bag.resolve())]
        for signal in summaries[key].fatigue:
            for m, value in zip(exponents, signal.equivalent_loads()):
                assert row[f'{signal.name}_del_m{m:g}'] == pytest.approx(value, rel=1e-12)
    machines = {row['machine']: row for row in read_csv(out / 'machines.csv')}
    assert sorted(machines) == ['robotA', 'robotB']
    assert list(machines['robotA']) == [name for name, _ in machine_columns(exponents)]
    pq = pip_only('pyarrow.parquet')
    assert pq.read_table(out / 'machines.parquet').num_rows == 2
    mine = {'robotA': [('robotA', 'shift1'), ('robotA', 'shift2')],
            'robotB': [('robotB', 'shift1')]}
    text = (out / 'machines.csv').read_text()
    for machine, keys in mine.items():
        row = machines[machine]
        assert row['bags'] == len(keys)
        # The hours logged, exact: the bags' first to last log time, in integer ns.
        spans = 0
        for k in keys:
            with Reader(bags[k]) as reader:
                times = [t for _, t, _ in reader.messages()]
            spans += max(times) - min(times)
        assert row['duration_s'] == Decimal(spans).scaleb(-9)
        assert f',{Decimal(spans).scaleb(-9):f},' in text
        assert row['solved'] == sum(summaries[k].solved for k in keys)
        for j, signal in enumerate(SIGNALS):
            parts = [summaries[k].fatigue[j] for k in keys]
            assert row[f'{signal.name}_cycles'] == sum(p.cycles for p in parts)
            for i, m in enumerate(exponents):
                damage = math.fsum(p.damage[i] for p in parts)
                assert row[f'{signal.name}_damage_m{m:g}'] == pytest.approx(damage, rel=1e-12)
                assert row[f'{signal.name}_del_m{m:g}'] == pytest.approx(
                    (damage / 1e6) ** (1 / m), rel=1e-12)
        # Two bags: the total's DEL is not their DELs' mean (it is larger).
        if len(keys) == 2:
            name = 'limb1_actuator_force'
            mean = sum(summaries[k].fatigue[0].equivalent_loads()[0] for k in keys) / 2
            assert row[f'{name}_del_m3'] > mean * 1.01
        # Miner's sum by hand: sum n / N(S) over each bag's rainflow cycles of the API's
        # cycles, N(S) = n_ref (s_ref / S)^m.
        curves = {s.name: (4.0, 4.0, 1e6) for s in SIGNALS if s.kind == 'revolute_torque'}
        curves['limb2_actuator_force'] = (60.0, 3.0, 2e6)
        histories = [api_histories(mechanism, messages[k]) for k in keys]
        for j, signal in enumerate(SIGNALS):
            if signal.name not in curves:
                assert row[f'{signal.name}_miner'] is None
                continue
            s_ref, m, n_ref = curves[signal.name]
            by_hand = math.fsum(n / (n_ref * (s_ref / s) ** m) for h in histories
                                for s, n in rainflow.count_cycles(h[:, j].tolist()) if s > 0)
            if by_hand < 1e-30:  # zero but for rounding (revolute_torque_w, on-axis masses)
                assert row[f'{signal.name}_miner'] < 1e-30
                continue
            assert row[f'{signal.name}_miner'] == pytest.approx(by_hand, rel=1e-6), signal.name
        miners = {s.name: row[f'{s.name}_miner'] for s in SIGNALS if s.name in curves}
        assert row['miner_max'] == max(miners.values())
        assert row['miner_max_signal'] == max(miners, key=lambda k: miners[k])


def test_a_bad_sn_curve_file_is_one_error(tmp_path, params_file):
    (tmp_path / 'archive').mkdir()
    for text, message in (('revolute_moment: {s_ref: 4, m: 4}\n', 'unknown key'),
                          ('revolute_torque: {s_ref: -4, m: 4}\n', 's_ref must be'),
                          ('- 1\n', 'expected a mapping')):
        (tmp_path / 'c.yaml').write_text(text)
        run = subprocess.run([installed_command('rps-force-fleet'), str(tmp_path / 'archive'),
                              '--output', str(tmp_path / 'out'), '--params-file',
                              str(params_file), '--sn-curve', str(tmp_path / 'c.yaml')],
                             capture_output=True, text=True, timeout=120, check=False)
        assert run.returncode == 2 and message in run.stderr, run.stderr
        assert run.stderr.count('\n') == 1 and not (tmp_path / 'out').exists()
