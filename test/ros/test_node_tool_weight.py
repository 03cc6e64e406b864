"""
What zeroing the wrench sensor with a tool attached does, over real DDS (docs/interfaces.md).

A force/torque sensor fixed on the platform carries a tool at rest: it reads the tool's
weight, turned into its own axes, so the reading depends on the platform's pose. A bias
taken at one pose removes exactly the weight read at that pose. Restarted with the
tool's mass and mass centre configured on the platform and that bias given back, the
node computes, at the zeroing pose, the loads it computed before zeroing without the
tool's mass from the raw readings; at another tilt it does not (the weight is then
counted once by the configured mass and, in part, once more or less by the reading
minus a bias of another pose); at the zeroing orientation at any height it does. The
readings are made here from the tool's mass by hand, the references are the API's.
"""

from __future__ import annotations

from helpers import params_yaml
import numpy as np
import pytest
from ros_helpers import MonitorProcess, Probe, unique_namespace
from rps_force_monitor import Mechanism
from scipy.spatial.transform import Rotation
from std_srvs.srv import Trigger

GEOMETRY = params_yaml(link_s_mass=[1.0], link_t_mass=[0.6], zero_wrench_samples=5,
                       sensor_frame_names=['ft'],
                       sensor_frames={'ft': {
                           'translation': [0.0, 0.02, -0.05],
                           'rotation_xyzw': [0.0, 0.0, 0.7071067811865476, 0.7071067811865476]}})
PLATFORM_MASS = 3.0
PLATFORM_CENTRE = np.array([0.01, 0.0, 0.02])
TOOL_MASS = 1.7
TOOL_CENTRE_IN_SENSOR = np.array([0.03, -0.01, 0.12])
SENSOR_ORIGIN = np.array([0.0, 0.02, -0.05])
SENSOR_ROTATION = Rotation.from_quat([0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)]).as_matrix()
GRAVITY = np.array([0.0, 0.0, -9.81])
# (height m, tilt azimuth rad, tilt rad): two tilts, and two heights at no tilt.
POSES = {'A': (0.36, 0.7, 0.15), 'B': (0.34, -1.2, 0.3), 'H1': (0.33, 0.0, 0.0),
         'H2': (0.41, 0.0, 0.0)}
SECOND = 1_000_000_000
MS = 1_000_000


def _params(tmp_path, name, mass, centre):
    path = tmp_path / f'{name}.yaml'
    path.write_text(GEOMETRY + f'    platform_mass: {mass!r}\n'
                    f'    platform_mass_centre: [{", ".join(repr(float(x)) for x in centre)}]\n')
    return path


def _reading(rotation):
    """Return the sensor's reading of the tool at rest, platform at ``rotation``: sensor axes."""
    force = SENSOR_ROTATION.T @ rotation.T @ (TOOL_MASS * GRAVITY)
    return np.concatenate((force, np.cross(TOOL_CENTRE_IN_SENSOR, force)))


def _in_platform(reading):
    """Move a sensor reading to the platform frame: platform axes, torque about c."""
    force = SENSOR_ROTATION @ reading[:3]
    torque = SENSOR_ROTATION @ reading[3:] + np.cross(SENSOR_ORIGIN, force)
    return np.concatenate((force, torque))


def _wrench(msg):
    f, t = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z, t.x, t.y, t.z])


def _numbers(outputs):
    """Return every load of a cycle as one vector: A_i, then the nine reactions."""
    reactions = [_wrench(outputs[f'reactions/limb{i}_{joint}']) for i in (1, 2, 3)
                 for joint in ('revolute', 'prismatic', 'spherical')]
    return np.concatenate([np.asarray(outputs['actuator_forces'].effort), *reactions])


def _expected(solution):
    reactions = [part for k in range(3) for part in (
        solution.revolute[k], solution.prismatic[k],
        np.concatenate((solution.spherical[k], np.zeros(3))))]
    return np.concatenate([solution.actuator_forces, *reactions])


class _Run:
    """A monitor process and its probe, cycles sent in sensor-frame readings."""

    def __init__(self, params, *args):
        namespace = unique_namespace('tool')
        self.process = MonitorProcess(params, namespace, *args)
        self.probe = Probe(namespace)
        self.probe.wait_for_monitor()
        self.stamp = 1000 * SECOND

    def cycle(self, lengths, reading, readings=1):
        for _ in range(readings):
            self.stamp += MS
            self.probe.send_wrench(self.stamp, reading, 'ft')
            self.probe.spin_until(lambda: False, 0.005)
        self.probe.spin_until(lambda: False, 0.01)
        self.stamp += MS
        self.probe.send_joints(self.stamp, lengths)
        return _numbers(self.probe.wait_cycle(self.stamp))

    def zero(self):
        answer = self.probe.call(Trigger, 'zero_wrench')
        assert answer.success, answer.message
        values = self.probe.monitor_parameters(['wrench_bias', 'wrench_bias_frame'])
        assert values['wrench_bias_frame'] == 'ft'
        return np.array(values['wrench_bias'])

    def close(self):
        self.probe.close()
        code, _, err = self.process.stop()
        assert code == 0, err


