"""
Rainflow counting, streamed: the standard's example, a hand-checked signal, a sine's DEL.

The reference counts are ASTM E1049-85's worked example (section 5.4.4, as the
``rainflow`` package's own tests reproduce it), a signal counted by hand, and
``rainflow.count_cycles`` of each whole history at once.
"""

from __future__ import annotations

from collections import Counter
import math

from fatigue_helpers import ASTM_COUNTS, ASTM_HISTORY
from helpers import pip_only
import numpy as np
import pytest
from rps_force_monitor.monitoring.fatigue import (
    equivalent_load, FatigueCounter, KINDS, miner_sum, N_REF, RainflowStream, SIGNALS,
    SnCurve, sum_fatigue, TurningPoints)
from rps_force_monitor.monitoring.rainflow import count_cycles, reversals

rainflow = pip_only('rainflow')


def _streamed(history, chunk_sizes, compact_at=2, exponents=(3.0, 5.0)):
    """Count a history given in chunks of the sizes given (cycled); return the stream."""
    points, counts = TurningPoints(), RainflowStream(exponents, compact_at=compact_at,
                                                     record=True)
    history = np.asarray(history, dtype=float)
    at, k = 0, 0
    while at < len(history):
        size = chunk_sizes[k % len(chunk_sizes)]
        counts.add(points.add(history[at:at + size]))
        at, k = at + size, k + 1
    counts.add(points.finish())
    counts.finish()
    return counts


def _counted(stream) -> dict[float, float]:
    out: Counter[float] = Counter()
    for rng, count in stream.recorded:
        out[rng] += count
    return dict(out)


def _reference(history) -> dict[float, float]:
    """Return ``rainflow.count_cycles`` of the whole history (a constant one: half a 0)."""
    return dict(rainflow.count_cycles(list(map(float, history))))


def _compiled_cycles(series):
    series = np.asarray(series, dtype=float)
    n = len(series)
    ranges, counts = np.empty(n), np.empty(n)
    starts, ends = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    found = count_cycles(series, ranges, counts, starts, ends)
    return list(zip(ranges[:found].tolist(), counts[:found].tolist(), starts[:found].tolist(),
                    ends[:found].tolist()))


@pytest.mark.parametrize('seed', range(6))
def test_the_compiled_count_is_the_packages_cycle_for_cycle(seed):
    """Ranges, counts and the package's start and end indices, in order, to the bit."""
    rng = np.random.default_rng(seed)
    histories = [ASTM_HISTORY, [], [1.0], [1.0, 1.0], [2.0, -1.0], [1.0, 1.0, 1.0, 2.0],
                 [0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 2.0, 2.0, -3.0], [1.0, math.nan, 2.0, 0.0]]
    for n in (3, 10, 257, 5000):
        histories += [rng.normal(size=n),                   # a turning point every other
                      np.round(rng.normal(size=n), 1),      # with plateaus and repeats
                      np.cumsum(rng.normal(size=n))]        # a random walk: long residues
    for history in histories:
        want = [(r, c, i, j) for r, _, c, i, j in rainflow.extract_cycles(list(history))]
        got = _compiled_cycles(history)
        assert len(got) == len(want)
        np.testing.assert_array_equal(np.array(got, dtype=float).reshape(-1, 4),
                                      np.array(want, dtype=float).reshape(-1, 4))
        points = np.empty(max(len(history), 1)), np.empty(max(len(history), 1), dtype=np.int64)
        found = reversals(np.asarray(history, dtype=float), points[1], points[0])
        reference = list(rainflow.reversals(list(history)))
        assert points[1][:found].tolist() == [i for i, _ in reference]
        np.testing.assert_array_equal(points[0][:found], [x for _, x in reference])


@pytest.mark.parametrize('chunks', [[len(ASTM_HISTORY)], [1], [2], [3, 1], [4, 5]])
def test_the_standards_worked_example(chunks):
    stream = _streamed(ASTM_HISTORY, chunks)
    assert _counted(stream) == ASTM_COUNTS
    assert _reference(ASTM_HISTORY) == ASTM_COUNTS  # the package agrees with the standard
    assert stream.cycles == 4.0 and stream.max_range == 9.0
    assert stream.damage[0] == pytest.approx(sum(n * s**3 for s, n in ASTM_COUNTS.items()))


