"""commflock: a swarm runtime and simulator in which every robot is its own OS process.

The subpackages are the architecture's floors: :mod:`commflock.bus` (the contract every
process shares), :mod:`commflock.agents`, :mod:`commflock.world` and :mod:`commflock.radio`
(the processes, each above the bus alone) and :mod:`commflock.orchestrator` (runs, logs,
views and experiments, above them all). Built-in scenarios are in
:mod:`commflock.scenarios`.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("commflock")
except PackageNotFoundError:  # imported from a source tree that was never installed
    __version__ = "0+unknown"
