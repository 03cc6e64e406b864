"""
The actuators' stroke, ``leg_length_range``: a length outside it is refused as beyond_stroke.

Each leg is two links, s from A_i and t from a_i, that must overlap to be connected,
so by default no leg is longer than l_s + l_t. Lengths beyond it may still close a
platform triangle (``--lengths 5 5 5`` does): they are refused by the API, single
and batch, by the solve command, by the live node and by the replay, and counted.
"""

from __future__ import annotations

import dataclasses
import subprocess

from bag_helpers import joint_state, read_bag, stamp_of, wrench, write_bag
from helpers import installed_command, params_yaml
import numpy as np
import pytest
from ros_helpers import latest_status, MonitorProcess, Probe, status_values, unique_namespace
from rps_force_monitor import Mechanism, MechanismConfig, SampleStatus
from rps_force_monitor.core.kinematics import forward_kinematics_single
from rps_force_monitor.errors import BeyondStrokeError, KinematicsError

SECOND = 1_000_000_000
MS = 1_000_000
PARAMS = params_yaml(platform_mass=2.0, diagnostics_period=0.2)
LOAD = [1.0, -2.0, -40.0, 0.1, 0.0, 0.2]


@pytest.fixture()
def params_file(tmp_path):
    path = tmp_path / 'stroke.yaml'
    path.write_text(PARAMS)
    return path


@pytest.fixture()
def mechanism(params_file):
    return Mechanism.from_params_file(params_file)


def _beyond(mechanism):
    """Leg lengths of a real pose (the triangle closes) just beyond l_s + l_t = 0.55 m."""
    lengths = mechanism.inverse_kinematics(0.56, 0.0, 0.0).lengths[0]
    assert lengths.min() > 0.55
    forward_kinematics_single(mechanism.geometry, lengths)  # closes: no exception
    return lengths


def _good(mechanism):
    return mechanism.inverse_kinematics(0.4, 0.3, 0.1).lengths[0]


def test_default_stroke_is_the_overlap_of_the_links(mechanism):
    assert mechanism.config.leg_length_range == (0.0, 0.55)
    shorter = MechanismConfig(base_radius=0.4, platform_radius=0.3, link_s_length=0.2,
                              link_t_length=0.25, leg_length_range=(0.1, 0.4))
    assert shorter.leg_length_range == (0.1, 0.4)


def test_solve_refuses_lengths_beyond_the_stroke(mechanism):
    beyond = _beyond(mechanism)
    with pytest.raises(BeyondStrokeError, match=r'leg 1 at 0\.56\d* m is outside '
                                                r'leg_length_range \[0, 0\.55\] m') as info:
        mechanism.solve(beyond, LOAD)
    assert isinstance(info.value, KinematicsError)
    # At l_s + l_t exactly the leg is still connected.
    edge = mechanism.inverse_kinematics(np.sqrt(0.55 ** 2 - 0.1 ** 2), 0.0, 0.0).lengths[0]
    assert mechanism.solve(edge).residual < 1e-10
    # The solver goes on: the next good cycle is solved as if the refused one never was.
    good = mechanism.solve(_good(mechanism), LOAD)
    fresh = Mechanism(mechanism.config).solve(_good(mechanism), LOAD)
    np.testing.assert_allclose(good.actuator_forces, fresh.actuator_forces, rtol=0, atol=1e-12)
    # A longer stroke admits them, a minimum refuses short ones.
    longer = Mechanism(dataclasses.replace(mechanism.config, leg_length_range=(0.3, 0.7)))
    assert longer.solve(beyond, LOAD).residual < 1e-10
    with pytest.raises(BeyondStrokeError, match=r'outside leg_length_range \[0\.3, 0\.7\] m'):
        longer.solve(mechanism.inverse_kinematics(0.25, 0.0, 0.0).lengths[0])


def test_batch_marks_beyond_stroke_samples(mechanism):
    beyond, good = _beyond(mechanism), _good(mechanism)
    batch = mechanism.solve_batch([good, beyond, (0.1, 0.5, 0.5), (5.0, 5.0, 5.0), good,
                                   (1e9, 0.4, 0.4), (-0.1, 0.4, 0.4)], LOAD)
    # The stroke is checked before the kinematics: lengths far outside it (1e9 m, -0.1 m)
    # are beyond the stroke, not unreachable; within it, lengths that close no pose are.
    assert batch.status.tolist() == [SampleStatus.OK, SampleStatus.BEYOND_STROKE,
                                     SampleStatus.UNREACHABLE, SampleStatus.BEYOND_STROKE,
                                     SampleStatus.OK, SampleStatus.BEYOND_STROKE,
                                     SampleStatus.BEYOND_STROKE]
    assert batch.ok.tolist() == [True, False, False, False, True, False, False]
    for field in ('actuator_forces', 'spherical', 'prismatic', 'revolute', 'position',
                  'condition_number', 'residual'):
        values = getattr(batch, field)
        assert np.isnan(values[[1, 3, 5, 6]]).all() and np.isfinite(values[[0, 4]]).all(), field
    for lengths in ((1e9, 0.4, 0.4), (-0.1, 0.4, 0.4)):
        with pytest.raises(BeyondStrokeError, match='is outside leg_length_range'):
            mechanism.solve(lengths, LOAD)
    np.testing.assert_allclose(batch.actuator_forces[0],
                               mechanism.solve(good, LOAD).actuator_forces, rtol=0, atol=1e-12)


