"""Inverse and forward kinematics, assembly modes, unreachable lengths and singular poses."""

from __future__ import annotations

import dataclasses

from helpers import random_dofs, singular_tilt
import numpy as np
import pytest
from rps_force_monitor import BeyondStrokeError, ForwardKinematicsError, Mechanism, SampleStatus
from rps_force_monitor import SingularPoseError, UnreachableLengthsError
from scipy.spatial.transform import Rotation


@pytest.fixture()
def long_stroke(paper):
    """
    Give the paper's geometry actuators long enough for every pose random_dofs draws.

    Its legs reach 0.62 m there, beyond the paper's stroke (l_s + l_t = 0.6 m);
    forward kinematics itself knows no stroke, and these tests check it over the
    whole range.
    """
    return Mechanism(dataclasses.replace(paper.config, leg_length_range=(0.0, 1.0)))


def test_inverse_kinematics_satisfies_the_joint_constraints(paper):
    rng = np.random.default_rng(1)
    poses = paper.inverse_kinematics(*random_dofs(rng, 500))
    g = paper.geometry
    # Each sphere centre lies in its R joint's plane: u_i . (a_i - A_i) = 0 (docs/conventions.md).
    legs = poses.sphere_centres - g.base_joints
    np.testing.assert_allclose(np.sum(legs * g.revolute_axis, axis=-1), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(legs, axis=-1), poses.lengths, atol=1e-15)
    # The platform is rigid: a_i = c + R p_i, with R a proper rotation.
    expected = poses.position[:, None, :] + g.platform_points @ np.swapaxes(poses.rotation, 1, 2)
    np.testing.assert_allclose(poses.sphere_centres, expected, atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(poses.rotation), 1.0, atol=1e-12)
    # Leg frames: w along the leg, v = w x u, all orthonormal.
    np.testing.assert_allclose(poses.leg_axis, legs / poses.lengths[..., None], atol=1e-15)
    np.testing.assert_allclose(poses.leg_normal, np.cross(poses.leg_axis, g.revolute_axis),
                               atol=1e-15)
    quat = Rotation.from_matrix(poses.rotation).as_quat()
    quat *= np.sign(quat[:, 3:])
    np.testing.assert_allclose(poses.orientation_xyzw, quat, atol=1e-12)


def test_forward_kinematics_returns_the_inverse_kinematics_pose(long_stroke):
    rng = np.random.default_rng(2)
    poses = long_stroke.inverse_kinematics(*random_dofs(rng, 400))
    batch = long_stroke.solve_batch(poses.lengths)
    assert batch.ok.all()
    np.testing.assert_allclose(batch.position, poses.position, atol=1e-12)
    np.testing.assert_allclose(batch.orientation_xyzw, poses.orientation_xyzw, atol=1e-12)
    np.testing.assert_allclose(batch.leg_angles, poses.leg_angles, atol=1e-12)
    # The parasitic motions are there and match: x, y and (zero) torsion of a tilted platform.
    assert np.abs(batch.position[:, :2]).max() > 1e-3


def test_warm_start_follows_a_smooth_path(paper):
    heights = np.linspace(0.25, 0.45, 200)
    tilts = np.radians(15) * np.sin(np.linspace(0, 4 * np.pi, 200))
    poses = paper.inverse_kinematics(heights, np.linspace(0, 2 * np.pi, 200), np.abs(tilts))
    for n in range(200):
        solution = paper.solve(poses.lengths[n])
        np.testing.assert_allclose(solution.position, poses.position[n], atol=1e-12)
    paper.reset()
    np.testing.assert_allclose(paper.solve(poses.lengths[17]).position, poses.position[17],
                               atol=1e-12)


@pytest.mark.parametrize('lengths', [(0.1, 0.6, 0.6), (0.05, 0.05, 0.05), (0.6, 0.05, 0.3)])
def test_unreachable_lengths_are_refused_clearly(paper, lengths):
    with pytest.raises(UnreachableLengthsError, match='not reachable'):
        paper.solve(lengths)
    batch = paper.solve_batch([lengths, (0.364, 0.364, 0.364)])
    assert batch.ok.tolist() == [False, True]
    assert batch.status[0] == SampleStatus.UNREACHABLE
    assert np.isnan(batch.actuator_forces[0]).all() and np.isnan(batch.revolute[0]).all()


