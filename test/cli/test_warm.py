"""
``python -m rps_force_monitor.warm`` compiles what every command runs, as a user runs them.

In a cache folder of the test's own (``RPS_FORCE_MONITOR_CACHE``), empty: a command says
that it compiles before it does; after the warm-up, the commands docs/interfaces.md shows
(``rps-force-solve`` by lengths and by pose, ``rps-force-replay`` with its CSV, /tf and
fatigue counts and with ``--wrench-source efforts``, ``rps-force-map``,
``rps-force-identify``) add no compiled kernel to the cache and say nothing of
compiling, nor does a copy of the package installed elsewhere; one whose kernel file
changed says it compiles. The kernels' files (``*.nbi``) are counted, not the commands'
speed.
test/test_readme.py runs the README's own blocks after the warm-up in the same way.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
import shutil
import subprocess
import sys

from bag_helpers import joint_state, MS, T0, wrench, write_bag
from helpers import installed_command
import numpy as np
from rps_force_monitor import Mechanism
from rps_force_monitor.params.share import share_directory

NOTICE = 'compiling the kernels into'


def _kernels(cache: Path) -> set[Path]:
    return set(cache.rglob('*.nbi'))


def _run(command: list[str], cache: Path, cwd: Path,
         more: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, 'RPS_FORCE_MONITOR_CACHE': str(cache), **(more or {})}
    return subprocess.run(command, env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=600, check=False)


def test_after_the_warm_up_no_command_compiles(tmp_path):
    cache = tmp_path / 'cache'
    mechanism = Mechanism.from_params_file(share_directory() / 'config' / 'paper_3rps.yaml')
    t = np.arange(200) * 1e-3
    lengths = mechanism.inverse_kinematics(0.35 + 0.02 * np.sin(5 * t), t,
                                           0.1 * np.abs(np.sin(3 * t))).lengths
    messages = []
    for k, row in enumerate(lengths):
        stamp = T0 + k * MS
        messages.append(('/platform_wrench', stamp, wrench(stamp, [1.0, 2.0, -50.0, 0, 0, 0])))
        messages.append(('/joint_states', stamp + MS // 10, joint_state(stamp, row)))
    bag = write_bag(tmp_path / 'in', messages)
    efforts_bag = _efforts_bag(tmp_path / 'efforts', mechanism)
    solve = [installed_command('rps-force-solve'), '--lengths', '0.5', '0.5', '0.5',
             '--platform-wrench', '0', '0', '-50', '0', '0', '0']

    cold = _run(solve, cache, tmp_path)
    assert cold.returncode == 0, cold.stderr
    assert cold.stderr.count(NOTICE) == 1 and str(cache) in cold.stderr, cold.stderr
    assert _kernels(cache)

    warm = _run([sys.executable, '-m', 'rps_force_monitor.warm'], cache, Path('/'))
    assert warm.returncode == 0 and 'compiled kernels ready in' in warm.stderr, warm.stderr
    compiled = _kernels(cache)
    commands = [
        solve, solve[:1] + ['--pose', '0.35', '0', '5', '--json'],
        [installed_command('rps-force-replay'), str(bag), '--output', str(tmp_path / 'out'),
         '--csv', str(tmp_path / 'cycles.csv'), '--fatigue', str(tmp_path / 'fatigue.csv')],
        [installed_command('rps-force-map'), '--height', '0.3', '0.4', '2', '--tilt', '10', '2',
         '--azimuth', '3', '--wrench-box', '1', '1', '1', '0.1', '0.1', '0.1', '--output',
         str(tmp_path / 'map.npz')],
        [installed_command('rps-force-replay'), str(efforts_bag), '--output',
         str(tmp_path / 'efforts_out'), '--wrench-source', 'efforts'],
        [installed_command('rps-force-identify'), str(efforts_bag), '--output',
         str(tmp_path / 'fit.yaml')],
    ]
    for command in commands:
        run = _run(command, cache, tmp_path)
        assert run.returncode == 0, (command, run.stderr)
        assert NOTICE not in run.stderr, run.stderr
        added = _kernels(cache) - compiled
        assert not added, (Path(command[0]).name, sorted(p.name for p in added))

    # The same sources installed elsewhere (a colcon workspace beside a pip environment)
    # share the kernels: their first start is a warm one.
    import rps_force_monitor
    elsewhere = tmp_path / 'elsewhere'
    shutil.copytree(Path(rps_force_monitor.__file__).parent, elsewhere / 'rps_force_monitor',
                    ignore=shutil.ignore_patterns('__pycache__'))
    moved = {'PYTHONPATH': str(elsewhere)}
    where = _run([sys.executable, '-c', 'import rps_force_monitor as m; print(m.__file__)'],
                 cache, tmp_path, moved)
    assert where.stdout.startswith(str(elsewhere)), where.stdout + where.stderr
    replay = [installed_command('rps-force-replay'), str(bag), '--csv',
              str(tmp_path / 'cycles.csv'), '--fatigue', str(tmp_path / 'fatigue.csv'),
              '--force', '--output']
    run = _run([*replay, str(tmp_path / 'out')], cache, tmp_path, moved)
    assert run.returncode == 0 and NOTICE not in run.stderr, run.stderr
    assert _kernels(cache) == compiled
    # A kernel file changed there: its kernels compile again, in a cache that is not
    # empty, and the command says so.
    changed = elsewhere / 'rps_force_monitor' / 'monitoring' / 'rainflow.py'
    changed.write_text(changed.read_text() + '\n# changed\n')
    run = _run([*replay, str(tmp_path / 'out')], cache, tmp_path, moved)
    assert run.returncode == 0 and run.stderr.count(NOTICE) == 1, run.stderr


def _efforts_bag(path: Path, mechanism: Mechanism) -> Path:
    """Return a bag of a second of leg motion both ways, with velocities and efforts."""
    t = np.arange(1000) * 1e-3
    arg = np.outer(t, [13.0, 17.0, 21.0]) + [0.0, 1.0, 2.0]
    lengths = np.array([0.36, 0.37, 0.35]) + 0.02 * np.sin(arg)
    rates = 0.02 * np.array([13.0, 17.0, 21.0]) * np.cos(arg)
    accels = -0.02 * np.array([13.0, 17.0, 21.0]) ** 2 * np.sin(arg)
    # A 2 kg platform: the identification refuses a machine with none.
    loaded = Mechanism(dataclasses.replace(mechanism.config, platform_mass=2.0))
    forces = loaded.solve_batch(lengths, None, leg_rates=rates,
                                leg_accelerations=accels).actuator_forces
    efforts = forces + 3.0 * np.sign(rates) + 10.0 * rates + 0.5
    return write_bag(path, [
        ('/joint_states', T0 + k * MS, joint_state(T0 + k * MS, lengths[k], velocities=rates[k],
                                                   efforts=efforts[k])) for k in range(len(t))])
