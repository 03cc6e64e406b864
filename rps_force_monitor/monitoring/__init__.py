"""
The monitoring cycle, ROS-free: the one path both the live node and the replay take.

The records and refusals every module here shares are the ground (:mod:`.records`).
Input records in, solved cycles or refusals out (:mod:`.cycle`), leg rates for the
inertia terms (:mod:`.rates`), health bookkeeping (:mod:`.diagnostics`) and the layout
of every output message (:mod:`.messages`), on top of :mod:`rps_force_monitor.core`.
"""
