"""
The efforts' model against independent references: the 42-unknown solve and Pinocchio.

Statics: efforts from the full 42 x 42 assembly (gravity and a tool force) give the tool
force back and every reaction of the sensor-fed solve. Motion: efforts from Pinocchio's
closed-chain inverse dynamics with the tool force as an external force, on a path fast
enough that the inertia is most of the actuator force, through the direct form with
exact accelerations and through the momentum observer.
"""

from __future__ import annotations

import math

from closed_chain import ClosedChain
import numpy as np
import pytest
from rps_force_monitor.core.full_system import solve_full_system
from rps_force_monitor.core.leg_dynamics import friction_force, leg_dynamics
from rps_force_monitor.core.observer import direct_residual, observe, start_observer
from rps_force_monitor.core.wrench_estimate import (
    contact_basis, ContactModel, estimate_wrench)
from rps_force_monitor.monitoring.efforts import EffortMonitor
from rps_force_monitor.params.records import MonitorConfig
from scipy.spatial.transform import Rotation

TOOL_POINT = np.array([0.04, -0.03, 0.15])  # platform frame (m)


def _tool_wrench(force, point=TOOL_POINT):
    """(f; p x f): platform frame, torque about c."""
    return np.r_[force, np.cross(point, force)]


def _to_base_at_c(solution, wrench_platform):
    rotation = Rotation.from_quat(solution.orientation_xyzw).as_matrix()
    return np.r_[rotation @ wrench_platform[:3], rotation @ wrench_platform[3:]]


def _fast_path(t):
    """Leg lengths with rates and accelerations: about 4 Hz, up to 18 m/s^2."""
    amp = np.array([0.025, 0.03, 0.02])
    freq = np.array([24.0, 28.0, 26.0])
    phase = np.array([0.0, 1.0, 2.0])
    arg = freq * t + phase
    return (np.array([0.36, 0.37, 0.35]) + amp * np.sin(arg), amp * freq * np.cos(arg),
            -amp * freq ** 2 * np.sin(arg))


def _slow_force(t):
    """Return a tool force that varies slowly (N, platform axes)."""
    return np.array([6.0 * math.sin(0.8 * t), -4.0 + 2.0 * math.cos(0.5 * t),
                     -25.0 + 5.0 * math.sin(0.6 * t)])


def test_statics_from_the_full_system_give_the_tool_force(heavy):
    rng = np.random.default_rng(24)
    poses = heavy.inverse_kinematics(rng.uniform(0.3, 0.4, 20), rng.uniform(-3, 3, 20),
                                     rng.uniform(0.05, 0.3, 20))
    forces = rng.normal(scale=20.0, size=(20, 3))
    wrenches = np.zeros((20, 6))
    for k in range(20):
        wrenches[k] = _to_base_at_c(heavy.solve(poses.lengths[k]), _tool_wrench(forces[k]))
    efforts = solve_full_system(heavy.geometry, poses, wrenches).actuator_forces
    basis = contact_basis(ContactModel.TOOL_FORCE, TOOL_POINT, 0.3)
    for k in range(20):
        status, dynamics = leg_dynamics(heavy.geometry.kernel, poses.lengths[k])
        assert status == 0
        estimate = estimate_wrench(dynamics.wrench_map, efforts[k] - dynamics.gravity, basis,
                                   1e3)
        assert estimate.observable
        np.testing.assert_allclose(estimate.unknowns, forces[k], rtol=0, atol=1e-9)


def test_heave_tilt_gives_the_normal_force_and_tilting_moments(heavy):
    poses = heavy.inverse_kinematics([0.33, 0.37], [0.4, -2.0], [0.1, 0.2])
    wrench_platform = np.array([0.0, 0.0, -30.0, 2.0, -1.5, 0.0])
    for k in range(2):
        wrench = _to_base_at_c(heavy.solve(poses.lengths[k]), wrench_platform)
        one = np.zeros((2, 6))
        one[k] = wrench
        effort = solve_full_system(heavy.geometry, poses, one).actuator_forces[k]
        _, dynamics = leg_dynamics(heavy.geometry.kernel, poses.lengths[k])
        estimate = estimate_wrench(dynamics.wrench_map, effort - dynamics.gravity,
                                   contact_basis(ContactModel.HEAVE_TILT, (0, 0, 0), 0.3), 1e3)
        np.testing.assert_allclose(estimate.wrench, wrench_platform, rtol=0, atol=1e-9)


def test_a_tool_point_in_the_plane_at_home_is_unobservable(heavy):
    lengths = heavy.solve_pose(0.35, 0.0, 0.0).lengths
    _, dynamics = leg_dynamics(heavy.geometry.kernel, lengths)
    estimate = estimate_wrench(dynamics.wrench_map, np.ones(3),
                               contact_basis(ContactModel.TOOL_FORCE, (0.05, 0.02, 0.0), 0.3),
                               1e6)
    assert not estimate.observable and not np.isfinite(estimate.wrench).any()
    assert estimate.condition_number > 1e6
    # Lifted off the plane, the same point is seen.
    raised = estimate_wrench(dynamics.wrench_map, np.ones(3),
                             contact_basis(ContactModel.TOOL_FORCE, (0.05, 0.02, 0.15), 0.3),
                             1e6)
    assert raised.observable and raised.condition_number < 100


