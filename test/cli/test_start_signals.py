"""
SIGINT and SIGTERM at any instant of every command, from its first instruction.

Each installed command runs as a user runs it, on inputs that keep it busy for a few
seconds, and gets a signal 0.05, 0.2, 0.5, 1 and 2 s after its start (the two signals
alternating from delay to delay and from command to command; the commands of one delay
run at once, as on a busy host): while Python
imports NumPy and rosbags, while the kernels load from their cache, and while it works.
Its start is its first instruction, the entry point's: the test waits for the process
to catch SIGTERM (/proc's SigCgt), which only the entry point makes it do. Before that
the interpreter is still starting (60 ms on a loaded host), and no program can answer.
It must end with the shell's status for the signal (or 0, had it finished), with no
traceback and no "Exception ignored" line, and leave no output behind it had not
finished, nor any staging folder. The instants are the test's input, not a wait: every
outcome they can give is one the command must handle.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import time

from helpers import installed_command
import pytest
from rps_force_monitor.params.share import share_directory

pytestmark = pytest.mark.skipif(not Path('/proc/self/status').exists(),
                                reason='needs /proc to see when a command starts')

DELAYS = (0.05, 0.2, 0.5, 1.0, 2.0)


def _catches_sigterm(pid: int) -> bool:
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return True  # gone: the command ended, as the assertions will say
    caught = next(line for line in status.splitlines() if line.startswith('SigCgt:'))
    return bool(int(caught.split()[1], 16) >> (signal.SIGTERM - 1) & 1)


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Write a 30-s demo bag (the replay's, the fleet's, the player's) and an exciting one."""
    root = tmp_path_factory.mktemp('signals')
    demo, excite = root / 'demo', root / 'excite'
    for args in (['--bag', str(demo), '--duration', '30'],
                 ['--bag', str(excite), '--excite', '--duration', '20']):
        subprocess.run([installed_command('rps-force-demo'), *args], check=True,
                       capture_output=True, timeout=600)
    return demo, excite


def _commands(demo: Path, excite: Path, out: Path) -> dict[str, tuple[list[str], Path | None]]:
    """Each command's arguments, and the output it must not leave half done."""
    return {
        'rps-force-replay': ([str(demo), '--output', str(out / 'replayed'), '--quiet'],
                             out / 'replayed'),
        'rps-force-fleet': ([str(demo), '--output', str(out / 'fleet'), '--jobs', '1'], None),
        'rps-force-map': (['--output', str(out / 'map.npz'), '--quiet', '--height', '0.3',
                           '0.4', '40', '--tilt', '20', '20', '--azimuth', '36'],
                          out / 'map.npz'),
        'rps-force-solve': (['--lengths', '0.364', '0.37', '0.36'], None),
        'rps-force-identify': ([str(excite), '--output', str(out / 'fit.yaml'), '--quiet'],
                               out / 'fit.yaml'),
        'rps-force-demo': (['--bag', str(out / 'bag'), '--duration', '300'], out / 'bag'),
        'rps-bag-play': ([str(demo), '--wait-for-subscribers', '30'], None),
        # SIGINT is its normal stop; with no monitor about it records nothing (exit 1).
        'rps-bag-record': ([str(out / 'recorded')], None),
        'rps-force-monitor': (['--ros-args', '--params-file',
                               str(share_directory() / 'config' / 'paper_3rps.yaml'), '-r',
                               f'__ns:=/signals_{os.getpid()}'], None),
    }


NAMES = list(_commands(Path(), Path(), Path()))


@pytest.mark.parametrize('delay', DELAYS)
def test_a_signal_at_any_instant_ends_every_command_cleanly(bags, tmp_path, delay):
    """All the commands at once, each signalled ``delay`` after its own start."""
    k = DELAYS.index(delay)
    runs = []
    for name in NAMES:
        out = tmp_path / name
        out.mkdir()
        args, output = _commands(*bags, out)[name]
        signum = (signal.SIGINT, signal.SIGTERM)[(k + NAMES.index(name)) % 2]
        process = subprocess.Popen([installed_command(name), *args], cwd=out,
                                   stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE, text=True)
        runs.append((name, out, output, signum, process))
    started: dict[str, float] = {}
    signalled: set[str] = set()
    deadline = time.monotonic() + 120
    while len(signalled) < len(runs) and time.monotonic() < deadline:
        now = time.monotonic()
        for name, _, _, signum, process in runs:
            if name not in started and _catches_sigterm(process.pid):
                started[name] = now
            if name in started and name not in signalled and now >= started[name] + delay:
                process.send_signal(signum)  # the instant is the input (module docstring)
                signalled.add(name)
        time.sleep(0.001)
    for name, out, output, signum, process in runs:
        try:
            _, stderr = process.communicate(timeout=120)
        finally:
            process.kill()
        where = f'{name} {signal.Signals(signum).name} at {delay} s'
        assert name in signalled, (where, 'never started')
        allowed = {0, 128 + signum}
        if name == 'rps-bag-record' and 'recorded no message' in stderr:
            allowed.add(1)  # its one line: nothing to keep
        assert process.returncode in allowed, (where, process.returncode, stderr)
        assert 'Traceback' not in stderr and 'Exception ignored' not in stderr, (where, stderr)
        if process.returncode != 0 and output is not None:
            assert not output.exists(), (where, 'a half-done output', stderr)
        left = [p.name for p in out.iterdir() if '.partial-' in p.name]
        assert not left, (where, left)
