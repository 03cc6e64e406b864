"""
A normal stop under full traffic is quiet: ten SIGINT and SIGTERM stops at 1 kHz, logs read.

Each run plays a 1 kHz bag (joint_states and platform_wrench) into the monitor with the
real player, waits on /diagnostics until the monitor has solved cycles of it, and stops
the monitor with a signal while the traffic goes on. Its stderr must hold nothing above
INFO: no WARN, ERROR or FATAL line (rclpy's executor logs a callback's failure to
publish on the shut-down context as FATAL), no "Failed to publish" and no traceback.
"""

from __future__ import annotations

import signal
import subprocess

from bag_helpers import joint_state, wrench, write_bag
from helpers import installed_command, params_yaml
import numpy as np
import pytest
from ros_helpers import DEADLINE, latest_status, MonitorProcess, Probe, status_values
from ros_helpers import unique_namespace
from rps_force_monitor import Mechanism

MS = 1_000_000
# 30 s at 1 kHz: the traffic must outlast the wait for the monitor's first report, which
# on a host with both cores busy took more than the 8 s an earlier bag lasted.
CYCLES = 30_000
NOISY = ('[WARN]', '[ERROR]', '[FATAL]', 'Failed to publish', 'Traceback', 'Exception')


@pytest.fixture(scope='module')
def setup(tmp_path_factory):
    folder = tmp_path_factory.mktemp('quiet')
    params = folder / 'monitor.yaml'
    # No wrench is required: on a loaded host the best-effort inputs drop some, and the
    # refusals that would follow are WARN lines of the traffic, not of the stop.
    params.write_text(params_yaml(diagnostics_period=0.1, publish_markers=True,
                                  platform_wrench_required=False))
    mechanism = Mechanism.from_params_file(params)
    k = np.arange(CYCLES)
    lengths = mechanism.inverse_kinematics(0.4 + 0.02 * np.sin(k * 1e-3), k * 1e-3,
                                           0.05 + 0.0 * k).lengths
    messages = []
    for n in range(CYCLES):
        stamp = 10**9 + n * MS
        messages.append(('/platform_wrench', stamp, wrench(stamp, [1.0, -2.0, -40.0, 0.1,
                                                                   0.0, 0.0])))
        messages.append(('/joint_states', stamp, joint_state(stamp, lengths[n])))
    return params, write_bag(folder / 'traffic', messages, storage='mcap')


@pytest.mark.parametrize('run', range(10))
def test_a_stop_under_traffic_logs_nothing_above_info(setup, run):
    params, bag = setup
    namespace = unique_namespace(f'quiet{run}')
    process = MonitorProcess(params, namespace)
    probe = Probe(namespace)
    probe.unsubscribe_outputs()  # only /diagnostics here: the monitor has the CPU
    player = subprocess.Popen([installed_command('rps-bag-play'), str(bag), '--namespace',
                               namespace, '--clock', '0'], stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)
    try:
        def solving():
            status = latest_status(probe, ': inputs')
            return status is not None and int(status_values(status)['cycles_solved']) > 100
        assert probe.spin_until(solving, DEADLINE), latest_status(probe, ': inputs')
        assert player.poll() is None  # the traffic still flows at the stop
        process.process.send_signal(signal.SIGINT if run % 2 == 0 else signal.SIGTERM)
        code = process.process.wait(timeout=DEADLINE)
    finally:
        probe.close()
        player.kill()
        player.communicate(timeout=DEADLINE)
        _, _, err = process.stop()
    assert code == 0, err
    noisy = [line for line in err.splitlines() if any(word in line for word in NOISY)]
    assert noisy == [], err
