"""
What every command shares, and the one front end that needs no adapter.

One-line ``ERROR:`` reporting of bad arguments (:mod:`.arguments`), outputs written
atomically and signals turned into a clean stop (:mod:`.outputs`), and the one-shot
solver ``rps-force-solve`` (:mod:`.solve`). Below the adapters: the node, the replay,
the player and the recorder build their command lines from it.
"""
