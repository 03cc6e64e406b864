"""``rps-force-solve`` as a user runs it: errors are one line on stderr and a non-zero exit."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

from helpers import (
    installed_command, params_yaml, TABLE1_LINK_T1_WRENCH, TABLE1_PLATFORM_WRENCH)
import pytest


def _run(*args):
    return subprocess.run([installed_command('rps-force-solve'), *args],
                          capture_output=True, text=True, timeout=60, check=False)


@pytest.mark.parametrize(('args', 'code', 'message'), [
    (['--params-file', '{params}'], 2, 'one of the arguments --lengths --pose is required'),
    (['--params-file', '{params}', '--lengths', '0.36', 'x', '0.36'], 2,
     "argument --lengths: invalid float value: 'x'"),
    (['--params-file', '{params}', '--lengths', '0.36', '0.36'], 2,
     'argument --lengths: expected 3 arguments'),
    (['--params-file', '{params}', '--lengths', 'nan', '0.36', '0.36'], 2,
     '`lengths` must be finite'),
    (['--params-file', '{params}', '--pose', '0.35', 'nan', '0'], 2,
     '--pose 0.35 nan 0: Z, AZIMUTH and TILT must be finite numbers'),
    (['--params-file', '{params}', '--lengths', '0.36', '0.36', '0.36', '--body-wrench',
      'limb7_t', '1', '2', '3', '4', '5', '6'], 2, "unknown body 'limb7_t'"),
    (['--params-file', '{params}', '--lengths', '0.36', '0.36', '0.36', '--body-wrench',
      'limb1_t', '1', '2', 'three', '4', '5', '6'], 2, 'could not convert string to float'),
    (['--params-file', '/nonexistent/p.yaml', '--lengths', '0.36', '0.36', '0.36'], 2,
     "parameters file '/nonexistent/p.yaml': No such file"),
    (['--params-file', '{params}', '--lengths', '0.1', '0.6', '0.6'], 1, 'not reachable'),
    (['--params-file', '{params}', '--pose', '0.35', '0', '38.928975522865734'], 1,
     'singular: condition number'),
])
def test_errors_are_one_clear_line(paper_params_file, args, code, message):
    run = _run(*(a.format(params=paper_params_file) for a in args))
    assert run.returncode == code, (run.stdout, run.stderr)
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith('ERROR: ') and message in lines[0], lines[0]
    assert run.stdout == ''


def test_pose_and_loads_on_several_bodies(paper_params_file, paper):
    run = _run('--params-file', str(paper_params_file), '--pose', '0.3', '30', '10',
               '--body-wrench', 'limb2_s', '1', '0', '0', '0', '0', '0',
               '--body-wrench', 'limb2_s', '0', '2', '0', '0', '0', '0',
               '--body-wrench', 'platform', '0', '0', '-20', '0', '0', '0', '--json')
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    lengths = paper.inverse_kinematics(0.3, 0.5235987755982988, 0.17453292519943295).lengths[0]
    expected = paper.solve(lengths, None, {'limb2_s': [1, 2, 0, 0, 0, 0],
                                           'platform': [0, 0, -20, 0, 0, 0]})
    got = [out['actuator_forces'][f'limb{i}_prismatic'] for i in (1, 2, 3)]
    assert got == pytest.approx(expected.actuator_forces.tolist(), abs=1e-9)
    assert out['reactions']['limb2_revolute']['force'] == pytest.approx(
        expected.revolute[1, :3].tolist(), abs=1e-9)


def test_params_file_defaults_to_the_installed_configuration(paper):
    """Without --params-file the command solves the installed paper_3rps.yaml's mechanism."""
    run = _run('--lengths', '0.364', '0.37', '0.36', '--json')
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout)['actuator_forces']
    expected = paper.solve((0.364, 0.37, 0.36)).actuator_forces  # gravity alone, massless
    assert [got[f'limb{i}_prismatic'] for i in (1, 2, 3)] == pytest.approx(
        expected.tolist(), abs=1e-12)
    assert json.loads(run.stdout)['pose']['position'] == pytest.approx(
        paper.solve((0.364, 0.37, 0.36)).position.tolist(), abs=1e-12)
    assert json.loads(run.stdout)['leg_lengths'] == [0.364, 0.37, 0.36]  # as given


