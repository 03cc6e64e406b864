"""The load map's worst cases against the API's own solves at the box's vertices and inside it."""

from __future__ import annotations

import dataclasses
import itertools
import math

from helpers import random_dofs, singular_tilt
import numpy as np
import pytest
from rps_force_monitor import (
    BelowBaseError, BeyondStrokeError, Mechanism, PoseOutOfRangeError, SingularPoseError)
from rps_force_monitor.analysis.load_map import (
    JOINT_NAMES, load_map, pose_grid, PoseStatus, ratings_of, worst_case_loads,
    worst_case_loads_by_load)
from rps_force_monitor.monitoring.diagnostics import (
    LOAD_KEYS, load_magnitudes, load_magnitudes_many)
from rps_force_monitor.params.records import MonitorConfig

CENTRE = np.array([5.0, -3.0, -40.0, 1.0, 2.0, -0.5])
HALF_WIDTHS = np.array([20.0, 15.0, 30.0, 3.0, 2.0, 4.0])
PAYLOAD = 3.0
# Every sign pattern of the six half-widths: the box's 64 vertices.
SIGNS = np.array(list(itertools.product((-1.0, 1.0), repeat=6)))


def _payload(mechanism, mass=PAYLOAD):
    return {'platform': np.concatenate((mass * np.asarray(mechanism.config.gravity),
                                        np.zeros(3)))}


@pytest.fixture(scope='module')
def sample():
    """Twenty random poses of the workspace (height, azimuth, tilt)."""
    height, azimuth, tilt = random_dofs(np.random.default_rng(20261218), 20)
    return np.stack((height, azimuth, tilt), axis=-1)


def test_the_worst_case_is_the_largest_over_the_64_vertices_of_the_api_solves(heavy, sample):
    """At each pose, every load's worst case is the max over the vertices of solve_pose."""
    result = load_map(heavy.config, np.zeros(len(JOINT_NAMES)), sample, payload=PAYLOAD,
                      wrench_centre=CENTRE, half_widths=HALF_WIDTHS, chunk=7)
    assert np.count_nonzero(result.reachable) >= 18, result.status
    for k in np.flatnonzero(result.reachable):
        height, azimuth, tilt = sample[k]
        vertices = np.array([load_magnitudes(heavy.solve_pose(
            height, azimuth, tilt, CENTRE + signs * HALF_WIDTHS, _payload(heavy)))
            for signs in SIGNS])
        brute = vertices.max(axis=0)
        np.testing.assert_allclose(result.worst_load[k], brute, rtol=1e-10, atol=1e-9)
        # Not a trivial box: the worst vertex is well above the load at the centre.
        centre = load_magnitudes(heavy.solve_pose(height, azimuth, tilt, CENTRE,
                                                  _payload(heavy)))
        assert np.all(brute[:3] > np.asarray(centre[:3]) + 1.0)
        np.testing.assert_allclose(result.leg_lengths[k],
                                   heavy.inverse_kinematics(height, azimuth, tilt).lengths[0],
                                   rtol=0, atol=1e-15)
        assert result.condition_number[k] == pytest.approx(heavy.solve_pose(
            height, azimuth, tilt).condition_number, rel=1e-12)