def test_a_signal_counted_by_hand_with_plateaus_across_chunks():
    # 0 -> 4 -> 1 -> 3 -> 0: 1 -> 3 closes a full cycle of range 2 inside the fall
    # 3 -> 0; what is left, 0 -> 4 -> 0, is two half cycles of range 4. Repeated values
    # (plateaus, one across a chunk boundary) change nothing.
    history = [0, 0, 4, 4, 4, 1, 3, 3, 0, 0]
    for chunks in ([10], [1], [3], [2, 5], [4, 1]):
        stream = _streamed(history, chunks)
        assert _counted(stream) == {2.0: 1.0, 4.0: 1.0}
        assert stream.cycles == 2.0 and stream.max_range == 4.0
        np.testing.assert_allclose(stream.damage, [2**3 + 4**3, 2**5 + 4**5])


def test_turning_points_are_the_packages_reversals_chunk_by_chunk():
    rng = np.random.default_rng(7)
    for trial in range(40):
        n = int(rng.integers(1, 300))
        history = (rng.integers(-3, 4, n).astype(float) if trial % 2
                   else np.cumsum(rng.normal(size=n)))
        sizes = [int(s) for s in rng.integers(1, 40, 5)]
        points, got, at, k = TurningPoints(), [], 0, 0
        while at < n:
            got += points.add(history[at:at + sizes[k % 5]]).tolist()
            at, k = at + sizes[k % 5], k + 1
        got += points.finish().tolist()
        want = [x for _, x in rainflow.reversals(history.tolist())]
        if n == 1:  # the package gives no reversal of one value; the stream its first point
            want = [history[0]]
        assert got == want, (trial, history.tolist(), sizes)


@pytest.mark.parametrize('history', [[0.0] * 7, [2.5] * 2, [1.0], [0.0, 0.0, 1.0, 1.0]])
@pytest.mark.parametrize('sizes', [[1], [3, 2], [100]])
def test_a_constant_history_counts_as_the_package_counts_it(history, sizes):
    """A signal identically zero (or any constant): one half cycle of range 0, no damage."""
    stream = _streamed(history, sizes)
    want = _reference(history)
    assert _counted(stream) == want and stream.cycles == sum(want.values())
    assert stream.max_range == max(want, default=0.0)
    assert stream.damage.tolist() == [sum(c * r**m for r, c in want.items()) for m in (3, 5)]


@pytest.mark.parametrize('kind', ['normal', 'ties', 'walk', 'decaying'])
def test_streamed_counts_equal_counting_the_whole_history(kind):
    rng = np.random.default_rng(hash(kind) % 2**32)
    for trial in range(25):
        n = int(rng.integers(2, 2000))
        if kind == 'normal':
            history = rng.normal(size=n)
        elif kind == 'ties':  # many equal values and equal ranges
            history = rng.integers(-2, 3, n).astype(float)
        elif kind == 'walk':
            history = np.cumsum(rng.normal(size=n))
        else:  # a decaying oscillation: every turning point stays in the residue
            t = np.arange(n)
            history = np.exp(-t / max(n, 1)) * np.cos(0.7 * t) + 1e-3 * rng.normal(size=n)
        sizes = [int(s) for s in rng.integers(1, 300, 4)]
        stream = _streamed(history, sizes, compact_at=int(rng.integers(2, 50)))
        want = _reference(history)
        assert _counted(stream) == want, (kind, trial)
        assert stream.cycles == sum(want.values())
        assert stream.max_range == max(want, default=0.0)
        np.testing.assert_allclose(
            stream.damage, [sum(c * s**m for s, c in want.items()) for m in (3, 5)],
            rtol=1e-11)


