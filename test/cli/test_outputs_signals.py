"""
Signals and kills: what a stopped run leaves behind.

A signal whose exception was swallowed still stops the run and writes nothing; a run
killed outright leaves a partial output that the next run removes.
"""

import os
from pathlib import Path
import signal
import subprocess
import time

from helpers import installed_command
import pytest

from rps_force_monitor.cli.outputs import (
    commit_all, raise_if_stopped, StagedOutput, stop_on_signals, Terminated)


def _swallowed_sigterm() -> None:
    # What C code calling back into Python can do (NumPy looking up an attribute of an
    # IntEnum member did, under load): the handler's exception goes nowhere.
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):  # the handler runs at the next bytecode boundaries
            pass
    except Terminated:
        pass
    else:
        pytest.fail('the handler did not raise')


def test_commit_after_a_swallowed_signal_raises_and_moves_nothing(tmp_path):
    target = tmp_path / 'out.txt'
    with pytest.raises(Terminated) as caught:
        with stop_on_signals():
            with StagedOutput(target) as staged:
                staged.temporary.write_text('finished')
                _swallowed_sigterm()
                commit_all([staged])
    assert caught.value.exit_status == 143
    assert list(tmp_path.iterdir()) == []


def test_a_check_between_steps_raises_a_swallowed_signal():
    with pytest.raises(Terminated):
        with stop_on_signals():
            raise_if_stopped()  # nothing yet
            _swallowed_sigterm()
            raise_if_stopped()
            pytest.fail('went on after the signal')


def test_a_block_that_ends_after_a_swallowed_signal_raises_it_on_the_way_out():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Terminated):
        with stop_on_signals():
            _swallowed_sigterm()
    with stop_on_signals():  # the next block starts clean, and the handlers are back
        raise_if_stopped()
    assert signal.getsignal(signal.SIGTERM) == before


def test_a_killed_replays_partial_output_is_removed_by_the_next_run(tmp_path):
    """SIGKILL mid-run leaves .OUT.partial-PID; the same command removes it and says so."""
    bag = tmp_path / 'demo'
    subprocess.run([installed_command('rps-force-demo'), '--bag', str(bag), '--duration', '30'],
                   check=True, capture_output=True, timeout=300)
    command = [installed_command('rps-force-replay'), str(bag), '--output', str(tmp_path / 'out'),
               '--quiet']
    first = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    partial = tmp_path / f'.out.partial-{first.pid}'
    deadline = time.monotonic() + 120
    while not partial.exists() and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)  # polling for the condition itself, with a deadline
    first.kill()
    first.wait(timeout=60)
    assert partial.is_dir(), 'the replay ended before its staging folder was seen'
    assert not (tmp_path / 'out').exists()
    # A partial of a process that runs (this one) is another run's: left alone.
    live = tmp_path / f'.out.partial-{os.getpid()}'
    live.mkdir()
    second = subprocess.run(command, capture_output=True, text=True, timeout=600, check=False)
    assert second.returncode == 0, second.stderr
    assert second.stderr.splitlines() == [
        f'rps-force-replay: removed {str(partial)!r}, the partial output of a run (process '
        f'{first.pid}) that no longer runs'], second.stderr
    assert not partial.exists() and live.is_dir()
    assert (tmp_path / 'out' / 'metadata.yaml').is_file()
    assert sorted(p.name for p in Path(tmp_path).iterdir()) == sorted(
        ['demo', 'out', live.name])
