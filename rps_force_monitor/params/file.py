"""
ROS 2 parameters files, read as rcl reads them.

The only module of the package that reads YAML: the node checks what rcl will make of
its files, and the offline tools read the same files the same way. It also reads the
plain YAML of the fleet's S-N curves (:func:`read_yaml_file`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import math
from pathlib import Path
import re
import sys
from typing import Any

from rps_force_monitor.errors import ConfigError
from rps_force_monitor.params.tables import EXECUTABLES, NODE_NAME
import yaml


def read_params_file(path: str | Path, *, node_name: str = NODE_NAME) -> dict[str, Any]:
    """
    Return the ``ros__parameters`` that apply to ``node_name`` in a ROS 2 parameters file.

    The file is read as rcl reads it (:func:`load_params_file`), and its sections apply
    as rclpy applies them (:func:`read_params_files`).
    """
    return read_params_files([path], node_name=node_name)


def read_params_files(paths: Sequence[str | Path], *,
                      node_name: str = NODE_NAME) -> dict[str, Any]:
    """
    Return the ``ros__parameters`` that apply to ``node_name`` in several files, as rclpy.

    As rcl merges the ``--params-file`` arguments of a node: each section's parameters
    are merged across the files in order (a later file's value replaces an earlier
    one's), the sections keep the order in which they first appeared, and every
    section that applies to the node (the ``/**`` wildcard, or its own name with or
    without a leading slash or namespace) is applied in that order, each overriding the
    last. So a fit's ``/**`` after a machine file's own-name section overrides it, as
    in the node. Each file must hold a section that applies.
    """
    merged_sections: dict[str, dict[str, Any]] = {}
    for path in paths:
        sections = load_params_file(path)
        where = f'parameters file {str(path)!r}'
        check_section_names(sections, where, f'/{node_name}')
        if not any(_applies(section, node_name) for section in sections):
            raise ConfigError(f"{where} has no '/**' or {node_name!r} section with "
                              "'ros__parameters'")
        for section, params in sections.items():
            merged_sections.setdefault(section, {}).update(params)
    merged: dict[str, Any] = {}
    for section, params in merged_sections.items():
        if _applies(section, node_name):
            merged.update(params)
    return merged


def _applies(section: str, node_name: str) -> bool:
    return section in ('/**', '**') or section.rstrip('/').rsplit('/', 1)[-1] == node_name


def _read_text(path: str | Path, where: str) -> str:
    """Return a file's UTF-8 text; ConfigError naming ``where`` if it cannot be read."""
    try:
        return Path(path).read_text(encoding='utf-8')
    except OSError as err:
        raise ConfigError(f'{where}: {err.strerror or err}') from err
    except UnicodeDecodeError as err:
        raise ConfigError(f'{where} is not UTF-8 text: {err.reason}') from err


def read_yaml_file(path: str | Path, what: str) -> Any:
    """Return a plain YAML file's content (safe loader); ConfigError naming ``what`` if not."""
    where = f'{what} {str(path)!r}'
    text = _read_text(path, where)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f'{where} is not valid YAML: {_yaml_problem(err)}') from err


def load_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """
    Read a ROS 2 parameters file as rcl does: ``{section: {parameter: value}}``.

    Sections keep rcl's names, nested namespace levels joined with ``/``
    (``robot1: {rps_force_monitor: ...}`` is ``robot1/rps_force_monitor``), in file
    order; nested parameter mappings become dotted names. Scalars are typed by rcl's
    rules, not YAML 1.1's (``1e-3`` is a double, ``null`` a string), and what rcl
    refuses is refused here, naming the file: an empty value, a list that mixes types.
    """
    where = f'parameters file {str(path)!r}'
    text = _read_text(path, where)
    try:
        root = yaml.compose(text, Loader=_RclLoader)
    except yaml.YAMLError as err:
        raise ConfigError(f'{where} is not valid YAML: {_yaml_problem(err)}') from err
    if not isinstance(root, yaml.MappingNode):
        raise ConfigError(f"{where}: expected a mapping of node names to 'ros__parameters'")
    sections: dict[str, dict[str, Any]] = {}
    _read_sections(root, [], sections, where)
    return sections


def parse_parameter_value(text: str, key: str, source: str) -> Any:
    """Type the value of a ``-p KEY:=VALUE`` rule as rcl does (a YAML scalar or flow list)."""
    try:
        node = yaml.compose(text, Loader=_RclLoader)
    except yaml.YAMLError as err:
        raise ConfigError(f'{source}: not a YAML value: {_yaml_problem(err)}') from err
    if node is None:
        raise ConfigError(f'parameter {key!r} has no value ({source})')
    return _parameter_value(node, key, source)


def section_applies(section: str, fqn: str) -> bool:
    """
    Say whether rcl applies a parameters file's section to the node named ``fqn``.

    As rclpy matches them: the section's name made absolute, ``/*`` standing for one
    namespace level or name and ``/**`` for any number, must match the whole name
    (``rps_force_monitor`` applies to ``/rps_force_monitor``, not to
    ``/robot1/rps_force_monitor``).
    """
    name = section if section.startswith('/') else f'/{section}'
    try:
        return re.fullmatch(name.replace('/*', r'(/\w+)'), fqn) is not None
    except re.error:
        return False


def check_section_names(sections: Mapping[str, Any], where: str, fqn: str) -> None:
    """
    Refuse a section named after the executable, and a section name rcl cannot read.

    ``force_monitor`` and ``rps-force-monitor`` name the executable; rcl looks for the
    node's name (``fqn``'s last part) and silently passes over any other section.
    """
    namespace, _, node_name = fqn.rpartition('/')
    use = f'{node_name}:' if not namespace else f'{fqn}:'
    for section in sections:
        last = section.rstrip('/').rsplit('/', 1)[-1]
        if last in EXECUTABLES and last != node_name and not section_applies(section, fqn):
            raise ConfigError(f'{where}: section {section!r} names the executable; the node '
                              f"is {node_name!r} (use {use!r} or '/**:')")
        if not _valid_section_name(section):
            raise ConfigError(f'{where}: section {section!r} is not a node name rcl can read '
                              "(letters, digits and '_' in names and namespaces, or the "
                              "wildcards '*' and '**')")


def check_sections_apply(sections: Mapping[str, Any], where: str, fqn: str) -> None:
    """Explain a file none of whose sections applies to ``fqn`` but one names its node."""
    if any(section_applies(section, fqn) for section in sections):
        return
    node_name = fqn.rsplit('/', 1)[-1]
    for section in sections:
        if section.rstrip('/').rsplit('/', 1)[-1] == node_name:
            raise ConfigError(f'{where}: section {section!r} does not apply to the node '
                              f"{fqn!r} (use '{fqn}:' or '/**:')")


_NAME = re.compile(r'[A-Za-z_][A-Za-z0-9_]*|\*\*?')


def _valid_section_name(section: str) -> bool:
    """Say whether rcl takes a section name: namespace and name tokens, or wildcards."""
    if section in ('/**', '/*'):
        return True
    tokens = (section[1:] if section.startswith('/') else section).split('/')
    return all(_NAME.fullmatch(token) for token in tokens)


class _RclLoader(yaml.SafeLoader):  # type: ignore[misc]
    """Compose YAML with its plain scalars untyped: rcl types them (:func:`_rcl_scalar`)."""

    def resolve(self, kind: Any, value: Any, implicit: Any) -> Any:
        if kind is yaml.ScalarNode:
            return _UNTYPED
        return super().resolve(kind, value, implicit)


_UNTYPED = '!rcl'
_STRING_TAG = 'tag:yaml.org,2002:str'


def _yaml_problem(err: yaml.YAMLError) -> str:
    """Say what is wrong in a YAML text in one line, with its lines and columns."""
    parts = []
    for text, mark in ((getattr(err, 'context', None), getattr(err, 'context_mark', None)),
                       (getattr(err, 'problem', None) or str(err),
                        getattr(err, 'problem_mark', None))):
        if text:
            where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
            parts.append(f'{text}{where}')
    return ' '.join(': '.join(parts).split())


def _read_sections(node: Any, names: list[str], sections: dict[str, dict[str, Any]],
                   where: str) -> None:
    """Walk the node-name levels of a parameters file down to each ``ros__parameters``."""
    for key_node, value in node.value:
        key = str(key_node.value)
        name = '/'.join(names)
        if key == 'ros__parameters':
            if not names:
                raise ConfigError(f"{where}: 'ros__parameters' must be under a node name "
                                  "('/**:' or 'rps_force_monitor:')")
            if not isinstance(value, yaml.MappingNode):
                raise ConfigError(f"{where}: section {name!r} has no 'ros__parameters' "
                                  'mapping')
            sections.setdefault(name, {}).update(_parameters(value, '', where))
        elif isinstance(value, yaml.MappingNode):
            _read_sections(value, [*names, key], sections, where)
        else:
            raise ConfigError(f'{where}: section {name or key!r} has no '
                              "'ros__parameters' mapping")


def _parameters(node: Any, prefix: str, where: str) -> dict[str, Any]:
    """Turn nested mappings into dotted names, as rcl reads a parameters file."""
    flat: dict[str, Any] = {}
    for key_node, value in node.value:
        name = f'{prefix}{key_node.value}'
        if isinstance(value, yaml.MappingNode):
            flat.update(_parameters(value, name + '.', where))
        else:
            flat[name] = _parameter_value(value, name, where)
    return flat


def _parameter_value(node: Any, key: str, where: str) -> Any:
    line = f'line {node.start_mark.line + 1}'
    if isinstance(node, yaml.ScalarNode):
        value = _rcl_scalar(node)
        if value is None:
            raise ConfigError(f'{where}: parameter {key!r} has no value ({line}; an empty '
                              "string is '')")
        return value
    if isinstance(node, yaml.SequenceNode) and all(
            isinstance(item, yaml.ScalarNode) for item in node.value):
        values = [_rcl_scalar(item) for item in node.value]
        kinds = list(dict.fromkeys(_KIND_NAMES[type(v)] for v in values))
        if None in values:
            raise ConfigError(f'{where}: parameter {key!r} has an empty list item ({line})')
        if len(kinds) > 1:
            raise ConfigError(f'{where}: parameter {key!r} = {values!r}: mixes '
                              f'{" and ".join(kinds)} values, which ROS 2 refuses in one list '
                              f'({line}; write 0.0, not 0, among decimals)')
        return values
    raise ConfigError(f'{where}: parameter {key!r}: expected a value or a list of values '
                      f'({line})')


_KIND_NAMES = {bool: 'boolean', int: 'integer', float: 'double', str: 'string',
               type(None): 'empty'}
_TRUE = ('y', 'Y', 'yes', 'Yes', 'YES', 'true', 'True', 'TRUE', 'on', 'On', 'ON')
_FALSE = ('n', 'N', 'no', 'No', 'NO', 'false', 'False', 'FALSE', 'off', 'Off', 'OFF')
_INTEGER = re.compile(r'[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
_DECIMAL = re.compile(r'[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?')
_HEX_FLOAT = re.compile(r'[+-]?0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)'
                        r'([pP][+-]?[0-9]+)?')
_NOT_A_NUMBER = re.compile(r'[+-]?(inf(inity)?|nan(\([0-9A-Za-z_]*\))?)', re.IGNORECASE)
_YAML_SPECIALS = {f'{sign}.{word}' for sign in ('', '+', '-') for word in ('inf', 'Inf', 'INF')}
_YAML_SPECIALS |= {'.nan', '.NaN', '.NAN'}


def _rcl_scalar(node: Any) -> bool | int | float | str | None:
    """
    Type a YAML scalar as rcl's parameter parser does; None for an empty plain value.

    rcl (``get_value`` of rcl_yaml_param_parser) takes a quoted or ``!!str`` scalar
    as a string; otherwise a boolean if it is one of YAML 1.1's words, an integer if
    C's ``strtoll`` reads all of it (hexadecimal and octal too), a double if
    ``strtod`` does (``1e-3``, ``inf``, ``nan``, ``.inf``), and a string if neither.
    """
    text = str(node.value)
    if node.tag == _STRING_TAG or node.style in ("'", '"'):
        return text
    if not text:
        return None
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    match = _INTEGER.fullmatch(text)
    if match:
        digits = match.group(1)
        base = 16 if digits[:2] in ('0x', '0X') else 8 if digits.startswith('0') else 10
        value = int(digits[2:] if base == 16 else digits, base)
        value = -value if text.startswith('-') else value
        if -2 ** 63 <= value < 2 ** 63:
            return value
    if text in _YAML_SPECIALS:
        return float(text.replace('.', ''))
    if _NOT_A_NUMBER.fullmatch(text):
        return float(text.split('(')[0])
    if _DECIMAL.fullmatch(text) or _HEX_FLOAT.fullmatch(text):
        number = float.fromhex(text) if _HEX_FLOAT.fullmatch(text) else float(text)
        # strtod's ERANGE: out of the double's range, rcl keeps the text as a string.
        mantissa = re.split('[eEpP]', text.lstrip('+-'))[0]
        if math.isinf(number) or (0 < abs(number) < sys.float_info.min) or (
                number == 0 and mantissa.strip('0.xX')):
            return text
        return number
    return text