@pytest.mark.parametrize('m', [3.0, 5.0, 10.0])
def test_the_del_of_a_pure_sine_is_its_closed_form(m):
    # n whole cycles of amplitude a, sampled from a peak to a peak: n ranges of 2a
    # (2n half cycles), so DEL_m = 2a (n / N_ref)^(1/m).
    a, n, per_cycle = 7.5, 400, 64
    k = np.arange(n * per_cycle + 1)
    history = a * np.cos(2 * np.pi * k / per_cycle)
    counter = FatigueCounter((m,))
    signals = np.zeros((len(history), len(SIGNALS)))
    signals[:, 0] = history
    for first in range(0, len(history), 1000):
        counter.add(signals[first:first + 1000])
    result = counter.results()[0]
    assert result.cycles == n
    assert result.max_range == pytest.approx(2 * a, rel=1e-12)
    assert result.damage[0] == pytest.approx(n * (2 * a) ** m, rel=1e-10)
    assert result.equivalent_loads()[0] == pytest.approx(2 * a * (n / N_REF) ** (1 / m),
                                                         rel=1e-12)
    # A magnitude would rectify it: |sine| counts 2n ranges of a, a smaller DEL.
    rectified = FatigueCounter((m,))
    signals[:, 0] = np.abs(history)
    rectified.add(signals)
    assert rectified.results()[0].cycles == 2 * n
    assert rectified.results()[0].equivalent_loads()[0] < result.equivalent_loads()[0]
    # Every other signal is constant: half a cycle of range 0, as rainflow counts it.
    assert all(r.cycles == 0.5 and r.max_range == 0.0 and r.damage == (0.0,)
               for r in counter.results()[1:])


def test_the_signals_are_the_replays_csv_columns_less_the_structural_zeros():
    names = [s.name for s in SIGNALS]
    assert len(names) == len(set(names)) == 3 + 3 * (3 + 5 + 5)
    for i in (1, 2, 3):
        assert f'limb{i}_actuator_force' in names
        assert f'limb{i}_prismatic_force_w' not in names
        assert f'limb{i}_revolute_torque_u' not in names
        assert f'limb{i}_revolute_torque_v' in names and f'limb{i}_spherical_force_w' in names
    assert {s.kind for s in SIGNALS} == set(KINDS)
    assert all(s.unit == ('N m' if 'torque' in s.name else 'N') for s in SIGNALS)


def test_damage_adds_across_histories_and_the_miner_sum():
    rng = np.random.default_rng(1)
    parts = []
    for _ in range(3):
        counter = FatigueCounter((3.0, 4.0))
        counter.add(rng.normal(size=(500, len(SIGNALS))))
        parts.append(counter.results())
    total = sum_fatigue(parts)
    for k, signal in enumerate(total):
        assert signal.cycles == sum(p[k].cycles for p in parts)
        for j, m in enumerate((3.0, 4.0)):
            damage = math.fsum(p[k].damage[j] for p in parts)
            assert signal.damage[j] == pytest.approx(damage, rel=1e-14)
            assert signal.equivalent_loads()[j] == pytest.approx(
                equivalent_load(damage, m), rel=1e-14)
            # Not the mean of the parts' DELs.
            mean = sum(p[k].equivalent_loads()[j] for p in parts) / 3
            assert signal.equivalent_loads()[j] > mean
    curve = SnCurve(s_ref=2.0, m=4.0, n_ref=2e6)
    history = rng.normal(size=300)
    by_hand = sum(n / (2e6 * (2.0 / s) ** 4) for s, n in _reference(history).items())
    stream = _streamed(history, [50])
    stream4 = RainflowStream((4.0,))
    stream4.add(np.array([x for _, x in rainflow.reversals(history.tolist())]))
    stream4.finish()
    assert miner_sum(float(stream4.damage[0]), curve) == pytest.approx(by_hand, rel=1e-12)
    assert stream.cycles == stream4.cycles


def test_memory_holds_the_residue_and_one_batch_of_turning_points():
    rng = np.random.default_rng(5)
    points, stream = TurningPoints(), RainflowStream((3.0,), compact_at=4096)
    largest = 0
    for _ in range(100):  # 1,000,000 samples of noise: 670,000 turning points
        stream.add(points.add(rng.normal(size=10_000)))
        largest = max(largest, len(stream._residue) + stream._waiting_count)
    assert largest < 2 * 4096 + 10_000  # never the history's turning points
    assert len(stream._residue) < 100  # a stationary signal's residue stays short
