"""
The platform wrench before the solver takes it: bias, first-order low-pass, zeroing.

References independent of the code: a continuous first-order lag's step response,
``y(t) = x + (y0 - x) exp(-(t - t0) / tau)``, which the exact discrete update must hit
at every sample whatever the spacing; and ``Mechanism.solve`` of the wrench worked
out by hand (reading minus bias, moved from the sensor frame to the platform).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from rps_force_monitor import Mechanism, MechanismConfig
from rps_force_monitor.core.screws import rotation_from_quaternion
from rps_force_monitor.errors import ConfigError
from rps_force_monitor.monitoring.conditioning import ZeroWrenchError
from rps_force_monitor.monitoring.cycle import (
    JointStateInput, MonitorCycle, Solved, WrenchInput, WrenchProblem)
from rps_force_monitor.monitoring.diagnostics import joint_loads, peak_load_fraction
from rps_force_monitor.params.records import MonitorConfig, SensorFrame
from rps_force_monitor.params.tables import MONITOR_PARAMETERS

MS = 1_000_000
PAPER = MechanismConfig(base_radius=0.4, platform_radius=0.3, link_s_length=0.3,
                        link_t_length=0.3, platform_mass=2.0, link_t_mass=(0.5,) * 3)
SENSOR = SensorFrame(translation=(0.01, -0.02, 0.05),
                     rotation_xyzw=(0.0, 0.0, math.sin(0.3), math.cos(0.3)))
JOINTS = ('limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic')


def _config(**values):
    return MonitorConfig(sensor_frame_names=('ft',), sensor_frames={'ft': SENSOR},
                         wrench_timeout=10.0, **values)


def _cycle(**values):
    return MonitorCycle(Mechanism(PAPER), _config(**values))


def _wrench(stamp_ns, values, frame='platform'):
    return WrenchInput(stamp_ns, frame, tuple(values[:3]), tuple(values[3:]))


def _lengths(mechanism=None):
    return (mechanism or Mechanism(PAPER)).inverse_kinematics(0.35, 0.4, 0.12).lengths[0]


def _solve(cycle, stamp_ns):
    outcome = cycle.on_joint_state(JointStateInput(stamp_ns, JOINTS, tuple(_lengths())))
    assert isinstance(outcome, Solved), outcome
    return outcome.solution


def _held(cycle):
    """Return the wrench the cycle holds for its next cycles, in the solver's frame."""
    return cycle.held_wrench[1]


def test_the_filter_follows_the_step_response_of_a_first_order_lag_at_uneven_stamps():
    tau = 0.02
    cycle = _cycle(wrench_filter_time_constant=tau)
    start = np.array([0.0, 0.0, -50.0, 0.0, 0.0, 0.0])
    step = np.array([10.0, -4.0, -80.0, 1.0, 2.0, -0.5])
    assert cycle.on_wrench(_wrench(0, start)) is None  # the first reading starts the filter
    np.testing.assert_allclose(_held(cycle), start, rtol=0, atol=1e-12)
    rng = np.random.default_rng(3)
    stamps = np.cumsum(rng.uniform(0.2, 7.0, 40) * MS).astype(int)
    for stamp in stamps:
        cycle.on_wrench(_wrench(int(stamp), step))
        expected = step + (start - step) * math.exp(-stamp * 1e-9 / tau)
        np.testing.assert_allclose(_held(cycle), expected, rtol=0, atol=1e-9)


def test_the_filter_restarts_at_a_time_jump_and_at_a_change_of_frame():
    cycle = _cycle(wrench_filter_time_constant=0.05)
    first, second = np.full(6, 1.0), np.full(6, 3.0)
    cycle.on_wrench(_wrench(100 * MS, first))
    cycle.on_wrench(_wrench(101 * MS, second))
    assert not np.allclose(_held(cycle), second)  # filtered: still near the first
    cycle.on_wrench(_wrench(50 * MS, second))  # time went back: start again from the reading
    np.testing.assert_allclose(_held(cycle), second, rtol=0, atol=1e-12)
    cycle.on_wrench(_wrench(51 * MS, first, frame='base'))  # another frame: start again
    np.testing.assert_allclose(_held(cycle), first, rtol=0, atol=1e-12)


