"""The replay's picture: actuator forces over time and each joint's peak load (matplotlib)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rps_force_monitor.errors import RpsForceMonitorError

__all__ = ['check_available', 'formats', 'plot_replay']

# Formats matplotlib lists but cannot save without more than itself: pgf needs LaTeX.
_UNSAVEABLE = {'pgf'}


def check_available() -> None:
    """Fail early, before a long replay, when matplotlib is not installed."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as err:
        raise RpsForceMonitorError(
            "--plot needs matplotlib: pip install 'rps_force_monitor[plot]'") from err


def formats() -> tuple[str, ...]:
    """Return the suffixes a plot can be saved as (.png, .svg, .pdf, ...): Agg's formats."""
    check_available()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    return tuple(sorted(f'.{name}' for name in FigureCanvasAgg.get_supported_filetypes()
                        if name not in _UNSAVEABLE))


def plot_replay(summary: Any, path: Path) -> None:
    """
    Write the picture: actuator forces against bag time above, peak loads by joint below.

    The format follows the suffix of ``path`` (one of :func:`formats`).
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    figure, (forces, peaks) = pyplot.subplots(
        2, 1, figsize=(11, 8), gridspec_kw={'height_ratios': [3, 2]}, constrained_layout=True)
    series = summary.actuator_series
    if series:
        start = series[0][0]
        t = [(row[0] - start) * 1e-9 for row in series]
        for k, colour in enumerate(('tab:blue', 'tab:orange', 'tab:green')):
            forces.plot(t, [row[k + 1] for row in series], color=colour, linewidth=1.0,
                        label=f'actuator {k + 1}')
        forces.set_xlabel(f'time since the first cycle (s), first stamp {start * 1e-9:.3f} s')
    else:
        forces.text(0.5, 0.5, 'no cycle solved', ha='center', va='center',
                    transform=forces.transAxes)
    forces.set_ylabel('actuator force A_i (N), + pushes the platform away')
    forces.set_title(f'Actuator forces: {summary.solved} cycles solved, '
                     f'{sum(summary.refused.values())} refused')
    forces.grid(True, alpha=0.3)
    forces.axhline(0.0, color='black', linewidth=0.6)
    if series:
        forces.legend(loc='upper right')

    names = sorted(k for k in summary.peaks if k.endswith('_force'))
    values = [summary.peaks[k][0] for k in names]
    bars = peaks.bar(range(len(names)), values,
                     color=['tab:green' if 'actuator' in n else 'tab:gray' for n in names])
    peaks.set_xticks(range(len(names)))
    peaks.set_xticklabels([n.replace('_force', '').replace('_', ' ') for n in names],
                          rotation=45, ha='right')
    peaks.set_ylabel('peak force (N)')
    peaks.set_title('Peak force of every joint over the replay')
    peaks.grid(True, axis='y', alpha=0.3)
    for bar, value in zip(bars, values):
        peaks.annotate(f'{value:.1f}', (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                       ha='center', va='bottom', fontsize=8)
    figure.savefig(path, dpi=120, format=path.suffix[1:].lower())
    pyplot.close(figure)
