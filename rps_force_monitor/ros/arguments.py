"""
The live node's command line, read as rcl reads it, before and beside rclpy.

rclpy hands the node the values of its parameters but not where they came from,
and rcl keeps one value per type for each key: a ``-p base_radius:=abc`` given
after a parameters file's ``base_radius: 0.4`` leaves the double in place, and
rclpy reads the double before the string. So the node reads its parameters files
and ``-p`` rules here too, checks every value where it is given, refuses a value
that rcl would let an earlier one hide, and explains the sections rcl passes over
(``force_monitor:``, the executable's name). Nothing here imports rclpy: ``--help``
answers without starting ROS.
"""

from __future__ import annotations

import argparse
from collections.abc import Collection, Iterable, Mapping, Sequence
import dataclasses
import math
import textwrap
from typing import Any, NamedTuple

from rps_force_monitor.cli.arguments import ArgumentParser, UsageError
from rps_force_monitor.errors import ConfigError
from rps_force_monitor.monitoring.messages import REACTION_TOPICS
from rps_force_monitor.params.file import (
    check_section_names, check_sections_apply, load_params_file, parse_parameter_value,
    section_applies)
from rps_force_monitor.params.tables import (
    MECHANISM_PARAMETERS, MONITOR_PARAMETERS, NODE_NAME, PARAMETERS, ParameterSpec,
    ROS_PARAMETERS, sensor_frame_parameters)
from rps_force_monitor.params.validation import check_parameter_types

__all__ = ['NodeArguments', 'SERVICES', 'TOPICS', 'check_parameters', 'explain_rcl_failure',
           'help_text', 'read_arguments', 'read_params_files', 'yaml_text']

PROG = 'rps-force-monitor'
USAGE = (f'{PROG} [--ros-args --params-file FILE -p KEY:=VALUE -r __ns:=/NS ...]\n'
         '       ros2 run rps_force_monitor force_monitor [--ros-args ...]')
# rcl's ROS arguments that take a value (the others are flags).
_VALUED = frozenset({'-p', '--param', '-r', '--remap', '--params-file', '-e', '--enclave',
                     '--log-level', '--log-config-file', '--log-file-name'})
QOS_POLICIES = ('history', 'depth', 'reliability')  # QoSOverridingOptions' default policies


class Topic(NamedTuple):
    """A topic of the node: in or out, its (relative) name, its type, what it carries."""

    direction: str
    name: str
    msg_type: str
    content: str


_WRENCH = 'geometry_msgs/msg/WrenchStamped'
TOPICS = (
    Topic('in', 'joint_states', 'sensor_msgs/msg/JointState',
          'positions (and velocities) of actuator_joints; L_i = position + length_offsets[i]'),
    Topic('in', 'platform_wrench', _WRENCH,
          "wrench on the platform; frame_id 'platform', 'base' or a sensor frame"),
    Topic('out', 'actuator_forces', 'sensor_msgs/msg/JointState',
          'effort = actuator force A_i (N); position and velocity echoed'),
    *(Topic('out', name, _WRENCH, 'the nine joint reactions, in frame limb{i}_leg_base (R, P; '
            'moments about A_i) or limb{i}_leg_top (S)') for name in REACTION_TOPICS),
    Topic('out', 'platform_pose', 'geometry_msgs/msg/PoseStamped',
          'forward kinematics, frame base'),
    Topic('out', 'overload', 'std_msgs/msg/Bool',
          'every solved cycle: true while a rated load is above load_error_fraction of its '
          'rating'),
    Topic('out', 'peak_load_fraction', 'std_msgs/msg/Float64',
          'every solved cycle: the largest fraction of its rating any rated load reaches (0 '
          'without ratings)'),
    Topic('out', '/tf', 'tf2_msgs/msg/TFMessage',
          'with publish_tf (default; needs tf2_msgs, which a ROS 2 installation has): base -> '
          'platform and the six leg frames, every solved cycle or every tf_period s'),
    Topic('out', 'reaction_markers', 'visualization_msgs/msg/MarkerArray',
          'with publish_markers: arrows of the R, S and actuator forces, the three legs and '
          "the platform's outline"),
    Topic('out', '/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray',
          'every diagnostics_period s: inputs, kinematics, loads'),
)


