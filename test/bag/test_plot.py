"""The replay's picture: what its figure holds (legends, rating lines, refusals, decimation)."""

from __future__ import annotations

from collections import Counter
import types

from helpers import texts_outside
from matplotlib.collections import PolyCollection
from matplotlib.colors import to_rgba
import numpy as np
import pytest
from rps_force_monitor.bag.plot import (
    BUCKETS, envelope, figure_of, plot_replay, RUG_BUCKETS)
from rps_force_monitor.bag.series import ReplaySeries
from rps_force_monitor.monitoring.diagnostics import LOAD_KEYS

START = 10**12
MAGIC = {'.png': b'\x89PNG\r\n\x1a\n', '.svg': b'<?xml'}
RATINGS = {key: (150.0 if 'actuator' in key else 40.0 if key.endswith('prismatic_moment')
                 else 25.0 if key.endswith('revolute_moment') else 0.0) for key in LOAD_KEYS}


def _summary(solved=2000, refused=(), ratings=None, signed=False, seed=0):
    """Return a summary as the replay gives one; ``refused``: (cycle index, reason) pairs."""
    rng = np.random.default_rng(seed)
    total = solved + len(refused)
    times = START + 5 * 10**9 + np.arange(total, dtype=np.int64) * 10**6
    bad = {k for k, _ in refused}
    good = np.array([k for k in range(total) if k not in bad], dtype=np.int64)
    series = ReplaySeries(start_ns=START, ratings=dict(ratings or dict.fromkeys(LOAD_KEYS, 0.0)),
                          warn_fraction=0.8, error_fraction=0.95)
    loads = np.abs(rng.normal(20.0, 5.0, (len(good), len(LOAD_KEYS))))
    forces = loads[:, :3] * (np.where(np.arange(len(good)) % 2, -1, 1)[:, None] if signed else 1)
    series.add_solved(times[good], loads, forces)
    if refused:
        series.add_refused(times[[k for k, _ in refused]], [r for _, r in refused])
    peaks = ({key: (float(loads[:, k].max()), 0, 0.0) for k, key in enumerate(LOAD_KEYS)}
             if len(good) else {})
    return types.SimpleNamespace(series=series, solved=len(good), peaks=peaks,
                                 refused=Counter(r for _, r in refused))


def _labels(axes):
    legend = axes.get_legend()
    return [] if legend is None else [text.get_text() for text in legend.get_texts()]


def _line(axes, label):
    (found,) = [line for line in axes.get_lines() if line.get_label() == label]
    return found


def _rugs(axes):
    return [c for c in axes.collections if isinstance(c, PolyCollection)]


@pytest.fixture()
def close_figures():
    from matplotlib import pyplot
    yield
    pyplot.close('all')


@pytest.mark.parametrize('suffix', ['.png', '.svg'])
@pytest.mark.parametrize('case', ['full', 'no_solved', 'no_ratings', 'nothing'])
def test_every_case_renders(tmp_path, case, suffix):
    summary = {'full': lambda: _summary(refused=[(10, 'singular'), (20, 'stale_wrench')],
                                        ratings=RATINGS),
               'no_solved': lambda: _summary(0, [(k, 'unreachable') for k in range(50)],
                                             ratings=RATINGS),
               'no_ratings': lambda: _summary(refused=[(3, 'no_wrench')]),
               'nothing': lambda: _summary(0)}[case]()
    picture = tmp_path / f'replay{suffix}'
    plot_replay(summary, picture)
    assert picture.read_bytes().startswith(MAGIC[suffix])


def test_legends_name_every_limb_rating_and_refusal(close_figures):
    refused = [(k, 'singular') for k in (100, 101, 700)] + [(1500, 'stale_wrench')]
    summary = _summary(refused=refused, ratings=RATINGS, signed=True)
    actuators, moments, forces, fraction, peaks = figure_of(summary).axes
    refusal_labels = ['refused: stale_wrench (1)', 'refused: singular (3)']  # Refusal's order
    labels = _labels(actuators)
    for limb in (1, 2, 3):
        assert f'limb {limb} actuator' in labels
        assert f'limb {limb} prismatic moment' in _labels(moments)
        assert f'limb {limb} revolute moment' in _labels(moments)
        assert f'limb {limb} spherical force' in _labels(forces)
    assert 'actuator force rating ±150 N' in labels
    assert 'prismatic moment rating 40 N m' in _labels(moments)
    assert 'revolute moment rating 25 N m' in _labels(moments)
    assert not any('rating' in label for label in _labels(forces))  # S, P, R forces unrated
    assert 'warn fraction 0.8' in _labels(fraction) and 'error fraction 0.95' in _labels(peaks)
    for axes in (actuators, moments, forces, fraction):
        assert [label for label in _labels(axes) if 'refused' in label] == refusal_labels
    assert not any('refused' in label for label in _labels(peaks))


