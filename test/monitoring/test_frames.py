"""
The transforms of a solved cycle (monitoring.frames) against docs/conventions.md's definitions.

The expected frames are built in the test from the conventions: u_i = (sin theta_i,
-cos theta_i, 0), A_i = R n_i, a_i = c + R_base_platform p_i from the pose that
:meth:`Mechanism.inverse_kinematics` gives, w_i = (a_i - A_i) / |a_i - A_i|,
v_i = w_i x u_i; quaternions are turned into rotations here, with the test's own
formula. The reactions, rotated by the transforms into base axes, must hold the
platform in equilibrium with its loads: an independent check of the axes and origins.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from rps_force_monitor import Mechanism, MechanismConfig
from rps_force_monitor.monitoring.frames import (
    cycle_transforms, FrameTransform, mechanism_lines, TfSchedule)
from rps_force_monitor.monitoring.messages import reaction_arrows

POSES = [(0.35, 0.0, 0.0), (0.32, 0.7, 0.18), (0.38, 2.5, 0.25), (0.30, -1.9, 0.12)]


def _rotate(q, vector):
    """Rotate ``vector`` by the unit quaternion q = (x, y, z, w): q v q*."""
    x, y, z, w = q
    u = np.array([x, y, z])
    v = np.asarray(vector, dtype=float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def _expected_frames(config, pose):
    """Return c, the pose's quaternion and per limb (A_i, a_i, u_i, v_i, w_i): the conventions'."""
    theta = np.radians(config.limb_angles_deg)
    n = np.stack((np.cos(theta), np.sin(theta), np.zeros(3)), axis=1)
    u = np.stack((np.sin(theta), -np.cos(theta), np.zeros(3)), axis=1)
    base_joints = config.base_radius * n
    platform_points = config.platform_radius * n
    c = pose.position[0]
    rotation = pose.rotation[0]
    limbs = []
    for k in range(3):
        a = c + rotation @ platform_points[k]
        w = (a - base_joints[k]) / np.linalg.norm(a - base_joints[k])
        limbs.append((base_joints[k], a, u[k], np.cross(w, u[k]), w))
    # conventions.md section 4: the shortest-arc quaternion from z to the normal.
    normal = rotation[:, 2]
    q = np.array([-normal[1], normal[0], 0.0, 1.0 + normal[2]]) / math.sqrt(
        2.0 * (1.0 + normal[2]))
    return c, q, limbs


def _mechanisms():
    paper = MechanismConfig(base_radius=0.4, platform_radius=0.3, link_s_length=0.4,
                            link_t_length=0.3, platform_mass=3.0)
    turned = dataclasses.replace(paper, limb_angles_deg=(100.0, 340.0, 220.0),
                                 platform_mass_centre=(0.01, -0.02, 0.03),
                                 gravity=(0.3, -0.2, -9.81))
    return [pytest.param(paper, id='paper'), pytest.param(turned, id='turned')]


@pytest.mark.parametrize('config', _mechanisms())
@pytest.mark.parametrize('pose_args', POSES)
def test_transforms_are_the_frames_of_the_conventions(config, pose_args):
    mechanism = Mechanism(config)
    pose = mechanism.inverse_kinematics(*pose_args)
    solution = mechanism.solve(pose.lengths[0])
    transforms = cycle_transforms(mechanism.geometry, solution, frame_prefix='cell/',
                                  base_frame='world_base', platform_frame='top')
    assert all(isinstance(t, FrameTransform) for t in transforms)
    assert [(t.parent, t.child) for t in transforms] == [
        ('cell/world_base', 'cell/top')] + [
        ('cell/world_base', f'cell/limb{i}_leg_{end}') for i in (1, 2, 3)
        for end in ('base', 'top')]
    c, q, limbs = _expected_frames(config, pose)

    platform = transforms[0]
    # base -> platform is platform_pose: c and the conventions' quaternion.
    np.testing.assert_allclose(platform.translation, c, atol=1e-9)
    np.testing.assert_allclose(platform.rotation_xyzw, q, atol=1e-9)
    np.testing.assert_allclose(platform.translation, solution.position, rtol=0, atol=0)
    np.testing.assert_allclose(platform.rotation_xyzw, solution.orientation_xyzw, rtol=0, atol=0)
    for k, (base_joint, sphere, u, v, w) in enumerate(limbs):
        leg_base, leg_top = transforms[1 + 2 * k], transforms[2 + 2 * k]
        np.testing.assert_allclose(leg_base.translation, base_joint, atol=1e-12)
        np.testing.assert_allclose(leg_top.translation, sphere, atol=1e-9)
        for transform in (leg_base, leg_top):
            rotation = transform.rotation_xyzw
            assert math.isclose(float(np.linalg.norm(rotation)), 1.0, abs_tol=1e-12)
            assert rotation[3] >= 0.0
            for axis, expected in zip(np.eye(3), (u, v, w)):
                np.testing.assert_allclose(_rotate(rotation, axis), expected, atol=1e-9)
        # The platform's sphere centre p_i, through base -> platform, is leg_top's origin.
        p = config.platform_radius * np.array([math.cos(math.radians(config.limb_angles_deg[k])),
                                               math.sin(math.radians(config.limb_angles_deg[k])),
                                               0.0])
        np.testing.assert_allclose(np.add(platform.translation,
                                          _rotate(platform.rotation_xyzw, p)),
                                   leg_top.translation, atol=1e-9)


def test_table_one_limb_one_frame():
    """conventions.md section 5's numbers: u_1, v_1, w_1 at Table I's pose."""
    mechanism = Mechanism(MechanismConfig(base_radius=0.4, platform_radius=0.3,
                                          link_s_length=0.4, link_t_length=0.3))
    solution = mechanism.solve(mechanism.inverse_kinematics(0.35, 0.0, 0.0).lengths[0])
    leg_base = cycle_transforms(mechanism.geometry, solution)[1]
    assert leg_base.child == 'limb1_leg_base' and leg_base.parent == 'base'
    np.testing.assert_allclose(leg_base.translation, [0.4, 0.0, 0.0], atol=1e-15)
    for axis, expected in zip(np.eye(3), ([0, -1, 0], [0.961524, 0, 0.274721],
                                          [-0.274721, 0, 0.961524])):
        np.testing.assert_allclose(_rotate(leg_base.rotation_xyzw, axis), expected, atol=1e-6)


@pytest.mark.parametrize('config', _mechanisms())
def test_reactions_rotated_by_the_transforms_hold_the_platform(config):
    """
    The S forces in leg_top axes, taken to base axes by the transforms, balance the platform.

    The platform receives -S_i at a_i (conventions.md section 9), the platform wrench
    F (base axes, through c) and its weight m g at its mass centre: the sum of forces
    and of moments about c is zero. The R forces, rotated by leg_base, are the arrows
    reaction_arrows draws.
    """
    mechanism = Mechanism(config)
    load = np.array([12.0, -7.0, -40.0, 1.5, -2.0, 0.8])
    mass_centre_platform = np.asarray(config.platform_mass_centre)
    weight = config.platform_mass * np.asarray(config.gravity)
    for pose_args in POSES:
        pose = mechanism.inverse_kinematics(*pose_args)
        solution = mechanism.solve(pose.lengths[0], load)
        transforms = cycle_transforms(mechanism.geometry, solution)
        platform = transforms[0]
        c = np.asarray(platform.translation)
        force, moment = load[:3] + weight, load[3:] + np.cross(
            _rotate(platform.rotation_xyzw, mass_centre_platform), weight)
        for k in range(3):
            top = transforms[2 + 2 * k]
            s_base = _rotate(top.rotation_xyzw, solution.spherical[k])
            force = force - s_base
            moment = moment + np.cross(np.subtract(top.translation, c), -s_base)
        scale = float(np.abs(solution.spherical).max())
        np.testing.assert_allclose(force, 0.0, atol=1e-9 * scale)
        np.testing.assert_allclose(moment, 0.0, atol=1e-9 * scale)

        arrows = {name: (np.array(start), np.array(end))
                  for name, start, end in reaction_arrows(mechanism.geometry, _solved(solution),
                                                          0.01)}
        for k in range(3):
            base = transforms[1 + 2 * k]
            start, end = arrows[f'limb{k + 1}_revolute']
            np.testing.assert_allclose(start, base.translation, atol=1e-9)
            revolute = _rotate(base.rotation_xyzw, solution.revolute[k][:3])
            np.testing.assert_allclose((end - start) / 0.01, revolute,
                                       atol=1e-9 * max(1.0, float(np.abs(revolute).max())))


def _solved(solution):
    from rps_force_monitor.monitoring.cycle import Solved
    return Solved(0, (0.0, 0.0, 0.0), None, solution)


def test_mechanism_lines_draw_the_legs_and_the_platform():
    config = MechanismConfig(base_radius=0.4, platform_radius=0.3, link_s_length=0.4,
                             link_t_length=0.3)
    mechanism = Mechanism(config)
    pose = mechanism.inverse_kinematics(0.33, 1.1, 0.2)
    lines = dict(mechanism_lines(mechanism.geometry, mechanism.solve(pose.lengths[0])))
    assert list(lines) == ['limb1_leg', 'limb2_leg', 'limb3_leg', 'platform']
    _, _, limbs = _expected_frames(config, pose)
    for k, (base_joint, sphere, *_) in enumerate(limbs):
        (start, end) = lines[f'limb{k + 1}_leg']
        np.testing.assert_allclose(start, base_joint, atol=1e-12)
        np.testing.assert_allclose(end, sphere, atol=1e-9)
        assert math.isclose(math.dist(start, end), pose.lengths[0][k], abs_tol=1e-9)
    outline = lines['platform']
    assert len(outline) == 4 and outline[0] == outline[3]
    np.testing.assert_allclose(outline[:3], [limb[1] for limb in limbs], atol=1e-9)


def test_tf_schedule_by_stamps():
    every = TfSchedule(0.0)
    assert all(every.due(s) for s in (5, 5, 6, 3))
    ms = 1_000_000
    schedule = TfSchedule(0.01)
    stamps = [0, 3 * ms, 9 * ms, 10 * ms, 19 * ms, 20 * ms, 35 * ms, 36 * ms, 12 * ms, 13 * ms,
              22 * ms]
    # Due: the first; then each at least 10 ms after the last due one; a stamp before the
    # last due one (time went backwards) restarts the schedule from it.
    assert [schedule.due(s) for s in stamps] == [True, False, False, True, False, True, True,
                                                 False, True, False, True]
    schedule.reset()
    assert schedule.due(23 * ms)
    schedule.period = 0.0
    assert schedule.due(23 * ms) and schedule.period == 0.0
