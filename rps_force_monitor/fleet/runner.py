"""
The executors of a fleet run: local worker processes or Ray tasks, one task per bag.

Both run :func:`~rps_force_monitor.fleet.task.run_bag` and hand each finished row to
``on_row`` in the calling process, as it finishes, in the order they finish. Local
workers are spawned (never forked: a forked Numba or rosbags state is not safe) with
``NUMBA_NUM_THREADS=1`` in their environment, so that N workers run N kernel threads.
Ray tasks ask for one CPU each and run with the same environment variable (the job's
``runtime_env``) and :func:`~rps_force_monitor.fleet.task.single_threaded`.

A :class:`~rps_force_monitor.cli.outputs.Terminated` (SIGINT, SIGTERM) in the caller
stops the workers (each discards the output bag it was writing), and is raised again
once they have stopped; the rows handed over before are kept by the caller.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import concurrent.futures as cf
import contextlib
import logging
import math
import multiprocessing
import os
from pathlib import Path
import shutil
import signal
import time
from typing import Any, IO

from rps_force_monitor.cli.outputs import staging_folder, Terminated
from rps_force_monitor.cli.progress import duration
from rps_force_monitor.fleet.table import Row, STATUS_ERROR
from rps_force_monitor.fleet.task import BagTask, run_bag, STAGED, worker_init

__all__ = ['Progress', 'run_local', 'run_ray']

OnRow = Callable[[Row], None]
_POLL_S = 0.5


def _error_row(task: BagTask, reason: str) -> Row:
    return {'bag': task.bag, 'machine': '', 'status': STATUS_ERROR, 'error': reason,
            'output': '', 'size_bytes': task.size_bytes, 'mtime_ns': task.mtime_ns,
            'options_hash': task.options_hash}


def run_local(tasks: Sequence[BagTask], jobs: int, on_row: OnRow,
              on_idle: Callable[[], None] = lambda: None) -> None:
    """Run the tasks on ``jobs`` spawned worker processes."""
    if not tasks:
        return
    os.environ['NUMBA_NUM_THREADS'] = '1'  # the spawned workers inherit it
    pool = cf.ProcessPoolExecutor(max_workers=max(1, min(jobs, len(tasks))),
                                  mp_context=multiprocessing.get_context('spawn'),
                                  initializer=worker_init)
    pending: dict[cf.Future[Row], BagTask] = {}
    retried: set[str] = set()
    try:
        pending = {pool.submit(run_bag, task): task for task in tasks}
        while pending:
            done, _ = cf.wait(pending, timeout=_POLL_S, return_when=cf.FIRST_COMPLETED)
            broken: list[BagTask] = []
            for future in done:
                task = pending.pop(future)
                try:
                    on_row(future.result())
                except cf.process.BrokenProcessPool:
                    broken.append(task)
            on_idle()
            if broken:  # a worker died (killed, out of memory): every bag in flight fails
                pool.shutdown(wait=True, cancel_futures=True)
                rest = broken + [pending.pop(f) for f in list(pending)]
                pool = cf.ProcessPoolExecutor(max_workers=max(1, min(jobs, len(rest))),
                                              mp_context=multiprocessing.get_context('spawn'),
                                              initializer=worker_init)
                for task in rest:
                    if task.bag in retried:  # died twice: this bag is the cause
                        on_row(_error_row(task, 'the worker process replaying it died'))
                        continue
                    if task in broken:
                        retried.add(task.bag)
                    pending[pool.submit(run_bag, task)] = task
    except Terminated:
        _stop_pool(pool, tasks)
        raise
    pool.shutdown(wait=True)


def _stop_pool(pool: cf.ProcessPoolExecutor, tasks: Sequence[BagTask]) -> None:
    """
    Stop the workers: each discards its unfinished output; wait for them to end.

    A bag a worker finished just before the stop, handed over but never placed (its row
    still in the pipe), is removed too once its worker has ended: nothing will place it.
    """
    processes = dict(getattr(pool, '_processes', None) or {})
    for process in processes.values():
        if process.is_alive() and process.pid is not None:
            try:
                os.kill(process.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    pool.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + 30
    for process in processes.values():
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join()
    for task in tasks:
        if task.output is not None:
            for pid in processes:
                shutil.rmtree(staging_folder(Path(task.output), pid), ignore_errors=True)


def run_ray(tasks: Sequence[BagTask], address: str, on_row: OnRow,
            on_idle: Callable[[], None] = lambda: None) -> None:
    """
    Run the tasks on Ray: one remote task per bag, one CPU each.

    ``address`` ``auto``: ``ray.init()`` (a cluster this machine is part of, else a new
    local one); otherwise the cluster at that address. When Ray is initialised already
    (by a caller), that connection is used and left open. With no task, Ray is not even
    imported: a rerun with every bag done pays nothing for it.
    """
    if not tasks:
        return
    try:
        import ray
    except ImportError as err:
        raise ImportError("--ray needs Ray: pip install 'ray[default]' (the fleet extra has it)"
                          ) from err
    started = False
    if not ray.is_initialized():
        ray.init(address=None if address == 'auto' else address,
                 runtime_env={'env_vars': {'NUMBA_NUM_THREADS': '1'}},
                 log_to_driver=False, logging_level=logging.WARNING)
        started = True
    remote = ray.remote(num_cpus=1, max_retries=1)(run_bag)
    pending: dict[Any, BagTask] = {}
    try:
        pending = {remote.remote(task): task for task in tasks}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=len(pending), timeout=_POLL_S,
                               fetch_local=True)
            for ref in done:
                task = pending.pop(ref)
                try:
                    row = ray.get(ref)
                except ray.exceptions.RayError as err:  # the worker or its node died
                    row = _error_row(task, 'the Ray task replaying it failed: '
                                     + ' '.join(str(err).split())[:300])
                on_row(row)
            on_idle()
    except Terminated:
        for ref in pending:  # not forced: each task discards the output it was writing
            ray.cancel(ref)
        done, _ = ray.wait(list(pending), num_returns=len(pending), timeout=30)
        for ref in done:  # finished before the stop, handed over, never to be placed
            with contextlib.suppress(Exception):  # cancelled, or its worker died
                staged = ray.get(ref, timeout=0).get(STAGED)
                if staged:
                    shutil.rmtree(Path(staged).parent, ignore_errors=True)
        raise
    finally:
        if started:
            ray.shutdown()


class Progress:
    """Bags done of all, cycles per second, the time left: a bar on a terminal, else lines."""

    def __init__(self, bags: int, size_bytes: int, stream: IO[str] | None) -> None:
        self.bags, self.size = max(bags, 1), max(size_bytes, 1)
        self.stream = stream
        self.tty = stream is not None and stream.isatty()
        self.done = self.done_bytes = self.cycles = 0
        self.start = time.monotonic()
        self.quarter = 0
        self.drawn = False

    def add(self, row: Row) -> None:
        """Count a finished bag."""
        self.done += 1
        self.done_bytes += int(row.get('size_bytes') or 0)
        self.cycles += int(row.get('cycles') or 0)
        self.show()

    def rate(self) -> float:
        """Return the cycles per second so far."""
        return self.cycles / max(time.monotonic() - self.start, 1e-9)

    def show(self) -> None:
        """Draw the bar, or write a line when another quarter of the bags is done."""
        if self.stream is None:
            return
        elapsed = max(time.monotonic() - self.start, 1e-9)
        left = (elapsed * (self.size - self.done_bytes) / self.done_bytes
                if self.done_bytes else math.inf)  # by bytes: bags differ in length
        text = (f'{self.done:,}/{self.bags:,} bags, {self.rate():,.0f} cycles/s, '
                f'{duration(left)} left')
        if self.tty:
            bar = '#' * int(30 * self.done / self.bags)
            self.stream.write(f'\rfleet [{bar:30s}] {text} ')
            self.stream.flush()
            self.drawn = True
        elif 4 * self.done // self.bags > self.quarter:
            self.quarter = 4 * self.done // self.bags
            self.stream.write(f'fleet: {text}\n')
            self.stream.flush()

    def close(self) -> None:
        """End the bar's line."""
        if self.tty and self.drawn and self.stream is not None:
            self.stream.write('\n')
            self.stream.flush()
