"""
The task of one bag: replay it, stage its output bag, return its row.

The same function runs in a local worker process and in a Ray task, so that both give
the same row. It never raises for a bad bag: whatever goes wrong is the row's
``status`` ``error`` with a one-line ``error``. Only a stop (SIGINT, SIGTERM) or the
worker's death ends it otherwise.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
from pathlib import Path
import re
import shutil
import signal
import threading
import time
from types import FrameType
from typing import Any

from rps_force_monitor.cli.outputs import (
    absorb_signal, place_staged, StagedOutput, Terminated)
from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.fleet.table import Row, seconds, STATUS_ERROR, summary_columns
from rps_force_monitor.monitoring.fatigue import DEFAULT_EXPONENTS

__all__ = ['BagTask', 'FleetOptions', 'place_output', 'run_bag', 'single_threaded', 'STAGED',
           'worker_init']


@dataclasses.dataclass(frozen=True)
class FleetOptions:
    """What every bag of a run is replayed with: the replay's parameters and options."""

    params: dict[str, Any]
    joint_topic: str = '/joint_states'
    wrench_topic: str = '/platform_wrench'
    storage: str | None = None
    compression: str | None = None  # None: each output's default (bag.storage)
    namespace: str | None = None  # None: each bag's own (its topics'), '' the root
    machine_from: str | None = None
    summaries_only: bool = False
    # The Wöhler exponents of the damage sums: --wohler-exponents', then the S-N curves'.
    wohler_exponents: tuple[float, ...] = DEFAULT_EXPONENTS

    def digest(self) -> str:
        """Return a hash of everything that changes a row: a rerun with another replays."""
        from rps_force_monitor import __file__ as package_file
        try:
            from importlib.metadata import version
            package = version('rps_force_monitor')
        except Exception:  # noqa: B902 (an uninstalled tree: its location stands in)
            package = package_file
        text = json.dumps({**dataclasses.asdict(self), 'package': package},
                          sort_keys=True, default=repr)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class BagTask:
    """One bag to replay: where it is, what it is on disk, where its output goes."""

    bag: str
    output: str | None  # None: no output bag (--summaries-only)
    size_bytes: int
    mtime_ns: int
    options: FleetOptions
    options_hash: str


# The row's key of its output bag, still staged: the driver places it after journaling
# the row (place_output). It is no column, so the journal never holds it.
STAGED = 'staged'
_STOPPING = False
# The staging folders this worker handed to its driver, perhaps not yet placed: a worker
# whose driver died removes those still there (the driver never placed them).
_HANDED_OVER: list[Path] = []


def worker_init() -> None:
    """Prepare a local worker process: one kernel thread, a signal stops the task cleanly."""
    single_threaded()

    def stop(signum: int, frame: FrameType | None) -> None:
        global _STOPPING
        _STOPPING = True
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, absorb_signal)
        raise Terminated(signum)

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, stop)
    _watch_driver()


# How often a worker checks that its driver lives, and how long it gives its task's
# clean-up (the staged output discarded) before it exits regardless.
_WATCH_PERIOD_S, _CLEAN_UP_S = 0.2, 2.0


def _watch_driver() -> None:
    """
    End this worker soon after its driver dies, however it died (SIGKILL too).

    A spawned worker whose driver is gone is re-parented; left alone it would replay on,
    place bags the journal never hears of, and hang writing its result to a pipe no one
    reads. A thread notices the new parent, removes the bags it handed over that the
    driver never placed, stops the task as a signal does (its staged output is
    discarded) and ends the process within :data:`_CLEAN_UP_S`.
    """
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(_WATCH_PERIOD_S)
        for folder in list(_HANDED_OVER):
            shutil.rmtree(folder, ignore_errors=True)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(_CLEAN_UP_S)
        os._exit(128 + signal.SIGTERM)

    threading.Thread(target=watch, name='watch-driver', daemon=True).start()


def single_threaded() -> None:
    """Run the batch solve on one thread: the workers share the cores, not each task."""
    import numba
    numba.set_num_threads(1)


def run_bag(task: BagTask) -> Row:
    """Replay one bag; return its row (status ``error`` and the reason when it fails)."""
    if _STOPPING:
        raise Terminated(signal.SIGTERM)
    single_threaded()
    started = time.monotonic()
    options = task.options
    row: Row = {'bag': task.bag, 'machine': _machine_from_path(task.bag, options.machine_from),
                'output': '', 'size_bytes': task.size_bytes, 'mtime_ns': task.mtime_ns,
                'options_hash': task.options_hash}
    try:
        row.update(_replay(task, row))
    except (RpsForceMonitorError, OSError) as err:  # BagError, ConfigError among them
        row.update(status=STATUS_ERROR, error=_one_line(err))
    except Exception as err:  # noqa: B902 (a fault stays the bag's: the others go on)
        reason = f'unexpected {type(err).__name__}: {_one_line(err)}'
        row.update(status=STATUS_ERROR, error=reason)
    row['replay_s'] = time.monotonic() - started
    return row