def test_every_coloured_line_is_in_its_legend(close_figures):
    summary = _summary(refused=[(5, 'singular')], ratings=RATINGS)
    for axes in figure_of(summary).axes[:4]:
        labels = _labels(axes)
        named = {line.get_color() for line in axes.get_lines()
                 if not line.get_label().startswith('_')}
        for line in axes.get_lines():
            if line.get_label().startswith('_'):  # the zero line, or a rating's mirror at -A
                assert line.get_color() == 'black' or line.get_color() in named
            else:
                assert line.get_label() in labels


def test_rating_lines_are_at_the_ratings(close_figures):
    ratings = dict(RATINGS, limb2_revolute_moment=30.0)  # one limb rated apart
    actuators, moments, *_ = figure_of(_summary(ratings=ratings, signed=True)).axes
    (upper, lower) = [line for line in actuators.get_lines()
                      if line.get_color() == 'crimson']
    assert list(upper.get_ydata()) == [150.0, 150.0] and list(lower.get_ydata()) == [-150, -150]
    assert list(_line(moments, 'prismatic moment rating 40 N m').get_ydata()) == [40.0, 40.0]
    assert list(_line(moments, 'revolute (limb 1, 3) moment rating 25 N m').get_ydata()) == [
        25, 25]
    assert list(_line(moments, 'revolute (limb 2) moment rating 30 N m').get_ydata()) == [30, 30]


def test_equal_ratings_are_one_line_labelled_once(close_figures):
    """Three joints rated 300 N: one line naming the three, not three lines on one another."""
    ratings = dict(RATINGS, **{f'limb{i}_{j}_force': 300.0 for i in (1, 2, 3)
                               for j in ('spherical', 'prismatic', 'revolute')})
    forces = figure_of(_summary(ratings=ratings)).axes[2]
    rated = [line for line in forces.get_lines() if 'rating' in line.get_label()]
    assert [line.get_label() for line in rated] == [
        'spherical, prismatic, revolute force rating 300 N']
    assert list(rated[0].get_ydata()) == [300.0, 300.0]
    assert _labels(forces).count('spherical, prismatic, revolute force rating 300 N') == 1


def test_loads_equal_cycle_for_cycle_are_one_line_labelled_for_each(close_figures):
    """By statics a limb's S and R forces (and P and R moments) coincide: one line each."""
    summary = _summary(ratings=RATINGS)
    loads = summary.series.loads
    for limb in (1, 2, 3):
        loads[:, LOAD_KEYS.index(f'limb{limb}_revolute_force')] = loads[
            :, LOAD_KEYS.index(f'limb{limb}_spherical_force')]
        loads[:, LOAD_KEYS.index(f'limb{limb}_revolute_moment')] = loads[
            :, LOAD_KEYS.index(f'limb{limb}_prismatic_moment')]
    _, moments, forces, *_ = figure_of(summary).axes
    for limb in (1, 2, 3):
        assert f'limb {limb} spherical = revolute force' in _labels(forces)
        assert f'limb {limb} prismatic force' in _labels(forces)
        assert f'limb {limb} prismatic = revolute moment' in _labels(moments)
        line = _line(forces, f'limb {limb} spherical = revolute force')
        np.testing.assert_array_equal(line.get_ydata(), loads[
            :, LOAD_KEYS.index(f'limb{limb}_revolute_force')])
    assert len([ln for ln in forces.get_lines() if ln.get_label().startswith('limb')]) == 6
    assert len([ln for ln in moments.get_lines() if ln.get_label().startswith('limb')]) == 3


@pytest.mark.parametrize('case', ['full', 'no_solved', 'no_ratings'])
def test_every_text_lies_inside_the_figure(close_figures, case):
    summary = {'full': lambda: _summary(refused=[(10, 'singular'), (20, 'stale_wrench')],
                                        ratings=RATINGS),
               'no_solved': lambda: _summary(0, [(k, 'unreachable') for k in range(50)],
                                             ratings=RATINGS),
               'no_ratings': lambda: _summary(refused=[(3, 'no_wrench')])}[case]()
    assert texts_outside(figure_of(summary)) == []


def test_no_ratings_draw_no_line(close_figures):
    figure = figure_of(_summary())
    assert not any('rating' in line.get_label() for axes in figure.axes
                   for line in axes.get_lines())
    assert 'no rating configured' in [text.get_text() for text in figure.axes[3].texts]


def test_signed_actuator_forces_are_drawn_signed(close_figures):
    summary = _summary(ratings=RATINGS, signed=True)
    line = _line(figure_of(summary).axes[0], 'limb 2 actuator')
    np.testing.assert_array_equal(line.get_ydata(), summary.series.actuator_forces[:, 1])
    assert line.get_ydata().min() < 0


