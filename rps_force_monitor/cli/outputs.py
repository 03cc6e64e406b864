"""
The files a command writes, written atomically.

Each is checked before the work starts, written under a temporary name beside its
final path, and renamed into place only when the whole run succeeded.

SIGINT and SIGTERM become a :class:`Terminated` exception inside
:func:`stop_on_signals`, so that the same clean-up that follows an error follows a
signal, and the command ends with the shell's status for it (130, 143) and no
traceback. The exception is raised wherever the interpreter happens to be, and C code
that calls back into Python (NumPy looking up an attribute, say) may swallow it: so
the signal is also recorded, and :func:`raise_if_stopped`, :func:`commit_all` and the
end of the block raise it again. A run killed outright (SIGKILL) leaves only its
``.NAME.partial-PID`` staging folder, never a file under the final name; the next run
that writes NAME removes such folders of processes that no longer run, and says so.

The order of a command: :func:`check_output` (and :func:`check_apart`) for every
output before any work, a :class:`StagedOutput` for each, the work, then
:func:`commit_all` as its very last step.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
import contextlib
import itertools
import os
from pathlib import Path
import shutil
import signal
import sys
from types import FrameType
from typing import Any

from rps_force_monitor.cli.arguments import UsageError

__all__ = ['StagedOutput', 'Terminated', 'check_apart', 'check_output', 'commit_all',
           'absorb_signal', 'load_kernels', 'place_staged', 'raise_if_stopped',
           'remove_stale_partials', 'staging_folder',
           'report_terminated', 'run_stopping_on_signals', 'signals_held', 'stop_handled',
           'stop_on_signals']

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_received: list[int] = []  # the signal stop_on_signals' block has had, if any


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
    """
    Raise :class:`Terminated` on SIGINT and SIGTERM while the block runs.

    Only the first signal raises: later ones are ignored until the block ends, so that
    a second Ctrl-C cannot cut short the clean-up the first one started. A block that
    ends normally after a signal whose exception was swallowed raises it on the way out.
    """
    def handler(signum: int, frame: FrameType | None) -> None:
        _ignore_signals()
        _received.append(signum)
        raise Terminated(signum)

    _received.clear()
    previous = {s: signal.signal(s, handler) for s in _SIGNALS}
    try:
        yield
        raise_if_stopped()
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)
        _received.clear()


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """
    Inside :func:`stop_on_signals`: record SIGINT and SIGTERM during the block, raise after.

    For C code that calls back into Python, where the exception a handler raises is
    printed as "Exception ignored ... Traceback" and lost: Numba loading the compiled
    kernels from their cache is such code, so each command loads them in this block
    (:func:`load_kernels`). :class:`Terminated` is raised when the block ends.
    """
    def record(signum: int, frame: FrameType | None) -> None:
        _ignore_signals()
        _received.append(signum)

    previous = {s: signal.signal(s, record) for s in _SIGNALS}
    try:
        yield
    finally:
        if not _received:
            for signum, old in previous.items():
                signal.signal(signum, old)
    raise_if_stopped()


def load_kernels(load: Callable[[], object]) -> None:
    """Run ``load`` (the kernels' warm-up) with the signals held: see :func:`signals_held`."""
    with signals_held():
        load()


def raise_if_stopped() -> None:
    """Raise :class:`Terminated` if the :func:`stop_on_signals` block has had a signal."""
    if _received:
        raise Terminated(_received[0])


def absorb_signal(signum: int, frame: FrameType | None) -> None:
    """
    Do nothing: ignore a signal from Python, race-free.

    SIG_IGN set while a signal is pending (a group's SIGINT, then the driver's SIGTERM)
    makes Python raise "OSError: Signal 15 ignored due to race condition" wherever it
    is next; a handler that does nothing takes the pending one too.
    """


def _ignore_signals() -> None:
    for signum in _SIGNALS:
        signal.signal(signum, absorb_signal)


def stop_handled() -> None:
    """Say that the block's :class:`Terminated` was caught and reported: not raised again."""
    _received.clear()


def run_stopping_on_signals(prog: str, run: Callable[[Any], int], argv: Any) -> int:
    """Return ``run(argv)`` run inside :func:`stop_on_signals`; a signal is reported."""
    try:
        with stop_on_signals():
            return run(argv)
    except Terminated as err:
        return report_terminated(prog, err)


def report_terminated(prog: str, err: Terminated) -> int:
    """Say on stderr that a signal ended the run and nothing was written; return the status."""
    print(f'{prog}: stopped by {err}; no output written', file=sys.stderr)
    return err.exit_status


def check_output(path: Path, *, option: str, inputs: Sequence[Path] = (), force: bool = False,
                 suffixes: Sequence[str] = (), bag: bool = False) -> None:
    """
    Refuse an output path before any work: raise :class:`UsageError` naming ``option``.

    An output may never be, contain or lie inside an input (``--force`` or not); its
    folder must exist; its suffix, when ``suffixes`` are given, must be one of them
    (the format follows from it); and it must not exist unless ``force``. A ``bag`` is a
    rosbag2 folder, as ``ros2 bag record -o`` makes one: a name ending in a storage
    file's suffix is refused (``x.mcap`` would be a folder holding ``x.mcap.mcap``).
    """
    if bag and path.suffix.lower() in ('.mcap', '.db3'):
        folder = path.with_suffix('')
        raise UsageError(f'{option} {str(path)!r}: a bag is a folder, as ros2 bag record -o '
                         f'makes one; name it without {path.suffix} ({str(folder)!r} will '
                         f'hold {folder.name}{path.suffix.lower()})')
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


def check_apart(outputs: Mapping[str, Path | None]) -> None:
    """Refuse two outputs (option -> path, None when not asked for) that are or hold the same."""
    given = [(option, path) for option, path in outputs.items() if path is not None]
    for (option, path), (other, other_path) in itertools.combinations(given, 2):
        a, b = path.resolve(), other_path.resolve()
        if a == b or a in b.parents or b in a.parents:
            raise UsageError(f'{other} {str(other_path)!r} and {option} {str(path)!r} are the '
                             'same path or one holds the other: choose two apart')


def commit_all(outputs: Iterable[StagedOutput | None]) -> None:
    """
    Move every finished output into place: the last step of a run that succeeded.

    Inside :func:`stop_on_signals`, SIGINT and SIGTERM are ignored from here on: a
    signal now would report "no output written" about outputs already in place. A
    signal that came before (its exception swallowed) is raised instead: nothing moves.
    """
    _ignore_signals()
    raise_if_stopped()
    for output in outputs:
        if output is not None:
            output.commit()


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
        self._staging = staging_folder(path, os.getpid())
        self.temporary = self._staging / path.name
        self._handed_over = False

    def __enter__(self) -> StagedOutput:
        self.discard()
        remove_stale_partials(self.path)
        try:
            self._staging.mkdir()
        except BaseException:  # a signal just after mkdir: __exit__ will not run
            self.discard()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        if not self._handed_over:
            self.discard()  # after commit() there is nothing left to discard

    def commit(self) -> None:
        """Move the finished output to its final path, replacing what ``--force`` allowed."""
        place_staged(self.temporary, self.path)

    def hand_over(self) -> str:
        """
        Leave the finished output staged; return its path, for :func:`place_staged`.

        The fleet's worker hands its bag to the driver, which places it only after its
        journal holds the bag's row: a killed driver then never leaves a placed bag that
        its journal does not know. Until then the staging folder carries this process's
        id, so a run that finds it after this process ended removes it as stale.
        """
        self._handed_over = True
        return str(self.temporary)

    def discard(self) -> None:
        """Remove the staging folder and whatever was written in it."""
        shutil.rmtree(self._staging, ignore_errors=True)


def staging_folder(path: Path, pid: int) -> Path:
    """Return the folder in which process ``pid`` stages ``path`` (:class:`StagedOutput`)."""
    return path.parent / f'.{path.name}.partial-{pid}'


def place_staged(temporary: Path, path: Path) -> None:
    """Move a :class:`StagedOutput`'s finished ``temporary`` to ``path``; remove its staging."""
    staging = temporary.parent
    if temporary.exists() or temporary.is_symlink():  # else: nothing was written, an empty plot
        old = staging.with_name(staging.name + '.old')
        replaced = path.exists() and (path.is_dir() or temporary.is_dir())
        if replaced:  # only a file replaces a file in one rename
            os.replace(path, old)
        os.replace(temporary, path)
        if replaced:
            shutil.rmtree(old) if old.is_dir() else old.unlink()
    shutil.rmtree(staging, ignore_errors=True)


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return True


def remove_stale_partials(path: Path) -> list[Path]:
    """
    Remove the staging folders of ``path`` left by killed runs; return those removed.

    A ``.NAME.partial-PID`` folder or file (or ``.old`` or a suffix after it) whose
    process no longer runs
    can only be a run killed outright: nothing will ever finish it. One of a running
    process (another run writing the same output now) is left alone. Each removal is
    said in one line on stderr.
    """
    removed: list[Path] = []
    prefix = f'.{path.name}.partial-'
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith(prefix):
            continue
        pid_text = entry.name[len(prefix):].split('.', 1)[0]  # PID, PID.old, PID.png
        if not pid_text.isdigit() or int(pid_text) == os.getpid() or _running(int(pid_text)):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)
        removed.append(entry)
        print(f'{Path(sys.argv[0]).name}: removed {str(entry)!r}, the partial output of a run '
              f'(process {pid_text}) that no longer runs', file=sys.stderr)
    return removed
