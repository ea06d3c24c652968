"""rewardlab's harness: grids, seeding, the runner, executors, the results store and the CLI.

Importing :mod:`bench` loads no plugin; plugins are found through entry points by
:mod:`bench.plan.registry` one name at a time.
"""

__version__ = "0.1.0"
