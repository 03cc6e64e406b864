"""
Kinetostatics: rates and accelerations, the power balance, zero motion, and Pinocchio.

The references are independent of the package's motion module: finite differences
of the position kinematics, the energy of the bodies computed here from those
differences, and Pinocchio's inverse dynamics of the same closed chain.
"""

from __future__ import annotations

from closed_chain import ClosedChain
import numpy as np
import pytest
from rps_force_monitor.core.kinematics import forward_kinematics_single
from rps_force_monitor.core.motion import motion_of
from rps_force_monitor.params.validation import inertia_matrix
from scipy.spatial.transform import Rotation


@pytest.fixture()
def dynamic(heavy):
    """Masses, off-axis mass centres and full inertia tensors on all seven bodies."""
    return heavy


def _trajectory(t):
    """Analytic leg lengths with their rates and accelerations."""
    amp = np.array([0.025, 0.03, 0.02])
    freq = np.array([2.0, 3.1, 2.6])
    phase = np.array([0.0, 1.0, 2.0])
    base = np.array([0.36, 0.37, 0.35])
    arg = freq * t + phase
    return (base + amp * np.sin(arg), amp * freq * np.cos(arg),
            -amp * freq ** 2 * np.sin(arg))


def _derivative(f, t, h):
    """Five-point central difference: error O(h^4)."""
    return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)


def _configuration(mechanism, lengths):
    """Mass-centre positions and body rotations from the position kinematics alone."""
    cfg = mechanism.config
    solution = mechanism.solve(lengths)
    rotation = Rotation.from_quat(solution.orientation_xyzw).as_matrix()
    theta = np.radians(cfg.limb_angles_deg)
    centres, rotations = [solution.position + rotation @ np.asarray(cfg.platform_mass_centre)], \
        [rotation]
    for k in range(3):
        n = np.array([np.cos(theta[k]), np.sin(theta[k]), 0.0])
        u = np.array([np.sin(theta[k]), -np.cos(theta[k]), 0.0])
        psi = solution.leg_angles[k]
        w = np.cos(psi) * n + np.sin(psi) * np.array([0, 0, 1.0])
        leg = np.stack((u, np.cross(w, u), w), axis=1)
        base_joint = cfg.base_radius * n
        centres.append(base_joint + leg @ np.asarray(cfg.link_s_mass_centre[k]))
        centres.append(base_joint + lengths[k] * w + leg @ np.asarray(cfg.link_t_mass_centre[k]))
        rotations += [leg, leg]
    return np.array(centres), np.array(rotations)


def _bodies(config):
    masses = [config.platform_mass]
    tensors = [np.array(inertia_matrix(config.platform_inertia))]
    for k in range(3):
        masses += [config.link_s_mass[k], config.link_t_mass[k]]
        tensors += [np.array(inertia_matrix(config.link_s_inertia[k])),
                    np.array(inertia_matrix(config.link_t_inertia[k]))]
    return np.array(masses), tensors


def test_rates_and_accelerations_match_finite_differences(dynamic):
    geometry, h = dynamic.geometry, 1e-3
    for t in np.linspace(0.1, 2.0, 7):
        lengths, rates, accels = _trajectory(t)
        motion = motion_of(geometry, forward_kinematics_single(geometry, lengths),
                           rates.tolist(), accels.tolist())

        def state(s):
            x = forward_kinematics_single(geometry, _trajectory(s)[0])
            return np.concatenate((x.position, x.leg_angles, np.ravel(x.sphere_centres)))
        velocity = _derivative(state, t, h)
        acceleration = _derivative(lambda s: _derivative(state, s, h), t, h)
        np.testing.assert_allclose(motion.platform_velocity, velocity[:3], atol=1e-9)
        np.testing.assert_allclose(motion.leg_angle_rates, velocity[3:6], atol=1e-9)
        np.testing.assert_allclose(np.ravel(motion.sphere_velocities), velocity[6:], atol=1e-9)
        np.testing.assert_allclose(motion.platform_acceleration, acceleration[:3], atol=1e-6)
        np.testing.assert_allclose(motion.leg_angle_accelerations, acceleration[3:6], atol=1e-6)
        np.testing.assert_allclose(np.ravel(motion.sphere_accelerations), acceleration[6:],
                                   atol=1e-6)

        # The platform's angular velocity against dR/dt R^T.
        def rotation(s):
            return _configuration(dynamic, _trajectory(s)[0])[1][0]
        spin = _derivative(rotation, t, h) @ rotation(t).T
        omega = np.array([spin[2, 1], spin[0, 2], spin[1, 0]])
        np.testing.assert_allclose(motion.platform_angular_velocity, omega, atol=1e-9)


