"""Fault injection: the CLI in subprocesses, under the faults of the issue "fault tolerance".

Every subprocess is bounded by a timeout (a hang fails the test, it never hangs the suite).
The deliberately broken plugins of ``faultplugins.py`` are registered through a throw-away
distribution on ``PYTHONPATH`` that only these subprocesses see. Tool state (Rerun analytics)
stays in a temporary folder, as in ``tests/logs``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))

import faultplugins  # noqa: E402

# The small grid most tests run: three cells, the arm, seconds of compute.
FAULTS_GRID = """name = "faults"
seed = 7
experiments = 2
trials = 3
steps = 20
[plant]
name = "arm"
[learner]
name = "{learner}"
[reward]
name = "quadratic"
[grid]
reward.name = {rewards}
"""
REWARDS = '["quadratic", "absolute", "sqrt"]'
# Named engel2014, so that claims and report read it (their grid); 26 trials x 30 steps is the
# least those metrics accept.
ENGEL_GRID = """name = "engel2014"
seed = 7
experiments = 3
trials = 26
steps = 30
[plant]
name = "arm"
[learner]
name = "random"
[reward]
name = "quadratic"
[grid]
reward.name = ["quadratic", "absolute", "sqrt"]
"""


def grid_text(learner: str = "fixed", rewards: str = REWARDS, name: str = "faults") -> str:
    return FAULTS_GRID.format(learner=learner, rewards=rewards).replace(
        'name = "faults"', f'name = "{name}"', 1)


@pytest.fixture(scope="session")
def fault_env(tmp_path_factory) -> dict[str, str]:
    """The environment of every subprocess: the fault plugins' distribution on PYTHONPATH,
    tool state in a temporary folder, no display."""
    base = tmp_path_factory.mktemp("fault-env")
    dist = base / "site" / "faultplugins-0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: faultplugins\nVersion: 0\n")
    lines = []
    for group, eps in faultplugins.ENTRY_POINTS.items():
        lines += [f"[{group}]", *(f"{k} = {v}" for k, v in eps.items())]
    (dist / "entry_points.txt").write_text("\n".join(lines) + "\n")
    (base / "tmp").mkdir()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(base / "site"), str(HERE),
                                                        str(ROOT)]),
           "CI": os.environ.get("CI", "1"), "XDG_CONFIG_HOME": str(base / "config"),
           "XDG_DATA_HOME": str(base / "data"), "XDG_CACHE_HOME": str(base / "cache"),
           "TMPDIR": str(base / "tmp"), "PYTHONDONTWRITEBYTECODE": "1"}
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "REWARDLAB_TEST_PAUSE_LOG", "REWARDLAB_DEBUG"):
        env.pop(var, None)
    return env


class CLI:
    """``python -m bench ...`` with the fault environment, bounded by ``timeout``."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env

    def __call__(self, *args: str, timeout: float = 120, env: dict[str, str] | None = None,
                 **kwargs) -> subprocess.CompletedProcess:
        try:
            return subprocess.run([sys.executable, "-m", "bench", *map(str, args)],
                                  capture_output=True, text=True, cwd=ROOT, timeout=timeout,
                                  env={**self.env, **(env or {})}, **kwargs)
        except subprocess.TimeoutExpired as err:
            pytest.fail(f"rewardlab {' '.join(map(str, args))} hung (> {timeout} s): "
                        f"{(err.stderr or b'')[-2000:]!r}")

    def popen(self, *args: str, env: dict[str, str] | None = None, **kwargs) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", "bench", *map(str, args)], cwd=ROOT,
                                env={**self.env, **(env or {})}, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, **kwargs)


@pytest.fixture(scope="session")
def cli(fault_env) -> CLI:
    return CLI(fault_env)


@pytest.fixture(scope="session")
def grids(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("grids")
    (d / "faults.toml").write_text(grid_text())
    (d / "engel.toml").write_text(ENGEL_GRID)
    return d


@pytest.fixture(scope="session")
def reference(cli, grids, tmp_path_factory) -> Path:
    """An undisturbed run of the faults grid (two workers, every log)."""
    out = tmp_path_factory.mktemp("reference")
    res = cli("run", grids / "faults.toml", "--out", out, "--workers", "2", "--progress", "none")
    assert res.returncode == 0, res.stderr
    assert res.stderr == "", res.stderr
    return out


@pytest.fixture(scope="session")
def engel_reference(cli, grids, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("engel-reference")
    res = cli("run", grids / "engel.toml", "--out", out, "--workers", "2", "--progress", "none",
              "--log", "none")
    assert res.returncode == 0, res.stderr
    return out


def copy_results(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, symlinks=True)
    return dst
