"""The compiled kernels: the same numbers interpreted, one compilation, and no cache needed."""

from __future__ import annotations

import ast
from collections import Counter
import inspect
import json
import os
from pathlib import Path
import pickle
import subprocess
import sys
import textwrap

from fatigue_helpers import ASTM_COUNTS, ASTM_HISTORY
from numba.core.dispatcher import Dispatcher
import numpy as np
import pytest

from rps_force_monitor.core import compiled
from rps_force_monitor.core.sample import solve_one, solve_samples

ROOT = Path(__file__).resolve().parents[2]

# Runs in a fresh interpreter: the case file holds a configuration and its inputs.
SOLVE_ALL = """
import pickle, sys
import numpy as np
from rps_force_monitor import Mechanism
from rps_force_monitor.core import compiled

case = pickle.loads(open(sys.argv[1], 'rb').read())
mechanism = Mechanism(case['config'])
rows = []
for k, lengths in enumerate(case['lengths']):
    frame = ('base_axes_at_c', 'base', 'platform')[k % 3]
    solution = mechanism.solve(lengths, case['wrenches'][k], {'limb2_t': case['wrenches'][-k]},
                               platform_wrench_frame=frame, leg_rates=case['rates'][k],
                               leg_accelerations=case['accelerations'][k])
    rows.append(solution.row)
batch = mechanism.solve_batch(case['lengths'], case['wrenches'],
                              {'limb1_s': case['wrenches'][::-1]}, leg_rates=case['rates'],
                              leg_accelerations=case['accelerations'])
np.savez(sys.argv[2], single=np.array(rows), batch=batch.rows, status=batch.status,
         jit=compiled.JIT_ENABLED)
"""


def _case(mechanism, tmp_path, count=40):
    rng = np.random.default_rng(11)
    poses = mechanism.inverse_kinematics(0.35 + 0.01 * np.sin(np.arange(count) / 5.0),
                                         np.arange(count) / 7.0,
                                         np.radians(12.0) * np.abs(np.sin(np.arange(count) / 9.0)))
    case = {'config': mechanism.config, 'lengths': poses.lengths,
            'wrenches': rng.normal(0.0, 20.0, (count, 6)),
            'rates': rng.normal(0.0, 0.05, (count, 3)),
            'accelerations': rng.normal(0.0, 0.5, (count, 3))}
    path = tmp_path / 'case.pkl'
    path.write_bytes(pickle.dumps(case))
    return path


def _solve_all(case, output, *, jit):
    env = {**os.environ, 'NUMBA_DISABLE_JIT': '0' if jit else '1'}
    run = subprocess.run([sys.executable, '-c', SOLVE_ALL, str(case), str(output)], env=env,
                         capture_output=True, text=True, timeout=600, cwd=output.parent)
    assert run.returncode == 0, run.stderr
    return np.load(output)


def test_compiled_and_interpreted_agree_to_1e_12(heavy, tmp_path):
    """Inertia, gravity on off-centre masses, body wrenches, the three wrench frames."""
    case = _case(heavy, tmp_path)
    compiled_run = _solve_all(case, tmp_path / 'compiled.npz', jit=True)
    interpreted = _solve_all(case, tmp_path / 'interpreted.npz', jit=False)
    assert compiled_run['jit'] and not interpreted['jit']
    np.testing.assert_array_equal(compiled_run['status'], interpreted['status'])
    assert np.all(compiled_run['status'] == 0)
    for key in ('single', 'batch'):
        a, b = compiled_run[key], interpreted[key]
        scale = np.maximum(1.0, np.abs(b))
        assert np.max(np.abs(a - b) / scale) < 1e-12, key


@pytest.mark.skipif(not compiled.JIT_ENABLED, reason='counts compiled signatures')
def test_every_call_of_the_api_reuses_one_compilation(heavy, paper):
    """A cycle never compiles: whatever a caller passes, the kernels see one type."""
    poses = heavy.inverse_kinematics([0.35, 0.36, 0.37], [0.1, 0.2, 0.3], [0.05, 0.1, 0.15])
    lengths = poses.lengths
    heavy.warm_up()
    heavy.solve(tuple(lengths[0]), [1, 2, 3, 4, 5, 6])  # ints, a list
    heavy.solve(lengths[1], np.arange(6.0)[::-1], {'platform': (0.0,) * 6},
                platform_wrench_frame='platform', leg_rates=[0.1, 0.0, 0.0])
    heavy.solve(np.asfortranarray(lengths)[2], leg_accelerations=np.zeros(3, dtype=np.float32))
    heavy.solve_pose(0.35, 0.1, 0.05, [0.0, 0.0, -9.0, 0.0, 0.0, 0.0])
    heavy.solve_batch(lengths)
    heavy.solve_batch(np.asfortranarray(lengths), np.arange(6), {'limb1_t': np.ones((3, 6))},
                      leg_rates=np.zeros((3, 3)))
    heavy.solve_batch(lengths.tolist(), np.ones((3, 6))[:, ::-1])
    paper.solve_poses(poses)
    assert len(solve_one.signatures) == 1, solve_one.signatures
    assert len(solve_samples.signatures) == 1, solve_samples.signatures


def _kernel_trees(module):
    """(name, syntax tree) of each kernel defined in ``module``."""
    for name, value in vars(module).items():
        if isinstance(value, Dispatcher) and value.py_func.__module__ == module.__name__:
            yield name, ast.parse(textwrap.dedent(inspect.getsource(value.py_func)))


