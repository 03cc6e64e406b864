"""
``rps-force-identify`` as a user runs it, on bags whose efforts come from Pinocchio.

The efforts of free motion are Pinocchio's closed-chain inverse dynamics of the machine
as it truly is (a payload the parameters file does not know), plus each drive's
Coulomb and viscous friction and an offset, plus noise: the command, given only the
geometry and the links, must find the payload, the friction and the offsets back, with
standard errors that cover the truth, and must refuse a bag at rest. Its file, given to
the replay with ``--wrench-source efforts``, finds a known tool force on a second bag of
the same machine; the demo's exciting bag is the machine it says, and is identified.
"""

from __future__ import annotations

import json
import math
import subprocess

from bag_helpers import joint_state, output_values, read_bag, write_bag
from closed_chain import ClosedChain
from helpers import installed_command, params_yaml
import numpy as np
import pytest
from rps_force_monitor import Mechanism
from rps_force_monitor.bag.demo_bag import EXCITE_TRUTH
from rps_force_monitor.params.file import read_params_file
from rps_force_monitor.params.records import MonitorConfig

MS = 1_000_000
T0 = 2 * 10**12
# The links, as the parameters file gives them (held fixed by the fit).
LINKS = {'link_s_mass': [1.1], 'link_t_mass': [0.7], 'gravity': [0.3, -0.2, -9.81],
         'link_s_inertia': [0.010, 0.0, 0.0, 0.011, 0.0, 0.002],
         'link_t_inertia': [0.007, 0.0, 0.0, 0.0072, 0.0, 0.001]}
# The machine as it is: a payload on the platform, friction and offsets in the drives.
PLATFORM = {'platform_mass': 3.2, 'platform_mass_centre': [0.012, -0.018, 0.035],
            'platform_inertia': [0.05, 0.0, 0.0, 0.05, 0.0, 0.08]}
COULOMB, VISCOUS, OFFSETS = [4.0, 5.0, 6.0], [20.0, 25.0, 30.0], [1.0, -2.0, 0.5]
DEADBAND = 0.001
NOISE = 0.3
TOOL_POINT = [0.03, -0.02, 0.12]  # platform frame, m: off the plane, every force observable


def _motion(seconds, rate, moving=True):
    """Leg lengths, rates and accelerations: two sines a leg, both ways at several speeds."""
    t = np.arange(int(seconds * rate)) / rate
    base = np.array([0.36, 0.37, 0.35])
    if not moving:
        zeros = np.zeros((len(t), 3))
        return t, base + zeros, zeros, zeros
    a1, f1 = np.array([0.03, 0.025, 0.02]), np.array([1.3, 1.7, 1.1]) * 2 * math.pi
    a2, f2 = np.array([0.008, 0.01, 0.012]), np.array([4.1, 3.3, 5.2]) * 2 * math.pi
    phase = np.array([0.0, 1.0, 2.0])
    arg1, arg2 = np.outer(t, f1) + phase, np.outer(t, f2) + 2 * phase
    lengths = base + a1 * np.sin(arg1) + a2 * np.sin(arg2)
    rates = a1 * f1 * np.cos(arg1) + a2 * f2 * np.cos(arg2)
    accels = -a1 * f1 ** 2 * np.sin(arg1) - a2 * f2 ** 2 * np.sin(arg2)
    return t, lengths, rates, accels


def _bag(tmp_path, name, *, seconds=6.0, rate=250, moving=True, seed=3, tool_force=None,
         non_finite=()):
    """Free motion (or, with ``tool_force``, platform axes, a force at TOOL_POINT)."""
    truth = tmp_path / 'truth.yaml'
    truth.write_text(params_yaml(**LINKS, **PLATFORM))
    chain = ClosedChain(Mechanism.from_params_file(truth))
    rng = np.random.default_rng(seed)
    t, lengths, rates, accels = _motion(seconds, rate, moving)
    messages = []
    for k in range(len(t)):
        friction = (np.array(COULOMB) * np.clip(rates[k] / DEADBAND, -1, 1)
                    + np.array(VISCOUS) * rates[k])
        efforts = (chain.actuator_forces(lengths[k], rates[k], accels[k], tool_force,
                                         TOOL_POINT) + friction
                   + np.array(OFFSETS) + rng.normal(scale=NOISE, size=3))
        if k in non_finite:
            efforts[k % 3] = math.nan
        stamp = T0 + int(round(t[k] * 1e9))
        messages.append(('/joint_states', stamp,
                         joint_state(stamp, lengths[k], velocities=rates[k], efforts=efforts)))
    return write_bag(tmp_path / name, messages)


