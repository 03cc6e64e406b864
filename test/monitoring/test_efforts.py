"""
The cycle from the drives' efforts, in process: estimate, refusals, contact, cross-check.

Efforts come from independent references: the 42-unknown assembly for the statics,
Pinocchio's closed-chain dynamics for free motion; the node and the replay run this
same cycle (their own tests check them over DDS and through bags).
"""

from __future__ import annotations

import math

from closed_chain import ClosedChain
import numpy as np
import pytest
from rps_force_monitor.core.full_system import solve_full_system
from rps_force_monitor.monitoring.cycle import (
    JointStateInput, MonitorCycle, Refusal, Refused, Solved, WrenchInput)
from rps_force_monitor.monitoring.effort_cycle import EffortCycle
from rps_force_monitor.params.records import MonitorConfig
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

JOINTS = ('limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic')
TOOL_POINT = (0.04, -0.03, 0.15)
MS = 1_000_000


def _cycle(mechanism, **values):
    config = MonitorConfig.from_params({'tool_point': list(TOOL_POINT), **values})
    cycle = MonitorCycle(mechanism, config)
    return cycle, EffortCycle(cycle, mechanism, config)


def _joints(stamp, lengths, efforts, velocities=(0.0, 0.0, 0.0)):
    return JointStateInput(stamp, JOINTS, tuple(lengths), tuple(velocities), tuple(efforts))


def _platform_to_base_at_c(solution, wrench):
    rotation = Rotation.from_quat(solution.orientation_xyzw).as_matrix()
    return np.r_[rotation @ wrench[:3], rotation @ wrench[3:]]


def _statics(mechanism, count, seed):
    """Poses, tool forces (platform axes) and the 42-unknown solve's actuator forces."""
    rng = np.random.default_rng(seed)
    poses = mechanism.inverse_kinematics(rng.uniform(0.3, 0.4, count),
                                         rng.uniform(-3, 3, count), rng.uniform(0.05, 0.3, count))
    forces = rng.normal(scale=20.0, size=(count, 3))
    platform = np.hstack((forces, np.cross(TOOL_POINT, forces)))
    wrenches = np.array([_platform_to_base_at_c(mechanism.solve(poses.lengths[k]), platform[k])
                         for k in range(count)])
    return poses, platform, solve_full_system(mechanism.geometry, poses, wrenches).actuator_forces


def test_efforts_give_the_tool_force_and_every_reaction_of_the_sensor_fed_solve(heavy):
    poses, platform, efforts = _statics(heavy, 20, 7)
    _, effort_cycle = _cycle(heavy, wrench_source='efforts', observer_gain=0.0)
    for k in range(20):
        result = effort_cycle.on_joint_state(_joints((k + 1) * MS, poses.lengths[k], efforts[k]))
        assert isinstance(result.outcome, Solved), result.outcome
        np.testing.assert_allclose(result.wrench, platform[k], rtol=0, atol=1e-9)
        heavy.reset()
        sensor = heavy.solve(poses.lengths[k], platform[k], platform_wrench_frame='platform')
        got = result.outcome.solution
        for field in ('actuator_forces', 'spherical', 'prismatic', 'revolute'):
            np.testing.assert_allclose(getattr(got, field), getattr(sensor, field),
                                       rtol=0, atol=1e-9)
        np.testing.assert_allclose(got.actuator_forces, efforts[k], rtol=0, atol=1e-9)


def test_an_in_plane_tool_point_at_home_is_refused_as_unobservable(heavy):
    _, effort_cycle = _cycle(heavy, wrench_source='efforts', tool_point=[0.05, 0.0, 0.0])
    lengths = heavy.solve_pose(0.35, 0.0, 0.0).lengths
    result = effort_cycle.on_joint_state(_joints(MS, lengths, (30.0, 30.0, 30.0)))
    assert isinstance(result.outcome, Refused)
    assert result.outcome.reason is Refusal.UNOBSERVABLE
    assert 'condition number' in result.outcome.detail and result.wrench is None
    assert result.residual is not None  # the drives' residual itself is still known


@pytest.mark.parametrize('efforts, reason', [
    ((), Refusal.NO_EFFORT), ((1.0, 2.0), Refusal.NO_EFFORT),
    ((1.0, math.nan, 3.0), Refusal.NON_FINITE_INPUT),
    ((1.0, 2.0, math.inf), Refusal.NON_FINITE_INPUT)])
def test_bad_efforts_are_refused_with_a_reason_and_the_next_cycle_solves(heavy, efforts, reason):
    _, effort_cycle = _cycle(heavy, wrench_source='efforts')
    lengths = heavy.solve_pose(0.35, 0.2, 0.1).lengths
    good = effort_cycle.on_joint_state(_joints(MS, lengths, (40.0, 40.0, 40.0)))
    assert isinstance(good.outcome, Solved)
    bad = effort_cycle.on_joint_state(_joints(2 * MS, lengths, efforts))
    assert isinstance(bad.outcome, Refused) and bad.outcome.reason is reason
    assert bad.residual is None and bad.wrench is None
    again = effort_cycle.on_joint_state(_joints(3 * MS, lengths, (40.0, 40.0, 40.0)))
    assert isinstance(again.outcome, Solved)


