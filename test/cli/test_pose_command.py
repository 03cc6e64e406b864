"""
A pose asked for is the pose solved, or it is refused with its reason: the whole tilt range.

The same leg lengths close several poses, so a pose turned into lengths and back by
a cold forward kinematics may come back as another one (``--pose 0.35 0 60`` once
printed the forces of z = 0.4232 m, tilt 22.2 deg). Every expectation here is worked
out independently of the package: the pose from scipy's rotation and the three R
joint constraints, the reason for a refusal from that pose, the forces from the
42-unknown reference solve.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
import json
import math
import re
import subprocess

from helpers import installed_command, TABLE1_LINK_T1_WRENCH, TABLE1_PLATFORM_WRENCH
import numpy as np
import pytest
from rps_force_monitor import SingularPoseError
from rps_force_monitor.core.full_system import solve_full_system
from rps_force_monitor.errors import BelowBaseError, BeyondStrokeError, PoseOutOfRangeError
from scipy.spatial.transform import Rotation

REASONS = {  # expected outcome -> (exception, what its one line says)
    'outside': (PoseOutOfRangeError, 'is outside the parametrisation: the tilt must be in '
                                     '[0, 90) deg'),
    'below': (BelowBaseError, 'is below the base'),
    'stroke': (BeyondStrokeError, 'beyond the stroke'),
    'singular': (SingularPoseError, 'is singular: condition number'),
}
API_HEIGHTS = (-0.35, 0.0, 0.05, 0.2, 0.35, 0.45, 0.6)
API_AZIMUTHS = (0.0, 30.0, 77.0, 180.0, 263.0)
API_TILTS = (-30.0, -1.0, 0.0, 0.5, *range(5, 90, 5), 89.0, 89.99, 90.0, 95.0, 120.0, 180.0,
             270.0)
# Fewer for the command, one process each (two seconds of CPU): every outcome, both
# azimuths' sides and the tilt's ends, and a dozen solved poses for the reference. The
# singular ones are Table I's height at the tilt where leg 1 lies in the platform plane,
# and a low pose.
COMMAND_CASES = [
    (0.05, 0.0, 0.0), (0.05, 200.0, 0.0), (0.35, 0.0, 0.0), (0.35, 0.0, 30.0),
    (0.35, 0.0, 60.0), (0.35, 0.0, 89.0), (0.35, 200.0, 0.0), (0.35, 200.0, 30.0),
    (0.5, 0.0, 0.0), (0.5, 0.0, 30.0), (0.5, 200.0, 0.0), (0.35, 0.0, 75.0),  # solved
    (-0.35, 0.0, -10.0), (0.35, 200.0, 90.0),  # outside the parametrisation
    (-0.35, 200.0, 30.0), (0.05, 0.0, 60.0),  # below the base
    (0.35, 200.0, 60.0), (0.5, 0.0, 89.0), (0.35, 77.0, 60.0), (0.35, 180.0, 89.9),  # stroke
    (0.35, 0.0, 38.928975522865734), (0.2, 30.0, 30.0)]  # singular


def _independent_pose(config, z, azimuth, tilt):
    """Centre c, rotation, sphere centres a_i, base joints A_i and R axes u_i (rad in)."""
    theta = np.radians(config.limb_angles_deg)
    radial = np.stack((np.cos(theta), np.sin(theta), np.zeros(3)), axis=1)
    axes = np.stack((np.sin(theta), -np.cos(theta), np.zeros(3)), axis=1)
    base = config.base_radius * radial
    rotation = Rotation.from_rotvec(tilt * np.array([-math.sin(azimuth), math.cos(azimuth), 0.0]))
    rotated = rotation.apply(config.platform_radius * radial)
    # The R joints hold a_i in the plane through A_i normal to u_i: u_i . (c + R p_i - A_i) = 0,
    # linear in c_x, c_y (u_i has no z part). Three equations, two unknowns: with zero
    # torsion they agree.
    rhs = np.einsum('ij,ij->i', axes, base - rotated)
    xy = np.linalg.lstsq(axes[:, :2], rhs, rcond=None)[0]
    centre = np.array([xy[0], xy[1], z])
    spheres = centre + rotated
    assert np.abs(np.einsum('ij,ij->i', axes, spheres - base)).max() < 1e-12
    return centre, rotation, spheres, base, axes


def _expected(config, z, azimuth_deg, tilt_deg):
    """Return what must become of a pose: 'solved' or the reason it must be refused."""
    if not 0.0 <= tilt_deg < 90.0:
        return 'outside'
    centre, _, spheres, base, axes = _independent_pose(
        config, z, math.radians(azimuth_deg), math.radians(tilt_deg))
    if spheres[:, 2].min() <= 0.0:
        return 'below'
    legs = spheres - base
    lengths = np.linalg.norm(legs, axis=1)
    if lengths.max() > config.link_s_length + config.link_t_length:  # the default stroke
        return 'stroke'
    # Eq. (8): unit forces along u_i and w_i through a_i, moments about c over r.
    arms = (spheres - centre) / config.platform_radius
    columns = [np.concatenate((d, np.cross(arm, d)))
               for arm, u, w in zip(arms, axes, legs / lengths[:, None]) for d in (u, w)]
    if np.linalg.cond(np.array(columns).T, 1) > config.condition_number_limit:
        return 'singular'
    return 'solved'


def _check_pose(config, position, quaternion, z, azimuth_deg, tilt_deg):
    """Check the solved pose is the asked one, as a whole and read back as (z, azimuth, tilt)."""
    azimuth, tilt = math.radians(azimuth_deg), math.radians(tilt_deg)
    centre, rotation, _, _, _ = _independent_pose(config, z, azimuth, tilt)
    np.testing.assert_allclose(position, centre, rtol=0, atol=1e-12)
    np.testing.assert_allclose(quaternion, rotation.as_quat(), rtol=0, atol=1e-12)
    qx, qy, _, qw = quaternion
    assert position[2] == pytest.approx(z, abs=1e-12)
    assert 2.0 * math.atan2(math.hypot(qx, qy), qw) == pytest.approx(tilt, abs=1e-9)
    if tilt > 1e-6:  # the azimuth of a level platform is any
        error = math.remainder(math.atan2(-qx, qy) - azimuth, 2.0 * math.pi)
        assert abs(error) < 1e-9 / math.sin(0.5 * tilt)


def _reference(mechanism, cases, platform=None, link_t1=None):
    """Return the 42-unknown solve at the asked poses: (N, 3, 19) outputs, limb by limb."""
    z, azimuth, tilt = np.array(cases).T
    poses = mechanism.inverse_kinematics(z, np.radians(azimuth), np.radians(tilt))
    n = len(cases)
    reference = solve_full_system(
        mechanism.geometry, poses, None if platform is None else np.tile(platform, (n, 1)),
        None if link_t1 is None else {'limb1_t': np.tile(link_t1, (n, 1))})
    assert reference.residual.max() < 1e-9
    return _outputs(reference.actuator_forces, reference.spherical, reference.prismatic,
                    reference.revolute)


def _outputs(actuator, spherical, prismatic, revolute):
    return np.concatenate((np.asarray(actuator)[..., None], spherical, prismatic, revolute),
                          axis=-1)


def _assert_same_forces(got, want):
    scale = np.abs(want).max(axis=(-2, -1), keepdims=True)
    error = np.abs(np.asarray(got) - want) / np.maximum(scale, 1.0)
    assert error.max() < 1e-9, f'worst relative disagreement {error.max():.3g}'


@pytest.mark.parametrize('height', API_HEIGHTS)
def test_solve_pose_solves_the_pose_asked_or_names_why_not(paper, height):
    config = paper.config
    seen, solved, forces = set(), [], []
    for azimuth in API_AZIMUTHS:
        for tilt in API_TILTS:
            expected = _expected(config, height, azimuth, tilt)
            seen.add(expected)
            case = f'pose ({height}, {azimuth}, {tilt})'
            if expected != 'solved':
                error, message = REASONS[expected]
                with pytest.raises(error, match=re.escape(message)):
                    paper.solve_pose(height, math.radians(azimuth), math.radians(tilt),
                                     TABLE1_PLATFORM_WRENCH, {'limb1_t': TABLE1_LINK_T1_WRENCH})
                continue
            solution = paper.solve_pose(height, math.radians(azimuth), math.radians(tilt),
                                        TABLE1_PLATFORM_WRENCH,
                                        {'limb1_t': TABLE1_LINK_T1_WRENCH})
            _check_pose(config, solution.position, solution.orientation_xyzw, height, azimuth,
                        tilt)
            _, _, spheres, base, _ = _independent_pose(config, height, math.radians(azimuth),
                                                       math.radians(tilt))
            np.testing.assert_allclose(solution.lengths, np.linalg.norm(spheres - base, axis=1),
                                       rtol=0, atol=1e-12, err_msg=case)
            assert solution.residual < 1e-9, case
            solved.append((height, azimuth, tilt))
            forces.append(_outputs(solution.actuator_forces, solution.spherical,
                                   solution.prismatic, solution.revolute))
    if solved:
        _assert_same_forces(forces, _reference(paper, solved, TABLE1_PLATFORM_WRENCH,
                                               TABLE1_LINK_T1_WRENCH))
    assert 'outside' in seen  # the walk goes past the parametrisation at every height


def test_the_walk_meets_every_outcome(paper):
    """The grids above and below reach every reason, so no check of a reason is idle."""
    api = {_expected(paper.config, z, a, t)
           for z in API_HEIGHTS for a in API_AZIMUTHS for t in API_TILTS}
    command = {_expected(paper.config, z, a, t) for z, a, t in COMMAND_CASES}
    assert api == command == {'solved', 'outside', 'below', 'stroke', 'singular'}


def test_non_finite_pose_values_are_input_errors(paper):
    from rps_force_monitor import InputError
    with pytest.raises(InputError, match='`tilt` must be finite'):
        paper.solve_pose(0.35, 0.0, math.nan)
    with pytest.raises(InputError, match='`height` must be numbers'):
        paper.solve_pose('high', 0.0, 0.1)


def _run_pose(params_file, z, azimuth, tilt):
    return subprocess.run(
        [installed_command('rps-force-solve'), '--params-file', str(params_file),
         '--pose', repr(z), repr(azimuth), repr(tilt),
         '--platform-wrench', *map(str, TABLE1_PLATFORM_WRENCH),
         '--body-wrench', 'limb1_t', *map(str, TABLE1_LINK_T1_WRENCH), '--json'],
        capture_output=True, text=True, timeout=60, check=False)


def test_pose_command_solves_the_pose_asked_or_names_why_not(paper, paper_params_file):
    """``rps-force-solve --pose`` as a user runs it, over the whole tilt range."""
    with ThreadPoolExecutor(max_workers=4) as pool:
        runs = list(pool.map(lambda case: _run_pose(paper_params_file, *case), COMMAND_CASES))
    solved, forces = [], []
    for (z, azimuth, tilt), run in zip(COMMAND_CASES, runs):
        case = f'--pose {z} {azimuth} {tilt}'
        expected = _expected(paper.config, z, azimuth, tilt)
        if expected != 'solved':
            assert run.returncode == 1, (case, expected, run.stdout, run.stderr)
            lines = run.stderr.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith('ERROR: '), (case, run.stderr)
            assert REASONS[expected][1] in lines[0], (case, expected, lines[0])
            assert run.stdout == ''
            continue
        assert run.returncode == 0, (case, run.stderr)
        out = json.loads(run.stdout)
        _check_pose(paper.config, out['pose']['position'], out['pose']['orientation_xyzw'], z,
                    azimuth, tilt)
        _, _, spheres, base, _ = _independent_pose(paper.config, z, math.radians(azimuth),
                                                   math.radians(tilt))
        np.testing.assert_allclose(out['leg_lengths'], np.linalg.norm(spheres - base, axis=1),
                                   rtol=0, atol=1e-12)
        assert out['residual'] < 1e-9, case
        reactions = out['reactions']
        limbs = range(1, 4)
        solved.append((z, azimuth, tilt))
        forces.append(_outputs(
            [out['actuator_forces'][f'limb{i}_prismatic'] for i in limbs],
            [reactions[f'limb{i}_spherical']['force'] for i in limbs],
            [reactions[f'limb{i}_prismatic']['force'] + reactions[f'limb{i}_prismatic']['torque']
             for i in limbs],
            [reactions[f'limb{i}_revolute']['force'] + reactions[f'limb{i}_revolute']['torque']
             for i in limbs]))
    assert len(solved) >= 10
    _assert_same_forces(forces, _reference(paper, solved, TABLE1_PLATFORM_WRENCH,
                                           TABLE1_LINK_T1_WRENCH))


@pytest.mark.parametrize(('pose', 'message'), [
    (('0.35', '0', '60'), None),
    (('0.35', '0', '89'), None),
    (('-0.35', '0', '0'), 'below the base: sphere centre a1 is at z = -0.35 m'),
    (('0.35', '0', '-5'), 'tilt -5 deg) is outside the parametrisation'),
    (('0.35', '0', '90'), 'tilt 90 deg) is outside the parametrisation'),
])
def test_the_poses_of_the_issue(paper, paper_params_file, pose, message):
    run = subprocess.run([installed_command('rps-force-solve'), '--params-file',
                          str(paper_params_file), '--pose', *pose, '--json'],
                         capture_output=True, text=True, timeout=60, check=False)
    if message is not None:
        assert run.returncode == 1 and message in run.stderr, run.stderr
        return
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    _check_pose(paper.config, out['pose']['position'], out['pose']['orientation_xyzw'],
                *map(float, pose))
