"""
The rclpy adapters: the live node, its command line, spinning, and the demo.

The node (:mod:`.node`) creates what the rooms beside it hold: its parameters
(:mod:`.parameters`), its outputs (:mod:`.outputs`) and its services (:mod:`.services`).

The only sub-package besides :mod:`rps_force_monitor.bridge` that imports rclpy.
"""
