"""The node's parameter logic, in-process with ``parameter_overrides`` (no DDS traffic needed)."""

from __future__ import annotations

import math
import sys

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
        specs = {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}
        for name, descriptor in zip(names, descriptors):
            assert descriptor.description, name
            assert descriptor.read_only == specs[name].read_only, name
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


def test_only_the_tables_live_parameters_can_be_set_while_running(context):
    node = _node(context)
    try:
        live = {name for name, spec in {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}.items()
                if not spec.read_only}
        # The geometry, the masses, the layout and the frames stay read-only.
        assert not live & set(MECHANISM_PARAMETERS)
        assert {'actuator_joints', 'sensor_frame_names', 'frame_prefix', 'inertia_enabled',
                'base_frame', 'platform_frame', 'autostart'}.isdisjoint(live)
        assert {'wrench_timeout', 'actuator_force_rating', 'load_error_fraction',
                'diagnostics_period', 'wrench_bias', 'wrench_bias_frame',
                'publish_markers'} <= live
        result = node.set_parameters([Parameter('base_radius', value=0.5)])[0]
        assert not result.successful and 'read-only' in result.reason
        assert node.get_parameter('base_radius').value == 0.4
        result = node.set_parameters([Parameter('wrench_timeout', value=0.2)])[0]
        assert result.successful, result.reason
        assert node.config.wrench_timeout == 0.2 and node.cycle.config.wrench_timeout == 0.2
    finally:
        node.destroy_node()


def test_the_efforts_parameters_are_retuned_live_and_their_topics_follow(context):
    node = _node(context, consistency_threshold=0.0)
    try:
        result = node.set_parameters([Parameter('wrench_source', value='efforts')])[0]
        assert not result.successful and 'read-only' in result.reason
        assert set(node.outputs.efforts.by_topic) == set()  # sensor, no cross-check
        results = node.set_parameters([
            Parameter('consistency_threshold', value=5.0),
            Parameter('contact_release', value=[4.0]),  # first: at most the threshold
            Parameter('contact_threshold', value=[8.0, 9.0, 10.0]),
            Parameter('observer_gain', value=20.0),
            Parameter('effort_model', value='heave_tilt')])
        assert all(r.successful for r in results), [r.reason for r in results]
        efforts = node.efforts
        assert efforts.consistency.enabled and efforts.contact._threshold == (8.0, 9.0, 10.0)
        assert efforts.monitor.config.observer_gain == 20.0
        assert efforts.monitor.config.effort_model == 'heave_tilt'
        # The cross-check's residual topic made when it turns on, destroyed when off.
        assert set(node.outputs.efforts.by_topic) == {'effort_residual'}
        assert node.set_parameters([Parameter('consistency_threshold', value=0.0)])[0].successful
        assert set(node.outputs.efforts.by_topic) == set()
    finally:
        node.destroy_node()
    node = _node(context, wrench_source='efforts')
    try:
        assert set(node.outputs.efforts.by_topic) == {'estimated_wrench', 'effort_residual',
                                                      'contact'}
    finally:
        node.destroy_node()


def _interval(spec):
    """Return (low, high, low excluded) of a spec, in plain numbers."""
    return spec.minimum, spec.maximum, spec.exclusive_minimum


@pytest.mark.parametrize('name', [name for name, spec in {
    **MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}.items()
    if spec.kind in ('double', 'double_array', 'integer')])
