"""Benchmark-session hooks: a deliberate slowdown, for testing the nightly regression check.

``REWARDLAB_PERF_SLOWDOWN="llr_query=2"`` makes every ``LLR.query``/``query_many`` call take
that many times as long (the query runs, then the call busy-waits for (factor − 1) times its
CPU time, so CPU time, which the nightly's benchmarks measure, and wall time both grow).
``tests/perf/test_perfwatch.py`` sets it in the environment of a benchmark run to prove that
``bench.perf.watch`` reports the regression. Without the variable nothing is changed.
"""

from __future__ import annotations

import functools
import os
import time

ENV = "REWARDLAB_PERF_SLOWDOWN"


def _slowed(fn, factor: float):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        start = time.process_time()
        out = fn(*args, **kwargs)
        until = start + factor * (time.process_time() - start)
        while time.process_time() < until:
            pass
        return out
    return wrapper


def pytest_configure(config):
    spec = os.environ.get(ENV, "").strip()
    if not spec:
        return
    targets = dict(part.split("=", 1) for part in spec.split(",") if "=" in part)
    factor = float(targets.get("llr_query", "1"))
    if factor != 1.0:
        from learners.llr import LLR
        LLR.query_many = _slowed(LLR.query_many, factor)