def test_a_second_params_file_overrides_the_first(paper_params_file, paper, tmp_path):
    """A 2 kg platform from a second file is its weight at c on the massless first's."""
    payload = tmp_path / 'payload.yaml'
    payload.write_text(params_yaml(platform_mass=2.0))
    run = _run('--params-file', str(paper_params_file), '--params-file', str(payload),
               '--lengths', '0.364', '0.37', '0.36', '--json')
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout)['actuator_forces']
    weight = paper.solve((0.364, 0.37, 0.36), [0.0, 0.0, -2.0 * 9.81, 0.0, 0.0, 0.0])
    assert [got[f'limb{i}_prismatic'] for i in (1, 2, 3)] == pytest.approx(
        weight.actuator_forces.tolist(), abs=1e-9)


def test_help_names_the_options_and_the_default():
    run = _run('--help')
    assert run.returncode == 0, run.stderr
    assert run.stderr == ''
    text = ' '.join(run.stdout.split())
    for option in ('--params-file', '--lengths', '--pose', '--platform-wrench', '--body-wrench',
                   '--json', '--digits'):
        assert option in text
    assert '(default: the installed paper_3rps.yaml' in text
    assert 'Exit status: 0 solved; 1 unsolvable pose' in text


def _floats(text):
    """Every number of a JSON text, as parsed."""
    numbers = []

    def keep(token):
        numbers.append(float(token))
        return numbers[-1]
    json.loads(text, parse_float=keep)
    return numbers


@pytest.mark.parametrize('where', [('--pose', '0.35', '30', '10'),
                                   ('--lengths', '0.364005494464026', '0.364005494464026',
                                    '0.364005494464026')])
def test_json_holds_no_negative_zero(paper_params_file, where):
    run = _run('--params-file', str(paper_params_file), *where,
               '--platform-wrench', *map(str, TABLE1_PLATFORM_WRENCH),
               '--body-wrench', 'limb1_t', *map(str, TABLE1_LINK_T1_WRENCH), '--json')
    assert run.returncode == 0, run.stderr
    numbers = _floats(run.stdout)
    assert numbers.count(0.0) > 10  # the structural zeros are there...
    negative = [x for x in numbers if x == 0.0 and math.copysign(1.0, x) < 0.0]
    assert not negative, f'{len(negative)} negative zeros'  # ...none of them -0.0
    assert '-0.0,' not in run.stdout and '-0.0]' not in run.stdout
    table = _run('--params-file', str(paper_params_file), *where, '--digits', '6')
    assert table.returncode == 0 and '-0.000000' not in table.stdout


@pytest.mark.parametrize('output', [(), ('--json',)])
def test_a_closed_pipe_is_no_traceback(paper_params_file, output):
    """``rps-force-solve --json | head -c 1``, the reader gone before the output is written."""
    read_end, write_end = os.pipe()
    os.close(read_end)  # closed before the command starts: every write meets a closed pipe
    try:
        run = subprocess.run([installed_command('rps-force-solve'), '--params-file',
                              str(paper_params_file), '--pose', '0.35', '0', '10', *output],
                             stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=60,
                             check=False)
    finally:
        os.close(write_end)
    assert run.stderr == '', run.stderr
    assert run.returncode == 141  # 128 + SIGPIPE, as the shell reports a reader gone


# The real entry point in a fresh interpreter, then what it imported.
ENTRY_THEN_MODULES = """
import json, sys
from rps_force_monitor import entry
sys.argv[0] = 'rps-force-solve'
status = entry.solve()
loaded = sorted(name for name in sys.modules if name.split('.')[0] == 'scipy')
import scipy.linalg  # noqa: F401 (hidden only while Numba looked)
print(json.dumps({'status': status, 'loaded': loaded}), file=sys.stderr)
"""


def test_a_start_imports_no_scipy_where_it_is_installed(paper_params_file, paper):
    """Numba's BLAS probe would import scipy.linalg, 0.2 s of each start: it sees none."""
    pytest.importorskip('scipy')
    run = subprocess.run(
        [sys.executable, '-c', ENTRY_THEN_MODULES, '--params-file', str(paper_params_file),
         '--lengths', '0.5', '0.45', '0.4', '--platform-wrench', '1', '2', '-30', '0.1',
         '0.2', '0.3', '--json'], capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stderr.splitlines()[-1]) == {'status': 0, 'loaded': []}
    expected = paper.solve([0.5, 0.45, 0.4], [1, 2, -30, 0.1, 0.2, 0.3]).actuator_forces
    got = json.loads(run.stdout)['actuator_forces']
    assert [got[f'limb{i}_prismatic'] for i in (1, 2, 3)] == expected.tolist()
