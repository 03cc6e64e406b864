"""
What the bag player and the bag recorder share: DDS on this host, message classes, names.

Both bridge rosbags and a live ROS 2 graph (:mod:`~rps_force_monitor.bridge.player`,
:mod:`~rps_force_monitor.bridge.recorder`).
"""

from __future__ import annotations

import importlib
import os
from typing import Any

from rps_force_monitor.bag.storage import BagError
from rps_force_monitor.cli.arguments import UsageError

__all__ = ['check_namespace', 'import_message_class', 'keep_dds_on_this_host', 'name_reason']


def keep_dds_on_this_host() -> None:
    """Keep DDS discovery on this host, unless the user chose a discovery range."""
    if not os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE'):
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def import_message_class(topic: str, msgtype: str) -> Any:
    """Import the rclpy class of a message type; BagError when it is not installed here."""
    package, _, name = msgtype.partition('/msg/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError, ValueError) as err:
        hint = ('; source the ROS 2 installation or workspace that has it (the ros extra '
                "installs ROS 2's common message packages: pip install '.[ros]' in this "
                "package's source tree)") if isinstance(err, ImportError) else ''
        raise BagError(f'{topic} carries {msgtype}, which is not installed here: '
                       f'{err}{hint}') from err


def check_namespace(namespace: str) -> None:
    """Raise UsageError, naming --namespace, unless ``namespace`` is a valid absolute one."""
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace

    try:
        validate_namespace(namespace)
    except InvalidNamespaceException as err:
        raise UsageError(f'--namespace {namespace!r}: {name_reason(err)}') from err


def name_reason(err: Exception) -> str:
    """Return rcl's reason for an invalid name in one line, without its source location."""
    return str(err).splitlines()[0].split(', at /')[0].rstrip(':')
