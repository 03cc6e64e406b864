"""
The rclpy adapters: the live node, its command line, spinning, and the demo.

The only sub-package besides :mod:`rps_force_monitor.bridge` that imports rclpy.
"""
