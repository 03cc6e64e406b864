"""
Load magnitudes, one cycle (the node) and a chunk (the replay), against NumPy's norms.

Both paths must give the same bits, so that the node's and the replay's
``peak_load_fraction`` bytes and ``overload`` flags agree; both must be the vector norms.
"""

from __future__ import annotations

import numpy as np
from rps_force_monitor.core.results import ROW, Solution
from rps_force_monitor.monitoring.diagnostics import (
    load_magnitudes, load_magnitudes_many, peak_load_fraction, peak_load_fractions)
from rps_force_monitor.params.records import MonitorConfig


def _rows(count=4000, seed=11):
    rng = np.random.default_rng(seed)
    rows = rng.normal(0.0, 1.0, (count, ROW)) * 10.0 ** rng.integers(-3, 4, (count, ROW))
    rows[:50, 3:48] = 0.0  # zero vectors too
    return rows


def test_one_cycle_and_a_chunk_give_the_same_bits_and_the_vector_norms():
    rows = _rows()
    many = load_magnitudes_many(rows)
    one = np.array([load_magnitudes(Solution(np.zeros(3), row)) for row in rows])
    assert np.array_equal(one.view(np.uint64), many.view(np.uint64))
    np.testing.assert_array_equal(many[:, :3], np.abs(rows[:, :3]))
    norms = np.linalg.norm(rows[:, 3:48].reshape(-1, 15, 3), axis=2)
    np.testing.assert_allclose(many[:, 3:], norms, rtol=4e-16, atol=0.0)


def test_peak_fractions_of_a_chunk_are_the_single_cycles_bits():
    config = MonitorConfig(actuator_force_rating=150.0, revolute_moment_rating=25.0,
                           spherical_force_rating=300.0)
    rows = _rows(seed=5)
    many = peak_load_fractions(load_magnitudes_many(rows), config)
    one = np.array([peak_load_fraction(load_magnitudes(Solution(np.zeros(3), row)), config)
                    for row in rows])
    assert np.array_equal(one.view(np.uint64), many.view(np.uint64))
    expected = np.maximum(np.abs(rows[:, :3]).max(axis=1) / 150.0,
                          np.linalg.norm(rows[:, 3:12].reshape(-1, 3, 3), axis=2).max(axis=1)
                          / 300.0)
    moments = rows[:, 30:48].reshape(-1, 3, 6)[:, :, 3:]
    expected = np.maximum(expected, np.linalg.norm(moments, axis=2).max(axis=1) / 25.0)
    np.testing.assert_allclose(many, expected, rtol=1e-15)
