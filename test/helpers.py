"""Constants and helpers the tests share (importable: setup.cfg puts test/ on sys.path)."""

from __future__ import annotations

from importlib.metadata import distribution
from pathlib import Path
import shutil
import subprocess
import sys
from typing import Any
import venv

import numpy as np
import pytest
from rps_force_monitor import MechanismConfig
from rps_force_monitor.core.decoupled import main_pair_matrix
from rps_force_monitor.core.kinematics import complete_leg_state, STATE_ROWS
from rps_force_monitor.params.share import share_directory
from scipy.optimize import brentq

# Table I of the paper: the pose and the loads of its numerical example (Sec. 4).
TABLE1_HEIGHT = 0.35
TABLE1_PLATFORM_WRENCH = np.array([10.0, 5.0, -78.2, 3.0, 4.0, 2.0])
TABLE1_LINK_T1_WRENCH = np.array([5.0, 5.0, 6.0, 2.0, 3.0, 2.0])


# The tests' mechanism: the geometry every parameters file of params_yaml starts with.
GEOMETRY = {'base_radius': 0.4, 'platform_radius': 0.3, 'link_s_length': 0.25,
            'link_t_length': 0.3}


def heavy_config() -> MechanismConfig:
    """Return the paper's geometry with masses, off-centre mass centres and full tensors."""
    return MechanismConfig(
        base_radius=0.4, platform_radius=0.3, link_s_length=0.4, link_t_length=0.3,
        platform_mass=4.2, link_s_mass=(1.1, 1.3, 0.9), link_t_mass=(0.7, 0.8, 0.6),
        platform_mass_centre=(0.01, -0.02, 0.03),
        link_s_mass_centre=((0.01, 0.0, 0.12), (0.0, 0.02, 0.1), (-0.01, 0.01, 0.13)),
        link_t_mass_centre=((0.0, 0.01, -0.14), (0.02, 0.0, -0.15), (0.0, 0.0, -0.16)),
        platform_inertia=(0.060, 0.002, -0.001, 0.070, 0.003, 0.110),
        link_s_inertia=((0.010, 0.0005, 0.0, 0.011, 0.0002, 0.002),
                        (0.009, 0.0, 0.0003, 0.010, 0.0, 0.0015),
                        (0.012, 0.0004, 0.0001, 0.012, 0.0, 0.0025)),
        link_t_inertia=((0.007, 0.0, 0.0002, 0.0072, 0.0001, 0.001),) * 3,
        gravity=(0.3, -0.2, -9.81))


def params_yaml(**values: Any) -> str:
    """
    Return a parameters file for every node (``/**:``): the tests' geometry, then ``values``.

    A value given for a geometry key takes its place; each is written as YAML flow text
    (``true``, ``[0.3, 0.3, 0.3]``), a mapping as a nested block.
    """
    return '/**:\n  ros__parameters:\n' + _yaml_lines({**GEOMETRY, **values}, '    ')


def _yaml_lines(values: dict[str, Any], indent: str) -> str:
    lines = []
    for key, value in values.items():
        if isinstance(value, dict):
            lines.append(f'{indent}{key}:\n' + _yaml_lines(value, indent + '  '))
        else:
            lines.append(f'{indent}{key}: {_yaml_value(value)}\n')
    return ''.join(lines)


def _yaml_value(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_yaml_value(v) for v in value) + ']'
    return str(value) if isinstance(value, str) else repr(value)


def random_dofs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """Heights, tilt azimuths and tilts spread over the paper mechanism's workspace."""
    return (rng.uniform(0.22, 0.5, n), rng.uniform(-np.pi, np.pi, n),
            rng.uniform(0.0, np.radians(22.0), n))


def installed_command(name: str) -> str:
    """Return the installed command: a colcon install space's or the environment's."""
    prefix = share_directory().parents[1]  # the prefix the imported package was installed in
    for path in (prefix / 'lib' / 'rps_force_monitor' / name, prefix / 'bin' / name,
                 Path(sys.prefix) / 'bin' / name):
        if path.exists():
            return str(path)
    found = shutil.which(name)
    assert found, f'{name} is not installed'
    return found


def singular_tilt(mechanism):
    """Find the tilt at which leg 1 lies in the platform plane: Eq. (8) is singular."""
    def det(tilt):
        poses = mechanism.inverse_kinematics([0.35], [0.0], [tilt])
        state, matrix = np.zeros((STATE_ROWS, 3)), np.zeros((6, 6))
        complete_leg_state(mechanism.geometry.kernel, poses.lengths[0], poses.leg_angles[0],
                           state)
        main_pair_matrix(mechanism.geometry.kernel, state, matrix)
        return np.linalg.det(matrix)
    return brentq(det, 0.5, 0.8, xtol=1e-15)


