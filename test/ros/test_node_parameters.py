"""The node's parameter logic, in-process with ``parameter_overrides`` (no DDS traffic needed)."""

from __future__ import annotations

import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rps_force_monitor import ConfigError
from rps_force_monitor.params.tables import MECHANISM_PARAMETERS, MONITOR_PARAMETERS
from rps_force_monitor.ros.node import ForceMonitorNode

GEOMETRY = {'base_radius': 0.4, 'platform_radius': 0.3, 'link_s_length': 0.3,
            'link_t_length': 0.3}


@pytest.fixture()
def context():
    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def _node(context, **values):
    overrides = [Parameter(k, value=v) for k, v in {**GEOMETRY, **values}.items()]
    return ForceMonitorNode(parameter_overrides=overrides, context=context)


def test_every_parameter_is_declared_with_description_and_range(context):
    node = _node(context)
    try:
        names = list(MECHANISM_PARAMETERS) + list(MONITOR_PARAMETERS)
        descriptors = node.describe_parameters(names)
        for name, descriptor in zip(names, descriptors):
            assert descriptor.description, name
            assert descriptor.read_only, name  # read once at start-up
        base = node.describe_parameters(['base_radius'])[0]
        assert 'range (0, inf)' in base.additional_constraints
        assert 'Required' in base.description
        timeout = node.describe_parameters(['wrench_timeout'])[0]
        assert 'range [0, inf)' in timeout.additional_constraints
        assert node.get_parameter('actuator_joints').value == [
            'limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic']
        assert node.config.wrench_timeout == 0.05
        assert node.mechanism.config.base_radius == 0.4
    finally:
        node.destroy_node()


def test_values_reach_the_configuration(context):
    node = _node(context, wrench_timeout=0.2, platform_mass=2, length_offsets=[0.1, 0.2, 0.3],
                 actuator_joints=['a', 'b', 'c'], sensor_frame_names=['ft'],
                 **{'sensor_frames.ft.translation': [0.0, 0.0, 0.1]})
    try:
        assert node.config.wrench_timeout == 0.2
        assert node.mechanism.config.platform_mass == 2.0  # an integer is a fine double
        assert node.config.length_offsets == (0.1, 0.2, 0.3)
        assert node.config.actuator_joints == ('a', 'b', 'c')
        assert node.config.sensor_frames['ft'].translation == (0.0, 0.0, 0.1)
        assert node.config.sensor_frames['ft'].rotation_xyzw == (0.0, 0.0, 0.0, 1.0)
        assert node.has_parameter('sensor_frames.ft.rotation_xyzw')
    finally:
        node.destroy_node()


@pytest.mark.parametrize(('values', 'message'), [
    ({'platform_radius': -1.0}, "'platform_radius' = -1.0: allowed range is"),
    ({'actuator_joints': ['a', 'a', 'b']}, 'three distinct, non-empty joint names'),
    ({'length_offsets': [0.1]}, "'length_offsets' = .*expected 3 values"),
    ({'load_warn_fraction': 0.9, 'load_error_fraction': 0.5}, "'load_error_fraction'"),
    ({'sensor_frame_names': ['ft']}, "'sensor_frames.ft.translation'.* is missing"),
    ({'sensor_frame_names': ['ft'], 'sensor_frames.ft.translation': [0.0, 0.0, 0.1],
      'sensor_frames.ft.rotation_xyzw': [0.0, 0.0, 1.0, 1.0]}, 'not a unit quaternion'),
    ({'sensor_frame_names': ['platform']}, "'platform' is built in"),
    ({'diagnostics_period': 0.0}, "'diagnostics_period' = 0.0: allowed range"),
    ({'hardware_id': 5}, "'hardware_id' = 5: expected a string"),
    ({'publish_markers': 'yes'}, "'publish_markers' = 'yes': expected true or false"),
])
def test_bad_values_fail_start_up_naming_the_key(context, values, message):
    with pytest.raises(ConfigError, match=message):
        _node(context, **values)


def test_missing_geometry_fails_start_up(context):
    with pytest.raises(ConfigError, match='missing required parameter.*base_radius'):
        ForceMonitorNode(parameter_overrides=[Parameter('platform_radius', value=0.3)],
                         context=context)


@pytest.mark.parametrize(('values', 'message'), [
    ({'foo_bar_baz': 1}, "parameter 'foo_bar_baz' is not known$"),
    ({'sensor_frames.ft.translation': [0.0, 0.0, 0.1]},
     "'sensor_frames.ft.translation' is not known: 'ft' is not in 'sensor_frame_names'"),
])
def test_unknown_keys_fail_start_up(context, values, message):
    with pytest.raises(ConfigError, match=message):
        _node(context, **values)


def test_the_overrides_the_unknown_key_check_reads_are_still_where_rclpy_keeps_them(context):
    """ForceMonitorNode._overrides reads a private rclpy attribute: fail here if it moves."""
    node = _node(context, wrench_timeout=0.02)
    try:
        overrides = node._overrides()
        assert overrides['wrench_timeout'].value == 0.02
        assert overrides['base_radius'].value == GEOMETRY['base_radius']
    finally:
        node.destroy_node()
