"""
The identification's picture (matplotlib): measured against predicted efforts, and the fit.

Three panels, one per actuator, of the efforts as measured
and as the fit predicts them against the sample's index, with the residual below
on its own axis; and a panel of the fitted parameters, each as its value over its
standard error's ±2σ bar, normalised to its own value so that kilograms and newtons
share one axis.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ['plot_fit']


def plot_fit(result: Any, path: Path) -> None:
    """Write the picture of a :class:`~rps_force_monitor.analysis.identification.Fit`."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    figure, axes = pyplot.subplots(4, 1, figsize=(10, 12), constrained_layout=True,
                                   gridspec_kw={'height_ratios': [1, 1, 1, 1.2]})
    try:
        t = np.arange(len(result.measured))
        for i in range(3):
            ax = axes[i]
            ax.plot(t, result.measured[:, i], color='tab:blue', lw=0.8, label='measured')
            ax.plot(t, result.predicted[:, i], color='tab:orange', lw=0.8, ls='--',
                    label='predicted')
            ax.set_ylabel(f'limb{i + 1} effort (N)')
            twin = ax.twinx()
            twin.plot(t, result.measured[:, i] - result.predicted[:, i], color='tab:grey',
                      lw=0.5, label='residual')
            twin.set_ylabel('residual (N)')
            ax.set_title(f'limb{i + 1}: RMS residual {result.rms[i]:.3g} N, held out '
                         f'{result.holdout_rms[i]:.3g} N')
            lines = ax.get_lines() + twin.get_lines()
            ax.legend(lines, [line.get_label() for line in lines], loc='upper right')
        axes[2].set_xlabel('sample')
        ax = axes[3]
        values, errors = result.values, result.standard_errors
        scale = np.where(np.abs(values) > 0, np.abs(values), 1.0)
        y = np.arange(len(values))
        ax.errorbar(values / scale, y, xerr=2 * errors / scale, fmt='o', capsize=3)
        ax.set_yticks(y, [f'{n} = {v:.4g} ± {e:.2g}' for n, v, e in
                          zip(result.names, values, errors)], fontsize=8)
        ax.axvline(0.0, color='black', lw=0.5)
        ax.set_xlabel('fitted value / |value|, with ±2 standard errors')
        ax.set_title(f'{len(values)} parameters, {result.samples} samples, condition number '
                     f'{result.condition_number:.3g}')
        ax.invert_yaxis()
        figure.savefig(path, dpi=110, format=path.suffix[1:].lower())
    finally:
        pyplot.close(figure)
