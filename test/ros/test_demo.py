"""The built-in demo, run as the README runs it: monitor and simulated 3-RPS over DDS."""

from __future__ import annotations

import re
import subprocess

from helpers import installed_command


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
