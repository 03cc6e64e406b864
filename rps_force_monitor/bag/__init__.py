"""
The rosbags adapters: bag input and output, the offline replay and its plot.

The only sub-package besides :mod:`rps_force_monitor.bridge` that imports rosbags;
no rclpy here, so a replay runs without a sourced ROS.
"""
