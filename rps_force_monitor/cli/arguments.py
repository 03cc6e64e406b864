"""What the package's commands share: one-line ``ERROR:`` reporting of bad arguments."""

from __future__ import annotations

import argparse
from typing import NoReturn

__all__ = ['ArgumentParser', 'UsageError']


class UsageError(Exception):
    """A bad command-line argument: the command prints it as one line and exits 2."""


class ArgumentParser(argparse.ArgumentParser):
    """An argument parser whose errors are one ``ERROR:`` line, not usage plus a message."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)