def _replay(task: BagTask, row: Row) -> Row:
    from rps_force_monitor.bag.replay import replay

    options = task.options
    path = Path(task.bag)
    topics, start, end = _probe(path)
    joint_topic, wrench_topic, namespace = _topics(topics, options)
    if not row['machine']:
        row['machine'] = namespace.strip('/') or path.parent.name
    if start is not None:
        row['start_s'] = seconds(start)
        row['end_s'] = seconds(end) if end is not None else None
    arguments: dict[str, Any] = {
        'params': options.params, 'joint_topic': joint_topic, 'wrench_topic': wrench_topic,
        'storage': options.storage, 'compression': options.compression,
        'wohler_exponents': options.wohler_exponents,
        'namespace': namespace if options.namespace is None else options.namespace}
    if task.output is None:
        summary = replay(path, None, **arguments)
        return summary_columns(summary)
    output = Path(task.output)
    output.parent.mkdir(parents=True, exist_ok=True)
    try:
        with StagedOutput(output) as staged:
            summary = replay(path, staged.temporary, **arguments)
            _HANDED_OVER[:] = [folder for folder in _HANDED_OVER if folder.exists()]
            handed = staged.hand_over()
            _HANDED_OVER.append(Path(handed).parent)
            return {**summary_columns(summary), 'output': task.output, STAGED: handed}
    except BaseException:
        with contextlib.suppress(OSError):  # the folder made for it, when it stays empty
            output.parent.rmdir()
        raise


def place_output(row: Row) -> Row:
    """
    Place a journaled row's output bag, staged by its worker; return the row as it stands.

    A bag that cannot be moved into place makes the row an error, to be journaled again.
    """
    staged = row.pop(STAGED, None)
    if staged is None:
        return row
    try:
        place_staged(Path(staged), Path(str(row['output'])))
    except OSError as err:
        return {**row, 'status': STATUS_ERROR, 'output': '',
                'error': f'its output bag could not be placed: {_one_line(err)}'}
    return row


def _probe(path: Path) -> tuple[dict[str, set[str]], int | None, int | None]:
    """Return the bag's topics and types, its first and last log time; empty if unreadable."""
    from rps_force_monitor.bag.salvage import salvaged_reader
    from rosbags.rosbag2 import Reader

    try:
        with Reader(path) as reader:
            return _probed(reader)
    except Exception:  # noqa: B902 (rosbags raises its own kinds for bad metadata too)
        salvaged = salvaged_reader(path)  # an unfinished bag: its intact part
        if salvaged is None:
            return {}, None, None  # the replay says why, in its own words
        try:
            return _probed(salvaged)
        finally:
            salvaged.close()


def _probed(reader: Any) -> tuple[dict[str, set[str]], int | None, int | None]:
    topics: dict[str, set[str]] = {}
    for connection in reader.connections:
        topics.setdefault(connection.topic, set()).add(connection.msgtype)
    if not reader.message_count:
        return topics, None, None
    return topics, int(reader.start_time), int(reader.end_time) - 1


def _topics(topics: dict[str, set[str]], options: FleetOptions) -> tuple[str, str, str]:
    """
    Return the joint states' and platform wrench's topics of this bag, and its namespace.

    The topics given are used when the bag has the joint states' one. Otherwise, when
    exactly one topic of the bag ends in its name (``/robot1/joint_states`` for
    ``/joint_states``), that one is used and its namespace is the bag's: the platform
    wrench's topic is taken in it too. Else the given topics (the replay says what is
    missing).
    """
    joint, wrench = options.joint_topic, options.wrench_topic
    given_ns = joint.rpartition('/')[0]
    if joint in topics or not topics:
        return joint, wrench, given_ns
    tail = '/' + joint.rpartition('/')[2]
    candidates = [t for t in topics if t.endswith(tail)]
    if len(candidates) != 1:
        return joint, wrench, given_ns
    namespace = candidates[0][:-len(tail)]
    wrench_name = wrench.rpartition('/')[2]
    return candidates[0], f'{namespace}/{wrench_name}', namespace


def _machine_from_path(bag: str, pattern: str | None) -> str:
    """Return the machine that ``--machine-from`` finds in the bag's path ('' if none)."""
    if pattern is None:
        return ''
    found = re.search(pattern, bag)
    if found is None:
        return ''
    if 'machine' in found.groupdict():
        return found.group('machine') or ''
    return (found.group(1) if found.re.groups else found.group(0)) or ''


def _one_line(err: BaseException) -> str:
    return ' '.join(str(err).split()) or type(err).__name__