def test_without_a_time_constant_the_reading_passes_unchanged():
    cycle = _cycle()
    reading = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    cycle.on_wrench(_wrench(0, np.zeros(6)))
    cycle.on_wrench(_wrench(MS, reading))
    np.testing.assert_array_equal(_held(cycle), reading)


def test_the_bias_is_taken_off_readings_in_its_frame_before_the_move_to_the_platform():
    bias = np.array([0.5, -1.0, 2.0, 0.01, 0.02, -0.03])
    reading = np.array([3.0, 1.0, -60.0, 0.4, -0.2, 0.1])
    cycle = _cycle(wrench_bias=tuple(bias), wrench_bias_frame='ft')
    cycle.on_wrench(_wrench(0, reading, frame='ft'))
    got = _solve(cycle, MS)
    # By hand: f_p = R f_s, m_p = R m_s + t x f_p, about c in platform axes.
    rotation = rotation_from_quaternion(SENSOR.rotation_xyzw)
    force = rotation @ (reading - bias)[:3]
    moment = rotation @ (reading - bias)[3:] + np.cross(SENSOR.translation, force)
    expected = Mechanism(PAPER).solve(_lengths(), np.concatenate((force, moment)),
                                      platform_wrench_frame='platform')
    np.testing.assert_allclose(got.actuator_forces, expected.actuator_forces, rtol=0,
                               atol=1e-9)
    np.testing.assert_allclose(got.revolute, expected.revolute, rtol=0, atol=1e-9)
    # A reading in another frame keeps its value.
    cycle.on_wrench(_wrench(2 * MS, reading, frame='platform'))
    np.testing.assert_array_equal(_held(cycle), reading)


def test_zeroing_averages_the_last_readings_as_they_arrived():
    cycle = _cycle(zero_wrench_samples=4, wrench_bias=(1.0,) * 6, wrench_bias_frame='ft')
    readings = [np.arange(6.0) + k for k in range(6)]
    for k, reading in enumerate(readings[:3]):
        cycle.on_wrench(_wrench(k * MS, reading, frame='ft'))
    with pytest.raises(ZeroWrenchError, match='3 platform_wrench readings received, '
                                              'zero_wrench_samples = 4 needed'):
        cycle.wrench_conditioner.bias_from_readings()
    for k, reading in enumerate(readings[3:], start=3):
        cycle.on_wrench(_wrench(k * MS, reading, frame='/ft'))
    bias, frame = cycle.wrench_conditioner.bias_from_readings()
    np.testing.assert_allclose(bias, np.mean(readings[2:], axis=0), rtol=0, atol=1e-12)
    assert frame == 'ft'
    cycle.on_wrench(_wrench(7 * MS, readings[0], frame='platform'))
    with pytest.raises(ZeroWrenchError, match='frames ft, platform'):
        cycle.wrench_conditioner.bias_from_readings()


def test_a_zeroed_constant_reading_solves_as_no_platform_wrench():
    reading = (4.0, -3.0, -70.0, 0.5, 0.3, -0.2)
    cycle = _cycle(zero_wrench_samples=5)
    for k in range(5):
        cycle.on_wrench(_wrench(k * MS, reading, frame='ft'))
    bias, frame = cycle.wrench_conditioner.bias_from_readings()
    cycle.retune(cycle.config.retuned({'wrench_bias': list(bias), 'wrench_bias_frame': frame}))
    cycle.on_wrench(_wrench(6 * MS, reading, frame='ft'))
    got = _solve(cycle, 6 * MS)
    expected = Mechanism(PAPER).solve(_lengths())  # gravity alone
    np.testing.assert_allclose(got.actuator_forces, expected.actuator_forces, rtol=0,
                               atol=1e-9)
    np.testing.assert_allclose(got.spherical, expected.spherical, rtol=0, atol=1e-9)


