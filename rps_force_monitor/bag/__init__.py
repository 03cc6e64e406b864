"""
The rosbags adapters: bag input and output, the offline replay and its plot.

The replay (:mod:`.replay`) streams a bag through the cycle in chunks, written by
:mod:`.chunk_writer` and summed up by :mod:`.reports`; its command line is
:mod:`rps_force_monitor.cli.replay`.

The only sub-package besides :mod:`rps_force_monitor.bridge` that imports rosbags;
no rclpy here, so a replay runs without a sourced ROS.
"""
