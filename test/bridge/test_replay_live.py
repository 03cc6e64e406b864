"""
A bag played into the live node and recorded equals the offline replay of the same bag.

With the inertia terms on (both differentiate the leg lengths the same way), a wrench
bias and the wrench filter (both condition the readings the same way), and ratings
that the loads cross, so that ``overload`` changes during the run.

Four processes, as a user would run them: ``rps-force-monitor``, ``rps-bag-record``,
``rps-bag-play`` (with the bag's timing and /clock) and, offline,
``rps-force-replay``. DDS stays on this host (conftest.py).
"""

from __future__ import annotations

import signal
import subprocess
import time

from bag_helpers import joint_state, output_values, read_bag, stamp_of, wrench, write_bag
from helpers import installed_command, params_yaml
import numpy as np
from ros_helpers import MonitorProcess, unique_namespace
from rps_force_monitor import Mechanism

MS = 1_000_000
PARAMS = params_yaml(platform_mass=1.5, link_t_mass=[0.4],
                     platform_inertia=[0.04, 0.0, 0.0, 0.04, 0.0, 0.07], inertia_enabled=True,
                     wrench_timeout=0.02, diagnostics_period=0.5,
                     wrench_bias=[1.0, -2.0, 3.0, 0.1, 0.0, -0.1], wrench_bias_frame='base',
                     wrench_filter_time_constant=0.01, actuator_force_rating=40.0,
                     revolute_moment_rating=6.0)


def test_live_node_and_offline_replay_agree(tmp_path):
    params = tmp_path / 'params.yaml'
    params.write_text(PARAMS)
    mechanism = Mechanism.from_params_file(params)
    n, namespace = 300, unique_namespace('live')
    t = np.arange(n) * 5e-3
    poses = mechanism.inverse_kinematics(0.34 + 0.04 * np.sin(2 * t), 1.5 * t,
                                         0.15 * np.abs(np.sin(3 * t)))
    rng = np.random.default_rng(8)
    messages = []
    for k in range(n):  # 200 Hz; each wrench 1 ms ahead of its joint_states
        stamp = 7 * 10**12 + k * 5 * MS
        messages.append((f'{namespace}/platform_wrench', stamp - MS,
                         wrench(stamp - MS, rng.normal(0, [10, 10, 30, 1, 1, 1]))))
        positions = [np.nan, 0.3, 0.3] if k == 100 else poses.lengths[k]
        messages.append((f'{namespace}/joint_states', stamp, joint_state(stamp, positions)))
    source = write_bag(tmp_path / 'in', messages, types={
        f'{namespace}/joint_states': 'sensor_msgs/msg/JointState',
        f'{namespace}/platform_wrench': 'geometry_msgs/msg/WrenchStamped'})

    monitor = MonitorProcess(params, namespace)
    recorder = subprocess.Popen([installed_command('rps-bag-record'), str(tmp_path / 'live'),
                                 '--namespace', namespace], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    try:
        assert recorder.stdout.readline().startswith('rps-bag-record: recording')
        play = subprocess.run([installed_command('rps-bag-play'), str(source)],
                              capture_output=True, text=True, timeout=120, check=False)
        assert play.returncode == 0, play.stderr
        assert f'published {2 * n} messages' in play.stdout
        time.sleep(1.0)
    finally:
        recorder.send_signal(signal.SIGINT)
        recorder.communicate(timeout=30)
        code, _, err = monitor.stop()
    assert recorder.returncode == 0 and code == 0, err

    offline = subprocess.run([installed_command('rps-force-replay'), str(source), '--output',
                              str(tmp_path / 'offline'), '--params-file', str(params),
                              '--joint-states-topic', f'{namespace}/joint_states',
                              '--platform-wrench-topic', f'{namespace}/platform_wrench',
                              '--namespace', namespace, '--quiet'],
                             capture_output=True, text=True, timeout=120, check=False)
    assert offline.returncode == 3, offline.stderr  # the NaN cycle is refused
    live_topics, offline_topics = read_bag(tmp_path / 'live'), read_bag(tmp_path / 'offline')
    for topic in [f'{namespace}/actuator_forces', f'{namespace}/platform_pose'] + [
            f'{namespace}/reactions/limb{i}_{j}' for i in (1, 2, 3)
            for j in ('revolute', 'prismatic', 'spherical')]:
        live = [m for _, m in live_topics[topic]]
        replayed = [m for _, m in offline_topics[topic]]
        stamps = [stamp_of(m) for m in live]
        # The same cycles, in order, each once: nothing lost, nothing duplicated.
        assert stamps == [stamp_of(m) for m in replayed], topic
        assert len(stamps) == len(set(stamps)) == n - 1
        for a, b in zip(live, replayed):
            np.testing.assert_allclose(output_values(a), output_values(b), rtol=0, atol=1e-9,
                                       err_msg=topic)

    # The load summary of every solved cycle, in order (no header to match stamps by).
    for topic in ('overload', 'peak_load_fraction'):
        live = [m.data for _, m in live_topics[f'{namespace}/{topic}']]
        replayed = [m.data for _, m in offline_topics[f'{namespace}/{topic}']]
        assert len(live) == len(replayed) == n - 1, topic
        np.testing.assert_allclose(np.asarray(live, dtype=float),
                                   np.asarray(replayed, dtype=float), rtol=0, atol=1e-9,
                                   err_msg=topic)
    overloads = [m.data for _, m in live_topics[f'{namespace}/overload']]
    assert any(overloads) and not all(overloads)  # the ratings are crossed both ways
