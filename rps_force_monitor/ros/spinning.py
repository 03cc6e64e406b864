"""Spinning rclpy's EventsExecutor: every event runs, without busy-waiting, and stops quietly."""

from __future__ import annotations

import functools
from typing import Any, Callable, TypeVar

import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.task import Future

__all__ = ['spin_until', 'stops_quietly']

F = TypeVar('F', bound=Callable[..., Any])
_RCLError = rclpy_implementation.RCLError


def stops_quietly(callback: F) -> F:
    """
    Make a callback end quietly when a signal shuts the context down while it runs.

    SIGINT and SIGTERM make rclpy shut the context down from its signal handler,
    whenever they come: a callback past its own check then fails to publish on the
    invalid context (RCLError), and the EventsExecutor logs that as FATAL with its stack
    before re-raising it. With the context down that failure is the stop itself: the
    callback returns, and :func:`spin_until` ends on the context. With the context up,
    the error is raised as it is.
    """
    @functools.wraps(callback)
    def quietly(*args: Any, **kwargs: Any) -> Any:
        try:
            return callback(*args, **kwargs)
        except _RCLError:
            if rclpy.ok():
                raise
            return None
    return quietly  # type: ignore[return-value]


def spin_until(executor: Any, done: Callable[[], bool], step: float = 0.1) -> None:
    """
    Spin an EventsExecutor until ``done()`` or shutdown.

    SIGINT (rclpy's handler shuts the context down) ends it with
    ``ExternalShutdownException`` or ``KeyboardInterrupt``, for the caller to handle as
    ros2/examples does. In this rclpy the EventsExecutor's spin() busy-waits and runs
    no callbacks, and spin_once() costs a round trip per event; spinning until a future
    only shutdown ends, in steps of ``step`` seconds, runs every event with neither.
    """
    forever = Future()
    while rclpy.ok() and not done():
        executor.spin_until_future_complete(forever, timeout_sec=step)
