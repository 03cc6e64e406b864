"""``rps-force-map`` as a user runs it: the file, the picture, the summary and its refusals."""

from __future__ import annotations

import itertools
import math
import signal
import subprocess

from helpers import installed_command, params_yaml
import numpy as np
import pytest
from rps_force_monitor import Mechanism
from rps_force_monitor.monitoring.diagnostics import LOAD_KEYS, load_magnitudes

# The paper's geometry with masses, a narrower stroke, every load rated and a low limit of
# the condition number, so that the grid has singular poses.
PARAMS = params_yaml(link_s_length=0.3, leg_length_range=[0.2, 0.55], platform_mass=2.0,
                     link_s_mass=[0.4], link_t_mass=[0.3], platform_mass_centre=[0.0, 0.01, 0.02],
                     actuator_force_rating=120.0, spherical_force_rating=150.0,
                     prismatic_force_rating=150.0, prismatic_moment_rating=30.0,
                     revolute_force_rating=150.0, revolute_moment_rating=30.0,
                     condition_number_warn=10.0, condition_number_limit=30.0)
GRID = ['--height', '0.3', '0.4', '3', '--tilt', '40', '9', '--azimuth', '24']
BOX = ['--payload', '2', '--wrench-box', '10', '10', '20', '1', '1', '1',
       '--wrench-centre', '0', '0', '-10', '0', '0', '0']
KEYS = {'poses': (648, 3), 'leg_lengths': (648, 3), 'joint_names': (18,),
        'worst_load': (648, 18), 'worst_fraction': (648, 18), 'condition_number': (648,),
        'reachable': (648,), 'status': (648,), 'status_names': (5,), 'ratings': (18,),
        'heights': (3,), 'tilts': (9,), 'azimuths': (24,), 'grid_shape': (3,), 'payload': (),
        'gravity': (3,), 'wrench_centre': (6,), 'wrench_half_widths': (6,),
        'condition_number_warn': (), 'condition_number_limit': (), 'leg_length_range': (2,),
        'params_file': (), 'params_text': ()}


def _run(*args):
    return subprocess.run([installed_command('rps-force-map'), *map(str, args)],
                          capture_output=True, text=True, timeout=300, check=False)


@pytest.fixture()
def params_file(tmp_path):
    path = tmp_path / 'rated.yaml'
    path.write_text(PARAMS)
    return path


def test_a_small_grid_writes_every_array_and_the_picture(tmp_path, params_file):
    out, png = tmp_path / 'map.npz', tmp_path / 'map.png'
    run = _run('--params-file', params_file, '--output', out, '--plot', png, *GRID, *BOX)
    assert run.returncode == 0, run.stderr
    with np.load(out, allow_pickle=False) as data:
        assert {key: data[key].shape for key in data.files} == KEYS
        assert data['joint_names'].tolist() == list(LOAD_KEYS)
        assert data['params_text'].item() == PARAMS
        assert data['grid_shape'].tolist() == [3, 9, 24]
        assert data['payload'] == 2.0 and data['wrench_half_widths'].tolist() == [
            10, 10, 20, 1, 1, 1]
        poses, worst, reachable = data['poses'], data['worst_load'], data['reachable']
        status, fraction = data['status'], data['worst_fraction']
        condition = data['condition_number']
        ratings = data['ratings']
    # The grid: height slowest, azimuth fastest; tilts 0 to 40 deg, azimuths 15 deg apart.
    assert poses[(2 * 9 + 8) * 24 + 5].tolist() == pytest.approx(
        [0.4, math.radians(75.0), math.radians(40.0)], abs=1e-15)
    # The grid reaches the condition number's limit (30) near leg 1's singularity.
    assert np.count_nonzero(status == 4) > 0 and np.count_nonzero(reachable) > 300
    assert np.all(np.isnan(worst[~reachable])) and np.all(np.isfinite(worst[reachable]))
    assert np.all(np.isnan(condition[~reachable]))
    np.testing.assert_array_equal(fraction[reachable], worst[reachable] / ratings)
    # Three reachable poses checked by brute force over the box's vertices, through the API.
    mechanism = Mechanism.from_params_file(params_file)
    payload = {'platform': [0.0, 0.0, -2.0 * 9.81, 0.0, 0.0, 0.0]}
    centre, half = np.array([0, 0, -10, 0, 0, 0.0]), np.array([10, 10, 20, 1, 1, 1.0])
    for k in np.random.default_rng(3).choice(np.flatnonzero(reachable), 3, replace=False):
        height, azimuth, tilt = poses[k]
        brute = np.max([load_magnitudes(mechanism.solve_pose(
            height, azimuth, tilt, centre + np.array(signs) * half, payload))
            for signs in itertools.product((-1, 1), repeat=6)], axis=0)
        np.testing.assert_allclose(worst[k], brute, rtol=1e-10, atol=1e-9)
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 20_000
    # Not a terminal: a progress line per quarter, with the rate and the time left.
    progress = [line for line in run.stderr.splitlines() if 'poses/s' in line]
    assert 1 <= len(progress) <= 4 and progress[-1].startswith('rps-force-map: 648/648 poses')
    summary = run.stdout
    assert summary.startswith('poses 648: reachable '), summary
    assert 'safe (reachable, every rated load below its rating' in summary
    largest = np.max(fraction[reachable])
    assert f'at {100 * largest:.1f} % of its rating' in summary
    assert sorted(tmp_path.iterdir()) == sorted([out, png, params_file])  # no staging left


