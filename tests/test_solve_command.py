"""``rps-force-solve`` as a user runs it: errors are one line on stderr and a non-zero exit."""

from __future__ import annotations

import json
import subprocess

from helpers import installed_command
import pytest


def _run(*args):
    return subprocess.run([installed_command('rps-force-solve'), *args],
                          capture_output=True, text=True, timeout=60, check=False)


@pytest.mark.parametrize(('args', 'code', 'message'), [
    (['--lengths', '0.36', '0.36', '0.36'], 2,
     'the following arguments are required: --params-file'),
    (['--params-file', '{params}'], 2, 'one of the arguments --lengths --pose is required'),
    (['--params-file', '{params}', '--lengths', '0.36', 'x', '0.36'], 2,
     "argument --lengths: invalid float value: 'x'"),
    (['--params-file', '{params}', '--lengths', '0.36', '0.36'], 2,
     'argument --lengths: expected 3 arguments'),
    (['--params-file', '{params}', '--lengths', 'nan', '0.36', '0.36'], 2,
     '`lengths` must be finite'),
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
