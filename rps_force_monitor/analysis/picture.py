"""
The load map's picture: per height, a polar map of tilt (radius) and tilt azimuth (angle).

Coloured by the largest fraction of its rating any load reaches over the wrench box;
the solid black line is where it reaches 1 (inside it, towards the centre as a rule,
every load stays below its rating); the dashed and dotted blue lines are the
condition number's ``condition_number_warn`` and ``condition_number_limit``. Each line
has a white edge, so that it shows on every colour of the map. Poses that are not
reachable (below the base, beyond the stroke, singular) are grey. With no load rated,
the colour is the condition number instead; the title and the colour bar say which is
drawn, and the legend names each line and the grey. At most :data:`MAX_PANELS`
heights are drawn, spread evenly. matplotlib is imported only here, when a picture is
drawn.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from rps_force_monitor.analysis.load_map import LoadMap
from rps_force_monitor.core.screws import FloatArray

__all__ = ['MAX_PANELS', 'UNREACHABLE_GREY', 'draw_load_map', 'largest_fraction',
           'load_map_figure']

MAX_PANELS = 12
UNREACHABLE_GREY = '0.85'
# A colour map without black, under the black boundary line (inferno_r ends in black).
FRACTION_COLOURS = 'YlOrRd'


def largest_fraction(load_map: LoadMap) -> FloatArray:
    """Return each pose's largest fraction of a rating (N,); NaN unreachable or unrated."""
    fractions = load_map.worst_fraction
    rated = np.isfinite(fractions)
    largest: FloatArray = np.max(np.where(rated, fractions, -np.inf), axis=1) \
        if fractions.shape[1] else np.full(len(load_map), -np.inf)
    largest[~np.isfinite(largest)] = np.nan
    return largest


def _edges(centres: FloatArray, *, low: float | None = None) -> FloatArray:
    """Cell edges half-way between centres, the outer ones as far out (clipped at ``low``)."""
    if len(centres) == 1:
        step = 1.0 if low is None else max(abs(centres[0] - low), 1.0)
        edges = np.array([centres[0] - 0.5 * step, centres[0] + 0.5 * step])
    else:
        middle = 0.5 * (centres[1:] + centres[:-1])
        edges = np.concatenate(([2 * centres[0] - middle[0]], middle,
                                [2 * centres[-1] - middle[-1]]))
    if low is not None:
        edges[0] = max(edges[0], low)
    return edges


def draw_load_map(load_map: LoadMap, shape: tuple[int, int, int], path: Path,
                  **axes: Any) -> None:
    """Draw :func:`load_map_figure` as a PNG into ``path``."""
    load_map_figure(load_map, shape, **axes).savefig(path, dpi=100, format='png')


def load_map_figure(load_map: LoadMap, shape: tuple[int, int, int], *,
                    heights: FloatArray, tilts: FloatArray, azimuths: FloatArray,
                    condition_warn: float, condition_limit: float) -> Any:
    """
    Return the figure of a grid's map (``shape`` = heights, tilts, azimuths, as ``pose_grid``).

    ``heights`` (m), ``tilts`` and ``azimuths`` (rad) are the grid's axes.
    """
    from matplotlib import patheffects
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    nh, nt, na = shape
    largest = largest_fraction(load_map).reshape(shape)
    rated = bool(np.any(load_map.ratings > 0.0))
    condition = load_map.condition_all.reshape(shape)
    shown_condition = np.where(load_map.reachable.reshape(shape), condition, np.nan)
    values = largest if rated else shown_condition
    finite = values[np.isfinite(values)]
    norm: Any
    if rated:
        top = min(max(1.2, float(finite.max()) if finite.size else 1.2), 2.0)
        norm, cmap = Normalize(0.0, top), FRACTION_COLOURS
        label = 'largest load / its rating'
        what = f'{label}, worst case over the wrench box'
    else:
        low = float(finite.min()) if finite.size else 1.0
        norm = LogNorm(low, max(condition_limit, low * 10.0))
        label, cmap = 'condition number (no load rated)', 'viridis'
        what = label
    edged = [patheffects.withStroke(linewidth=3.5, foreground='white')]
    styles: list[tuple[str, Any, str]] = ([('black', '-', 'largest load / rating = 1 (inside: '
                                           'every load below its rating)')] if rated else []) + [
        ('tab:blue', '--', f'condition number {condition_warn:g} (warn)'),
        ('tab:blue', ':', f'condition number {condition_limit:g} (limit)')]
    panels = sorted({int(round(x)) for x in np.linspace(0, nh - 1, min(nh, MAX_PANELS))})
    columns = min(len(panels), 4)
    rows = math.ceil(len(panels) / columns)
    figure = Figure(figsize=(4.4 * columns + 1.4, 4.4 * rows + 1.0), layout='constrained')
    FigureCanvasAgg(figure)
    degrees = np.degrees(tilts)
    theta_edges = _edges(azimuths) if na > 1 else np.array([0.0, 2.0 * math.pi])
    r_edges = _edges(degrees, low=0.0)
    # Contours across the seam: the first azimuth again at 2 pi.
    theta_wrap = np.concatenate((azimuths, [azimuths[0] + 2.0 * math.pi]))
    image = None
    for panel, ih in enumerate(panels):
        axes: Any = figure.add_subplot(rows, columns, panel + 1, projection='polar')  # PolarAxes
        axes.set_facecolor(UNREACHABLE_GREY)
        grid = np.ma.masked_invalid(values[ih])
        image = axes.pcolormesh(theta_edges, r_edges, grid, cmap=cmap, norm=norm,
                                shading='flat')
        if nt > 1 and na > 1:
            def wrapped(field: FloatArray) -> Any:
                return np.ma.masked_invalid(np.concatenate((field, field[:, :1]), axis=1))

            lines = [(wrapped(largest[ih]), 1.0, 'black', '-')] if rated else []
            lines += [(wrapped(condition[ih]), condition_warn, 'tab:blue', '--'),
                      (wrapped(condition[ih]), condition_limit, 'tab:blue', ':')]
            for field, level, colour, style in lines:
                if np.ma.count(field) and np.nanmin(field.filled(np.nan)) < level < np.nanmax(
                        field.filled(np.nan)):
                    lines_drawn = axes.contour(theta_wrap, degrees, field, levels=[level],
                                               colors=colour, linestyles=style, linewidths=1.5)
                    lines_drawn.set_path_effects(edged)
        axes.set_ylim(0.0, float(r_edges[-1]))
        axes.set_title(f'height {heights[ih]:.4g} m', fontsize=10)
        axes.tick_params(labelsize=7)
        axes.set_rlabel_position(100.0)  # the tilt labels clear of the 0 deg azimuth
    if image is not None:
        bar = figure.colorbar(image, ax=figure.axes, shrink=0.8)
        bar.set_label(label)
    note = f' ({len(panels)} of {nh} heights)' if len(panels) < nh else ''
    figure.suptitle(
        f'colour: {what}{note}\nradius: tilt (deg), angle: tilt azimuth', fontsize=10)
    handles: list[Any] = [Line2D([], [], color=colour, linestyle=style, linewidth=1.5,
                                 path_effects=edged, label=text)
                          for colour, style, text in styles]
    handles.append(Patch(facecolor=UNREACHABLE_GREY, edgecolor='0.6',
                         label='grey: unreachable or singular'))
    figure.legend(handles=handles, loc='outside lower center', ncol=len(handles), fontsize=8)
    return figure