def test_solve_command_refuses_lengths_beyond_the_stroke(paper_params_file):
    run = subprocess.run([installed_command('rps-force-solve'), '--params-file',
                          str(paper_params_file), '--lengths', '5', '5', '5'],
                         capture_output=True, text=True, timeout=60, check=False)
    assert run.returncode == 1, (run.stdout, run.stderr)
    assert run.stdout == ''
    assert run.stderr.splitlines() == [
        'ERROR: leg lengths (5, 5, 5) m are beyond the stroke: leg 1 at 5 m is outside '
        'leg_length_range [0, 0.6] m']


def test_live_node_refuses_a_cycle_beyond_the_stroke_and_goes_on(params_file, mechanism):
    namespace = unique_namespace('stroke')
    process = MonitorProcess(params_file, namespace)
    probe = Probe(namespace)
    try:
        probe.wait_for_monitor()
        stamp = 9000 * SECOND
        probe.send_wrench(stamp - MS, LOAD)
        probe.spin_until(lambda: False, 0.02)
        probe.send_joints(stamp, _beyond(mechanism))
        good = _good(mechanism)
        probe.send_joints(stamp + MS, good)
        outputs = probe.wait_cycle(stamp + MS)
        assert probe.outputs_at(stamp) == {}, 'the cycle beyond the stroke published numbers'
        expected = mechanism.solve(good, LOAD, platform_wrench_frame='base')
        np.testing.assert_allclose(outputs['actuator_forces'].effort, expected.actuator_forces,
                                   rtol=0, atol=1e-9)

        def reported():
            inputs = latest_status(probe, ': inputs')
            return inputs is not None and status_values(inputs).get('cycles_solved') == '1'
        assert probe.spin_until(reported)
        inputs = status_values(latest_status(probe, ': inputs'))
        assert inputs['refused_beyond_stroke'] == '1' and inputs['cycles_refused'] == '1'

        def kinematics_error():
            # The period holding the refusal reports it; a later, quiet one may follow.
            return any(s.name.endswith(': kinematics') and s.level == b'\x02'
                       and '1 beyond_stroke' in s.message
                       for m in probe.received['/diagnostics'] for s in m.status)
        assert probe.spin_until(kinematics_error)
        assert process.process.poll() is None, 'the monitor exited'
    finally:
        probe.close()
        code, _, err = process.stop()
    assert code == 0, err


def test_replay_counts_cycles_beyond_the_stroke(tmp_path, params_file, mechanism):
    poses = mechanism.inverse_kinematics(np.linspace(0.3, 0.4, 20), 0.0, 0.05)
    beyond = _beyond(mechanism)
    messages, solved = [], []
    for k in range(20):
        stamp = 5000 * SECOND + k * MS
        messages.append(('/platform_wrench', stamp, wrench(stamp, LOAD)))
        lengths = beyond if k == 7 else poses.lengths[k]
        messages.append(('/joint_states', stamp, joint_state(stamp, lengths)))
        if k != 7:
            solved.append((stamp, lengths))
    source = write_bag(tmp_path / 'in', messages)
    run = subprocess.run([installed_command('rps-force-replay'), str(source), '--output',
                          str(tmp_path / 'out'), '--params-file', str(params_file)],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 3, (run.stdout, run.stderr)  # done, with a refused cycle
    assert 'Traceback' not in run.stderr
    assert 'cycles read 20, solved 19, refused 1 (1 beyond_stroke)' in run.stdout
    topics = read_bag(tmp_path / 'out')
    forces = {stamp_of(m): m for _, m in topics['/actuator_forces']}
    assert sorted(forces) == [stamp for stamp, _ in solved]
    for stamp, lengths in solved[::6]:
        want = mechanism.solve(lengths, LOAD, platform_wrench_frame='base')
        np.testing.assert_allclose(forces[stamp].effort, want.actuator_forces, rtol=0,
                                   atol=1e-9)
    last = {s.name.split(': ')[1]: s for s in topics['/diagnostics'][-1][1].status}
    assert {kv.key: kv.value for kv in last['inputs'].values}['refused_beyond_stroke'] == '1'
