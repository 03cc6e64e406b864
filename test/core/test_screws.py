"""The screw conventions, written once and tested once: (force; moment), the paper's order."""

from __future__ import annotations

import numpy as np
import pytest
from rps_force_monitor.core.screws import (
    free_screw, line_screw, reciprocal_product, reciprocal_system, rotation_from_quaternion,
    shift_moment)
from rps_force_monitor.errors import InputError


def test_a_force_at_an_offset_has_the_known_moment():
    # 10 N along +z through (1, 0, 0): moment about O is r x f = (0, -10, 0).
    wrench = line_screw([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]) * 10.0
    np.testing.assert_array_equal(wrench, [0, 0, 10, 0, -10, 0])
    # The same wrench about (1, 0, 0) is a pure force; about (0, 2, 0), moment (20, -10, 0).
    np.testing.assert_array_equal(shift_moment(wrench, np.zeros(3), np.array([1.0, 0, 0])),
                                  [0, 0, 10, 0, 0, 0])
    np.testing.assert_array_equal(shift_moment(wrench, np.zeros(3), np.array([0.0, 2, 0])),
                                  [0, 0, 10, -20, -10, 0])


def test_reciprocal_product_is_the_power():
    force = line_screw([1.0, 0, 0], [0, 0, 0.5])
    # A revolute whose axis the force line meets does no work: intersecting lines.
    assert reciprocal_product(force, line_screw([0, 1.0, 0], [0, 0, 0.5])) == 0.0
    # A revolute about z through O, force along x at height 0.5 -> no moment about z: zero.
    assert reciprocal_product(force, line_screw([0, 0, 1.0], [0, 0, 0])) == 0.0
    # A slider along the force: power = force magnitude x speed.
    assert reciprocal_product(force, free_screw([1.0, 0, 0])) == 1.0
    # A couple and a rotation about the same axis.
    assert reciprocal_product(free_screw([0, 0, 2.0]), line_screw([0, 0, 1.0], [3, 4, 0])) == 2.0


def test_reciprocal_system_dimensions():
    revolute = line_screw([0, 0, 1.0], [0.2, 0, 0])
    assert reciprocal_system([revolute]).shape == (5, 6)
    spherical = [line_screw(axis, [0.1, 0.2, 0.3]) for axis in np.eye(3)]
    forces = reciprocal_system(spherical)
    assert forces.shape == (3, 6)  # a spherical joint transmits three forces, no couple
    for f in forces:
        np.testing.assert_allclose(f[3:], np.cross([0.1, 0.2, 0.3], f[:3]), atol=1e-12)
    with pytest.raises(ValueError, match=r'shape \(k, 6\)'):
        reciprocal_system(np.zeros((2, 5)))


def test_a_quaternion_is_normalised_as_scipy_does():
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(7)
    for q in rng.normal(size=(20, 4)) * rng.uniform(0.01, 100.0, size=(20, 1)):
        np.testing.assert_allclose(rotation_from_quaternion(q),
                                   Rotation.from_quat(q).as_matrix(), atol=1e-12)


@pytest.mark.parametrize('quaternion, message', [
    ([0.0, 0.0, 0.0, 0.0], 'non-zero'), ([0.0, 0.0, np.nan, 1.0], 'finite'),
    ([0.0, 0.0, np.inf, 1.0], 'finite'), ([0.0, 0.0, 1.0], 'shape (4,)'),
    ([[0.0, 0.0, 0.0, 1.0]], 'shape (4,)')])
def test_a_quaternion_that_is_no_rotation_is_refused(quaternion, message):
    with pytest.raises(InputError, match=message.replace('(', r'\(').replace(')', r'\)')):
        rotation_from_quaternion(quaternion)
