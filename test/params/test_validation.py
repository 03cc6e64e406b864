"""Bad arguments and bad parameters: each refused with a message that names the problem."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from rps_force_monitor import ConfigError, InputError, Mechanism, MechanismConfig

GOOD = {'base_radius': 0.4, 'platform_radius': 0.3, 'link_s_length': 0.3, 'link_t_length': 0.3}
LENGTHS = (0.364, 0.364, 0.364)


@pytest.mark.parametrize(('call', 'message'), [
    (lambda m: m.solve((0.36, 0.36)), r'`lengths` to have shape \(3,\), got \(2,\)'),
    (lambda m: m.solve([[0.36] * 3]), r'`lengths` to have shape \(3,\), got \(1, 3\)'),
    (lambda m: m.solve(('a', 0.3, 0.3)), '`lengths` must be numbers'),
    (lambda m: m.solve((np.nan, 0.36, 0.36)), '`lengths` must be finite'),
    (lambda m: m.solve(LENGTHS, [1, 2, 3]), r'`platform_wrench` to have shape \(6,\)'),
    (lambda m: m.solve(LENGTHS, [0, 0, np.inf, 0, 0, 0]), '`platform_wrench` must be finite'),
    (lambda m: m.solve(LENGTHS, None, {'limb4_t': [0] * 6}), "unknown body 'limb4_t'"),
    (lambda m: m.solve(LENGTHS, None, {'platfrom': [0] * 6}), "unknown body 'platfrom'"),
    (lambda m: m.solve(LENGTHS, None, {'limb1_s': [0] * 5}),
     r"`body_wrenches\['limb1_s'\]` to have shape \(6,\)"),
    (lambda m: m.solve(LENGTHS, None, {'limb1_s': [np.nan] * 6}),
     r"`body_wrenches\['limb1_s'\]` must be finite"),
    (lambda m: m.solve_batch(LENGTHS), r'`lengths` to have shape \(N, 3\), got \(3,\)'),
    (lambda m: m.solve(LENGTHS, leg_rates=[0.1, 0.2]),
     r'`leg_rates` to have shape \(3,\), got \(2,\)'),
    (lambda m: m.solve(LENGTHS, leg_accelerations=[0.0, np.nan, 0.0]),
     '`leg_accelerations` must be finite'),
    (lambda m: m.solve_batch([LENGTHS] * 2, leg_rates=np.zeros((3, 3))),
     r'`leg_rates` to have shape \(N, 3\) with N = 2'),
    (lambda m: m.solve_batch([LENGTHS] * 2, np.zeros((3, 6))),
     r'`platform_wrench` to have shape \(N, 6\), got \(3, 6\)'),
])
def test_bad_arguments_name_the_problem(paper, call, message):
    with pytest.raises(InputError, match=message):
        call(paper)


@pytest.mark.parametrize(('change', 'message'), [
    ({'base_radius': -0.4}, r"'base_radius' = -0.4: allowed range is \(0, 100\]"),
    ({'platform_radius': 0.0}, r"'platform_radius' = 0.0: allowed range is \(0, 100\]"),
    ({'link_t_length': float('nan')}, "'link_t_length' = nan: must be finite"),
    ({'platform_mass': -1.0}, r"'platform_mass' = -1.0: allowed range is \[0, 100000\]"),
    ({'link_s_mass': [1.0, 2.0]}, "'link_s_mass' = .*expected 1 or 3 values, got 2"),
    ({'link_t_mass': [1.0, -2.0, 1.0]}, r"'link_t_mass' = .*allowed range is \[0, 100000\]"),
    ({'limb_angles_deg': [0.0, 120.0, 200.0]}, "'limb_angles_deg' = .*120 deg apart"),
    ({'limb_angles_deg': [0.0, 120.0]}, "'limb_angles_deg' = .*expected 3 values"),
    ({'gravity': 'down'}, "'gravity' = 'down': expected a list of numbers"),
    ({'base_radius': 'wide'}, "'base_radius' = 'wide': expected a number"),
    ({'base_radius': True}, "'base_radius' = True: expected a number"),
    ({'fk_max_iterations': 2.5}, "'fk_max_iterations' = 2.5: expected an integer"),
    ({'fk_max_iterations': 0}, r"'fk_max_iterations' = 0: allowed range is \[1, 1000\]"),
    ({'condition_number_limit': 0.5}, r"'condition_number_limit' = 0.5: allowed range"),
    ({'link_s_mass_centre': [0.0, 0.1]}, "'link_s_mass_centre' = .*expected 0 or 3 or 9"),
    ({'platform_inertia': [0.1, 0.0, 0.0, 0.1, 0.0, 0.5]},
     "'platform_inertia' = .*not a physical inertia tensor"),
    ({'link_t_inertia': [-0.1, 0.0, 0.0, 0.1, 0.0, 0.1]},
     "'link_t_inertia' = .*not a physical inertia tensor"),
    ({'link_s_inertia': [0.1] * 7}, "'link_s_inertia' = .*expected 6 or 18 values"),
    ({'platform_radiu': 0.3}, "'platform_radiu' is not known: did you mean 'platform_radius'"),
    ({'leg_length_range': [-0.1, 0.5]},
     r"'leg_length_range' = .*-0.1, 0.5.*: allowed range is \[0, 200\]"),
    ({'leg_length_range': [0.5, 0.2]},
     r"'leg_length_range' = \[0.5, 0.2\]: the maximum must exceed the minimum"),
    ({'leg_length_range': [0.3, 0.3]}, "'leg_length_range' = .*maximum must exceed the minimum"),
    ({'leg_length_range': [0.5]}, "'leg_length_range' = .*expected 0 or 2 values, got 1"),
    ({'leg_length_range': [0.1, float('inf')]}, "'leg_length_range' = .*must be finite"),
    ({'leg_length_range': 'long'}, "'leg_length_range' = 'long': expected a list of numbers"),
])
def test_bad_parameter_values_name_key_value_and_range(change, message):
    with pytest.raises(ConfigError, match=message):
        MechanismConfig.from_params({**GOOD, **change})


def test_missing_required_parameters_are_listed():
    with pytest.raises(ConfigError, match='missing required parameter.*base_radius.*link_t'):
        MechanismConfig.from_params({'platform_radius': 0.3, 'link_s_length': 0.3})


def test_parameters_of_other_tools_and_ros_are_accepted():
    config = MechanismConfig.from_params({**GOOD, 'use_sim_time': True,
                                          'wrench_timeout': 0.05,
                                          'qos_overrides./joint_states.subscription.depth': 5})
    assert config.base_radius == 0.4


def test_per_limb_values_and_defaults():
    config = MechanismConfig.from_params({**GOOD, 'link_s_mass': [2.0],
                                          'link_t_mass': [1.0, 2.0, 3.0],
                                          'link_s_mass_centre': [0.0, 0.0, 0.1] * 3})
    assert config.link_s_mass == (2.0, 2.0, 2.0) and config.link_t_mass == (1.0, 2.0, 3.0)
    assert config.link_s_mass_centre == ((0.0, 0.0, 0.1),) * 3
    assert config.link_t_mass_centre == ((0.0, 0.0, -0.15),) * 3  # -l_t / 2 by default
    assert config.leg_length_range == (0.0, 0.6)  # l_s + l_t: the links must overlap
    stroke = MechanismConfig.from_params({**GOOD, 'leg_length_range': [0.2, 0.5]})
    assert stroke.leg_length_range == (0.2, 0.5)


def _write(tmp_path, text):
    path = tmp_path / 'params.yaml'
    path.write_text(textwrap.dedent(text))
    return path


def test_params_file_sections_merge_in_ros_order(tmp_path):
    path = _write(tmp_path, """\
        /**:
          ros__parameters: {base_radius: 0.5, platform_radius: 0.3,
                            link_s_length: 0.3, link_t_length: 0.3}
        /robot/rps_force_monitor:
          ros__parameters: {base_radius: 0.45}
        other_node:
          ros__parameters: {base_radius: 9.0}
        """)
    assert Mechanism.from_params_file(path).config.base_radius == 0.45


@pytest.mark.parametrize(('text', 'message'), [
    ('base_radius: [0.4\n', 'is not valid YAML'),
    ('- 1\n- 2\n', 'expected a mapping of node names'),
    ('other_node:\n  ros__parameters: {base_radius: 0.4}\n',
     "has no '/\\*\\*' or 'rps_force_monitor' section"),
    ('/**:\n  base_radius: 0.4\n', "section '/\\*\\*' has no 'ros__parameters' mapping"),
])
def test_bad_params_files(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        Mechanism.from_params_file(_write(tmp_path, text))


def test_missing_params_file(tmp_path):
    with pytest.raises(ConfigError, match="parameters file '.*nope.yaml': No such file"):
        Mechanism.from_params_file(tmp_path / 'nope.yaml')
