"""The node's parameter logic, in-process with ``parameter_overrides`` (no DDS traffic needed)."""

from __future__ import annotations

import math

import pytest
from rcl_interfaces.msg import ParameterType
import rclpy
from rclpy.context import Context
from rclpy.lifecycle import TransitionCallbackReturn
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


_ROS_TYPES = {'double': ParameterType.PARAMETER_DOUBLE,
              'integer': ParameterType.PARAMETER_INTEGER,
              'bool': ParameterType.PARAMETER_BOOL, 'string': ParameterType.PARAMETER_STRING,
              'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
              'string_array': ParameterType.PARAMETER_STRING_ARRAY}


def test_every_parameter_is_declared_typed_with_description_and_range(context):
    node = _node(context)
    try:
        names = list(MECHANISM_PARAMETERS) + list(MONITOR_PARAMETERS)
        descriptors = node.describe_parameters(names)
        specs = {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}
        for name, descriptor in zip(names, descriptors):
            assert descriptor.description, name
            # Statically typed, of the table's type; only autostart is read-only, the
            # rest is the node's own callback's to refuse (by lifecycle state).
            assert not descriptor.dynamic_typing, name
            assert descriptor.type == _ROS_TYPES[specs[name].kind], name
            assert descriptor.read_only == (name == 'autostart'), name
            # Every parameter has a value of its type: an empty array is an array.
            assert node.get_parameter(name).type_.value == _ROS_TYPES[specs[name].kind], name
        assert node.get_parameter('leg_length_range').value == []
        base = node.describe_parameters(['base_radius'])[0]
        assert 'range (0, 100]' in base.additional_constraints
        assert 'Required' in base.description
        timeout = node.describe_parameters(['wrench_timeout'])[0]
        assert 'range [0, 3600]' in timeout.additional_constraints
        assert node.get_parameter('actuator_joints').value == [
            'limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic']
        assert node.config.wrench_timeout == 0.05
        assert node.mechanism.config.base_radius == 0.4
    finally:
        node.destroy_node()


def test_a_value_of_another_type_is_refused_and_the_type_stays(context):
    """No dynamic typing: an integer for a double is refused by rclpy, never a type change."""
    node = _node(context, platform_mass=2, limb_angles_deg=[0, 240, 120])
    try:
        # Given as a parameters file writes them, integers that mean doubles are doubles.
        assert node.get_parameter('platform_mass').type_ == Parameter.Type.DOUBLE
        assert node.get_parameter('platform_mass').value == 2.0
        assert node.get_parameter('limb_angles_deg').type_ == Parameter.Type.DOUBLE_ARRAY
        for name, value in (('wrench_timeout', 1), ('zero_wrench_samples', 2.5),
                            ('hardware_id', 5), ('publish_markers', 'yes')):
            before = node.get_parameter(name)
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and 'Wrong parameter type' in result.reason, name
            after = node.get_parameter(name)
            assert (after.type_, after.value) == (before.type_, before.value), name
    finally:
        node.destroy_node()


def test_only_the_tables_live_parameters_can_be_set_while_configured(context):
    node = _node(context)
    try:
        live = {name for name, spec in {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}.items()
                if spec.live}
        # The geometry, the masses, the layout and the frames only while unconfigured.
        assert not live & set(MECHANISM_PARAMETERS)
        assert {'actuator_joints', 'sensor_frame_names', 'frame_prefix', 'inertia_enabled',
                'base_frame', 'platform_frame', 'autostart'}.isdisjoint(live)
        assert {'wrench_timeout', 'actuator_force_rating', 'load_error_fraction',
                'diagnostics_period', 'wrench_bias', 'wrench_bias_frame',
                'publish_markers'} <= live
        result = node.set_parameters([Parameter('base_radius', value=0.5)])[0]
        assert not result.successful
        assert result.reason == ("parameter 'base_radius' can be set only while the node is "
                                 'unconfigured (it is active): deactivate and clean up, set '
                                 'it, then configure')
        assert node.get_parameter('base_radius').value == 0.4
        result = node.set_parameters([Parameter('wrench_timeout', value=0.2)])[0]
        assert result.successful, result.reason
        assert node.config.wrench_timeout == 0.2 and node.cycle.config.wrench_timeout == 0.2
    finally:
        node.destroy_node()


