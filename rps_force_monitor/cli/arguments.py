"""What the package's commands share: one-line ``ERROR:`` reporting of bad arguments."""

from __future__ import annotations

import argparse
import math
from typing import NoReturn

__all__ = ['ArgumentParser', 'UsageError', 'positive_number']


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
