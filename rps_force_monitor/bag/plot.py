"""
The replay's picture (matplotlib): loads over time, refused cycles, ratings and peaks.

Four time panels share the time axis (s since the bag's start): the actuator forces and,
beside them, the prismatic and revolute moments; below, the spherical, prismatic and
revolute forces and the peak load fraction (each cycle's largest fraction of a rating).
Each configured rating is a horizontal line in the panel of the load it rates (± for the
signed actuator forces). Refused cycles are ticks along the foot of every time panel, one
row and colour per reason. The bottom panel has each load's peak, as a fraction of its
rating where it has one, with the warn and error fractions. Every colour is in a legend.

A million cycles are drawn decimated (:func:`envelope`): in each of about as many
buckets as the panel has pixels, the cycle with the bucket's smallest and the one with
its largest value, so no spike is lost.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any, TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.monitoring.cycle import Refusal
from rps_force_monitor.monitoring.diagnostics import LOAD_KEYS

if TYPE_CHECKING:  # matplotlib is imported only when a picture is drawn
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ['BUCKETS', 'check_available', 'envelope', 'figure_of', 'formats', 'plot_replay']

# Formats matplotlib lists but cannot save without more than itself: pgf needs LaTeX.
_UNSAVEABLE = {'pgf'}
# Buckets of the decimation: about the width of a time panel in pixels at 120 dpi.
BUCKETS = 1000
# Buckets of the refusal ticks: one is about two pixels wide, so that one refusal shows.
RUG_BUCKETS = 400
LIMB_COLOURS = ('tab:blue', 'tab:orange', 'tab:green')
# Line style by joint: the same style for a load's line and its rating's.
JOINT_STYLES = {'actuator': '-', 'spherical': ':', 'prismatic': '-', 'revolute': '--'}
RATING_COLOURS = {'actuator_force': 'crimson', 'spherical_force': 'saddlebrown',
                  'prismatic_force': 'darkred', 'prismatic_moment': 'darkred',
                  'revolute_force': 'darkmagenta', 'revolute_moment': 'darkmagenta'}
REFUSAL_COLOURS = dict(zip((r.value for r in Refusal), (
    'tab:red', 'tab:purple', 'tab:brown', 'tab:pink', 'tab:olive', 'tab:cyan', 'black',
    'tab:gray', 'gold')))
_EXTRA_COLOURS = ('navy', 'teal', 'maroon', 'darkkhaki', 'indigo')
LEVEL_COLOURS = (('below warn', 'tab:green'), ('warn', 'tab:orange'), ('error', 'tab:red'))
_RUG = 0.03  # height of a refusal reason's row of ticks, in axes fractions
_ABBREVIATION = {'actuator': 'A', 'spherical': 'S', 'prismatic': 'P', 'revolute': 'R'}
_Array = npt.NDArray[Any]


def check_available() -> None:
    """Fail early, before a long replay, when matplotlib is not installed."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as err:
        raise RpsForceMonitorError(
            '--plot needs matplotlib: pip install matplotlib (the plot extra has it)') from err


def formats() -> tuple[str, ...]:
    """Return the suffixes a plot can be saved as (.png, .svg, .pdf, ...): Agg's formats."""
    check_available()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    return tuple(sorted(f'.{name}' for name in FigureCanvasAgg.get_supported_filetypes()
                        if name not in _UNSAVEABLE))


def plot_replay(summary: Any, path: Path) -> None:
    """
    Write the picture of a replay (:func:`figure_of`) to ``path``.

    The format follows the suffix of ``path`` (one of :func:`formats`).
    """
    figure = figure_of(summary)
    try:
        figure.savefig(path, dpi=120, format=path.suffix[1:].lower())
    finally:
        from matplotlib import pyplot
        pyplot.close(figure)


