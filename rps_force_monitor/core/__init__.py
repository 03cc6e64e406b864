"""
The pure mechanics: screws, geometry, kinematics, loads and the force-decoupling solver.

NumPy and nothing else: no ROS, rosbags, YAML or matplotlib. :class:`Mechanism` is the
facade; :mod:`~rps_force_monitor.core.full_system` (the 42-unknown reference) and
:mod:`~rps_force_monitor.core.mobility` (the mobility analysis) stand beside it.
"""
