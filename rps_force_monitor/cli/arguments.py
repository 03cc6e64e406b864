"""What the package's commands share: one-line ``ERROR:`` reporting of bad arguments."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any, NoReturn

__all__ = ['ArgumentParser', 'UsageError', 'add_compression', 'add_params_files',
           'params_files', 'positive_number']


class UsageError(Exception):
    """A bad command-line argument: the command prints it as one line and exits 2."""


class ArgumentParser(argparse.ArgumentParser):
    """An argument parser whose errors are one ``ERROR:`` line, not usage plus a message."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


def positive_number(text: str) -> float:
    """Read an argument that must be a finite number above 0 (an argparse ``type``)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f'{text!r} is not a positive number')
    return value


def add_params_files(parser: argparse.ArgumentParser, what: str) -> None:
    """Add ``--params-file``, repeatable: later files override earlier ones, as in ROS 2."""
    parser.add_argument('--params-file', metavar='FILE', type=Path, action='append',
                        dest='params_files',
                        help=f'ROS 2 parameters file: {what} (default: the installed '
                             'paper_3rps.yaml); give it again for a file whose keys override '
                             "the first's, as the node takes several (the fit of "
                             'rps-force-identify)')


def add_compression(parser: argparse.ArgumentParser) -> None:
    """Add ``--compression``, an output bag's chunk compression (``bag.storage``)."""
    from rps_force_monitor.bag.mcap_codecs import COMPRESSIONS
    parser.add_argument('--compression', choices=COMPRESSIONS,
                        help="the output bag's chunk compression: zstd (the default for mcap, "
                             'as ros2 bag record writes), lz4 (faster, larger) or none; a '
                             'sqlite3 bag has none')


def params_files(args: Any) -> list[Path]:
    """Return the ``--params-file`` paths given, or the installed paper's file."""
    from rps_force_monitor.params.share import paper_params_file
    return list(args.params_files or [paper_params_file()])
