"""The paper-claims suite: runs each paper's grid once per test session, through the harness
and its cache, into ``$REWARDLAB_CLAIMS_RESULTS`` (reused across sessions) or a temporary folder.
"""

import os
from pathlib import Path

import pytest

from bench import claims
from bench.executor import run_grid
from bench.grid import Grid

_verdicts: dict[str, dict[str, claims.Verdict]] = {}


def results_root(tmp_path_factory) -> Path:
    configured = os.environ.get("REWARDLAB_CLAIMS_RESULTS")
    return Path(configured) if configured else tmp_path_factory.mktemp("claims-results")


@pytest.fixture(scope="session")
def paper_verdicts(tmp_path_factory):
    root = results_root(tmp_path_factory)

    def get(paper: str) -> dict[str, claims.Verdict]:
        if paper not in _verdicts:
            claims_file = claims.load_claims(paper)
            # Viewer logs are tested on their own (tests/logs); the claims need the Parquet only.
            summary = run_grid(Grid.load(claims_file.grid), root, progress="lines", log="none")
            assert not summary.failed, f"grid {claims_file.grid} had failing jobs: {summary.errors}"
            _, verdicts = claims.check(paper, root)
            _verdicts[paper] = {v.claim.id: v for v in verdicts}
        return _verdicts[paper]

    return get
