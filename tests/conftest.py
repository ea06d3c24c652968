"""Suite-wide: the order in which modules are handed to the xdist workers.

The suite runs on every core (pytest-xdist, ``--dist loadfile``: a module stays on one worker).
Modules are handed out in collection order, so a long module collected last keeps one worker
busy while the other has nothing left: the longest modules go first (longest-first scheduling).
The list is by the CI's durations (pytest prints the slowest tests); order only, never which
tests run, and tests keep their order within a module.
"""

from __future__ import annotations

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