def _identify(tmp_path, *bags, extra=(), **known):
    params = tmp_path / 'machine.yaml'
    params.write_text(params_yaml(**LINKS, **known))  # no payload: the fit is to find it
    return subprocess.run(
        [installed_command('rps-force-identify'), *map(str, bags), '--params-file', str(params),
         '--output', str(tmp_path / 'fit.yaml'), '--quiet', *extra],
        capture_output=True, text=True, timeout=600, check=False)


def test_the_payload_friction_and_offsets_are_found_with_honest_errors(tmp_path):
    bag = _bag(tmp_path, 'motion')
    run = _identify(tmp_path, bag, extra=['--json', '--smooth', '0', '--inertia', '--report',
                                          str(tmp_path / 'fit.png')])
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    fitted = {name: (v['value'], v['standard_error']) for name, v in result['fitted'].items()}
    mass = PLATFORM['platform_mass']
    truth = {'platform_mass': mass,
             **{f'platform_first_moment_{a}': mass * c
                for a, c in zip('xyz', PLATFORM['platform_mass_centre'])},
             **{f'limb{i + 1}_friction_coulomb': COULOMB[i] for i in range(3)},
             **{f'limb{i + 1}_friction_viscous': VISCOUS[i] for i in range(3)},
             **{f'limb{i + 1}_effort_offset': OFFSETS[i] for i in range(3)}}
    # The inertia about c, the platform frame's origin (about the mass centre in the file).
    centre = np.array(PLATFORM['platform_mass_centre'])
    ixx, ixy, ixz, iyy, iyz, izz = PLATFORM['platform_inertia']
    about_c = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]) + mass * (
        centre @ centre * np.eye(3) - np.outer(centre, centre))
    for name, (i, j) in zip(('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz'),
                            ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        truth[f'platform_inertia_{name}'] = about_c[i, j]
    assert set(fitted) == set(truth)
    for name, true in truth.items():
        value, error = fitted[name]
        # Within five standard errors: the errors are honest, not decorative.
        assert abs(value - true) < 5 * error + 1e-9, (name, value, true, error)
    assert fitted['platform_mass'][0] == pytest.approx(mass, rel=0.01)
    for i in range(3):
        assert fitted[f'limb{i + 1}_friction_coulomb'][0] == pytest.approx(COULOMB[i], abs=0.3)
    # The residual is the noise, and the held-out fifth is predicted as well.
    assert max(result['rms_residual']) < 1.5 * NOISE
    assert max(result['holdout_rms_residual']) < 2.0 * NOISE
    assert result['condition_number'] < 1e4
    # The file is a parameters file the monitor takes, beside the machine's own.
    values = read_params_file(tmp_path / 'fit.yaml')
    assert values['platform_mass'] == pytest.approx(mass, rel=0.01)
    np.testing.assert_allclose(values['platform_mass_centre'],
                               PLATFORM['platform_mass_centre'], atol=0.003)
    config = MonitorConfig.from_params({**read_params_file(tmp_path / 'machine.yaml'),
                                        **values})
    np.testing.assert_allclose(config.actuator_friction_viscous, VISCOUS, rtol=0.05)
    np.testing.assert_allclose(config.actuator_effort_offsets, OFFSETS, atol=0.3)
    assert (tmp_path / 'fit.png').stat().st_size > 10_000


def test_without_inertia_the_files_tensor_is_held_and_the_payload_found(tmp_path):
    bag = _bag(tmp_path, 'motion', seed=4)
    params = tmp_path / 'machine.yaml'
    params.write_text(params_yaml(**LINKS, platform_inertia=PLATFORM['platform_inertia']))
    run = subprocess.run(
        [installed_command('rps-force-identify'), str(bag), '--params-file', str(params),
         '--output', str(tmp_path / 'fit.yaml')], capture_output=True, text=True, timeout=600,
        check=False)
    assert run.returncode == 0, run.stderr
    assert 'fitted 13 parameters' in run.stdout and 'held out' in run.stdout, run.stdout
    values = read_params_file(tmp_path / 'fit.yaml')
    assert 'platform_inertia' not in values  # the file's stands
    assert values['platform_mass'] == pytest.approx(PLATFORM['platform_mass'], rel=0.01)
    np.testing.assert_allclose(values['platform_mass_centre'],
                               PLATFORM['platform_mass_centre'], atol=0.002)
    np.testing.assert_allclose(values['actuator_friction_coulomb'], COULOMB, atol=0.3)


def test_a_bag_at_rest_is_refused_naming_what_it_cannot_give(tmp_path):
    bag = _bag(tmp_path, 'rest', seconds=2.0, moving=False)
    run = _identify(tmp_path, bag)
    assert run.returncode == 2, run.stdout
    (line,) = run.stderr.strip().splitlines()
    assert line.startswith('ERROR: the motion does not excite'), line
    assert 'friction_coulomb' in line and 'friction_viscous' in line
    assert not (tmp_path / 'fit.yaml').exists()


def test_a_bag_without_efforts_is_refused(tmp_path):
    bag = write_bag(tmp_path / 'plain', [('/joint_states', T0 + k * MS,
                                          joint_state(T0 + k * MS, [0.36, 0.37, 0.35]))
                                         for k in range(50)])
    run = _identify(tmp_path, bag)
    assert run.returncode == 2
    assert 'no joint_states with the efforts of' in run.stderr, run.stderr


def test_the_fitted_file_lets_the_replay_find_a_tool_force_from_the_efforts(tmp_path):
    """
    Fit on free motion, then a 1 kHz bag under a known tool force: within 1 N after 10/K.

    The payload's tensor is known (from its drawing), its mass and mass centre are not.
    """
    fitted = _identify(tmp_path, _bag(tmp_path, 'motion'),
                       platform_inertia=PLATFORM['platform_inertia'])
    assert fitted.returncode == 0, fitted.stderr
    force = np.array([6.0, -4.0, -30.0])
    loaded = _bag(tmp_path, 'loaded', seconds=1.5, rate=1000, seed=5, tool_force=force)
    tool = tmp_path / 'tool.yaml'
    tool.write_text(params_yaml(tool_point=TOOL_POINT, observer_gain=50.0))
    run = subprocess.run(
        [installed_command('rps-force-replay'), str(loaded), '--output', str(tmp_path / 'out'),
         '--params-file', str(tmp_path / 'machine.yaml'), '--params-file',
         str(tmp_path / 'fit.yaml'), '--params-file', str(tool), '--wrench-source', 'efforts'],
        capture_output=True, text=True, timeout=600, check=False)
    assert run.returncode == 0, run.stderr
    estimated = np.array([output_values(msg)[:3]
                          for _, msg in read_bag(tmp_path / 'out')['/estimated_wrench']])
    assert len(estimated) == 1500
    error = np.abs(estimated[200:] - force).max(axis=0)  # after 10/K: the observer's start
    assert error.max() < 1.0, error
    # The file alone is not the machine: without the fit the payload is a force.
    bare = subprocess.run(
        [installed_command('rps-force-replay'), str(loaded), '--output', str(tmp_path / 'bare'),
         '--params-file', str(tmp_path / 'machine.yaml'), '--params-file', str(tool),
         '--wrench-source', 'efforts'], capture_output=True, text=True, timeout=600,
        check=False)
    assert bare.returncode == 0, bare.stderr
    unfitted = np.array([output_values(msg)[:3]
                         for _, msg in read_bag(tmp_path / 'bare')['/estimated_wrench']])
    assert np.abs(unfitted[200:] - force).max() > 10.0


def test_the_demos_exciting_bag_is_its_machine_and_is_identified(tmp_path, paper_params_file):
    """rps-force-demo --excite: its efforts are Pinocchio's of EXCITE_TRUTH; identify finds it."""
    bag = tmp_path / 'excite'
    demo = subprocess.run([installed_command('rps-force-demo'), '--bag', str(bag), '--excite',
                           '--duration', '8'], capture_output=True, text=True, timeout=600,
                          check=False)
    assert demo.returncode == 0, demo.stderr
    assert 'rps-force-identify' in demo.stdout
    states = [msg for _, msg in read_bag(bag)['/joint_states']]
    assert len(states) == 8000 and all(len(m.effort) == 3 for m in states)
    truth = tmp_path / 'truth.yaml'
    truth.write_text(params_yaml(**{**read_params_file(paper_params_file), **{
        key: value for key, value in EXCITE_TRUTH.items() if key.startswith('platform_')}}))
    chain = ClosedChain(Mechanism.from_params_file(truth))
    coulomb, viscous, offsets = (np.array(EXCITE_TRUTH[k]) for k in (
        'actuator_friction_coulomb', 'actuator_friction_viscous', 'actuator_effort_offsets'))
    differences = []
    for k in range(1200, 8000, 50):  # after the fade-in, where accelerations matter
        msg, after = states[k], states[k + 1]
        rates = np.array(msg.velocity)
        accels = (np.array(after.velocity) - np.array(states[k - 1].velocity)) / 2e-3
        expected = (chain.actuator_forces(msg.position, rates, accels)
                    + coulomb * np.clip(rates / DEADBAND, -1, 1) + viscous * rates + offsets)
        differences.append(np.array(msg.effort) - expected)
    differences = np.array(differences)
    # The noise (0.3 N) and the central difference's error in the acceleration.
    assert np.abs(differences).max() < 2.0 and abs(differences.mean()) < 0.1
    run = subprocess.run(
        [installed_command('rps-force-identify'), str(bag), '--output', str(tmp_path / 'fit.yaml'),
         '--inertia', '--json', '--quiet'], capture_output=True, text=True, timeout=600,
        check=False)
    assert run.returncode == 0, run.stderr
    fitted = json.loads(run.stdout)['parameters']
    assert fitted['platform_mass'] == pytest.approx(EXCITE_TRUTH['platform_mass'], rel=0.005)
    np.testing.assert_allclose(fitted['platform_mass_centre'],
                               EXCITE_TRUTH['platform_mass_centre'], atol=0.001)
    np.testing.assert_allclose(fitted['actuator_friction_coulomb'], coulomb, atol=0.1)
    np.testing.assert_allclose(fitted['actuator_friction_viscous'], viscous, rtol=0.01)
    np.testing.assert_allclose(fitted['actuator_effort_offsets'], offsets, atol=0.1)


def test_efforts_on_other_joints_are_refused(tmp_path):
    messages = []
    for k in range(200):
        stamp = T0 + k * MS
        messages.append(('/joint_states', stamp, joint_state(stamp, [0.36, 0.37, 0.35])))
        messages.append(('/joint_states', stamp, joint_state(
            stamp, [0.1], names=['gripper_joint'], efforts=[2.0])))
    run = _identify(tmp_path, write_bag(tmp_path / 'other', messages))
    assert run.returncode == 2
    (line,) = run.stderr.strip().splitlines()
    assert line.startswith('ERROR: no joint_states with the efforts of limb1_prismatic'), line


def test_too_few_samples_are_refused(tmp_path):
    run = _identify(tmp_path, _bag(tmp_path, 'short', seconds=0.2, rate=250))
    assert run.returncode == 2
    (line,) = run.stderr.strip().splitlines()
    assert line == ('ERROR: too few samples: 50 joint_states with efforts, at least 100 needed '
                    'to fit 13 parameters and check them'), line


def test_non_finite_efforts_are_skipped_and_counted(tmp_path):
    bag = _bag(tmp_path, 'holes', non_finite=range(100, 107))
    run = _identify(tmp_path, bag, extra=['--json'])
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert result['skipped'] == 7 and result['samples'] == 1500 - 7
    text = (tmp_path / 'fit.yaml').read_text()
    assert '(7 joint_states skipped)' in text and 'fitted 20' in text
