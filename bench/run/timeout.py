"""How long a job may go without progress before it is stopped (:mod:`bench.run.pool`).

A job reports its steps after every trial; the pool restarts the job's clock at each report, so
the bound is how long the job may stay silent. A healthy job's longest silence is one trial (or
the numba compilation before its first step), so a bound that covers the whole job at a very
slow rate plus a start-up allowance cannot fire on a healthy job, while a step that never returns
(a policy that sleeps or waits on a lock) ends in bounded time as an error record of its job.
"""

from __future__ import annotations

import math

# Experiment-steps per second that even a slow plugin on a slow machine exceeds: the Python
# loop with a policy called once per row runs thousands per second on a laptop core
# (`rewardlab run` of a one-cell `policy = "learners.policy:arm_pd"` grid, `--workers 1`,
# `--log none`: steps / wall_time_s of its meta.json), so this leaves a factor above 100 for
# slower plugins (a network per row) and a machine five times slower.
SLOW_RATE = 50.0
# Before a job's first report: a fresh worker's imports and, on a cold numba cache, the
# compilation of the cell's trial loop (minutes), on a slow machine.
STARTUP_S = 900.0


def job_bound(steps: int, trials: int, seeds: int, override: float | None = None
              ) -> tuple[float, float]:
    """(seconds allowed before the first report, seconds allowed between reports) for a job of
    ``seeds`` experiments; ``override`` (``--job-timeout``) is both."""
    if override is not None:
        return float(override), float(override)
    work = math.ceil(steps * trials * seeds / SLOW_RATE)
    return STARTUP_S + work, float(work + 60)


def message(seconds: float) -> str:
    """The error record of a job stopped after ``seconds`` without progress."""
    return (f"did not finish within {seconds:g} s: no progress for {seconds:g} s (a step that "
            f"never returns?); its worker was stopped. If the job is only slow, rerun with a "
            f"larger --job-timeout SECONDS")
