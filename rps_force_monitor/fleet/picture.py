"""
``fleet.png``: each bag's (or machine's) peak fraction of rating per joint load, worst first.

A heatmap: a row per bag (per machine when there are more than :data:`MAX_ROWS`
bags; the worst :data:`MAX_ROWS` when still more), a column per rated load of
:data:`~rps_force_monitor.monitoring.diagnostics.LOAD_KEYS`, the colour the peak's
fraction of its rating, rows sorted by their worst load. The colour bar marks
``load_warn_fraction`` and ``load_error_fraction``; cells above the error fraction
are outlined. With no rating configured, each load's peaks are divided by the
largest over the rows (each column's worst is 1), and the title says so. matplotlib
is imported only here.
"""

from __future__ import annotations

from collections.abc import Sequence
import os
from pathlib import Path
from typing import Any

import numpy as np

from rps_force_monitor.cli.outputs import remove_stale_partials
from rps_force_monitor.fleet.table import Row, STATUS_ERROR, STATUS_NOTHING_SOLVED
from rps_force_monitor.monitoring.diagnostics import LOAD_KEYS

__all__ = ['MAX_ROWS', 'draw_fleet', 'fleet_figure', 'picture_matrix']

MAX_ROWS = 60


def picture_matrix(rows: Sequence[Row]) -> tuple[np.ndarray, list[str], list[str], bool, str]:
    """
    Return what the picture shows: values (rows, loads), row labels, load keys, rated, note.

    Bags in error have no loads and are left out (the note counts them).
    """
    good = [r for r in rows if r.get('status') != STATUS_ERROR]
    errors = len(rows) - len(good)
    rated = [key for key in LOAD_KEYS if any(r.get(f'{key}_peak_fraction') is not None
                                             for r in good)]
    keys = rated or list(LOAD_KEYS)
    suffix = '_peak_fraction' if rated else '_peak'
    values = np.array([[np.nan if r.get(f'{k}{suffix}') is None else float(r[f'{k}{suffix}'])
                        for k in keys] for r in good], dtype=np.float64).reshape(len(good),
                                                                                 len(keys))
    labels = [f'{r.get("machine") or "?"}: {Path(str(r["bag"])).name}'
              + (' (nothing solved)' if r.get('status') == STATUS_NOTHING_SOLVED else '')
              for r in good]
    notes = []
    if len(good) > MAX_ROWS:  # one row per machine: its worst bag for each load
        machines = sorted({str(r.get('machine') or '?') for r in good})
        grouped = np.full((len(machines), len(keys)), np.nan)
        for i, machine in enumerate(machines):
            mine = values[[str(r.get('machine') or '?') == machine for r in good]]
            if np.isfinite(mine).any():
                grouped[i] = np.nanmax(np.where(np.isfinite(mine), mine, -np.inf), axis=0)
        grouped[~np.isfinite(grouped)] = np.nan
        values, labels = grouped, [f'{m} (worst of its bags)' for m in machines]
        notes.append(f'{len(good)} bags as {len(machines)} machines')
    if not rated and len(values):
        top = np.nanmax(np.where(np.isfinite(values), values, -np.inf), axis=0)
        values = np.divide(values, top, out=np.full_like(values, np.nan), where=top > 0)
    worst = np.nanmax(np.where(np.isfinite(values), values, -np.inf), axis=1) \
        if len(values) else np.zeros(0)
    order = np.argsort(-worst, kind='stable')
    if len(order) > MAX_ROWS:
        notes.append(f'the worst {MAX_ROWS} of {len(order)} shown')
        order = order[:MAX_ROWS]
    if errors:
        notes.append(f'{errors} bags in error left out')
    return values[order], [labels[i] for i in order], keys, bool(rated), '; '.join(notes)


def draw_fleet(rows: Sequence[Row], path: Path, *, warn_fraction: float,
               error_fraction: float) -> None:
    """Draw :func:`fleet_figure` into ``path`` (a PNG), atomically."""
    figure = fleet_figure(rows, warn_fraction=warn_fraction, error_fraction=error_fraction)
    temporary = path.with_name(f'.{path.name}.partial-{os.getpid()}.png')
    remove_stale_partials(path)
    try:
        figure.savefig(temporary, dpi=110)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def fleet_figure(rows: Sequence[Row], *, warn_fraction: float, error_fraction: float) -> Any:
    """Return the fleet's picture: a row per bag (or machine), a column per load."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    values, labels, keys, rated, note = picture_matrix(rows)
    height = 3.6 + 0.28 * max(len(labels), 1)  # the colour bar as long as its label
    # Constrained: the colour bar's label and the rotated load names stay in the frame.
    figure = Figure(figsize=(max(8.0, 0.55 * len(keys) + 4.5), height), layout='constrained')
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    top = max(1.2 * error_fraction, float(np.nanmax(values)) if np.isfinite(values).any()
              else 1.0) if rated else 1.0
    shown = np.ma.masked_invalid(values if len(labels) else np.full((1, len(keys)), np.nan))
    image = axes.imshow(shown, aspect='auto', cmap='inferno_r', vmin=0.0, vmax=top,
                        interpolation='nearest')
    axes.set_xticks(range(len(keys)), [k.replace('_', ' ') for k in keys], rotation=60,
                    ha='right', fontsize=8)
    axes.set_yticks(range(len(labels)), labels, fontsize=8)
    bar = figure.colorbar(image, ax=axes)
    if rated:
        bar.set_label('peak load / rating')
        for fraction, style in ((warn_fraction, '--'), (error_fraction, '-')):
            bar.ax.axhline(fraction, color='tab:blue', linestyle=style, linewidth=2)
        ticks = sorted({0.0, warn_fraction, error_fraction, round(top, 2)})
        names = {warn_fraction: f'warn {warn_fraction:g}',
                 error_fraction: f'error {error_fraction:g}'}
        bar.set_ticks(ticks, labels=[names.get(t, f'{t:g}') for t in ticks])
        for i, j in zip(*np.nonzero(np.nan_to_num(values, nan=-1.0) > error_fraction)):
            axes.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor='tab:blue',
                                     linewidth=2))
        title = ('peak fraction of rating per bag and joint, worst first '
                 f'(warn {warn_fraction:g}, error {error_fraction:g})')
    else:
        bar.set_label("peak / the load's largest")
        title = 'no ratings configured: peak values, normalised per load (1 = its largest)'
    if len(labels) <= 30 and len(keys) <= 18:
        for i, j in zip(*np.nonzero(np.isfinite(values))):
            v = values[i, j]
            axes.text(j, i, f'{v:.2f}', ha='center', va='center', fontsize=6,
                      color='white' if v > 0.6 * top else 'black')
    axes.set_title(title + (f'\n{note}' if note else ''), fontsize=10)
    return figure