def test_the_direct_form_with_exact_accelerations_matches_pinocchio(heavy):
    chain = ClosedChain(heavy)
    basis = contact_basis(ContactModel.TOOL_FORCE, TOOL_POINT, 0.3)
    shares = []
    for t in np.linspace(0.05, 0.6, 12):
        lengths, rates, accels = _fast_path(t)
        force = _slow_force(t)
        efforts = chain.actuator_forces(lengths, rates, accels, force, TOOL_POINT)
        _, dynamics = leg_dynamics(heavy.geometry.kernel, lengths, rates)
        inertia = dynamics.velocity + dynamics.mass_matrix @ accels
        size = np.linalg.norm(inertia)
        shares.append(size / (size + np.linalg.norm(dynamics.gravity)))
        residual = direct_residual(dynamics, efforts, accels)
        estimate = estimate_wrench(dynamics.wrench_map, residual, basis, 1e3)
        np.testing.assert_allclose(estimate.unknowns, force, rtol=0, atol=1e-6)
    assert np.median(shares) > 0.5, shares  # the inertia is most of the actuator force


def test_the_observer_tracks_a_slow_tool_force_at_speed(heavy):
    """
    1 kHz, K = 50 /s: after 5/K, within 1 N of a 25 N force, on the fast path.

    The observer lags the residual r = G(q) W by about 1/K, and on this path G changes
    with the pose at 4 Hz even where W does not: that lag, not the force's own rate, sets
    the tolerance (0.69 N measured; 0.02 N with no lag, K very large).
    """
    chain = ClosedChain(heavy)
    basis = contact_basis(ContactModel.TOOL_FORCE, TOOL_POINT, 0.3)
    gain, dt = 50.0, 1e-3
    state, errors = None, []
    for k in range(400):
        t = k * dt
        lengths, rates, accels = _fast_path(t)
        force = _slow_force(t)
        efforts = chain.actuator_forces(lengths, rates, accels, force, TOOL_POINT)
        _, dynamics = leg_dynamics(heavy.geometry.kernel, lengths, rates)
        stamp = int(round(t * 1e9))
        state = (start_observer(stamp, dynamics, efforts, rates) if state is None
                 else observe(state, stamp, dynamics, efforts, rates, gain))
        if t >= 5.0 / gain:
            estimate = estimate_wrench(dynamics.wrench_map, state.residual, basis, 1e3)
            errors.append(np.abs(estimate.unknowns - force).max())
    assert max(errors) < 1.0, max(errors)


def test_the_observer_step_reaches_63_percent_at_one_time_constant(paper):
    lengths = paper.solve_pose(0.35, 0.3, 0.1).lengths
    _, dynamics = leg_dynamics(paper.geometry.kernel, lengths)
    rest = dynamics.gravity.copy()
    for gain in (20.0, 50.0, 200.0):
        dt, step_at = 1e-3, 0.01
        state = start_observer(0, dynamics, rest, np.zeros(3))
        crossed = None
        for k in range(1, 2000):
            t = k * dt
            efforts = rest + (np.array([25.0, 0.0, 0.0]) if t >= step_at else 0.0)
            state = observe(state, int(round(t * 1e9)), dynamics, efforts, np.zeros(3), gain)
            if crossed is None and state.residual[0] >= 25.0 * (1 - math.exp(-1.0)):
                crossed = t - step_at
        # The step lands at a sample: the lag starts from it.
        assert crossed == pytest.approx(1.0 / gain, rel=0.05, abs=dt), gain


def test_friction_is_coulomb_with_a_smooth_sign_plus_viscous():
    coulomb, viscous = np.array([10.0, 20.0, 30.0]), np.array([100.0, 0.0, 50.0])
    rates = np.array([0.5, -0.0005, 0.0])
    np.testing.assert_allclose(friction_force(rates, coulomb, viscous, 0.001),
                               [10.0 + 50.0, -10.0, 0.0])
    np.testing.assert_allclose(friction_force(rates, coulomb, viscous, 0.0),
                               [60.0, -20.0, 0.0])


@pytest.mark.parametrize('gain', [0.0, 50.0])
def test_the_compiled_cycle_is_the_records_equations(heavy, gain):
    """
    EffortMonitor.step (one compiled call, M never formed) against the records' path.

    The records (leg_dynamics' M column by column, observe / direct_residual, then
    estimate_wrench) are what the tests above check against Pinocchio; the node and the
    replay run the compiled step: both must give the same residual and wrench.
    """
    monitor = EffortMonitor(heavy, MonitorConfig(
        wrench_source='efforts', tool_point=tuple(TOOL_POINT.tolist()), observer_gain=gain))
    chain = ClosedChain(heavy)
    basis = contact_basis(ContactModel.TOOL_FORCE, TOOL_POINT, 0.3)
    state = None
    for k in range(200):
        t = k * 1e-3
        lengths, rates, accels = _fast_path(t)
        efforts = chain.actuator_forces(lengths, rates, accels, _slow_force(t), TOOL_POINT)
        stamp = int(round(t * 1e9))
        step = monitor.step(stamp, lengths.tolist(), rates.tolist(), accels.tolist(),
                            efforts.tolist())
        _, dynamics = leg_dynamics(heavy.geometry.kernel, lengths, rates)
        if gain == 0.0:
            residual = direct_residual(dynamics, efforts, accels)
        else:
            state = (start_observer(stamp, dynamics, efforts, rates) if state is None
                     else observe(state, stamp, dynamics, efforts, rates, gain))
            residual = state.residual
        estimate = estimate_wrench(dynamics.wrench_map, residual, basis, 1e3)
        np.testing.assert_allclose(step.residual, residual, rtol=0, atol=1e-9)
        np.testing.assert_allclose(step.estimate.wrench, estimate.wrench, rtol=0, atol=1e-9)