def test_efforts_on_the_wrong_joints_are_refused(heavy):
    _, effort_cycle = _cycle(heavy, wrench_source='efforts')
    result = effort_cycle.on_joint_state(JointStateInput(
        MS, ('a', 'b', 'c'), (0.35, 0.35, 0.35), (), (1.0, 2.0, 3.0)))
    assert result.outcome.reason is Refusal.MISSING_JOINT


def _noisy_run(mechanism, effort_cycle, seconds, efforts_at, seed):
    """Feed 1 kHz joint_states with exact rates and efforts with 0.5 N noise; the flags."""
    rng = np.random.default_rng(seed)
    flags = []
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        lengths, rates, efforts = efforts_at(t)
        result = effort_cycle.on_joint_state(_joints(
            (k + 1) * MS, lengths, efforts + rng.normal(scale=0.5, size=3), rates))
        assert isinstance(result.outcome, Solved), result.outcome
        flags.append(result.contact)
    return np.array(flags)


def test_a_25_newton_step_is_flagged_within_twelve_cycles_and_released(heavy):
    """K = 50 /s, threshold 10 N: the observer's lag puts 10 of 25 N at 0.51/K = 10 ms."""
    _, effort_cycle = _cycle(heavy, wrench_source='efforts', contact_threshold=[10.0],
                             contact_release=[5.0])
    lengths = heavy.solve_pose(0.35, 0.4, 0.12).lengths
    rest = heavy.solve(lengths).actuator_forces.copy()
    step_at, step_end = 0.5, 1.5

    def efforts_at(t):
        push = np.array([0.0, 25.0, 0.0]) if step_at <= t < step_end else 0.0
        return lengths, np.zeros(3), rest + push

    flags = _noisy_run(heavy, effort_cycle, 2.0, efforts_at, 11)
    onset = np.flatnonzero(flags)[0]
    delay = onset - int(step_at * 1000)
    assert 0 <= delay <= 12, delay
    assert not flags[:int(step_at * 1000)].any()
    assert not flags[int(step_end * 1000) + 100:].any()  # released after the step
    (contact,) = effort_cycle.contact.contacts
    assert contact.start_ns == (onset + 1) * MS and contact.actuator == 1
    assert contact.end_ns is not None and contact.peak_force > 20.0


def test_sixty_seconds_of_free_motion_give_no_false_contact(heavy):
    """
    Efforts from Pinocchio along a moving path, 0.5 N noise: never a contact.

    Pinocchio is asked every 10 ms and its forces are interpolated to the 1 ms cycles by a
    cubic spline: for these 2-3 rad/s motions its error is below 1e-8 N, against the
    0.5 N noise and the 10 N threshold (a millisecond each, its 60,000 calls would take
    a minute).
    """
    chain = ClosedChain(heavy)
    _, effort_cycle = _cycle(heavy, wrench_source='efforts', contact_threshold=[10.0],
                             contact_release=[5.0])
    amp, freq = np.array([0.02, 0.025, 0.015]), np.array([2.0, 3.1, 2.6])

    def motion(t):
        arg = freq * t + np.array([0.0, 1.0, 2.0])
        return (np.array([0.36, 0.37, 0.35]) + amp * np.sin(arg), amp * freq * np.cos(arg),
                -amp * freq ** 2 * np.sin(arg))

    knots = np.arange(6002) * 0.01
    spline = CubicSpline(knots, [chain.actuator_forces(*motion(t)) for t in knots])

    def efforts_at(t):
        lengths, rates, _ = motion(t)
        return lengths, rates, spline(t)

    flags = _noisy_run(heavy, effort_cycle, 60.0, efforts_at, 12)
    assert not flags.any(), np.flatnonzero(flags)[:5]


def _sensor_cycle(mechanism, poses, platform, efforts, bias, **values):
    cycle, effort_cycle = _cycle(mechanism, consistency_threshold=3.0,
                                 consistency_duration=0.2, **values)
    flagged = []
    for k in range(600):
        stamp = (k + 1) * MS
        wrench = platform + np.r_[0.0, 0.0, bias, 0.0, 0.0, 0.0]
        cycle.on_wrench(WrenchInput(stamp, 'platform', tuple(wrench[:3]), tuple(wrench[3:])))
        message = _joints(stamp, poses, efforts)
        outcome = cycle.on_joint_state(message)
        assert isinstance(outcome, Solved)
        result = effort_cycle.cross_check(message, outcome)
        flagged.append(result.inconsistent)
    return flagged


def test_a_15_newton_sensor_bias_is_flagged_and_none_without_it(heavy):
    """15 N along the platform normal shares out to about 5 N a drive: threshold 3 N."""
    poses, platform, efforts = _statics(heavy, 1, 3)
    clean = _sensor_cycle(heavy, poses.lengths[0], platform[0], efforts[0], 0.0)
    assert not any(clean)
    biased = _sensor_cycle(heavy, poses.lengths[0], platform[0], efforts[0], 15.0)
    first = next(k for k, f in enumerate(biased) if f)
    assert first == 200  # held for consistency_duration, 0.2 s of 1 ms cycles
    assert all(biased[first:]) and set(biased[-1]) <= {0, 1, 2} and biased[-1]
