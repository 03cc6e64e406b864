"""
Offline analyses over many poses at once, ROS-free.

:mod:`.load_map`: the worst case over a box of process wrenches of every actuator
force and joint reaction, pose by pose over a grid, on the compiled batch
(``rps-force-map``; docs/method.md, section 20); :mod:`.picture`: its polar maps
(matplotlib, imported only when one is drawn).
"""