def test_no_wrench_inside_the_box_exceeds_the_worst_case(heavy, sample):
    """Thousands of random wrenches in the box per pose, solved in a batch: none is worse."""
    result = load_map(heavy.config, np.zeros(len(JOINT_NAMES)), sample, payload=PAYLOAD,
                      wrench_centre=CENTRE, half_widths=HALF_WIDTHS)
    rng = np.random.default_rng(7)
    count = 4000
    for k in np.flatnonzero(result.reachable):
        wrenches = CENTRE + rng.uniform(-1.0, 1.0, (count, 6)) * HALF_WIDTHS
        # A fifth on the faces, where a norm's maximum lies, the rest inside.
        faces = rng.integers(0, 6, count // 5)
        wrenches[np.arange(count // 5), faces] = CENTRE[faces] + HALF_WIDTHS[faces] * np.sign(
            rng.uniform(-1.0, 1.0, count // 5))
        poses = heavy.inverse_kinematics(*(np.full(count, x) for x in sample[k]))
        solved = heavy.solve_poses(poses, wrenches, _payload(heavy))
        rows = np.concatenate((solved.actuator_forces, solved.spherical.reshape(count, 9),
                               solved.prismatic.reshape(count, 18),
                               solved.revolute.reshape(count, 18)), axis=1)
        loads = load_magnitudes_many(rows).max(axis=0)
        assert np.all(loads <= result.worst_load[k] * (1.0 + 1e-12) + 1e-9), (
            k, loads - result.worst_load[k])


def test_the_statics_are_linear_in_the_platform_wrench(heavy, sample):
    """The API's solve at w = the solve at 0 plus the weightless solves at w's components."""
    weightless = Mechanism(dataclasses.replace(heavy.config, gravity=(0.0, 0.0, 0.0)))
    rng = np.random.default_rng(11)
    for height, azimuth, tilt in sample[:8]:
        at_zero = heavy.solve_pose(height, azimuth, tilt, None, _payload(heavy)).row[:48]
        columns = np.array([weightless.solve_pose(height, azimuth, tilt, unit).row[:48]
                            for unit in np.eye(6)]).T
        for _ in range(5):
            w = rng.normal(0.0, [30.0, 30.0, 60.0, 5.0, 5.0, 5.0])
            got = heavy.solve_pose(height, azimuth, tilt, w, _payload(heavy)).row[:48]
            np.testing.assert_allclose(got, at_zero + columns @ w, rtol=0,
                                       atol=1e-10 * (1.0 + np.max(np.abs(got))))
        # The weightless copy carries no gravity: nothing at all without a wrench.
        assert np.max(np.abs(weightless.solve_pose(height, azimuth, tilt).row[:48])) == 0.0


def test_the_kernel_on_hand_made_vectors():
    """Exact by hand: |b| + sum |d| for a scalar, the farthest vertex for a vector."""
    base = np.zeros((1, 48))
    base[0, 0] = -2.0
    base[0, 3:6] = (1.0, 0.0, 0.0)
    directions = np.zeros((2, 1, 48))
    directions[0, 0, 0], directions[1, 0, 0] = 0.5, -0.25
    directions[0, 0, 3:6] = (0.0, 3.0, 0.0)
    directions[1, 0, 3:6] = (1.0, 0.0, 4.0)
    out = np.empty((1, 18))
    worst_case_loads(base, directions, out)
    assert out[0, 0] == 2.75
    assert out[0, 3] == pytest.approx(math.sqrt(2.0 ** 2 + 3.0 ** 2 + 4.0 ** 2), rel=1e-15)
    assert out[0, 4] == 0.0
    worst_case_loads(base, np.zeros((0, 1, 48)), out)  # no box: the centre's magnitudes
    assert out[0, 0] == 2.0 and out[0, 3] == 1.0


@pytest.mark.parametrize('k', range(7))
def test_the_two_kernels_agree_for_every_number_of_half_widths(k):
    """The vectorised kernel against the one-load-at-a-time one, 0 to 6 half-widths."""
    rng = np.random.default_rng(k)
    base, directions = rng.normal(size=(300, 48)), rng.normal(size=(k, 300, 48))
    fast, reference = np.empty((300, 18)), np.empty((300, 18))
    worst_case_loads(base, directions, fast)
    worst_case_loads_by_load(base, directions, reference)
    np.testing.assert_allclose(fast, reference, rtol=1e-14, atol=0)
    # And against every vertex, by NumPy.
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=k))).reshape(2 ** k, k)
    vertices = base[None] + np.einsum('sk,kni->sni', signs, directions)
    loads = np.concatenate((np.abs(vertices[:, :, :3]), np.linalg.norm(
        vertices[:, :, 3:].reshape(len(signs), 300, 15, 3), axis=-1)), axis=-1).max(axis=0)
    np.testing.assert_allclose(fast, loads, rtol=1e-13, atol=0)


def test_fractions_are_of_each_rating_and_nan_where_unrated(heavy, sample):
    monitor = MonitorConfig(actuator_force_rating=200.0, revolute_moment_rating=40.0)
    ratings = ratings_of(monitor)
    assert [name for name, r in zip(LOAD_KEYS, ratings) if r] == [
        'limb1_actuator_force', 'limb2_actuator_force', 'limb3_actuator_force',
        'limb1_revolute_moment', 'limb2_revolute_moment', 'limb3_revolute_moment']
    result = load_map(heavy.config, ratings, sample, payload=PAYLOAD, wrench_centre=CENTRE,
                      half_widths=HALF_WIDTHS)
    ok = result.reachable
    rated = ratings > 0.0
    np.testing.assert_array_equal(result.worst_fraction[np.ix_(ok, rated)],
                                  result.worst_load[np.ix_(ok, rated)] / ratings[rated])
    assert np.all(np.isnan(result.worst_fraction[:, ~rated]))


def test_unreachable_and_singular_poses_are_marked_and_given_no_numbers(paper):
    """Below the base, beyond the stroke, tilt >= 90 deg, singular: marked, all NaN."""
    config = dataclasses.replace(paper.config, leg_length_range=(0.2, 0.5))
    mechanism = Mechanism(config)
    singular = singular_tilt(paper)
    poses = np.array([
        [0.35, 0.3, 0.2],  # fine
        [0.02, 0.0, math.radians(30.0)],  # a sphere centre below the base
        [0.62, 1.0, 0.1],  # every leg beyond 0.5 m
        [0.35, 0.0, 0.5 * math.pi],  # tilt 90 deg
        [0.35, 0.0, 2.0],  # tilt beyond 90 deg
        [0.35, 0.0, -0.1],  # a negative tilt
        [math.nan, 0.0, 0.1],  # not a number
        [0.35, 0.0, singular],  # leg 1 in the platform plane
        [0.30, 2.0, 0.25],  # fine
    ])
    result = load_map(config, np.full(len(JOINT_NAMES), 100.0), poses, payload=1.0,
                      half_widths=np.ones(6))
    expected = [PoseStatus.OK, PoseStatus.BELOW_BASE, PoseStatus.BEYOND_STROKE] + [
        PoseStatus.OUTSIDE_PARAMETRISATION] * 4 + [PoseStatus.SINGULAR, PoseStatus.OK]
    assert result.status.tolist() == [int(s) for s in expected]
    np.testing.assert_array_equal(result.reachable, [s == PoseStatus.OK for s in expected])
    bad = ~result.reachable
    for values in (result.worst_load, result.worst_fraction, result.leg_lengths,
                   result.condition_number):
        assert np.all(np.isnan(values[bad]))
        assert np.all(np.isfinite(values[~bad]))
    assert result.condition_all[7] > config.condition_number_limit  # kept for the contour
    np.testing.assert_array_equal(result.poses, poses)  # the poses asked, as asked
    # The API refuses each of them alike.
    for pose, error in zip(poses[1:8], (BelowBaseError, BeyondStrokeError, PoseOutOfRangeError,
                                        PoseOutOfRangeError, PoseOutOfRangeError, Exception,
                                        SingularPoseError)):
        with pytest.raises(error):
            mechanism.solve_pose(*pose)


def test_a_grid_comes_out_in_its_documented_order(paper):
    heights, tilts, azimuths = [0.3, 0.35], [0.0, 0.1, 0.2], [0.0, 1.0, 2.0, 3.0]
    grid = pose_grid(heights, tilts, azimuths)
    assert grid.shape == (24, 3)
    k = (1 * 3 + 2) * 4 + 3
    assert grid[k].tolist() == [0.35, 3.0, 0.2]
    result = load_map(paper.config, np.zeros(len(JOINT_NAMES)), grid, chunk=5)
    assert result.worst_load.reshape(2, 3, 4, 18).shape == (2, 3, 4, 18)
    # No box, no payload, massless: the loads are the solve's at zero wrench (zero).
    assert np.all(result.reachable)
    assert np.max(result.worst_load) == 0.0


def test_bad_arguments_are_refused(paper):
    zeros = np.zeros(len(JOINT_NAMES))
    with pytest.raises(ValueError, match='half_widths'):
        load_map(paper.config, zeros, np.zeros((1, 3)), half_widths=[-1.0] + [0.0] * 5)
    with pytest.raises(ValueError, match='poses'):
        load_map(paper.config, zeros, np.zeros((4, 2)))
    with pytest.raises(ValueError, match='payload'):
        load_map(paper.config, zeros, np.zeros((1, 3)), payload=-1.0)


@pytest.mark.parametrize('rated', [True, False])
def test_the_picture_says_what_it_colours_and_every_line_shows(paper, rated):
    """Title, colour bar and legend true to the drawing; the boundary shows on any colour."""
    from helpers import texts_outside
    from matplotlib.colors import to_rgba
    from rps_force_monitor.analysis.picture import load_map_figure, UNREACHABLE_GREY
    heights, tilts, azimuths = [0.05, 0.3], np.radians([0, 15, 30, 45, 60]), np.radians(
        np.arange(0, 360, 30))
    ratings = np.full(len(JOINT_NAMES), 60.0 if rated else 0.0)
    result = load_map(paper.config, ratings, pose_grid(heights, tilts, azimuths),
                      payload=4.0, half_widths=[10, 10, 20, 1, 1, 1])
    figure = load_map_figure(result, (2, 5, 12), heights=np.array(heights), tilts=tilts,
                             azimuths=azimuths, condition_warn=8.0, condition_limit=30.0)
    what = ('largest load / its rating' if rated else 'condition number (no load rated)')
    assert figure._suptitle.get_text().startswith(
        f'colour: {what}' + (', worst case over the wrench box' if rated else ''))
    bar = figure.axes[-1]
    assert bar.get_ylabel() == what
    legend = {t.get_text(): h for t, h in zip(figure.legends[0].get_texts(),
                                              figure.legends[0].legend_handles)}
    # The grey of the unreachable poses is the grey the legend shows.
    assert to_rgba(legend['grey: unreachable or singular'].get_facecolor()) == to_rgba(
        UNREACHABLE_GREY) == to_rgba(figure.axes[0].get_facecolor())
    assert not result.reachable.all()  # 60 deg of tilt is beyond this machine
    boundary = 'largest load / rating = 1 (inside: every load below its rating)'
    assert (boundary in legend) == rated
    # Every contour has a white edge around its line: it shows on the darkest colours
    # and on the lightest alike, whatever the colour map ends in.
    contours = [c for axes in figure.axes[:2] for c in axes.collections
                if type(c).__name__ == 'QuadContourSet']
    assert contours and all(
        [e.__class__.__name__ for e in c.get_path_effects()] == ['withStroke'] for c in contours)
    cmap = figure.axes[0].collections[0].get_cmap()
    darkest = min(sum(cmap(x)[:3]) for x in np.linspace(0, 1, 64))
    if rated:  # the black boundary sits on a map without black
        assert darkest > 0.3
    assert texts_outside(figure) == []