def test_power_balance_along_analytic_trajectories(dynamic):
    """Check: sum A_i dL_i/dt + power of the external loads = d(kinetic + potential)/dt."""
    masses, tensors = _bodies(dynamic.config)
    h = 1e-3
    platform_wrench = np.array([3.0, -2.0, -15.0, 0.4, -0.3, 0.2])

    def energy(t):
        centres, rotations = _configuration(dynamic, _trajectory(t)[0])
        velocities = _derivative(lambda s: _configuration(dynamic, _trajectory(s)[0])[0], t, h)
        spins = _derivative(lambda s: _configuration(dynamic, _trajectory(s)[0])[1], t, h)
        kinetic = 0.0
        for m, tensor, v, spin, rot in zip(masses, tensors, velocities, spins, rotations):
            skew = spin @ rot.T
            omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
            kinetic += 0.5 * m * v @ v + 0.5 * omega @ (rot @ tensor @ rot.T) @ omega
        potential = -np.sum(masses * (centres @ np.asarray(dynamic.config.gravity)))
        return kinetic + potential

    for t in (0.3, 0.9, 1.7):
        lengths, rates, accels = _trajectory(t)
        solution = dynamic.solve(lengths, platform_wrench, leg_rates=rates,
                                 leg_accelerations=accels)
        motion = motion_of(dynamic.geometry,
                           forward_kinematics_single(dynamic.geometry, lengths),
                           rates.tolist(), accels.tolist())
        external = (platform_wrench[:3] @ np.array(motion.platform_velocity)
                    + platform_wrench[3:] @ np.array(motion.platform_angular_velocity))
        power = solution.actuator_forces @ rates + external
        rate_of_energy = _derivative(energy, t, h)
        assert power == pytest.approx(rate_of_energy, rel=1e-6, abs=1e-9), (t, power)
        # Statics alone would miss it: the inertia terms matter on this trajectory.
        static = dynamic.solve(lengths, platform_wrench)
        assert abs(static.actuator_forces @ rates + external - rate_of_energy) > 1e-3


def test_zero_motion_gives_the_statics_exactly(dynamic):
    rng = np.random.default_rng(4)
    poses = dynamic.inverse_kinematics(rng.uniform(0.3, 0.4, 20), rng.uniform(-3, 3, 20),
                                       rng.uniform(0, 0.25, 20))
    load = np.array([1.0, 2.0, -30.0, 0.1, 0.2, 0.3])
    for lengths in poses.lengths:
        dynamic.reset()  # both from the same cold start: bit for bit the same pose
        static = dynamic.solve(lengths, load)
        dynamic.reset()
        still = dynamic.solve(lengths, load, leg_rates=np.zeros(3), leg_accelerations=np.zeros(3))
        for field in ('actuator_forces', 'spherical', 'prismatic', 'revolute'):
            np.testing.assert_array_equal(getattr(still, field), getattr(static, field))
    batch = dynamic.solve_batch(poses.lengths, load, leg_rates=np.zeros((20, 3)))
    np.testing.assert_array_equal(batch.actuator_forces,
                                  dynamic.solve_batch(poses.lengths, load).actuator_forces)


def test_single_and_batch_agree_with_motion(dynamic):
    ts = np.linspace(0.0, 3.0, 25)
    lengths, rates, accels = (np.array(x) for x in zip(*(_trajectory(t) for t in ts)))
    batch = dynamic.solve_batch(lengths, [0, 0, -20, 0, 0, 0], leg_rates=rates,
                                leg_accelerations=accels)
    for k in range(len(ts)):
        single = dynamic.solve(lengths[k], [0, 0, -20, 0, 0, 0], leg_rates=rates[k],
                               leg_accelerations=accels[k])
        np.testing.assert_allclose(single.actuator_forces, batch.actuator_forces[k],
                                   rtol=0, atol=1e-11)
        np.testing.assert_allclose(single.revolute, batch.revolute[k], rtol=0, atol=1e-11)


def test_inverse_dynamics_agrees_with_pinocchio(dynamic):
    """Pinocchio: limb 1 carries the platform, limbs 2 and 3 close the loops at their S joints."""
    chain = ClosedChain(dynamic)
    for t in np.linspace(0.2, 2.2, 6):
        lengths, rates, accels = _trajectory(t)
        expected = chain.actuator_forces(lengths, rates, accels)
        solution = dynamic.solve(lengths, leg_rates=rates, leg_accelerations=accels)
        np.testing.assert_allclose(solution.actuator_forces, expected, rtol=1e-6,
                                   atol=1e-6 * np.abs(expected).max())
