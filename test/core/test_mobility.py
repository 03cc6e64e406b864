"""Mobility (Eqs. (1)-(5), (9)) and the constraint screws computed from the joint screws."""

from __future__ import annotations

from helpers import random_dofs
import numpy as np
from rps_force_monitor.core.mobility import analyse_mobility, grubler_kutzbach, limb_joint_screws
from rps_force_monitor.core.screws import line_screw, reciprocal_product, reciprocal_system


def _span_contains(basis, screw, atol=1e-10):
    coefficients, *_ = np.linalg.lstsq(basis.T, screw, rcond=None)
    return np.allclose(basis.T @ coefficients, screw, atol=atol)


def test_grubler_kutzbach_counts_of_the_paper():
    assert grubler_kutzbach(8, 9, 15) == 3  # Eq. (5)
    assert grubler_kutzbach(6, 6, 10) == 4  # Eq. (9), the RPSSPR sub-mechanism
    assert grubler_kutzbach(8, 9, 15, common_constraints=1) == 5  # d = 6 - lambda


def test_mechanism_has_three_degrees_of_freedom_at_random_poses(paper):
    rng = np.random.default_rng(5)
    poses = paper.inverse_kinematics(*random_dofs(rng, 20))
    for n in range(20):
        analysis = analyse_mobility(paper.geometry, poses, n)
        assert (analysis.freedoms, analysis.common_constraints,
                analysis.redundant_constraints, analysis.mobility) == (15, 0, 0, 3)


def test_each_limb_has_one_constraint_force_along_u_through_the_sphere_centre(paper):
    rng = np.random.default_rng(6)
    poses = paper.inverse_kinematics(*random_dofs(rng, 20))
    g = paper.geometry
    for n in range(20):
        for k in range(3):
            twists = limb_joint_screws(g, poses, k, n)
            constraint = reciprocal_system(twists)
            assert constraint.shape == (1, 6)
            np.testing.assert_allclose(reciprocal_product(constraint, twists), 0.0, atol=1e-12)
            # Eq. (4): a pure force parallel to the R axis through a_i.
            expected = line_screw(g.revolute_axis[k], poses.sphere_centres[n, k])
            assert _span_contains(constraint, expected)


def test_locked_prismatic_adds_the_force_along_the_leg(paper):
    """Eqs. (6)-(7): the two main-pair screws of Eq. (8) are exactly the computed ones."""
    rng = np.random.default_rng(8)
    poses = paper.inverse_kinematics(*random_dofs(rng, 10))
    g = paper.geometry
    for n in range(10):
        for k in range(3):
            twists = limb_joint_screws(g, poses, k, n, lock_prismatic=True)
            constraints = reciprocal_system(twists)
            assert constraints.shape == (2, 6)
            a = poses.sphere_centres[n, k]
            for direction in (g.revolute_axis[k], poses.leg_axis[n, k]):
                screw = line_screw(direction, a)
                assert _span_contains(constraints, screw)
                np.testing.assert_allclose(reciprocal_product(screw, twists), 0.0, atol=1e-12)