def envelope(t: _Array, y: _Array, buckets: int = BUCKETS) -> tuple[_Array, _Array]:
    """
    Return the points of (t, y) to draw: each bucket's smallest and largest, in time order.

    The cycles are cut into ``buckets`` runs of equal count; of each run the two cycles
    with its extremes are kept (once when they are the same), so a line through the
    points reaches every run's minimum and maximum. Up to ``2 * buckets`` points are
    returned as they are. NaNs in ``y`` are ignored.
    """
    n = len(y)
    if n <= 2 * buckets:
        return t, y
    size = -(-n // buckets)  # cycles per bucket; the last is padded with its last value
    padded = np.empty(size * buckets, dtype=y.dtype)
    padded[:n] = y
    padded[n:] = y[-1]
    finite = np.isfinite(padded)
    rows = np.where(finite, padded, np.inf).reshape(buckets, size)
    low = rows.argmin(axis=1)
    rows = np.where(finite, padded, -np.inf).reshape(buckets, size)
    high = rows.argmax(axis=1)
    base = np.arange(buckets) * size
    first, last = np.minimum(low, high) + base, np.maximum(low, high) + base
    index = np.stack((first, last), axis=1).ravel()
    index = index[index < n]
    keep = np.ones(len(index), dtype=bool)
    keep[1:] = index[1:] != index[:-1]
    index = index[keep]
    return t[index], y[index]


def figure_of(summary: Any) -> Figure:
    """
    Return the figure of a replay, not saved; its legends name every colour in it.

    ``summary`` has ``series`` (a :class:`~rps_force_monitor.bag.series.ReplaySeries`),
    ``solved``, ``refused`` (reason: count) and ``peaks`` (load key:
    (value, stamp ns, s since the bag's start)). The axes are the figure's ``axes``
    in the order: actuator forces, moments, joint forces, peak load fraction, peaks.
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    series = summary.series
    t = np.asarray(series.solved_t, dtype=np.float64)
    loads = np.asarray(series.loads)
    ratings = {key: float(series.ratings.get(key, 0.0) or 0.0) for key in LOAD_KEYS}
    refused_t = np.asarray(series.refused_t, dtype=np.float64)
    reasons = np.asarray(series.refused_reason)
    refused = Counter(getattr(summary, 'refused', None) or {})

    figure = pyplot.figure(figsize=(16, 12), constrained_layout=True)
    grid = figure.add_gridspec(3, 2, height_ratios=[3, 3, 2.4])
    actuators = figure.add_subplot(grid[0, 0])
    moments = figure.add_subplot(grid[0, 1], sharex=actuators)
    forces = figure.add_subplot(grid[1, 0], sharex=actuators)
    fraction = figure.add_subplot(grid[1, 1], sharex=actuators)
    peaks = figure.add_subplot(grid[2, :])
    panels = (actuators, moments, forces, fraction)
    total_refused = sum(refused.values()) or len(refused_t)
    figure.suptitle(f'Replay: {summary.solved} cycles solved, {total_refused} refused'
                    + (f' (bag start {series.start_ns * 1e-9:.3f} s)' if series.start_ns else ''))

    gap = _gap(t)
    _actuator_panel(actuators, t, series.actuator_forces, ratings, gap)
    _load_panel(moments, t, loads, ratings, ('prismatic_moment', 'revolute_moment'),
                'moment magnitude (N m)', 'Prismatic and revolute moments', gap)
    _load_panel(forces, t, loads, ratings,
                ('spherical_force', 'prismatic_force', 'revolute_force'),
                'force magnitude (N)', 'Spherical, prismatic and revolute forces', gap)
    _fraction_panel(fraction, t, loads, ratings, series.warn_fraction, series.error_fraction,
                    gap)
    rug = _refusal_rug(panels, t, refused_t, reasons, refused)
    for axes in panels:
        axes.set_xlabel("time since the bag's start (s)")
        axes.grid(True, alpha=0.3)
        if rug:  # room below the data for the rows of ticks
            low, high = axes.get_ylim()
            share = len(rug) * _RUG + 0.01
            axes.set_ylim(low - (high - low) * share / (1.0 - share), high)
        handles, labels = axes.get_legend_handles_labels()
        handles, labels = handles + [h for h, _ in rug], labels + [label for _, label in rug]
        if handles:  # below the panel, off the data
            axes.legend(handles, labels, loc='upper center', bbox_to_anchor=(0.5, -0.14),
                        fontsize=7, ncol=4 if len(handles) > 4 else len(handles))
    _peak_panel(peaks, summary.peaks, ratings, series.warn_fraction, series.error_fraction)
    return figure


def _gap(t: _Array) -> float:
    """Return the time step past which a line is broken: no cycle solved in between."""
    if len(t) < 2:
        return np.inf
    step = float(np.median(np.diff(t)))
    size = -(-len(t) // BUCKETS) if len(t) > 2 * BUCKETS else 1
    return max(5.0 * step, 2.5 * size * step) if step > 0.0 else np.inf


def _drawn(t: _Array, y: _Array, gap: float) -> tuple[_Array, _Array]:
    """Return the envelope of (t, y) with a NaN in every gap wider than ``gap``."""
    x, y = envelope(t, y)
    breaks = np.flatnonzero(np.diff(x) > gap) + 1
    if len(breaks):
        x = np.insert(x, breaks, np.nan)
        y = np.insert(y.astype(np.float64), breaks, np.nan)
    return x, y


def _key(limb: int, load: str) -> str:
    return f'limb{limb}_{load}'


def _nothing_solved(axes: Axes) -> None:
    axes.text(0.5, 0.5, 'no cycle solved', ha='center', va='center', transform=axes.transAxes)


def _actuator_panel(axes: Axes, t: _Array, values: _Array, ratings: dict[str, float],
                    gap: float) -> None:
    for i, colour in enumerate(LIMB_COLOURS):
        if len(t):
            x, y = _drawn(t, np.ascontiguousarray(values[:, i]), gap)
            axes.plot(x, y, color=colour, linewidth=0.9, label=f'limb {i + 1} actuator')
    if not len(t):
        _nothing_solved(axes)
    axes.axhline(0.0, color='black', linewidth=0.6)
    _rating_lines(axes, ratings, ('actuator_force',), 'N', (1.0, -1.0))
    axes.set_ylabel('actuator force (N), + pushes')
    axes.set_title('Actuator forces A_i (+ pushes the platform away)')


def _load_panel(axes: Axes, t: _Array, loads: _Array, ratings: dict[str, float],
                kinds: tuple[str, ...], ylabel: str, title: str, gap: float) -> None:
    quantity = kinds[0].split('_')[1]
    for limb, colour in zip((1, 2, 3), LIMB_COLOURS):
        if not len(t):
            continue
        # Loads equal cycle for cycle (by statics a limb's S and R forces, its P and R
        # moments) are one line, labelled for each, not lines hiding one another.
        columns = [np.ascontiguousarray(loads[:, LOAD_KEYS.index(_key(limb, kind))])
                   for kind in kinds]
        drawn: list[tuple[_Array, list[str]]] = []
        for kind, column in zip(kinds, columns):
            same = next((joints for values, joints in drawn
                         if np.array_equal(values, column)), None)
            if same is not None:
                same.append(kind.split('_')[0])
            else:
                drawn.append((column, [kind.split('_')[0]]))
        for column, joints in drawn:
            x, y = _drawn(t, column, gap)
            axes.plot(x, y, color=colour, linestyle=JOINT_STYLES[joints[0]], linewidth=0.9,
                      label=f'limb {limb} {" = ".join(joints)} {quantity}')
    _rating_lines(axes, ratings, kinds, 'N m' if quantity == 'moment' else 'N', (1.0,))
    if not len(t):
        _nothing_solved(axes)
    axes.set_ylabel(ylabel)
    axes.set_title(title)
    axes.set_ylim(bottom=0.0)


def _rating_lines(axes: Axes, ratings: dict[str, float], kinds: tuple[str, ...], unit: str,
                  signs: tuple[float, ...]) -> None:
    """
    Draw each distinct rating of ``kinds``: one line per value, labelled once.

    The label names the joints and limbs that share the value (all limbs unnamed).
    """
    by_value: dict[float, dict[str, list[int]]] = {}
    for kind in kinds:
        for limb in (1, 2, 3):
            rating = ratings[_key(limb, kind)]
            if rating > 0.0:
                by_value.setdefault(rating, {}).setdefault(kind, []).append(limb)
    for value, rated in by_value.items():
        named = []
        for kind, limbs in rated.items():
            which = '' if len(limbs) == 3 else ' (limb ' + ', '.join(map(str, limbs)) + ')'
            named.append(kind.split('_')[0] + which)
        first = next(iter(rated))
        joint, quantity = first.split('_')
        label = (f'{", ".join(named)} {quantity} rating '
                 f'{"±" if len(signs) > 1 else ""}{value:g} {unit}')
        colour = RATING_COLOURS[first] if len(rated) == 1 else 'dimgray'
        for k, sign in enumerate(signs):
            axes.axhline(sign * value, color=colour, linewidth=1.6,
                         linestyle=JOINT_STYLES[joint] if joint != 'actuator' else '-.',
                         label=label if k == 0 else None)


def _fraction_panel(axes: Axes, t: _Array, loads: _Array, ratings: dict[str, float],
                    warn: float, error: float, gap: float) -> None:
    axes.set_title("Peak load fraction: each cycle's largest load / rating")
    axes.set_ylabel('fraction of rating')
    rated = [(k, 1.0 / ratings[key]) for k, key in enumerate(LOAD_KEYS) if ratings[key] > 0.0]
    if not rated:
        axes.text(0.5, 0.5, 'no rating configured', ha='center', va='center',
                  transform=axes.transAxes)
        return
    if len(t):
        worst = np.zeros(len(t), dtype=np.float32)
        for column, inverse in rated:
            np.maximum(worst, loads[:, column] * np.float32(inverse), out=worst)
        x, y = _drawn(t, worst, gap)
        axes.plot(x, y, color='tab:blue', linewidth=0.9, label='peak load fraction')
    else:
        _nothing_solved(axes)
    _fraction_lines(axes, warn, error)
    axes.set_ylim(bottom=0.0)


def _fraction_lines(axes: Axes, warn: float, error: float) -> None:
    axes.axhline(warn, color='tab:orange', linestyle='--', linewidth=1.4,
                 label=f'warn fraction {warn:g}')
    axes.axhline(error, color='tab:red', linestyle='--', linewidth=1.4,
                 label=f'error fraction {error:g}')


def _refusal_rug(panels: tuple[Axes, ...], t: _Array, refused_t: _Array, reasons: _Array,
                 refused: Counter[str]) -> list[tuple[Any, str]]:
    """Tick the refused cycles along each panel's foot; return (handle, label) per reason."""
    from matplotlib.patches import Patch
    if not len(refused_t):
        return []
    names = [r.value for r in Refusal] + sorted(set(refused) - {r.value for r in Refusal})
    low = min(refused_t[0], t[0]) if len(t) else refused_t[0]
    high = max(refused_t[-1], t[-1]) if len(t) else refused_t[-1]
    width = max(high - low, 1e-9) / RUG_BUCKETS
    extra = iter(_EXTRA_COLOURS * 4)
    out: list[tuple[Any, str]] = []
    row = 0
    for name in names:
        at = refused_t[reasons == name]
        if not len(at) and not refused.get(name):
            continue
        colour = REFUSAL_COLOURS.get(name) or next(extra)
        spans = _spans(at, low, width)
        for axes in panels:
            axes.broken_barh(spans, (row * _RUG, _RUG * 0.9), facecolors=colour,
                             edgecolors=colour, linewidth=0.5,
                             transform=axes.get_xaxis_transform())
        out.append((Patch(color=colour), f'refused: {name} ({refused.get(name, len(at))})'))
        row += 1
    if len(t) == 0:  # no line sets the time axis
        panels[0].set_xlim(low - 4 * width, high + 5 * width)
    return out


def _spans(at: _Array, low: float, width: float) -> list[tuple[float, float]]:
    """Return (start, width) of each run of pixel buckets that has a refused cycle."""
    if not len(at):
        return []
    bucket = np.unique(np.floor((at - low) / width).astype(np.int64))
    breaks = np.flatnonzero(np.diff(bucket) > 1)
    starts = bucket[np.concatenate(([0], breaks + 1))]
    ends = bucket[np.concatenate((breaks, [len(bucket) - 1]))] + 1
    return [(low + s * width, (e - s) * width) for s, e in zip(starts.tolist(), ends.tolist())]


def _peak_panel(axes: Axes, peaks: dict[str, Any], ratings: dict[str, float], warn: float,
                error: float) -> None:
    from matplotlib.patches import Patch
    keys = [key for key in LOAD_KEYS if key in peaks]
    axes.grid(True, axis='y', alpha=0.3)
    if not keys:
        axes.text(0.5, 0.5, 'no cycle solved: no peak', ha='center', va='center',
                  transform=axes.transAxes)
        axes.set_title('Peak load of every joint over the replay')
        return
    values = [float(peaks[key][0]) for key in keys]
    as_fraction = any(ratings[key] > 0.0 for key in keys)
    heights, colours, notes = [], [], []
    for key, value in zip(keys, values):
        unit = 'N m' if key.endswith('moment') else 'N'
        if not as_fraction:
            heights.append(value)
            colours.append(JOINT_COLOURS[key.split('_')[1]])
            notes.append(f'{value:.3g}')
        elif ratings[key] > 0.0:
            share = value / ratings[key]
            heights.append(share)
            colours.append(LEVEL_COLOURS[2 if share > error else 1 if share > warn else 0][1])
            notes.append(f'{share:.2f}')
        else:
            heights.append(0.0)
            colours.append(UNRATED_COLOUR)
            notes.append(f'{value:.3g} {unit}')
    bars = axes.bar(range(len(keys)), heights, color=colours)
    for bar, note in zip(bars, notes):
        axes.annotate(note, (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                      ha='center', va='bottom', fontsize=7)
    axes.set_xticks(range(len(keys)))
    axes.set_xticklabels([_short(key) for key in keys], rotation=30, ha='right', fontsize=8)
    if as_fraction:
        _fraction_lines(axes, warn, error)
        handles = [Patch(color=c, label=f'peak {name}') for name, c in LEVEL_COLOURS]
        if any(ratings[key] <= 0.0 for key in keys):
            handles.append(Patch(color=UNRATED_COLOUR, label='no rating (peak written)'))
        lines, _ = axes.get_legend_handles_labels()
        axes.legend(handles=lines + handles, loc='upper left', bbox_to_anchor=(1.0, 1.0),
                    fontsize=7)
        axes.set_ylabel('peak / rating')
        axes.set_title('Peak load of every joint as a fraction of its rating')
    else:
        used = dict.fromkeys(key.split('_')[1] for key in keys)
        axes.legend(handles=[Patch(color=JOINT_COLOURS[j], label=f'{j} peak (no rating)')
                             for j in used], loc='upper left', bbox_to_anchor=(1.0, 1.0),
                    fontsize=7)
        axes.set_ylabel('peak (N, N m for moments)')
        axes.set_title('Peak load of every joint (no rating configured)')


JOINT_COLOURS = {'actuator': 'tab:green', 'spherical': 'tab:brown', 'prismatic': 'tab:blue',
                 'revolute': 'tab:purple'}
UNRATED_COLOUR = 'lightgray'


def _short(key: str) -> str:
    """Return ``limb1_prismatic_moment`` as ``1 P moment``."""
    limb, joint, quantity = key.split('_')
    return f'{limb[4:]} {_ABBREVIATION[joint]} {quantity}'
