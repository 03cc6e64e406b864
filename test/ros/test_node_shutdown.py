"""
The node's shutdown race, forced in-process: a signal that shuts the context down mid-callback.

SIGINT and SIGTERM make rclpy shut the context down from its signal handler, whenever
they come; a callback that checked the context and then publishes fails on the invalid
context with RCLError, which ``main`` takes as the normal way to stop (seen once in CI,
by chance). Here the diagnostics timer's callback shuts the context down itself, after
its check and before its publish: the race, every run. Every callback of the node takes
that failure as the stop (``ros/spinning.py``'s ``stops_quietly``): nothing on stderr.
"""

from __future__ import annotations

import gc

import pytest
import rclpy
from rclpy.executors import ExternalShutdownException
from rps_force_monitor.ros import node as node_module

PARAMS = """\
/**:
  ros__parameters:
    base_radius: 0.4
    platform_radius: 0.3
    link_s_length: 0.25
    link_t_length: 0.3
    diagnostics_period: 0.05
"""


def _raced(monkeypatch, tmp_path):
    """
    Run ``main`` with the context shut down inside the diagnostics timer, before it publishes.

    Return main's exit status and the exceptions that came out of its spin (rclpy's own
    for a shut-down context at most: the callback takes the publish's RCLError as the
    stop); stderr is left to the caller's capfd.
    """
    path = tmp_path / 'monitor.yaml'
    path.write_text(PARAMS)
    shut, through = [], []
    build, spin = node_module.diagnostics_message, node_module.spin_until

    def built_then_shut_down(*args, **kwargs):
        # After the callback's check of the context, before its publish: what rclpy's
        # signal handler does when SIGINT or SIGTERM lands there.
        message = build(*args, **kwargs)
        if not shut:
            shut.append(rclpy.ok())
            rclpy.shutdown()
        return message

    def spinning(*args, **kwargs):
        try:
            spin(*args, **kwargs)
        except BaseException as err:
            through.append(err)
            raise
    monkeypatch.setattr(node_module, 'diagnostics_message', built_then_shut_down)
    monkeypatch.setattr(node_module, 'spin_until', spinning)
    try:
        code = node_module.main(['rps-force-monitor', '--ros-args', '--params-file', str(path),
                                 '-r', '__ns:=/shutdown_race'])
    finally:
        gc.unfreeze()  # main froze what it built: let this process collect it
        rclpy.try_shutdown()
    assert shut == [True], 'the diagnostics timer never ran with the context up'
    return code, through


def test_a_publish_on_the_context_a_signal_shut_down_ends_main_normally(
        monkeypatch, tmp_path, capfd):
    code, through = _raced(monkeypatch, tmp_path)
    # The race, taken every run: the publish failed on the invalid context inside the
    # callback, which took it as the stop it is; main's spin ended on the context, as
    # rclpy ends it on a signal (ExternalShutdownException), not on the RCLError.
    assert all(isinstance(err, ExternalShutdownException) for err in through), through
    assert code == 0
    err = capfd.readouterr().err
    assert 'Traceback' not in err, err
    # Nor the EventsExecutor's FATAL line and stack for a callback's exception.
    assert 'FATAL' not in err and 'Error occurred at' not in err, err


def test_a_callback_failing_with_the_context_up_still_raises():
    """The quiet stop is for a context a signal shut down, not for any publish failure."""
    from rps_force_monitor.ros.spinning import stops_quietly

    @stops_quietly
    def failing():
        raise node_module.RCLError('a real failure')
    rclpy.init(args=['test', '--ros-args', '-r', '__ns:=/quiet'])
    try:
        with pytest.raises(node_module.RCLError, match='a real failure'):
            failing()
    finally:
        rclpy.try_shutdown()
    assert failing() is None  # the context down: the stop, quietly