# The node's services (std_srvs/srv/Trigger), in its own namespace: ~/NAME.
SERVICES = (
    ('reset', 'forget the warm start, the leg rates and the load peaks'),
    ('zero_wrench', 'set wrench_bias and wrench_bias_frame to the mean of the last '
     'zero_wrench_samples platform_wrench readings (all in one frame)'),
)


@dataclasses.dataclass(frozen=True)
class NodeArguments:
    """What the command line gives the node: help, its name, its parameter sources."""

    show_help: bool = False
    node_name: str = NODE_NAME
    namespace: str = '/'
    # ('file', path) or ('param', 'KEY:=VALUE' rule), in the order rcl reads them.
    sources: tuple[tuple[str, str], ...] = ()

    @property
    def fqn(self) -> str:
        """Return the node's fully qualified name, as rclpy matches file sections to it."""
        return f'{self.namespace.rstrip("/")}/{self.node_name}'

    @property
    def params_files(self) -> list[str]:
        """Return the ``--params-file`` paths in order."""
        return [item for kind, item in self.sources if kind == 'file']


def read_arguments(argv: Sequence[str]) -> NodeArguments:
    """
    Split ``argv`` (``sys.argv``: the program first) as rcl does and read both parts.

    The node's own arguments are only ``-h``/``--help``; anything else outside
    ``--ros-args ... [--]`` is a :class:`~rps_force_monitor.cli.arguments.UsageError`.
    """
    own: list[str] = []
    ros: list[str] = []
    inside = False
    for token in argv[1:]:
        if token == '--ros-args':
            inside = True
        elif token == '--' and inside:
            inside = False
        else:
            (ros if inside else own).append(token)
    parser = _parser()
    try:
        options = parser.parse_args(own)
    except UsageError as err:
        raise UsageError(f'{err} (ROS arguments go after --ros-args; see {PROG} --help)'
                         ) from err
    sources: list[tuple[str, str]] = []
    node_name, namespace = None, None
    pairs = iter(ros)
    for flag in pairs:
        if flag not in _VALUED:
            continue
        value = next(pairs, None)
        if value is None:
            break  # rcl refuses it
        if flag == '--params-file':
            sources.append(('file', value))
        elif flag in ('-p', '--param'):
            sources.append(('param', value))
        elif flag in ('-r', '--remap'):
            prefix, _, rule = value.rpartition(':=')[0].rpartition(':')
            target = value.partition(':=')[2]
            if prefix in ('', NODE_NAME):
                if rule in ('__node', '__name') and node_name is None:
                    node_name = target
                elif rule == '__ns' and namespace is None:
                    namespace = target if target.startswith('/') else f'/{target}'
    return NodeArguments(show_help=options.help, node_name=node_name or NODE_NAME,
                         namespace=namespace or '/', sources=tuple(sources))


def read_params_files(arguments: NodeArguments) -> dict[str, dict[str, dict[str, Any]]]:
    """Read every ``--params-file`` as rcl reads it: ``{path: {section: parameters}}``."""
    return {path: load_params_file(path) for path in arguments.params_files}


def explain_rcl_failure(arguments: NodeArguments) -> str | None:
    """Say in one line why rcl refused the ROS arguments, when it is a file or a -p rule."""
    for kind, item in arguments.sources:
        try:
            if kind == 'file':
                check_section_names(load_params_file(item), f'parameters file {item!r}',
                                    arguments.fqn)
            else:
                _rule(item)
        except ConfigError as err:
            return str(err)
    return None


