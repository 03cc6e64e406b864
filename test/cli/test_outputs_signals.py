"""A signal whose exception was swallowed still stops the run and writes nothing."""

import os
import signal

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
