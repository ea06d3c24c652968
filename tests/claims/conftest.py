"""The paper-claims suite: runs each paper's grid once per test session under every base seed of
its claims file's budget, with that budget's number of experiments, through the harness and its
cache, into ``$REWARDLAB_CLAIMS_RESULTS`` (reused across sessions) or a temporary folder.

The budget is ``$REWARDLAB_CLAIMS_TIER``: ``quick`` (the default: the claims files' ``[quick]``
budget, what CI affords) or ``full`` (the verdicts that count; the nightly's budget, about an
hour on two cores).
"""

import os
from pathlib import Path

import pytest

from bench.claims import engine as claims
from bench.plan.grid import Grid
from bench.run.executor import run_grid

_checks: dict[str, claims.Check] = {}


def tier() -> str:
    return os.environ.get("REWARDLAB_CLAIMS_TIER", "quick").strip() or "quick"


def results_root(tmp_path_factory) -> Path:
    configured = os.environ.get("REWARDLAB_CLAIMS_RESULTS")
    return Path(configured) if configured else tmp_path_factory.mktemp("claims-results")


@pytest.fixture(scope="session")
def paper_check(tmp_path_factory):
    root = results_root(tmp_path_factory)

    def get(paper: str) -> claims.Check:
        if paper not in _checks:
            cf = claims.load_claims(paper, tier=tier())
            for seed in cf.seeds:
                grid = Grid.load(cf.grid).with_overrides(experiments=cf.experiments, seed=seed)
                # Viewer logs are tested on their own (tests/logs); the claims need the Parquet.
                summary = run_grid(grid, root, progress="lines", log="none")
                assert not summary.failed, f"grid {cf.grid} (seed {seed}) had failing jobs: " \
                                           f"{summary.errors}"
            _checks[paper] = claims.check(paper, root, tier=tier())
        return _checks[paper]

    return get
