"""Spinning rclpy's EventsExecutor: every event runs, without busy-waiting."""

from __future__ import annotations

from typing import Any, Callable

import rclpy
from rclpy.task import Future

__all__ = ['spin_until']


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