def test_only_settings_that_leave_the_mechanism_and_the_layout_alone_can_be_retuned():
    config = _config()
    live = {name for name, spec in MONITOR_PARAMETERS.items() if spec.live}
    assert {'actuator_force_rating', 'load_warn_fraction', 'wrench_bias',
            'wrench_filter_time_constant', 'tf_period', 'diagnostics_period'} <= live
    assert not live & {'actuator_joints', 'frame_prefix', 'base_frame', 'inertia_enabled',
                       'sensor_frame_names', 'autostart'}
    for name in sorted(set(MONITOR_PARAMETERS) - live) + ['base_radius']:
        with pytest.raises(ConfigError, match=f"'{name}' is read-only"):
            config.retuned({name: 0})
    with pytest.raises(ConfigError, match="'tf_period' = -1.0: allowed range"):
        config.retuned({'tf_period': -1.0})
    with pytest.raises(ConfigError, match="must not be below 'load_warn_fraction'"):
        config.retuned({'load_warn_fraction': 0.9, 'load_error_fraction': 0.85})
    with pytest.raises(ConfigError, match="'wrench_bias_frame' must name"):
        config.retuned({'wrench_bias': [1.0, 0, 0, 0, 0, 0]})
    # A frame that does not exist: no reading would ever lose the bias.
    with pytest.raises(ConfigError, match="'wrench_bias_frame' = 'ft_sensor': no such frame; "
                                          'expected base_frame, platform_frame or a '
                                          "sensor_frame_names entry: 'base', 'platform', 'ft'"):
        config.retuned({'wrench_bias': [1.0, 0, 0, 0, 0, 0], 'wrench_bias_frame': 'ft_sensor'})
    for frame in ('ft', '/ft', 'platform'):
        assert config.retuned({'wrench_bias_frame': frame}).wrench_bias_frame == frame
    changed = config.retuned({'load_warn_fraction': 0.5, 'actuator_force_rating': 80})
    assert (changed.load_warn_fraction, changed.actuator_force_rating) == (0.5, 80.0)
    assert config.load_warn_fraction == 0.8  # a new record: the old one is unchanged


def test_a_retuned_timeout_takes_effect_at_the_next_cycle():
    cycle = _cycle()
    cycle.on_wrench(_wrench(0, np.zeros(6)))
    assert isinstance(cycle.on_joint_state(JointStateInput(
        500 * MS, JOINTS, tuple(_lengths()))), Solved)
    cycle.retune(cycle.config.retuned({'wrench_timeout': 0.1}))
    refused = cycle.on_joint_state(JointStateInput(600 * MS, JOINTS, tuple(_lengths())))
    assert refused.reason.value == 'stale_wrench'


def test_the_peak_load_fraction_is_the_largest_rated_load_over_its_rating():
    mechanism = Mechanism(PAPER)
    solution = mechanism.solve(_lengths(mechanism), [10.0, 5.0, -78.2, 3.0, 4.0, 2.0])
    config = MonitorConfig(actuator_force_rating=60.0, revolute_moment_rating=9.0)
    # By hand from the solution: |A_i| / 60 and |R_i moment| / 9.
    expected = max(max(abs(solution.actuator_forces)) / 60.0,
                   max(np.linalg.norm(solution.revolute[:, 3:], axis=1)) / 9.0)
    assert peak_load_fraction(joint_loads(solution), config) == pytest.approx(expected,
                                                                              rel=1e-12)
    assert peak_load_fraction(joint_loads(solution), MonitorConfig()) == 0.0


def test_an_unknown_frame_is_refused_before_it_reaches_the_filter():
    cycle = _cycle(wrench_filter_time_constant=0.01, zero_wrench_samples=1)
    assert cycle.on_wrench(_wrench(0, np.zeros(6), frame='tool')) is WrenchProblem.UNKNOWN_FRAME
    with pytest.raises(ZeroWrenchError):
        cycle.wrench_conditioner.bias_from_readings()
