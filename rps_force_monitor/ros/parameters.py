"""
The live node's parameters: declared from the tables, read back, checked where rclpy cannot.

Every parameter comes from the tables of :mod:`rps_force_monitor.params` (the offline
tools' too) and is declared with its description, its range (:func:`descriptor_range`)
and its mutability; :class:`NodeParameters` declares them on the node and reads them
back, with the overrides rclpy refused or nobody declared, for the shared validation.
A new parameter is a row of those tables, not a change of the node.
"""

from __future__ import annotations

import array
import dataclasses
import math
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException, ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, ReliabilityPolicy
from rps_force_monitor.errors import ConfigError
from rps_force_monitor.params.tables import (
    MECHANISM_PARAMETERS, MONITOR_PARAMETERS, ParameterSpec, ROS_PARAMETERS,
    sensor_frame_parameters)
from rps_force_monitor.params.validation import coerce, spec_of
from rps_force_monitor.ros.arguments import QOS_POLICIES

__all__ = ['NodeParameters', 'changes_of', 'descriptor_range', 'parameter_value', 'typed_value']


def _range_text(spec: ParameterSpec) -> str:
    if spec.kind not in ('double', 'integer', 'double_array'):
        return ''
    if spec.minimum == -math.inf and spec.maximum == math.inf:
        return 'any finite value'
    text = f'range {spec.interval()}'
    return text + (', each value' if spec.kind == 'double_array' else '')


def descriptor_range(spec: ParameterSpec) -> dict[str, Any]:
    """
    Return the descriptor fields that give a numeric parameter's range to ROS tools.

    rcl's ranges are closed: an exclusive minimum is given as the minimum itself, stated
    open in ``additional_constraints`` and refused by the node's own check (the tables'),
    which is the exact one (rclpy admits a double within 1e-6, relative, of a bound). A
    parameter any finite value suits has no range. For a double array the range is each
    value's (rclpy does not check arrays).
    """
    if spec.kind not in ('double', 'double_array', 'integer') or (
            spec.minimum == -math.inf and spec.maximum == math.inf):
        return {}
    if not (math.isfinite(spec.minimum) and math.isfinite(spec.maximum)):
        raise ValueError(f'parameter {spec.name!r}: a range needs two finite bounds, '
                         f'not {spec.interval()}')
    if spec.kind == 'integer':
        return {'integer_range': [IntegerRange(from_value=int(spec.minimum),
                                               to_value=int(spec.maximum), step=1)]}
    return {'floating_point_range': [FloatingPointRange(
        from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0)]}


def parameter_value(value: Any) -> Any:
    """Return a parameter's value as the tables take it: arrays as lists."""
    return list(value) if isinstance(value, (array.array, tuple)) else value


_TYPES = {'double': Parameter.Type.DOUBLE, 'integer': Parameter.Type.INTEGER,
          'bool': Parameter.Type.BOOL, 'string': Parameter.Type.STRING,
          'double_array': Parameter.Type.DOUBLE_ARRAY,
          'string_array': Parameter.Type.STRING_ARRAY}


def typed_value(spec: ParameterSpec, value: Any) -> Any:
    """
    Return ``value`` as the spec's ROS type, or None when it is not of that type.

    A parameters file writes ``2`` for a double and ``[0, 240, 120]`` for a double
    array, which rcl reads as integers, and one number for an array of one: each is the
    value it means (the tables' :func:`coerce`, whatever its length), not a change of the
    parameter's type. None is itself.
    """
    if value is None:
        return None
    try:
        return coerce(dataclasses.replace(spec, lengths=()), parameter_value(value))
    except ConfigError:
        return None