def test_refusals_are_ticked_at_their_times_on_every_time_panel(close_figures):
    refused = [(400, 'beyond_stroke'), (1200, 'singular'), (1201, 'singular')]
    summary = _summary(refused=refused, ratings=RATINGS)
    figure = figure_of(summary)
    span = (summary.series.solved_t[-1] - summary.series.solved_t[0]) / RUG_BUCKETS
    for axes in figure.axes[:4]:
        rugs = _rugs(axes)
        assert len(rugs) == 2
        colours = {tuple(rug.get_facecolor()[0]) for rug in rugs}
        handles = [h for h, text in zip(axes.get_legend().legend_handles,
                                        _labels(axes)) if text.startswith('refused')]
        assert colours == {tuple(to_rgba(h.get_facecolor())) for h in handles}
        starts = sorted(path.vertices[:, 0].min() for rug in rugs for path in rug.get_paths())
        want = [summary.series.refused_t[0], summary.series.refused_t[1]]
        assert starts == pytest.approx(want, abs=span * 1.01)
        widths = [np.ptp(path.vertices[:, 0]) for rug in rugs for path in rug.get_paths()]
        assert min(widths) >= span * 0.99  # a single refusal is a tick as wide as a bucket


def test_lines_break_where_no_cycle_was_solved(close_figures):
    summary = _summary(3000, refused=[(k, 'singular') for k in range(1000, 1100)])
    figure = figure_of(summary)
    for axes, label in zip(figure.axes, ('limb 1 actuator', 'limb 3 revolute moment',
                                         'limb 2 spherical force')):
        x, y = _line(axes, label).get_data()
        (hole,) = np.flatnonzero(np.isnan(y))
        refused_t = summary.series.refused_t
        assert x[hole - 1] < refused_t[0] and x[hole + 1] > refused_t[-1]
    unbroken = _line(figure_of(_summary(3000)).axes[0], 'limb 1 actuator')
    assert not np.isnan(unbroken.get_ydata()).any()


def test_only_refusals_still_show_them_and_no_peaks(close_figures):
    summary = _summary(0, [(k, 'unreachable') for k in range(30)] + [(30, 'no_wrench')])
    figure = figure_of(summary)
    actuators, *_, peaks = figure.axes
    assert 'no cycle solved' in [text.get_text() for text in actuators.texts]
    assert {'refused: unreachable (30)', 'refused: no_wrench (1)'} <= set(_labels(actuators))
    low, high = actuators.get_xlim()
    assert low <= summary.series.refused_t[0] and high >= summary.series.refused_t[-1]
    assert not peaks.patches and 'no cycle solved: no peak' in [t.get_text() for t in peaks.texts]


def test_peaks_are_fractions_of_their_ratings_or_values(close_figures):
    summary = _summary(ratings=RATINGS)
    peaks = figure_of(summary).axes[4]
    heights = [bar.get_height() for bar in peaks.patches]
    for k, key in enumerate(LOAD_KEYS):
        rating = RATINGS[key]
        want = summary.peaks[key][0] / rating if rating else 0.0
        assert heights[k] == pytest.approx(want)
    assert {'peak below warn', 'peak warn', 'peak error',
            'no rating (peak written)'} <= set(_labels(peaks))
    summary.peaks['limb1_actuator_force'] = (149.0, 0, 0.0)  # 0.99: above the error fraction
    bar = figure_of(summary).axes[4].patches[0]
    assert bar.get_facecolor() == to_rgba('tab:red')
    plain = _summary()
    heights = [bar.get_height() for bar in figure_of(plain).axes[4].patches]
    assert heights == pytest.approx([plain.peaks[key][0] for key in LOAD_KEYS])


def test_envelope_keeps_every_spike_and_the_time_order():
    n = 1_000_003
    t = np.arange(n) * 1e-3
    y = np.sin(t)
    y[123_457], y[800_001], y[n - 1] = 50.0, -70.0, 9.0
    x, drawn = envelope(t, y, buckets=1000)
    assert len(drawn) <= 2000 and np.all(np.diff(x) > 0)
    assert drawn.max() == 50.0 and drawn.min() == -70.0 and drawn[-1] == 9.0
    assert set(x[np.isin(drawn, (50.0, -70.0))]) == {t[123_457], t[800_001]}
    # every bucket's extremes, not only the global ones
    rows = np.concatenate((y, np.full(1000 * 1001 - n, y[-1]))).reshape(1000, 1001)
    assert set(rows.max(axis=1)) <= set(drawn) and set(rows.min(axis=1)) <= set(drawn)
    small = np.arange(10.0)
    assert envelope(small, small, buckets=5)[1] is small


def test_envelope_ignores_nans():
    y = np.ones(10_000)
    y[::7] = np.nan
    y[5000] = 3.0
    assert np.nanmax(envelope(np.arange(10_000.0), y, buckets=100)[1]) == 3.0


def test_a_million_cycles_keep_their_spike(close_figures):
    summary = _summary(1_000_000, refused=[(10, 'singular')], ratings=RATINGS)
    column = LOAD_KEYS.index('limb2_revolute_moment')
    summary.series.loads[654_321, column] = 999.0
    summary.series.loads[222_222, column] = -1.0  # not a magnitude, but a dip to keep
    line = _line(figure_of(summary).axes[1], 'limb 2 revolute moment')
    assert len(line.get_ydata()) <= 2 * BUCKETS
    assert line.get_ydata().max() == 999.0 and line.get_ydata().min() == -1.0
