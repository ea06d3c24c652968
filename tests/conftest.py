"""Suite-wide: the order in which modules are handed to the xdist workers.

The suite runs on every core (pytest-xdist, ``--dist loadfile``: a module stays on one worker).
Modules are handed out in collection order, so a long module collected last keeps one worker
busy while the other has nothing left: the longest modules go first (longest-first scheduling).
The list is by the CI's durations (pytest prints the slowest tests); order only, never which
tests run, and tests keep their order within a module.

Tests marked ``nightly`` repeat, for more plugins, what CI checks on one (the edit-in-place
checks of the second and third reward of a module, of the second learner of a module and of
SAC's update, MLAC's Python loop with a reward without kernels, whose compile is the costliest
of the suite): they run with ``REWARDLAB_NIGHTLY=1``
(the nightly workflow), and are skipped otherwise.
"""

from __future__ import annotations

import os

import pytest

NIGHTLY_ENV = "REWARDLAB_NIGHTLY"

LONGEST_FIRST = (
    "tests/claims/test_shaping_claims.py",
    "tests/reports/test_report_navigation.py",
    "tests/reports/test_report_nightly.py",
    "tests/harness/test_fused.py",
    "tests/harness/test_edit_in_place_arm.py",
    "tests/harness/test_edit_in_place_navigation.py",
    "tests/claims/test_engel2014_claims.py",
    "tests/faults/test_storage.py",
    "tests/harness/test_dask.py",
    "tests/logs/test_logs_resume.py",
    "tests/reports/test_report_sensitivity.py",
    "tests/logs/test_logs_kill.py",
    "tests/faults/test_concurrency.py",
    "tests/faults/test_workers.py",
    "tests/harness/test_integrity.py",
    "tests/perf/test_perfwatch.py",
)


def pytest_collection_modifyitems(session, config, items):
    rank = {path: i for i, path in enumerate(LONGEST_FIRST)}

    def key(item):
        path = item.nodeid.split("::", 1)[0]
        return rank.get(path, len(rank))

    items[:] = sorted(items, key=key)  # stable: the rest keeps its order
    if os.environ.get(NIGHTLY_ENV) != "1":
        skip = pytest.mark.skip(reason=f"a nightly check: runs with {NIGHTLY_ENV}=1")
        for item in items:
            if item.get_closest_marker("nightly"):
                item.add_marker(skip)