def test_an_existing_output_is_replaced_only_with_force(tmp_path, params_file):
    out = tmp_path / 'map.npz'
    out.write_bytes(b'old')
    args = ['--params-file', params_file, '--output', out, '--height', '0.35', '0.35', '1',
            '--tilt', '0', '1', '--azimuth', '1']
    run = _run(*args)
    assert run.returncode == 2 and 'exists already' in run.stderr
    assert out.read_bytes() == b'old'
    run = _run(*args, '--force', '--quiet')
    assert run.returncode == 0, run.stderr
    assert run.stderr == ''
    with np.load(out) as data:
        assert data['poses'].tolist() == [[0.35, 0.0, 0.0]] and bool(data['reachable'][0])


def test_the_default_mechanism_has_no_ratings_and_says_so(tmp_path):
    """The installed paper_3rps.yaml: fractions NaN, the largest actuator force instead."""
    out, png = tmp_path / 'map.npz', tmp_path / 'map.png'
    run = _run('--output', out, '--plot', png, '--height', '0.3', '0.4', '2', '--tilt', '30',
               '4', '--azimuth', '12', '--wrench-box', '5', '5', '5', '0', '0', '0', '--quiet')
    assert run.returncode == 0, run.stderr
    assert 'no load is rated' in run.stdout and 'largest worst-case actuator force' in run.stdout
    with np.load(out) as data:
        assert np.all(np.isnan(data['worst_fraction'])) and np.all(data['ratings'] == 0.0)
        assert data['params_file'].item().endswith('paper_3rps.yaml')
        # Massless, no payload: the worst actuator force is the box's alone.
        assert np.all(data['worst_load'][data['reachable']] > 0.0)
    assert png.read_bytes()[:4] == b'\x89PNG'


def test_sigterm_mid_run_exits_143_and_writes_nothing(tmp_path, params_file):
    out, png = tmp_path / 'map.npz', tmp_path / 'map.png'
    process = subprocess.Popen(
        [installed_command('rps-force-map'), '--params-file', str(params_file), '--output',
         str(out), '--plot', str(png), '--height', '0.3', '0.4', '10', '--tilt', '20', '100',
         '--azimuth', '1000', '--wrench-box', '1', '1', '1', '1', '1', '1'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = process.stderr.readline()  # a quarter of the million poses done
        assert first.startswith('rps-force-map: ') and 'poses/s' in first, first
        process.send_signal(signal.SIGTERM)
        stdout, stderr = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == 143, stderr
    assert 'stopped by SIGTERM; no output written' in stderr
    assert stdout == ''
    assert sorted(tmp_path.iterdir()) == [params_file]


@pytest.mark.parametrize(('args', 'message'), [
    ([*GRID], 'the following arguments are required: --output'),
    (['--output', '{tmp}/m.txt', *GRID], 'unknown format; expected a name ending in .npz'),
    (['--output', '{tmp}/m.npz', '--plot', '{tmp}/m.pdf', *GRID],
     'expected a name ending in .png'),
    (['--output', '{tmp}/no/such/m.npz', *GRID], 'does not exist'),
    (['--output', '{tmp}/m.npz', '--height', '0.4', '0.3', '3', '--tilt', '20', '5',
      '--azimuth', '8'], 'MAX must not be below MIN'),
    (['--output', '{tmp}/m.npz', '--height', '0.3', '0.4', '3', '--tilt', '90', '5',
      '--azimuth', '8'], 'MAX_DEG must be in [0, 90) deg'),
    (['--output', '{tmp}/m.npz', '--height', '0.3', '0.4', '3', '--tilt', '20', '5',
      '--azimuth', '0'], '--azimuth: N 0 must be at least 1'),
    (['--output', '{tmp}/m.npz', '--height', '0.3', '0.4', 'x', '--tilt', '20', '5',
      '--azimuth', '8'], "--height: N 'x' is not a whole number"),
    (['--output', '{tmp}/m.npz', '--height', '0.3', 'nan', '3', '--tilt', '20', '5',
      '--azimuth', '8'], "--height: 'nan' must be finite"),
    (['--output', '{tmp}/m.npz', '--height', '0.3', '0.4', '1000', '--tilt', '20', '1000',
      '--azimuth', '1000'], 'at most 10,000,000'),
    (['--output', '{tmp}/m.npz', *GRID, '--payload', '-1'], 'a mass must not be negative'),
    (['--output', '{tmp}/m.npz', *GRID, '--wrench-box', '1', '1', '-1', '0', '0', '0'],
     'half-widths must not be negative'),
    (['--output', '{tmp}/m.npz', *GRID, '--wrench-box', '1', '1'],
     'argument --wrench-box: expected 6 arguments'),
    (['--output', '{tmp}/m.npz', '--params-file', '{tmp}/none.yaml', *GRID],
     'No such file'),
], ids=['no-output', 'output-suffix', 'plot-suffix', 'no-folder', 'height-order',
        'tilt-90', 'azimuth-0', 'count-word', 'height-nan', 'too-many', 'payload',
        'box-negative', 'box-short', 'params-missing'])
def test_bad_arguments_are_one_error_line_and_exit_2(tmp_path, args, message):
    run = _run(*(a.format(tmp=tmp_path) for a in args))
    assert run.returncode == 2, (run.stdout, run.stderr)
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('ERROR: ') and message in lines[0], lines
    assert run.stdout == ''
    assert list(tmp_path.iterdir()) == []  # nothing written, not even a staging folder


def test_help_names_every_option():
    run = _run('--help')
    assert run.returncode == 0, run.stderr
    for option in ('--params-file', '--output', '--plot', '--force', '--height', '--tilt',
                   '--azimuth', '--payload', '--wrench-box', '--wrench-centre', '--quiet'):
        assert option in run.stdout
