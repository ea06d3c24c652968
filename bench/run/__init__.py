"""Running: the Python and compiled trial loops, executors, worker pools, progress."""
