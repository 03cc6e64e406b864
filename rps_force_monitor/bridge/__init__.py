"""
Bags in and out of a live ROS 2 graph: ``rps-bag-play`` and ``rps-bag-record``.

The one place that imports both rclpy and rosbags, on purpose: it moves serialised
messages between the two as they are.
"""