def texts_outside(figure: Any) -> list[str]:
    """
    Return what of a matplotlib figure is drawn outside its place: [] when nothing is.

    The figure is drawn (labels are placed at drawing time); an axis label longer than
    its panel is returned; then the figure's tight bounding box,
    that of everything drawn (titles, axis and tick labels, legends, colour bars), is
    compared with the canvas, a pixel's give allowed; when it reaches out, the texts
    whose boxes do are returned (or the box itself, when no text is to blame).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.text import Text
    if not isinstance(figure.canvas, FigureCanvasAgg):
        FigureCanvasAgg(figure)
    figure.canvas.draw()
    renderer = figure.canvas.get_renderer()
    # An axis label longer than its panel runs into the next one's, or off the figure.
    overlong = []
    for axes in figure.axes:
        panel = axes.get_window_extent(renderer)
        for label, (low, high), (start, end) in (
                (axes.yaxis.label, (panel.y0, panel.y1), (1, 3)),
                (axes.xaxis.label, (panel.x0, panel.x1), (0, 2))):
            if label.get_visible() and label.get_text().strip():
                box = label.get_window_extent(renderer).extents
                if box[start] < low - 1 or box[end] > high + 1:
                    overlong.append(label.get_text())
    if overlong:
        return overlong
    tight = figure.get_tightbbox(renderer)  # inches
    give = 1.0 / figure.dpi
    width, height = figure.get_size_inches()
    if (tight.x0 >= -give and tight.y0 >= -give and tight.x1 <= width + give
            and tight.y1 <= height + give):
        return []
    canvas = figure.bbox
    out = []
    for text in figure.findobj(Text):
        if not text.get_visible() or not text.get_text().strip():
            continue
        box = text.get_window_extent(renderer)
        if (box.x0 < canvas.x0 - 1 or box.y0 < canvas.y0 - 1 or box.x1 > canvas.x1 + 1
                or box.y1 > canvas.y1 + 1):
            out.append(text.get_text())
    return out or [f'the drawing reaches {tight} inches, the canvas {width} x {height}']


# What the tests import that pip has and rosdep has no key for (package.xml names them in
# a comment): a test that needs one skips without it, so that `colcon test` with only
# package.xml's dependencies installed runs the rest (module -> its pip distribution).
PIP_ONLY = {'rainflow': 'rainflow', 'mcap': 'mcap', 'mcap_ros2': 'mcap-ros2-support',
            'pyarrow': 'pyarrow', 'zstandard': 'zstandard'}


def pip_only(module: str) -> Any:
    """Import a module of :data:`PIP_ONLY` (``mcap.reader``), or skip the test saying why."""
    top = module.split('.')[0]
    return pytest.importorskip(module, reason=f'{top} is not installed: pip install '
                               f'{PIP_ONLY[top]} (no rosdep key; package.xml names it)')


def required_distributions(names: list[str], extras: dict[str, str] | None = None) -> set[str]:
    """
    Return the distributions ``names`` need, themselves among them, as pip would install them.

    ``extras`` maps a distribution (normalised: ``ros_jazzy_rclpy``) to the one extra it is
    installed with; every other requirement is followed without extras.
    """
    from packaging.requirements import Requirement
    extras = extras or {}
    seen: set[str] = set()
    todo = list(names)
    while todo:
        dist = distribution(todo.pop())
        key = dist.metadata['Name'].lower().replace('-', '_')
        if key in seen:
            continue
        seen.add(key)
        for text in dist.requires or []:
            requirement = Requirement(text)
            if requirement.marker is None or requirement.marker.evaluate(
                    {'extra': extras.get(key, '')}):
                todo.append(requirement.name)
    return seen


def linked_environment(root: Path, distributions: set[str]) -> Path:
    """
    Make a virtual environment at ``root`` holding exactly ``distributions``; return its Python.

    Each is linked from the project's own environment rather than downloaded again:
    its top-level files and folders, and its metadata. Data files outside site-packages
    are left out.
    """
    venv.create(root, with_pip=False)
    python = root / 'bin' / 'python'
    site = Path(subprocess.run([python, '-c', 'import site; print(site.getsitepackages()[0])'],
                               capture_output=True, text=True, check=True).stdout.strip())
    for name in distributions:
        dist = distribution(name)
        for top in {f.parts[0] for f in dist.files or []}:
            source = Path(dist.locate_file(top))
            if top == '..':  # data files: share/rps_force_monitor, share/ament_index
                continue
            if source.exists() and not (site / top).exists():
                (site / top).symlink_to(source)
    return python
