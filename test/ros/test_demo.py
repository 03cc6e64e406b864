"""The built-in demo, run as the README runs it: monitor and simulated 3-RPS over DDS."""

from __future__ import annotations

import os
from pathlib import Path
import re
import signal
import subprocess
import time

from helpers import installed_command
import pytest


def test_demo_shows_live_forces_and_a_summary():
    run = subprocess.run([installed_command('rps-force-demo'), '--duration', '2.5'],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    out = run.stdout
    live = [line for line in out.splitlines() if re.match(r'^\s+\d+\.\d\d\s+-?\d', line)]
    assert len(live) >= 3, out
    for line in live:
        forces = [float(x) for x in line.split()[1:4]]
        assert all(5.0 < f < 150.0 for f in forces), line  # 8 kg payload shared by three legs
        assert '%' in line  # the most loaded joints, as fractions of their ratings
    sent, received, missing = map(int, re.search(
        r'cycles sent (\d+), solved and received (\d+), missing (\d+)', out).groups())
    assert sent == 500 and received == sent and missing == 0, out  # 2.5 s at 200 Hz
    assert 'most loaded joints (peak, % of rating)' in out


def _children(pid):
    return [int(x) for x in Path(f'/proc/{pid}/task/{pid}/children').read_text().split()]


def _alive(pid):
    try:
        return Path(f'/proc/{pid}/stat').read_text().split()[2] != 'Z'
    except FileNotFoundError:
        return False


@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGKILL])
def test_the_monitor_ends_with_the_demo_however_the_demo_is_stopped(signum):
    demo = subprocess.Popen([installed_command('rps-force-demo'), '--duration', '30'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in demo.stdout:  # the live table's header: the monitor is up
            if line.startswith(' t (s)'):
                break
        monitors = _children(demo.pid)
        assert monitors, 'the demo started no monitor'
        demo.send_signal(signum)
        demo.wait(timeout=60)
        deadline = time.monotonic() + 60.0
        while any(map(_alive, monitors)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(map(_alive, monitors)), f'monitor {monitors} outlived the demo'
    finally:
        demo.kill()
        demo.wait()
        for pid in _children(demo.pid) if _alive(demo.pid) else ():
            os.kill(pid, signal.SIGKILL)
