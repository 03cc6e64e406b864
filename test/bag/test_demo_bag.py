"""
``rps-force-demo --bag``: the simulated machine recorded, read back with rosbags, replayed.

The poses are checked against the motion the demo documents (heave 0.34 + 0.04 sin 1.3t m,
tilt 9 (1 - cos 0.8t) deg about an azimuth of 0.9t rad) through the API's forward
kinematics, and the wrench against the payload's weight; the installed replay then
solves every cycle.
"""

from __future__ import annotations

import math
import subprocess

from bag_helpers import read_bag, stamp_of
from helpers import installed_command, pip_only
import numpy as np
from rps_force_monitor import Mechanism
from rps_force_monitor.params.share import share_directory


def test_the_demo_bag_is_the_scripted_machine_and_replays_whole(tmp_path):
    bag = tmp_path / 'demo'
    demo = [installed_command('rps-force-demo'), '--bag', str(bag), '--duration', '0.5',
            '--rate', '200', '--storage', 'sqlite3']
    run = subprocess.run(demo, capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stderr
    assert f'rps-force-replay {bag} --output' in run.stdout
    topics = read_bag(bag)
    joints, wrenches = topics['/joint_states'], topics['/platform_wrench']
    assert len(joints) == len(wrenches) == 100
    mechanism = Mechanism.from_params_file(share_directory() / 'config' / 'paper_3rps.yaml')
    first = stamp_of(joints[0][1])
    for k, ((log, state), (wrench_log, wrench)) in enumerate(zip(joints, wrenches)):
        t = k / 200
        assert stamp_of(state) == log == first + k * 5_000_000 and wrench_log < log
        assert list(state.name) == ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic']
        solution = mechanism.solve(state.position)
        assert math.isclose(solution.position[2], 0.34 + 0.04 * math.sin(1.3 * t), abs_tol=1e-9)
        normal = solution.row[60:63]  # the platform z axis
        tilt = math.degrees(math.acos(normal[2]))
        assert math.isclose(tilt, 9.0 * (1 - math.cos(0.8 * t)), abs_tol=1e-7)
        force = wrench.wrench.force
        assert wrench.header.frame_id == 'base' and force.z <= -9.81 * 8.0 + 1e-9
    assert np.ptp([w.wrench.force.x for _, w in wrenches]) > 1.0  # the tool force comes and goes

    again = subprocess.run(demo, capture_output=True, text=True, timeout=120, check=False)
    assert again.returncode == 2 and 'exists already' in again.stderr, again.stderr
    named = subprocess.run([installed_command('rps-force-demo'), '--bag',
                            str(tmp_path / 'demo.mcap'), '--duration', '0.5'],
                           capture_output=True, text=True, timeout=120, check=False)
    assert named.returncode == 2 and 'a bag is a folder' in named.stderr, named.stderr
    assert not (tmp_path / 'demo.mcap').exists()  # a folder demo.mcap holding demo.mcap.mcap
    replay = subprocess.run([installed_command('rps-force-replay'), str(bag), '--output',
                             str(tmp_path / 'out'), '--quiet'], capture_output=True, text=True,
                            timeout=120, check=False)
    assert replay.returncode == 0, replay.stderr
    assert len(read_bag(tmp_path / 'out')['/actuator_forces']) == 100
    sqlite_lz4 = subprocess.run([installed_command('rps-force-demo'), '--bag',
                                 str(tmp_path / 'lz4'), '--storage', 'sqlite3',
                                 '--compression', 'lz4'],
                                capture_output=True, text=True, timeout=120, check=False)
    assert sqlite_lz4.returncode == 2 and '--storage mcap' in sqlite_lz4.stderr
    assert not (tmp_path / 'lz4').exists()


def test_the_demo_bag_is_zstd_mcap_by_default_and_lz4_or_plain_on_request(tmp_path):
    """Chunks compressed as asked, each with its CRC, read by the mcap library: one bag."""
    make_reader = pip_only('mcap.reader').make_reader
    got = {}
    for compression in (None, 'lz4', 'none'):
        bag = tmp_path / str(compression)
        chosen = [] if compression is None else ['--compression', compression]
        run = subprocess.run([installed_command('rps-force-demo'), '--bag', str(bag),
                              '--duration', '0.5', *chosen],
                             capture_output=True, text=True, timeout=120, check=False)
        assert run.returncode == 0, run.stderr
        with (bag / f'{bag.name}.mcap').open('rb') as stream:
            reader = make_reader(stream, validate_crcs=True)
            got[compression] = ([(c.topic, m.log_time, m.data)
                                 for _, c, m in reader.iter_messages()],
                                {c.compression for c in reader.get_summary().chunk_indexes})
    assert got[None][1] == {'zstd'} and got['lz4'][1] == {'lz4'} and got['none'][1] == {''}
    assert got[None][0] == got['lz4'][0] == got['none'][0] and len(got[None][0]) == 200