def check_parameters(arguments: NodeArguments,
                     files: Mapping[str, Mapping[str, Mapping[str, Any]]], *,
                     set_keys: Collection[str] = ()) -> None:
    """
    Check every parameter value where it is given, as the node will receive it.

    ``set_keys`` are the keys set on the node since it started: what the command line
    gave for them no longer applies, so it is not checked (a value the node refused at
    start-up, mended in the unconfigured state).

    Raises :class:`~rps_force_monitor.errors.ConfigError` for a section named after
    the executable or for another namespace, a key no part of the node reads, a value
    of the wrong type in any file section or ``-p`` rule that applies to the node
    (even one a later source overrides), and a value rcl would let an earlier value
    of another type hide.
    """
    fqn = arguments.fqn
    given: dict[tuple[str, str], list[tuple[Any, str]]] = {}
    for kind, item in arguments.sources:
        if kind == 'file':
            where = f'parameters file {item!r}'
            sections = files[item]
            check_section_names(sections, where, fqn)
            check_sections_apply(sections, where, fqn)
            entries = [(section, params, where) for section, params in sections.items()
                       if section_applies(section, fqn)]
        else:
            entry, key, value = _rule(item)
            if not section_applies(entry, fqn):
                continue
            entries = [(entry, {key: value}, f'-p {item}')]
        for entry, params, where in entries:
            params = {key: value for key, value in params.items() if key not in set_keys}
            check_parameter_types(params, where)
            for key, value in params.items():
                given.setdefault((entry, key), []).append((value, where))
    for (_, key), values in given.items():
        _check_last_value_wins(key, values)


def _rule(rule: str) -> tuple[str, str, Any]:
    """Read a ``-p [NODE:]KEY:=VALUE`` rule into (file section it joins, key, typed value)."""
    name, separator, text = rule.partition(':=')
    if not separator or not name:
        raise ConfigError(f"parameter rule '-p {rule}' is not KEY:=VALUE")
    node, _, key = name.rpartition(':')
    return node or '/**', key, parse_parameter_value(text, key, f'-p {rule}')


# rclpy reads rcl's value of a key from the first of these that is set (rcl keeps one
# per type, and a later value of another type does not clear an earlier one).
_SLOTS = ('bool', 'integer', 'double', 'string', 'bool list', 'integer list', 'double list',
          'string list')


def _slot(value: Any) -> str | None:
    """Return which of rcl's typed values holds ``value``; None for an empty list (none)."""
    if isinstance(value, list):
        return f'{_slot(value[0])} list' if value else None
    return {bool: 'bool', int: 'integer', float: 'double'}.get(type(value), 'string')


def _check_last_value_wins(key: str, values: list[tuple[Any, str]]) -> None:
    """Refuse a key whose last value rcl would not hand over (``values`` in rcl's order)."""
    slots = [_slot(value) for value, _ in values]
    kept = next(((values[k], slot) for slot in _SLOTS for k in reversed(range(len(values)))
                 if slots[k] == slot), None)
    if kept is None or kept[0] is values[-1]:
        return
    (value, where), slot = kept
    last, last_where = values[-1]
    later = f'a later {slots[-1]}' if slots[-1] else 'a later empty list'
    raise ConfigError(f'parameter {key!r} = {last!r} ({last_where}) would not take effect: '
                      f'ROS 2 keeps the earlier {value!r} ({where}), as it reads {_an(slot)} '
                      f'before {later}; give both the same type')


def _an(word: str) -> str:
    return f'an {word}' if word[0] in 'aeiou' else f'a {word}'


def _parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG, usage=USAGE, add_help=False,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill(
            f"The live force monitor of a 3-RPS parallel mechanism, node '{NODE_NAME}': for "
            'every joint_states message, the actuator forces, the reaction wrench of every '
            'joint and the platform pose, by the screw-theory force-decoupling method (Zhao, '
            'Liu and Huang). A managed (lifecycle) node; runs until SIGINT or SIGTERM.', 90),
        epilog=_epilog())
    parser.add_argument('-h', '--help', action='store_true', help='show this help and exit')
    return parser


def help_text() -> str:
    """Return ``--help``: usage, topics and every parameter from the tables of params."""
    return _parser().format_help()


def _topic_lines() -> list[str]:
    """List the topics, what a run of them carries after its last one."""
    width = max(len(topic.name) for topic in TOPICS)
    lines = []
    for k, topic in enumerate(TOPICS):
        lines.append(f'  {topic.direction:<4} {topic.name:<{width}}  {topic.msg_type}')
        if k + 1 == len(TOPICS) or TOPICS[k + 1].content != topic.content:
            lines.append(textwrap.fill(topic.content, 90, initial_indent=' ' * 7,
                                       subsequent_indent=' ' * 7))
    return lines


