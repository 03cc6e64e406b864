"""
The identification in process, against the dynamics of the true machine (Pinocchio's).

The regressor times the true parameters is the true machine's dynamics; noise-free
efforts give the parameters back to 1e-6; with 0.3 N of noise at 1 kHz over 20 s each
parameter lies within three of its standard errors, and the standard errors are the
spread of repeated noisy fits.
"""

from __future__ import annotations

import dataclasses

from closed_chain import ClosedChain
from helpers import heavy_config
import numpy as np
import pytest
from rps_force_monitor import Mechanism
from rps_force_monitor.analysis.identification import (
    fit, MotionSamples, parameter_names, physical_inertia, regressor, smooth)
from rps_force_monitor.bag.demo_bag import excite_motion
from rps_force_monitor.params.validation import check_inertia

# The drives: Coulomb (N), viscous (N s/m) and offset (N) per actuator, parameter order.
FRICTION = np.array([4.0, 5.0, 6.0, 20.0, 25.0, 30.0, 1.0, -2.0, 0.5])
DEADBAND = 0.001
NOISE = 0.3


def _true_parameters(config):
    """Return π as the regressor orders it, inertia about c, with :data:`FRICTION`."""
    m, c = config.platform_mass, np.array(config.platform_mass_centre)
    ixx, ixy, ixz, iyy, iyz, izz = config.platform_inertia
    about_c = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]) + m * (
        c @ c * np.eye(3) - np.outer(c, c))
    return np.r_[m, m * c, about_c[np.triu_indices(3)], FRICTION]


def _drives(rates):
    return (FRICTION[:3] * np.clip(rates / DEADBAND, -1, 1) + FRICTION[3:6] * rates
            + FRICTION[6:])


@pytest.fixture(scope='module')
def free_motion():
    """20 s at 1 kHz of free motion: Pinocchio's efforts plus the drives', noise-free."""
    config = heavy_config()
    chain = ClosedChain(Mechanism(config))
    t = np.arange(20_000) * 1e-3
    lengths, rates, accels = excite_motion(t, np.array([0.5, 0.52, 0.48]))
    efforts = np.array([chain.actuator_forces(lengths[k], rates[k], accels[k])
                        for k in range(len(t))]) + _drives(rates)
    return config, MotionSamples((t * 1e9).astype(np.int64), lengths, rates, accels, efforts)


def test_the_regressor_times_the_true_parameters_is_the_true_machines_dynamics(heavy):
    """A_0 + Y pi, with pi about c, equals Pinocchio's closed chain of the true machine."""
    config = heavy.config
    chain = ClosedChain(heavy)
    t = np.arange(60) * 0.01
    arg = np.outer(t, [7.0, 9.0, 11.0]) + [0.0, 1.0, 2.0]
    lengths = np.array([0.5, 0.52, 0.48]) + 0.03 * np.sin(arg)
    rates = 0.03 * np.array([7.0, 9.0, 11.0]) * np.cos(arg)
    accels = -0.03 * np.array([7.0, 9.0, 11.0]) ** 2 * np.sin(arg)
    samples = MotionSamples(np.arange(len(t)), lengths, rates, accels, np.zeros_like(lengths))
    y, links, solved = regressor(config, samples, inertia=True)
    assert solved.all() and y.shape == (3 * len(t), len(parameter_names(True)))
    predicted = (links + y @ _true_parameters(config)).reshape(-1, 3)
    truth = np.array([chain.actuator_forces(lengths[k], rates[k], accels[k])
                      for k in range(len(t))])
    np.testing.assert_allclose(predicted, truth + _drives(rates), rtol=0, atol=1e-9)
    # The solver of a machine without the platform gives A_0: the links' own.
    bare = Mechanism(dataclasses.replace(config, platform_mass=0.0,
                                         platform_inertia=(0.0,) * 6))
    np.testing.assert_allclose(links.reshape(-1, 3), bare.solve_batch(
        lengths, None, leg_rates=rates, leg_accelerations=accels).actuator_forces, atol=1e-12)


def test_the_smoothing_is_a_centred_mean_with_short_ends():
    values = np.arange(10.0)[:, None] ** 2
    out = smooth(values, 3)
    np.testing.assert_allclose(out[1:-1, 0], [(values[k - 1, 0] + values[k, 0]
                                               + values[k + 1, 0]) / 3 for k in range(1, 9)])
    assert out[0, 0] == (0 + 1) / 2 and out[-1, 0] == (64 + 81) / 2
    assert smooth(values, 1) is values


