"""Table I of the paper, to every printed digit, through the API and through rps-force-solve."""

from __future__ import annotations

import json
import subprocess

from helpers import (
    installed_command, TABLE1_HEIGHT, TABLE1_LINK_T1_WRENCH, TABLE1_PLATFORM_WRENCH)
import numpy as np
import pytest

# Paper, Table I: (f_u, f_v, f_w, m_u, m_v, m_w); None where it prints a dash.
TABLE1 = {
    'A1': (None, None, 28.52, None, None, None),
    'S1': (-7.46, -12.04, -32.92, None, None, None),
    'P1': (12.46, 5.58, None, 0, 1.31, -1.37),
    'R1': (12.46, 5.58, 28.52, None, 1.31, -1.37),
    'A2': (None, None, 28.49, None, None, None),
    'S2': (-10.41, 0, -28.49, None, None, None),
    'P2': (10.41, 0, None, 0, 3.79, 0),
    'R2': (10.41, 0, 28.49, None, 3.79, 0),
    'A3': (None, None, 16.48, None, None, None),
    'S3': (11.20, 0, -16.48, None, None, None),
    'P3': (-11.20, 0, None, 0, -4.08, 0),
    'R3': (-11.20, 0, 16.48, None, -4.08, 0),
}


def table_rows(actuator, spherical, prismatic, revolute):
    rows = {}
    for k in range(3):
        i = k + 1
        rows[f'A{i}'] = (None, None, actuator[k], None, None, None)
        rows[f'S{i}'] = tuple(spherical[k]) + (None,) * 3
        rows[f'P{i}'] = tuple(prismatic[k])
        rows[f'R{i}'] = tuple(revolute[k])
    return rows


def assert_matches_table(rows):
    for name, printed in TABLE1.items():
        for axis, (expected, value) in enumerate(zip(printed, rows[name])):
            if expected is None:
                continue
            # "To every printed digit": the value rounds to what the paper prints.
            assert round(float(value), 2) + 0.0 == pytest.approx(expected, abs=1e-9), (
                f'{name} component {axis}: {value:.6f} does not print as {expected}')


def test_api_reproduces_table1(paper):
    pose = paper.inverse_kinematics(TABLE1_HEIGHT, 0.0, 0.0)
    solution = paper.solve(pose.lengths[0], TABLE1_PLATFORM_WRENCH,
                           {'limb1_t': TABLE1_LINK_T1_WRENCH})
    assert_matches_table(table_rows(solution.actuator_forces, solution.spherical,
                                    solution.prismatic, solution.revolute))
    # Structural zeros of the joints (the dashes): P carries no force along w, R no moment
    # about u.
    np.testing.assert_array_equal(solution.prismatic[:, 2], 0.0)
    np.testing.assert_array_equal(solution.revolute[:, 3], 0.0)
    np.testing.assert_allclose(solution.position, [0.0, 0.0, 0.35], atol=1e-12)
    np.testing.assert_allclose(solution.orientation_xyzw, [0, 0, 0, 1], atol=1e-12)
    assert solution.residual < 1e-12


def test_batch_reproduces_table1(paper):
    pose = paper.inverse_kinematics(TABLE1_HEIGHT, 0.0, 0.0)
    batch = paper.solve_batch(np.repeat(pose.lengths, 2, axis=0), TABLE1_PLATFORM_WRENCH,
                              {'limb1_t': TABLE1_LINK_T1_WRENCH})
    assert batch.ok.all()
    assert_matches_table(table_rows(batch.actuator_forces[1], batch.spherical[1],
                                    batch.prismatic[1], batch.revolute[1]))


def _solve_command(paper_params_file, *extra):
    lengths = [f'{np.hypot(0.1, TABLE1_HEIGHT):.15f}'] * 3
    return subprocess.run(
        [installed_command('rps-force-solve'), '--params-file', str(paper_params_file),
         '--lengths', *lengths,
         '--platform-wrench', *map(str, TABLE1_PLATFORM_WRENCH),
         '--body-wrench', 'limb1_t', *map(str, TABLE1_LINK_T1_WRENCH), *extra],
        capture_output=True, text=True, timeout=60, check=False)


def test_solve_command_json_reproduces_table1(paper_params_file):
    run = _solve_command(paper_params_file, '--json')
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    reactions = out['reactions']
    rows = table_rows(
        [out['actuator_forces'][f'limb{i}_prismatic'] for i in (1, 2, 3)],
        [reactions[f'limb{i}_spherical']['force'] for i in (1, 2, 3)],
        [reactions[f'limb{i}_prismatic']['force'] + reactions[f'limb{i}_prismatic']['torque']
         for i in (1, 2, 3)],
        [reactions[f'limb{i}_revolute']['force'] + reactions[f'limb{i}_revolute']['torque']
         for i in (1, 2, 3)])
    assert_matches_table(rows)
    for i in (1, 2, 3):
        assert reactions[f'limb{i}_spherical']['frame_id'] == f'limb{i}_leg_top'
        assert reactions[f'limb{i}_spherical']['torque'] == [0.0, 0.0, 0.0]
        assert reactions[f'limb{i}_prismatic']['frame_id'] == f'limb{i}_leg_base'
        assert reactions[f'limb{i}_revolute']['frame_id'] == f'limb{i}_leg_base'
    assert out['pose']['position'] == pytest.approx([0.0, 0.0, 0.35], abs=1e-12)
    assert out['pose']['orientation_xyzw'] == pytest.approx([0, 0, 0, 1], abs=1e-12)
    assert 1.0 < out['condition_number'] < 10.0
    assert out['residual'] < 1e-12


def test_solve_command_prints_the_table_as_the_paper(paper_params_file):
    run = _solve_command(paper_params_file)
    assert run.returncode == 0, run.stderr
    printed = {line.split()[0]: line.split()[1:] for line in run.stdout.splitlines()
               if line[:2] in {f'{r}{i}' for r in 'ASPR' for i in '123'}}
    for name, expected in TABLE1.items():
        cells = printed[name]
        for cell, value in zip(cells, expected):
            if value is None:
                assert cell == '-'
            else:
                assert float(cell) == pytest.approx(value, abs=1e-9), (name, cells)