def test_every_numeric_range_is_in_the_descriptor_for_tools(context, name):
    """floating_point_range / integer_range: what rqt_reconfigure and ros2 param describe read."""
    spec = {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}[name]
    node = _node(context, autostart=False)  # the descriptors need no configuration
    try:
        descriptor = node.describe_parameters([name])[0]
        low, high, excluded = _interval(spec)
        if spec.kind == 'integer':
            assert not descriptor.floating_point_range
            (bounds,) = descriptor.integer_range
            assert (bounds.from_value, bounds.to_value, bounds.step) == (low, high, 1)
            return
        assert not descriptor.integer_range
        (bounds,) = descriptor.floating_point_range
        assert bounds.step == 0.0
        # Closed and finite, as rcl's ranges are: the next double above an excluded
        # minimum, the largest double for an infinite side.
        want_low = (-sys.float_info.max if low == -math.inf else
                    math.nextafter(low, math.inf) if excluded else low)
        want_high = sys.float_info.max if high == math.inf else high
        assert (bounds.from_value, bounds.to_value) == (want_low, want_high)
        assert math.isfinite(bounds.from_value) and math.isfinite(bounds.to_value)
        text = descriptor.additional_constraints
        if low == -math.inf and high == math.inf:
            assert text == 'any finite value'
        else:
            assert text.startswith(f'range {spec.interval()}')
    finally:
        node.destroy_node()


@pytest.mark.parametrize(('name', 'value', 'by'), [
    ('diagnostics_period', 0.001, 'rclpy'),      # below [0.01, 3600]
    ('diagnostics_period', 7200.0, 'rclpy'),     # above it
    ('wrench_timeout', math.inf, 'rclpy'),       # [0, inf): inf is not a finite value
    ('wrench_timeout', math.nan, 'rclpy'),
    ('marker_scale', 0.0, 'rclpy'),              # (0, inf): the minimum excluded
    ('zero_wrench_samples', 0, 'rclpy'),         # [1, 100000]
    ('condition_number_warn', -1.0, 'rclpy'),
    # Within rclpy's 1e-6 relative tolerance of a bound, or of another type than the range:
    # the tables' check refuses it, with the key and the exact interval.
    ('diagnostics_period', 0.00999999999, 'tables'),
    ('wrench_timeout', -1, 'tables'),            # an integer: rclpy checks no double range
    ('zero_wrench_samples', 2.5, 'tables'),
    ('load_warn_fraction', 5.0, 'tables'),       # above load_error_fraction (1.0)
    # The efforts' parameters, settable while running (the same checks).
    ('observer_gain', -1.0, 'rclpy'),            # [0, 1e5]
    # (1, inf): 1.0 is within rclpy's tolerance of the bound nudged above 1, so the
    # tables' check refuses it.
    ('estimate_condition_limit', 1.0, 'tables'),
    ('friction_velocity_deadband', 2.0, 'rclpy'),  # [0, 1]
    ('contact_threshold', [0.0], 'tables'),      # (0, inf), each value: rclpy checks no array
    ('contact_release', [30.0], 'tables'),       # above contact_threshold (20)
    ('contact_threshold', [10.0, 20.0], 'tables'),  # one value or three
    ('actuator_friction_coulomb', [1.0, -1.0, 0.0], 'tables'),  # [0, inf), each value
    ('effort_model', 'point_force', 'tables'),   # tool_force or heave_tilt
])
def test_out_of_range_values_are_refused_and_change_nothing(context, name, value, by):
    node = _node(context)
    try:
        before = node.get_parameter(name).value
        config = node.config
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful
        if by == 'rclpy':
            assert 'out of range' in result.reason, result.reason
        else:
            assert f"'{name}'" in result.reason, result.reason
        assert node.get_parameter(name).value == before
        assert node.config is config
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
    ({'wrench_source': 'drives'}, "'wrench_source' = 'drives': expected one of sensor, efforts"),
    ({'tool_point': [0.0, 0.1]}, "'tool_point' = .*expected 3 values"),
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


def test_a_destroyed_node_leaves_nothing_that_holds_it(context):
    """
    Nothing process-wide (Numba's compile listeners, say) keeps a destroyed node alive.

    And so its DDS participant: in-process tests that built many nodes ended every later
    test's discovery, the participants' ids all taken.
    """
    import gc
    import weakref
    node = _node(context)
    held = weakref.ref(node)
    node.destroy_node()
    del node
    gc.unfreeze()  # configure froze what it built, for its collections to stay short
    gc.collect()
    assert held() is None, gc.get_referrers(held())
