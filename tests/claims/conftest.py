"""The paper-claims suite: runs each paper's grid once per test session under every base seed of
its claims file, with the claims file's number of experiments, through the harness and its cache,
into ``$REWARDLAB_CLAIMS_RESULTS`` (reused across sessions) or a temporary folder.
"""

import os
from pathlib import Path

import pytest

from bench import claims
from bench.executor import run_grid
from bench.grid import Grid

_checks: dict[str, claims.Check] = {}


def results_root(tmp_path_factory) -> Path:
    configured = os.environ.get("REWARDLAB_CLAIMS_RESULTS")
    return Path(configured) if configured else tmp_path_factory.mktemp("claims-results")


@pytest.fixture(scope="session")
def paper_check(tmp_path_factory):
    root = results_root(tmp_path_factory)

    def get(paper: str) -> claims.Check:
        if paper not in _checks:
            cf = claims.load_claims(paper)
            for seed in cf.seeds:
                grid = Grid.load(cf.grid).with_overrides(experiments=cf.experiments, seed=seed)
                # Viewer logs are tested on their own (tests/logs); the claims need the Parquet.
                summary = run_grid(grid, root, progress="lines", log="none")
                assert not summary.failed, f"grid {cf.grid} (seed {seed}) had failing jobs: " \
                                           f"{summary.errors}"
            _checks[paper] = claims.check(paper, root)
        return _checks[paper]

    return get