def _epilog() -> str:
    lines = [
        'ROS arguments:',
        '  --params-file FILE   a ROS 2 parameters file; its sections apply to the node by '
        'its',
        f"                       name: '/**:' or '{NODE_NAME}:', not the executable's name",
        '  -p KEY:=VALUE        one parameter, over the files given before it',
        '  -r __ns:=/NS         the namespace of the node and of its relative topics',
        '',
        'topics (relative names are in the namespace of the node):',
        *_topic_lines(),
        '',
        f'services (std_srvs/srv/Trigger; ~ is the node, /NS/{NODE_NAME}):',
        *[line for name, what in SERVICES for line in (
            f'  ~/{name}',
            textwrap.fill(what, 90, initial_indent=' ' * 6, subsequent_indent=' ' * 6))],
        '',
        'lifecycle (lifecycle_msgs services ~/get_state, ~/change_state, ...):',
        *textwrap.wrap(
            'configure reads and checks the parameters and builds the monitor (on failure the '
            'node stays unconfigured and says why on /diagnostics); activate starts the '
            'outputs; deactivate stops them while the inputs are still solved and counted on '
            '/diagnostics; cleanup and shutdown release the monitor. With autostart (the '
            'default) the node configures and activates itself at start-up, and exits with '
            'status 1 if that fails.', 88, initial_indent='  ', subsequent_indent='  '),
        '',
        *textwrap.wrap(
            'parameters (type, default, range): read at configure. Those marked "set while '
            'running" can be changed in any state (ros2 param set); those marked "set while '
            'unconfigured" only before configure or after cleanup, for the next configure '
            '(a failed configure is mended by setting them, then configuring again):', 90),
        *_parameter_lines(MECHANISM_PARAMETERS.values()),
        *_parameter_lines(MONITOR_PARAMETERS.values()),
        *_parameter_lines(sensor_frame_parameters('<name>').values(),
                          required='required for each name in sensor_frame_names'),
        '',
        'parameters every ROS 2 node has:',
        *_parameter_lines(ROS_PARAMETERS.values()),
        '  qos_overrides.<topic>.subscription.{' + ','.join(QOS_POLICIES) + '}',
        '      QoS of the subscriptions to joint_states and platform_wrench (<topic> is the '
        'full',
        '      name, /NS/joint_states).',
        '',
        'exit status: 0 stopped by SIGINT or SIGTERM, 1 a bad, missing or unknown parameter',
        '(with autostart; without it, configure fails and the node waits),',
        '2 bad arguments or a parameters file rcl cannot read, 3 output templates that cannot',
        "be built from rclpy's serialiser or fail their check.",
    ]
    return '\n'.join(lines)


def _parameter_lines(specs: Iterable[ParameterSpec], required: str = 'required'
                     ) -> list[str]:
    lines = []
    for spec in specs:
        facts = [spec.kind, required if spec.default is None else
                 f'default {yaml_text(spec.default)}']
        if spec.kind in ('double', 'integer', 'double_array') and (
                math.isfinite(spec.minimum) or math.isfinite(spec.maximum)):
            facts.append(f'range {spec.interval()}')
        if spec.lengths:
            counts = [str(n) for n in spec.lengths]
            facts.append((' or '.join(counts) if len(counts) < 3 else
                          f'{", ".join(counts[:-1])} or {counts[-1]}') + ' values')
        if spec.name in PARAMETERS:
            facts.append('set while running' if spec.live else
                         'read at start-up' if spec.read_only else 'set while unconfigured')
        lines.append(textwrap.fill(f'{spec.name}  {", ".join(facts)}', 90, initial_indent='  ',
                                   subsequent_indent=' ' * 6))
        lines.append(textwrap.fill(spec.description, 90, initial_indent=' ' * 6,
                                   subsequent_indent=' ' * 6))
    return lines


def yaml_text(value: Any) -> str:
    """Write a default as it would be written in a parameters file."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(yaml_text(item) for item in value) + ']'
    if isinstance(value, str):
        return value or "''"
    return repr(value)