class NodeParameters:
    """
    The parameters of one node: declared at construction, read back for each configuration.

    ``refused_overrides`` are the overrides whose declaration rclpy refused (out of the
    descriptor's range): declared with their default, and configured with the value
    given, so that the tables' check names it as the offline tools do.
    """

    def __init__(self, node: Node) -> None:
        self.node = node
        self.refused_overrides: dict[str, Any] = {}
        # Keys set since start-up: the command line's values of these no longer apply.
        self.set_keys: set[str] = set()
        self.declared: list[str] = []
        self._declare()

    def _declare(self) -> list[str]:
        """Declare every parameter with its description, range and mutability; return names."""
        self.declared = []
        for name, spec in {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}.items():
            self.declare(name, spec)
        self.declare_sensor_frames()
        return self.declared

    def declare(self, name: str, spec: ParameterSpec) -> None:
        """
        Declare one parameter, statically typed, with the override given or its default.

        An override of another type that means the same value (``2`` for a double) is
        taken as that value; one that does not, or lies outside the descriptor's range,
        is kept in ``refused_overrides`` for the configuration to name, and the default
        declared. An empty array is declared typed (rclpy would make ``[]`` a byte
        array), and a required parameter without a value declared uninitialised.
        """
        descriptor = ParameterDescriptor(
            description=spec.description + (' Required.' if spec.default is None else ''),
            additional_constraints=_range_text(spec), read_only=spec.read_only,
            dynamic_typing=False, **descriptor_range(spec))
        override = self.overrides().get(name)
        given = None if override is None else override.value
        value = typed_value(spec, spec.default)
        if given is not None:
            value = typed_value(spec, given)
            if value is None:
                self.refused_overrides[name] = given
                value = typed_value(spec, spec.default)
        elif override is not None and spec.kind.endswith('_array'):
            value = []  # `key: []` in a parameters file, which rcl reads as no value
        try:
            self._declare_typed(name, spec, value, descriptor)
        except InvalidParameterValueException:  # out of the descriptor's range
            self.refused_overrides[name] = given
            self._declare_typed(name, spec, typed_value(spec, spec.default), descriptor)
        self.declared.append(name)

    def _declare_typed(self, name: str, spec: ParameterSpec, value: Any,
                       descriptor: ParameterDescriptor) -> None:
        if value is not None and value != []:
            self.node.declare_parameter(name, value, descriptor, ignore_override=True)
            return
        self.node.declare_parameter(name, _TYPES[spec.kind], descriptor, ignore_override=True)
        if value == []:
            self.node.set_parameters([Parameter(name, _TYPES[spec.kind], [])])

    def declare_sensor_frames(self) -> None:
        """Declare the two parameters of each sensor frame listed and not yet declared."""
        frames = self.value('sensor_frame_names')
        if not isinstance(frames, list) or not all(isinstance(frame, str) for frame in frames):
            return
        for frame in frames:
            for name, spec in sensor_frame_parameters(frame).items():
                if not self.node.has_parameter(name):
                    self.declare(name, spec)

    def value(self, name: str) -> Any:
        """Return a declared parameter's value as given (an override rclpy refused included)."""
        if name in self.refused_overrides:
            return self.refused_overrides[name]
        try:
            return parameter_value(self.node.get_parameter(name).value)
        except ParameterUninitializedException:  # required, and not given
            return None

    def values(self) -> dict[str, Any]:
        """Return every parameter value the node was given, for the shared validation."""
        values = {name: self.value(name) for name in self.declared}
        values = {name: value for name, value in values.items() if value is not None}
        # rclpy ignores overrides nobody declares; pass their names on so that the shared
        # validation can catch a misspelt key ('platform_radiu' for 'platform_radius').
        for name, parameter in self.overrides().items():
            values.setdefault(name, parameter.value)
        return values

    def overrides(self) -> dict[str, Any]:
        """
        Return every parameter override the node was given, declared or not.

        rclpy has no public route to the overrides nobody declares (declaring every key
        from them would clash with the typed, read-only declarations), so this reads
        ``Node._parameter_overrides``, here only. It raises if rclpy renames it, rather
        than letting a misspelt key pass unseen; the parameter tests catch both.
        """
        overrides = getattr(self.node, '_parameter_overrides', None)
        if not isinstance(overrides, dict):
            raise RuntimeError('this rclpy keeps no Node._parameter_overrides: the check for '
                               'unknown parameters needs another route to the overrides')
        return overrides

    def check_qos_overrides(self, topics: list[str]) -> None:
        """
        Check the qos_overrides.* of the node's subscriptions before rclpy applies them.

        rclpy raises on a mistyped or unknown policy value, a traceback at start-up, and
        passes over a policy it does not override: each is a ConfigError naming the key.
        """
        choices = {'history': [p.name.lower() for p in HistoryPolicy if p.name != 'UNKNOWN'],
                   'reliability': [p.name.lower() for p in ReliabilityPolicy
                                   if p.name != 'UNKNOWN']}
        overrides = self.overrides()
        for topic in topics:
            prefix = f'qos_overrides.{self.node.resolve_topic_name(topic)}.subscription.'
            for name, parameter in overrides.items():
                if not name.startswith(prefix):
                    continue
                policy, value = name[len(prefix):], parameter.value
                if policy not in QOS_POLICIES:
                    raise ConfigError(f'parameter {name!r} is not known: the node takes only '
                                      f'{", ".join(QOS_POLICIES[:-1])} and {QOS_POLICIES[-1]} '
                                      f'for {topic}')
                if policy == 'depth':
                    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                        raise ConfigError(f'parameter {name!r} = {value!r}: expected an '
                                          'integer >= 0')
                elif not isinstance(value, str) or value.lower() not in choices[policy]:
                    raise ConfigError(f'parameter {name!r} = {value!r}: expected one of '
                                      f'{", ".join(choices[policy])}')

    def mended(self, parameters: list[Parameter]) -> dict[str, Any]:
        """
        Take parameters that were set: return those of the tables, as values.

        A value set replaces an override that was refused, and its key is no longer
        checked where the command line gave it (:attr:`set_keys`).
        """
        changes = changes_of(parameters)
        for name in changes:
            self.refused_overrides.pop(name, None)
            self.set_keys.add(name)
        return changes


def changes_of(parameters: list[Parameter]) -> dict[str, Any]:
    """Return the parameters of the tables (and of the sensor frames) among ``parameters``."""
    return {p.name: parameter_value(p.value) for p in parameters
            if spec_of(p.name) is not None and p.name not in ROS_PARAMETERS}