def test_cleanup_set_the_geometry_configure_builds_the_new_mechanism(context):
    node = _node(context)
    try:
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        result = node.set_parameters([Parameter('platform_radius', value=0.2)])[0]
        assert not result.successful and '(it is inactive)' in result.reason
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        # Unconfigured: each value is checked alone, as the tables check it (0 is within
        # the descriptor's closed range, and excluded by the table's).
        result = node.set_parameters([Parameter('platform_radius', value=0.0)])[0]
        assert not result.successful
        assert result.reason == "parameter 'platform_radius' = 0.0: allowed range is (0, 100]"
        results = node.set_parameters([
            Parameter('platform_radius', value=0.2), Parameter('platform_mass', value=3.0),
            Parameter('sensor_frame_names', value=['ft'])])
        assert all(r.successful for r in results), [r.reason for r in results]
        # A sensor frame listed while unconfigured has its keys declared, to be set next.
        assert node.get_parameter('sensor_frames.ft.rotation_xyzw').value == [
            0.0, 0.0, 0.0, 1.0]
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert "'sensor_frames.ft.translation'" in node.failure_text()
        result = node.set_parameters([
            Parameter('sensor_frames.ft.translation', value=[0.0, 0.0, 0.05])])[0]
        assert result.successful, result.reason
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.mechanism.config.platform_radius == 0.2
        assert node.mechanism.config.platform_mass == 3.0
        assert node.config.sensor_frames['ft'].translation == (0.0, 0.0, 0.05)
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    finally:
        node.destroy_node()


def test_a_failed_configure_is_mended_in_place(context):
    """A bad value given at start-up fails configure; set right, configure succeeds."""
    overrides = [Parameter(k, value=v) for k, v in {
        **GEOMETRY, 'base_radius': -0.4, 'autostart': False}.items()]
    node = ForceMonitorNode(parameter_overrides=overrides, context=context)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert "'base_radius' = -0.4: allowed range is (0, 100]" in node.failure_text()
        assert node.set_parameters([Parameter('base_radius', value=0.4)])[0].successful
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.mechanism.config.base_radius == 0.4
    finally:
        node.destroy_node()


def test_the_efforts_parameters_are_retuned_live_and_their_topics_follow(context):
    node = _node(context, consistency_threshold=0.0)
    try:
        result = node.set_parameters([Parameter('wrench_source', value='efforts')])[0]
        assert not result.successful and 'only while the node is unconfigured' in result.reason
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


@pytest.mark.parametrize('name', [name for name, spec in {
    **MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}.items()
    if spec.kind in ('double', 'double_array', 'integer')])
def test_every_numeric_range_is_in_the_descriptor_for_tools(context, name):
    """floating_point_range / integer_range: what rqt_reconfigure and ros2 param describe read."""
    spec = {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}[name]
    node = _node(context, autostart=False)  # the descriptors need no configuration
    try:
        descriptor = node.describe_parameters([name])[0]
        text = descriptor.additional_constraints
        if spec.minimum == -math.inf and spec.maximum == math.inf:
            assert text == 'any finite value'
            assert not descriptor.floating_point_range and not descriptor.integer_range
            return
        # Closed and finite, as rcl's ranges are, with the table's own bounds: an
        # excluded minimum is stated open in the text and refused by the node's check.
        assert text.startswith(f'range {spec.interval()}')
        assert math.isfinite(spec.minimum) and math.isfinite(spec.maximum)
        if spec.kind == 'integer':
            assert not descriptor.floating_point_range
            (bounds,) = descriptor.integer_range
            assert (bounds.from_value, bounds.to_value, bounds.step) == (
                spec.minimum, spec.maximum, 1)
            return
        assert not descriptor.integer_range
        (bounds,) = descriptor.floating_point_range
        assert (bounds.from_value, bounds.to_value, bounds.step) == (
            spec.minimum, spec.maximum, 0.0)
    finally:
        node.destroy_node()


@pytest.mark.parametrize(('name', 'value', 'by'), [
    ('diagnostics_period', 0.001, 'rclpy'),      # below [0.01, 3600]
    ('diagnostics_period', 7200.0, 'rclpy'),     # above it
    ('wrench_timeout', math.inf, 'rclpy'),       # [0, 3600]
    ('wrench_timeout', math.nan, 'rclpy'),
    ('marker_scale', 0.0, 'tables'),             # (0, 100]: the minimum excluded
    ('zero_wrench_samples', 0, 'rclpy'),         # [1, 100000]
    ('condition_number_warn', -1.0, 'rclpy'),
    # Within rclpy's 1e-6 relative tolerance of a bound, or of another type than the range:
    # the tables' check refuses it, with the key and the exact interval.
    ('diagnostics_period', 0.00999999999, 'tables'),
    ('wrench_timeout', 5000.0, 'rclpy'),
    ('load_warn_fraction', 5.0, 'tables'),       # above load_error_fraction (1.0)
    # The efforts' parameters, settable while running (the same checks).
    ('observer_gain', -1.0, 'rclpy'),            # [0, 1e5]
    ('estimate_condition_limit', 1.0, 'tables'),  # (1, 1e16]: the minimum excluded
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
