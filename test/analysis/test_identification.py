"""The identification's regressor against the dynamics of the true machine, in process."""

from __future__ import annotations

import dataclasses

from closed_chain import ClosedChain
import numpy as np
from rps_force_monitor import Mechanism
from rps_force_monitor.analysis.identification import (
    MotionSamples, parameter_names, regressor, smooth)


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
    m, c = config.platform_mass, np.array(config.platform_mass_centre)
    ixx, ixy, ixz, iyy, iyz, izz = config.platform_inertia
    about_c = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]) + m * (
        c @ c * np.eye(3) - np.outer(c, c))
    friction = np.array([4.0, 5.0, 6.0, 20.0, 25.0, 30.0, 1.0, -2.0, 0.5])
    pi = np.r_[m, m * c, about_c[np.triu_indices(3)], friction]
    predicted = (links + y @ pi).reshape(-1, 3)
    truth = np.array([chain.actuator_forces(lengths[k], rates[k], accels[k])
                      for k in range(len(t))])
    drives = (friction[:3] * np.clip(rates / 0.001, -1, 1) + friction[3:6] * rates
              + friction[6:])
    np.testing.assert_allclose(predicted, truth + drives, rtol=0, atol=1e-9)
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
