"""
The files a command writes, written atomically.

Each is checked before the work starts, written under a temporary name beside its
final path, and renamed into place only when the whole run succeeded.

SIGINT and SIGTERM become a :class:`Terminated` exception inside
:func:`stop_on_signals`, so that the same clean-up that follows an error follows a
signal, and the command ends with the shell's status for it (130, 143) and no
traceback. A run killed outright (SIGKILL) leaves only its ``.NAME.partial-PID``
staging folder, never a file under the final name.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
import contextlib
import os
from pathlib import Path
import shutil
import signal
import sys
from types import FrameType

from rps_force_monitor.cli.arguments import UsageError

__all__ = ['StagedOutput', 'Terminated', 'check_output', 'report_terminated', 'stop_on_signals']


class Terminated(BaseException):
    """SIGINT or SIGTERM arrived; like KeyboardInterrupt, not an error to catch broadly."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_status(self) -> int:
        """Return the shell's status of a process ended by this signal: 128 + its number."""
        return 128 + self.signum


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """Raise :class:`Terminated` on SIGINT and SIGTERM while the block runs."""
    def handler(signum: int, frame: FrameType | None) -> None:
        raise Terminated(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def report_terminated(prog: str, err: Terminated) -> int:
    """Say on stderr that a signal ended the run and nothing was written; return the status."""
    print(f'{prog}: stopped by {err}; no output written', file=sys.stderr)
    return err.exit_status


def check_output(path: Path, *, option: str, inputs: Sequence[Path] = (), force: bool = False,
                 suffixes: Sequence[str] = ()) -> None:
    """
    Refuse an output path before any work: raise :class:`UsageError` naming ``option``.

    An output may never be, contain or lie inside an input (``--force`` or not); its
    folder must exist; its suffix, when ``suffixes`` are given, must be one of them
    (the format follows from it); and it must not exist unless ``force``.
    """
    target = path.resolve()
    for source in inputs:
        source = source.resolve()
        if target == source or source in target.parents or target in source.parents:
            raise UsageError(f'{option} {str(path)!r} is the input {str(source)!r} or part '
                             'of it: choose another output')
    if not target.parent.is_dir():
        raise UsageError(f'{option} {str(path)!r}: folder {str(target.parent)!r} does not exist')
    if suffixes and path.suffix.lower() not in suffixes:
        raise UsageError(f'{option} {str(path)!r}: unknown format; expected a name ending in '
                         f'{" or ".join(suffixes)}')
    if path.exists() or path.is_symlink():
        if not force:
            raise UsageError(f'{option} {str(path)!r} exists already: not overwriting it '
                             '(--force overwrites it)')
        if suffixes and path.is_dir():
            raise UsageError(f'{option} {str(path)!r} is a folder: not overwriting it')


class StagedOutput:
    """
    One output, a file or a folder, written at :attr:`temporary` and moved into place.

    The temporary path keeps the final name (so a bag's files and a plot's format come
    out as they should) inside a staging folder ``.NAME.partial-PID`` beside the final
    path: the rename into place stays on one file system, and a killed run never leaves
    anything under the final name.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._staging = path.parent / f'.{path.name}.partial-{os.getpid()}'
        self.temporary = self._staging / path.name

    def __enter__(self) -> StagedOutput:
        self.discard()
        self._staging.mkdir()
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()  # after commit() there is nothing left to discard

    def commit(self) -> None:
        """Move the finished output to its final path, replacing what ``--force`` allowed."""
        if not (self.temporary.exists() or self.temporary.is_symlink()):
            self.discard()
            return  # the run wrote nothing here (an empty plot, say): nothing to place
        old = self._staging.with_name(self._staging.name + '.old')
        replaced = self.path.exists() and (self.path.is_dir() or self.temporary.is_dir())
        if replaced:  # only a file replaces a file in one rename
            os.replace(self.path, old)
        os.replace(self.temporary, self.path)
        if replaced:
            shutil.rmtree(old) if old.is_dir() else old.unlink()
        self.discard()

    def discard(self) -> None:
        """Remove the staging folder and whatever was written in it."""
        shutil.rmtree(self._staging, ignore_errors=True)