def _constant_arguments(module):
    """(kernel, callee, argument) wherever a kernel of ``module`` passes another a constant."""
    found = []
    for name, tree in _kernel_trees(module):
        for call in ast.walk(tree):
            if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name)
                    and isinstance(module.__dict__.get(call.func.id), Dispatcher)):
                continue
            for argument in call.args:
                constant = (argument.value if isinstance(argument, ast.Constant) else
                            module.__dict__.get(argument.id, None)
                            if isinstance(argument, ast.Name) else None)
                if isinstance(constant, (bool, int)):  # IntEnum members too
                    found.append((name, call.func.id, ast.unparse(argument)))
    return found


def _slice_copies(module):
    """(kernel, line) wherever a kernel of ``module`` copies into a slice what is not a number."""
    return [(name, ast.unparse(node)) for name, tree in _kernel_trees(module)
            for node in ast.walk(tree)
            if isinstance(node, ast.Assign)  # a number (0.0, math.inf) fills without a check
            and not isinstance(node.value, (ast.Constant, ast.Attribute))
            and any(isinstance(target, ast.Subscript) and any(
                isinstance(part, ast.Slice) for part in ast.walk(target.slice))
                for target in node.targets)]


def _package_modules():
    """Return the package's modules; fail unless more than 40 kernels are among them."""
    import rps_force_monitor.warm  # noqa: F401 (imports every module with kernels)
    modules = [m for n, m in sorted(sys.modules.items()) if n.startswith('rps_force_monitor.')]
    kernels = [v for m in modules for v in vars(m).values() if isinstance(v, Dispatcher)]
    assert len(kernels) > 40  # else the source checks below would read nothing
    return modules


@pytest.mark.skipif(not compiled.JIT_ENABLED, reason='reads the compiled kernels')
def test_no_kernel_copies_an_array_into_a_slice():
    """
    A slice copy checks the shapes and compiles the message it would raise.

    Its formatting (repr, str, concatenation of Numba's strings) took about 4 s of the
    node's cold start; the kernels copy element by element instead.
    """
    found = [f for module in _package_modules() for f in _slice_copies(module)]
    assert not found, found


@pytest.mark.skipif(not compiled.JIT_ENABLED, reason='reads the compiled kernels')
def test_no_kernel_passes_another_a_constant():
    """
    Numba types an int or bool constant as a literal of its own.

    A kernel that passes one to another kernel compiles that callee, and its whole tree,
    once more for it, beside the int64 every other caller passes: seconds of the cold
    start each. The callers pass ``as_int64(...)`` or ``as_bool(...)`` instead.
    """
    found = [f for module in _package_modules() for f in _constant_arguments(module)]
    assert not found, found


# A load history (JSON, the first argument), counted by the compiled rainflow kernel.
COUNT_CYCLES = """
import json, sys
import numpy as np
from rps_force_monitor.core import compiled
from rps_force_monitor.monitoring.rainflow import count_cycles

series = np.array(json.loads(sys.argv[1]), dtype=float)
n = len(series)
ranges, counts = np.empty(n), np.empty(n)
found = count_cycles(series, ranges, counts, np.empty(n, dtype=np.int64),
                     np.empty(n, dtype=np.int64))
print(compiled.cache_directory())
print(json.dumps([ranges[:found].tolist(), counts[:found].tolist()]))
"""


@pytest.mark.skipif(not compiled.JIT_ENABLED, reason='the cache of compiled kernels')
def test_without_a_writable_cache_it_compiles_in_memory_and_says_so_once(tmp_path):
    """
    The rainflow counter, compiled in memory, counts ASTM E1049-85's history as the standard.

    Any kernel shows the cache's absence; this one compiles in a second where the solver
    takes ten or more.
    """
    # Nobody, root included, can make a folder under /proc: an unwritable cache.
    env = {**os.environ, compiled.CACHE_ENVIRONMENT: '/proc/rps_force_monitor_cache'}
    run = subprocess.run([sys.executable, '-c', COUNT_CYCLES, json.dumps(ASTM_HISTORY)],
                         env=env, capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    cached, counted = run.stdout.splitlines()
    assert cached == 'None'
    assert run.stderr.count('cannot cache its compiled kernels') == 1, run.stderr
    assert '/proc/rps_force_monitor_cache' in run.stderr
    by_range: Counter[float] = Counter()
    for value, count in zip(*json.loads(counted)):
        by_range[value] += count
    assert by_range == ASTM_COUNTS  # the standard's table


def test_the_core_tests_pass_interpreted():
    """
    The core and cycle tests, again with NUMBA_DISABLE_JIT=1: the kernels as plain Python.

    All but the sixty seconds of free motion, 60,000 cycles of the efforts' cycle that the
    tests of a second or two run interpreted too (140 s interpreted, 10 s compiled).
    """
    env = {**os.environ, 'NUMBA_DISABLE_JIT': '1'}
    run = subprocess.run(
        [sys.executable, '-m', 'pytest', 'test/core', 'test/params', 'test/monitoring', '-q', '-p',
         'no:cacheprovider', '-k', 'not interpreted and not sixty_seconds'],
        env=env, capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    summary = run.stdout.strip().splitlines()[-1]
    passed = int(summary.split(' passed')[0].split()[-1])
    assert passed > 80, summary
