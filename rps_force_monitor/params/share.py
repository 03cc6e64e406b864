"""The package's installed share directory, where ``config/`` lives."""

from __future__ import annotations

from pathlib import Path
import sys

from rps_force_monitor.params.tables import NODE_NAME


def share_directory() -> Path:
    """
    Return the package's installed share directory (``config/`` lives there).

    The ament index when ROS is sourced, else the Python environment's prefix, where
    a plain ``pip install`` puts the same data files.
    """
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(NODE_NAME))
    except (ImportError, LookupError, OSError, ValueError):
        return Path(sys.prefix) / 'share' / NODE_NAME


def paper_params_file() -> Path:
    """Return the installed ``config/paper_3rps.yaml``, the paper's mechanism: the default."""
    return share_directory() / 'config' / 'paper_3rps.yaml'