def test_noise_free_efforts_give_every_parameter_back_to_1e_6(free_motion):
    config, samples = free_motion
    result = fit(config, samples, inertia=True, deadband=DEADBAND)
    assert result.names == tuple(parameter_names(True))
    np.testing.assert_allclose(result.values, _true_parameters(config), rtol=1e-6, atol=0)
    assert result.condition_number < 1e3


@pytest.mark.parametrize('window', [1, 11])
def test_noisy_fits_lie_within_three_errors_and_the_errors_are_their_spread(free_motion,
                                                                            window):
    """
    σ = 0.3 N at 1 kHz over 20 s; the errors against the spread of 12 fits (factor 2).

    Smoothed over 11 samples (the command's default at 1 kHz) as well as not: the
    averaging must not make the errors or the residual look smaller than they are.
    """
    config, samples = free_motion
    truth = _true_parameters(config)
    values, errors = [], []
    for seed in range(12):
        noise = np.random.default_rng(seed).normal(scale=NOISE, size=samples.efforts.shape)
        noisy = dataclasses.replace(samples, efforts=samples.efforts + noise)
        result = fit(config, noisy, inertia=True, deadband=DEADBAND, window=window)
        values.append(result.values)
        errors.append(result.standard_errors)
        if seed == 0:
            off = np.abs(result.values - truth) / result.standard_errors
            assert off.max() < 3.0, dict(zip(result.names, off.round(2)))
            assert np.all(np.abs(result.rms - NOISE) < 0.02), result.rms
    spread = np.std(values, axis=0, ddof=1)
    ratio = np.mean(errors, axis=0) / spread
    assert np.all((ratio > 0.5) & (ratio < 2.0)), dict(zip(parameter_names(True), ratio.round(2)))


def test_a_tensor_past_the_triangle_inequality_is_moved_onto_it():
    """Moments (1, 2, 4) in rotated axes: 4 > 1 + 2 by 1, so (4/3, 7/3, 11/3) in the same axes."""
    c, s = np.cos(0.3), np.sin(0.3)
    axes = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    tensor = axes @ np.diag([1.0, 2.0, 4.0]) @ axes.T
    urdf = [tensor[i, j] for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))]
    moved, changed = physical_inertia(urdf)
    assert changed
    check_inertia('platform_inertia', moved)
    expected = axes @ np.diag([4 / 3, 7 / 3, 11 / 3]) @ axes.T
    np.testing.assert_allclose(moved, [expected[i, j] for i, j in (
        (0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))], atol=1e-12)
    # (-1, 0.5, 3): onto I_3 = I_1 + I_2 by 3.5/3 each, (1/6, 5/3, 11/6), nearer than
    # clipping -1 to 0 first would give.
    moved, changed = physical_inertia([-1.0, 0.0, 0.0, 0.5, 0.0, 3.0])
    assert changed
    np.testing.assert_allclose(moved, [1 / 6, 0.0, 0.0, 5 / 3, 0.0, 11 / 6], atol=1e-12)
    assert physical_inertia([0.05, 0.001, 0.0, 0.06, 0.0, 0.08]) == (
        [0.05, 0.001, 0.0, 0.06, 0.0, 0.08], False)


def test_a_parameter_held_at_zero_leaves_the_others_exact(free_motion):
    """A drive without Coulomb friction, the command's refit of a friction fitted below 0."""
    config, samples = free_motion
    coulomb = FRICTION[0] * np.clip(samples.rates[:, 0] / DEADBAND, -1, 1)
    efforts = samples.efforts.copy()
    efforts[:, 0] -= coulomb
    result = fit(config, dataclasses.replace(samples, efforts=efforts), inertia=True,
                 deadband=DEADBAND, zero=['limb1_friction_coulomb'])
    truth = _true_parameters(config)
    truth[result.names.index('limb1_friction_coulomb')] = 0.0
    np.testing.assert_allclose(result.values, truth, rtol=1e-6, atol=1e-12)
    assert result.standard_errors[result.names.index('limb1_friction_coulomb')] == 0.0
