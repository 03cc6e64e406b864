"""``--sn-curve`` files: YAML or CSV, a curve per kind or per signal, the signal's own first."""

from __future__ import annotations

import pytest
from rps_force_monitor.errors import ConfigError
from rps_force_monitor.fleet.curves import curve_exponents, read_sn_curves, signal_curves
from rps_force_monitor.monitoring.fatigue import miner_sum, SIGNALS, SnCurve


def test_csv_and_yaml_give_the_same_curves_and_a_signal_key_wins_over_its_kind(tmp_path):
    (tmp_path / 'c.csv').write_text('key,s_ref,m,n_ref\nrevolute_torque,40,5,\n'
                                    'limb2_revolute_torque_v,30,4,2e6\n')
    (tmp_path / 'c.yaml').write_text('revolute_torque: {s_ref: 40, m: 5}\n'
                                     'limb2_revolute_torque_v: {s_ref: 30, m: 4, n_ref: 2e6}\n')
    for name in ('c.csv', 'c.yaml'):
        curves = signal_curves(read_sn_curves(tmp_path / name))
        assert sorted(curves) == sorted(s.name for s in SIGNALS if s.kind == 'revolute_torque')
        assert curves['limb1_revolute_torque_v'] == SnCurve(40.0, 5.0, 1e6)
        assert curves['limb2_revolute_torque_v'] == SnCurve(30.0, 4.0, 2e6)
        assert curve_exponents(curves) == (5.0, 4.0)
    # N(S) = n_ref (s_ref / S)^m: 10 cycles of range 15 against s_ref 30, m 4, n_ref 2e6.
    assert miner_sum(10 * 15.0**4, SnCurve(30.0, 4.0, 2e6)) == pytest.approx(
        10 / (2e6 * (30 / 15) ** 4))


@pytest.mark.parametrize('name, text, message', [
    ('c.csv', 'key,s_ref\nrevolute_torque,4\n', 'the columns key, s_ref, m'),
    ('c.csv', 'key,s_ref,m\nrevolute_torque,4,0\n', 'm must be a positive number'),
    ('c.yaml', 'revolute_torque: {s_ref: 4, m: 3, slope: 2}\n', 'unknown field'),
    ('c.yaml', 'limb4_revolute_torque_v: {s_ref: 4, m: 3}\n', 'unknown key'),
    ('c.yaml', 'revolute_torque: [4, 3]\n', 'expected a mapping'),
    ('c.yaml', 'revolute_torque: {s_ref: 4, m: 3\n', 'not valid YAML'),
])
def test_a_bad_curve_file_names_what_is_wrong(tmp_path, name, text, message):
    (tmp_path / name).write_text(text)
    with pytest.raises(ConfigError, match=message):
        read_sn_curves(tmp_path / name)