def test_a_zero_length_is_unreachable_a_negative_or_huge_one_beyond_the_stroke(paper):
    with pytest.raises(UnreachableLengthsError, match='finite and > 0'):
        paper.solve((0.0, 0.36, 0.36))  # within [0, l_s + l_t]: the kinematics refuse it
    # The stroke is checked first: no length outside it reaches the kinematics.
    for lengths in ((-0.3, 0.36, 0.36), (1e9, 0.36, 0.36), (0.36, 2.0, 0.36)):
        with pytest.raises(BeyondStrokeError, match=r'outside leg_length_range \[0, 0\.6\] m'):
            paper.solve(lengths)


def test_failed_warm_start_does_not_poison_the_next_cycle(paper):
    good = paper.inverse_kinematics(0.35, 0.3, 0.1).lengths[0]
    paper.solve(good)
    with pytest.raises(ForwardKinematicsError):
        paper.solve((0.1, 0.6, 0.6))
    assert paper.solve(good).residual < 1e-10


def test_a_pose_built_at_a_singularity_is_refused(paper):
    tilt = singular_tilt(paper)
    poses = paper.inverse_kinematics([0.35], [0.0], [tilt])
    # Leg 1 lies in the platform plane there: an actuation singularity.
    normal = poses.rotation[0][:, 2]
    assert abs(poses.leg_axis[0, 0] @ normal) < 1e-12
    assert paper.solve_poses(poses).condition_number[0] > 1e12
    with pytest.raises(SingularPoseError, match='singular: condition number') as info:
        paper.solve(poses.lengths[0], [0, 0, -50, 0, 0, 0])
    assert info.value.condition_number > paper.config.condition_number_limit
    batch = paper.solve_batch(np.vstack((poses.lengths, poses.lengths * 0 + 0.364)))
    assert batch.status.tolist() == [SampleStatus.SINGULAR, SampleStatus.OK]
    assert np.isnan(batch.actuator_forces[0]).all()
    assert np.isnan(batch.condition_number[0])
    # Close to it, but inside the limit, the pose solves and reports how ill-conditioned it is.
    near = paper.inverse_kinematics(0.35, 0.0, tilt - 0.05).lengths[0]
    assert 10 < paper.solve(near).condition_number < paper.config.condition_number_limit


def test_batch_statuses_without_raising(paper):
    good = paper.inverse_kinematics(0.3, 1.0, 0.1).lengths[0]
    lengths = np.array([good, (np.nan, 0.3, 0.3), (0.1, 0.6, 0.6), good])
    batch = paper.solve_batch(lengths, np.array([[0, 0, -10, 0, 0, 0]] * 3
                                                + [[np.inf, 0, 0, 0, 0, 0]]))
    assert batch.status.tolist() == [SampleStatus.OK, SampleStatus.NON_FINITE_INPUT,
                                     SampleStatus.UNREACHABLE, SampleStatus.NON_FINITE_INPUT]
    assert batch.ok.tolist() == [True, False, False, False]
    for field in ('actuator_forces', 'spherical', 'prismatic', 'revolute', 'position',
                  'orientation_xyzw', 'condition_number', 'residual'):
        values = getattr(batch, field)
        assert np.isfinite(values[0]).all() and np.isnan(values[1:]).all(), field


def test_empty_batch(paper):
    batch = paper.solve_batch(np.empty((0, 3)))
    assert len(batch) == 0 and batch.actuator_forces.shape == (0, 3)


def test_a_jump_between_distant_poses_does_not_change_assembly_mode(long_stroke):
    """A warm start from far away may converge to another mode: the solver must notice."""
    rng = np.random.default_rng(11)
    poses = long_stroke.inverse_kinematics(*random_dofs(rng, 300))
    for n in range(300):
        # Alternate pairs of unrelated poses: the extrapolated start is far off each time.
        solution = long_stroke.solve(poses.lengths[n])
        np.testing.assert_allclose(solution.position, poses.position[n], atol=1e-12)
        np.testing.assert_allclose(solution.orientation_xyzw, poses.orientation_xyzw[n],
                                   atol=1e-12)
