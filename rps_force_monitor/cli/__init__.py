"""
What every command shares, and the front ends that need no adapter.

One-line ``ERROR:`` reporting of bad arguments (:mod:`.arguments`), outputs written
atomically and signals turned into a clean stop (:mod:`.outputs`), the one-shot
solver ``rps-force-solve`` (:mod:`.solve`) and the load maps ``rps-force-map``
(:mod:`.map`). Below the adapters: the node, the replay,
the player and the recorder build their command lines from it. Above them, one front
end: the replay's command line ``rps-force-replay`` (:mod:`.replay`), over
:mod:`rps_force_monitor.bag.replay`.
"""
