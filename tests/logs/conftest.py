"""Shared set-up of the log tests: tool state kept in a temporary folder, and a smoke run.

The rerun CLI writes analytics settings under ``$XDG_CONFIG_HOME/rerun`` and
``$XDG_DATA_HOME/rerun`` on first use. rerun 0.41 turns analytics off when ``CI`` is set (the
variable ``RERUN_ANALYTICS`` is not read by this version; ``FORCE_RERUN_ANALYTICS`` forces
them on). The tests set ``CI`` and point the XDG folders at a temporary folder, in this process
and so in every subprocess they start (and ``TMPDIR``, where ``view`` writes blueprint files),
so nothing outside the test folders changes.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from logs_helpers import rewardlab

TOOL_VARS = ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "CI", "TMPDIR")


@pytest.fixture(scope="session", autouse=True)
def tool_state(tmp_path_factory) -> dict[str, str]:
    home = tmp_path_factory.mktemp("tool-home")
    (home / "tmp").mkdir()
    values = {"XDG_CONFIG_HOME": str(home / "config"), "XDG_DATA_HOME": str(home / "data"),
              "XDG_CACHE_HOME": str(home / "cache"), "CI": os.environ.get("CI", "1"),
              "TMPDIR": str(home / "tmp")}  # `view --experiment` writes its .rbl there
    saved = {k: os.environ.get(k) for k in TOOL_VARS}
    os.environ.update(values)
    yield values
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="session")
def smoke(tmp_path_factory) -> Path:
    """``rewardlab run smoke`` (two workers) into a fresh folder; tests only read it."""
    out = tmp_path_factory.mktemp("smoke-logs")
    res = rewardlab("run", "smoke", "--out", str(out), "--workers", "2", "--progress", "none")
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr, res.stderr
    return out
