"""
Compile every kernel the package's commands run into the cache, or load them from it.

``python -m rps_force_monitor.warm`` after an install or an upgrade (``scripts/test``
and ``scripts/demo`` do it), so that no command pays for compilation on its first
run: the monitor's kernels (the node's, the replay's, ``rps-force-solve``'s, the
efforts' estimate), the /tf transforms', the fatigue counts' and the load map's. Tens of
seconds when they compile, about a second when they are cached.
"""

from __future__ import annotations

import sys

from rps_force_monitor.analysis import load_map
from rps_force_monitor.core.compiled import cache_directory
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.monitoring import efforts, frames, node_cycle, rainflow
from rps_force_monitor.params.share import paper_params_file

__all__ = ['main', 'warm_up']


def warm_up() -> float:
    """Compile (or load) every kernel of every command; return the seconds it took."""
    mechanism = Mechanism.from_params_file(paper_params_file())
    return (node_cycle.warm_up_monitor(mechanism) + efforts.warm_up(mechanism)
            + frames.warm_up(mechanism.geometry) + rainflow.warm_up() + load_map.warm_up())


def main() -> int:
    """Warm the cache and say how long it took and where it is."""
    from rps_force_monitor.cli.progress import announce_compiling
    announce_compiling('rps_force_monitor.warm')
    seconds = warm_up()
    print(f'compiled kernels ready in {seconds:.1f} s (cache {cache_directory()})',
          file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
