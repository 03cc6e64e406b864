"""The decoupled solver against the traditional 42-unknown solve, and against itself in batch."""

from __future__ import annotations

from helpers import random_dofs
import numpy as np
import pytest
from rps_force_monitor.core.full_system import assemble_full_system, solve_full_system
from rps_force_monitor.core.loads import BODY_NAMES

N_POSES = 240


@pytest.fixture()
def random_case(heavy):
    rng = np.random.default_rng(20261212)
    poses = heavy.inverse_kinematics(*random_dofs(rng, N_POSES))
    platform = rng.normal(0.0, [40, 40, 80, 5, 5, 5], (N_POSES, 6))
    bodies = {name: rng.normal(0.0, [10, 10, 10, 2, 2, 2], (N_POSES, 6)) for name in BODY_NAMES}
    return poses, platform, bodies


def _outputs(result):
    return np.concatenate((result.actuator_forces[:, :, None],
                           np.concatenate((result.spherical, result.prismatic, result.revolute),
                                          axis=-1)), axis=-1).reshape(len(result.actuator_forces),
                                                                      -1)


def test_reference_is_square_and_well_posed(heavy, random_case):
    poses, platform, bodies = random_case
    matrix, rhs = assemble_full_system(heavy.geometry, poses, platform, bodies)
    assert matrix.shape == (N_POSES, 42, 42) and rhs.shape == (N_POSES, 42)
    assert np.all(np.linalg.matrix_rank(matrix) == 42)


def test_decoupled_matches_42_unknown_solve(heavy, random_case):
    poses, platform, bodies = random_case
    reference = solve_full_system(heavy.geometry, poses, platform, bodies)
    assert np.all(reference.residual < 1e-9)
    batch = heavy.solve_batch(poses.lengths, platform, bodies)
    assert batch.ok.all(), np.unique(batch.status, return_counts=True)
    expected = _outputs(reference)
    scale = np.abs(expected).max(axis=1, keepdims=True)
    error = np.abs(_outputs(batch) - expected) / scale
    assert error.max() < 1e-9, f'worst relative disagreement {error.max():.3g}'
    # The forward kinematics of the batch found the same poses the references were built at.
    np.testing.assert_allclose(batch.position, poses.position, atol=1e-12)
    np.testing.assert_allclose(batch.orientation_xyzw, poses.orientation_xyzw, atol=1e-12)


def test_single_sample_path_agrees_with_batch(heavy, random_case):
    poses, platform, bodies = random_case
    batch = heavy.solve_batch(poses.lengths, platform, bodies)
    for n in range(0, N_POSES, 7):
        single = heavy.solve(poses.lengths[n], platform[n],
                             {name: w[n] for name, w in bodies.items()})
        for field in ('actuator_forces', 'spherical', 'prismatic', 'revolute', 'position',
                      'orientation_xyzw', 'leg_angles'):
            got, want = getattr(single, field), getattr(batch, field)[n]
            scale = max(1.0, float(np.abs(want).max()))
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale, err_msg=field)
        assert single.condition_number == pytest.approx(batch.condition_number[n], rel=1e-12)


def test_gravity_alone_matches_reference(heavy):
    """Configured masses and mass centres, no applied load: both methods see the same gravity."""
    rng = np.random.default_rng(7)
    poses = heavy.inverse_kinematics(*random_dofs(rng, 30))
    reference = _outputs(solve_full_system(heavy.geometry, poses))
    batch = _outputs(heavy.solve_batch(poses.lengths))
    np.testing.assert_allclose(batch, reference, rtol=0, atol=1e-10 * np.abs(reference).max())
    # And the actuators hold the total weight: the z forces of the three R joints sum to it.
    weight = 9.81 * (4.2 + 1.1 + 1.3 + 0.9 + 0.7 + 0.8 + 0.6)
    solution = heavy.solve(poses.lengths[0])
    frames = np.stack((heavy.geometry.revolute_axis, poses.leg_normal[0], poses.leg_axis[0]),
                      axis=-1)
    r_base = np.einsum('lij,lj->li', frames, solution.revolute[:, :3])
    assert r_base[:, 2].sum() == pytest.approx(weight, rel=1e-12)