@pytest.fixture()
def runs():
    started = []
    yield started
    for run in started:
        run.close()


def test_zeroing_with_the_tool_attached_is_exact_at_the_zeroing_pose(tmp_path, runs):
    bare = _params(tmp_path, 'bare', PLATFORM_MASS, PLATFORM_CENTRE)
    tool_centre = SENSOR_ORIGIN + SENSOR_ROTATION @ TOOL_CENTRE_IN_SENSOR  # platform coords
    total = PLATFORM_MASS + TOOL_MASS
    centre = (PLATFORM_MASS * PLATFORM_CENTRE + TOOL_MASS * tool_centre) / total
    with_tool = _params(tmp_path, 'tool', total, centre)
    no_tool, tool = Mechanism.from_params_file(bare), Mechanism.from_params_file(with_tool)
    poses = {name: no_tool.inverse_kinematics(*pose) for name, pose in POSES.items()}
    lengths = {name: p.lengths[0] for name, p in poses.items()}
    readings = {name: _reading(p.rotation[0]) for name, p in poses.items()}
    # At no tilt the platform keeps its orientation: the reading does not turn.
    np.testing.assert_allclose(readings['H1'], readings['H2'], rtol=0, atol=1e-12)

    # Before zeroing: no tool mass configured, the raw readings. Zero at A, B and H1.
    run = _Run(bare)
    runs.append(run)
    before, biases = {}, {}
    for name in ('A', 'B', 'H1', 'H2'):
        before[name] = run.cycle(lengths[name], readings[name], readings=5)
        truth = no_tool.solve(lengths[name], _in_platform(readings[name]),
                              platform_wrench_frame='platform')
        np.testing.assert_allclose(before[name], _expected(truth), rtol=0, atol=1e-9,
                                   err_msg=name)
        if name != 'H2':
            biases[name] = run.zero()
            # The bias is the reading as it arrived, in the sensor's frame.
            np.testing.assert_allclose(biases[name], readings[name], rtol=0, atol=1e-12)
            assert run.probe.set_monitor_parameters(
                {'wrench_bias': [0.0] * 6, 'wrench_bias_frame': ''},
                atomically=True)[0].successful
    run.close()
    runs.remove(run)

    # Restarted with the tool's mass and mass centre on the platform, A's bias given back.
    bias = '[' + ', '.join(repr(float(x)) for x in biases['A']) + ']'
    run = _Run(with_tool, '-p', f'wrench_bias:={bias}', '-p', 'wrench_bias_frame:=ft')
    runs.append(run)
    at_a = run.cycle(lengths['A'], readings['A'])
    np.testing.assert_allclose(at_a, before['A'], rtol=0, atol=1e-9)
    np.testing.assert_allclose(at_a, _expected(tool.solve(lengths['A'], None)), rtol=0,
                               atol=1e-9)
    # At B with A's bias: the reading minus A's weight reading is not zero, and the mass
    # counts the weight too. The node computes exactly that, which is not the truth.
    at_b = run.cycle(lengths['B'], readings['B'])
    np.testing.assert_allclose(at_b, _expected(tool.solve(
        lengths['B'], _in_platform(readings['B'] - biases['A']),
        platform_wrench_frame='platform')), rtol=0, atol=1e-9)
    assert np.abs(at_b - before['B']).max() > 1.0
    # Zeroed at B (the bias set while running, as a saved one would be given back): exact.
    assert run.probe.set_monitor_parameters(
        {'wrench_bias': [float(x) for x in biases['B']]})[0].successful
    np.testing.assert_allclose(run.cycle(lengths['B'], readings['B']), before['B'], rtol=0,
                               atol=1e-9)
    # Zeroed at no tilt: exact at every height that keeps the orientation.
    assert run.probe.set_monitor_parameters(
        {'wrench_bias': [float(x) for x in biases['H1']]})[0].successful
    for name in ('H1', 'H2'):
        np.testing.assert_allclose(run.cycle(lengths[name], readings[name]), before[name],
                                   rtol=0, atol=1e-9, err_msg=name)
