"""Fault injection: the CLI in subprocesses, under the faults of the issue "fault tolerance".

Every subprocess is bounded by a timeout (a hang fails the test, it never hangs the suite).
The deliberately broken plugins of ``faultplugins.py`` are registered through a throw-away
distribution on ``PYTHONPATH`` that only these subprocesses see. Tool state (Rerun analytics)
stays in a temporary folder, as in ``tests/logs``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))

import faultplugins  # noqa: E402

# The grid the tests run: the engel2014 layout (named so, for claims and report, which read the
# grid of that name), tiny: 3 cells x 3 experiments, 26 trials x 30 steps (the least the
# paper's metrics accept), a random learner: a second of compute, a few processes' start-up.
GRID = """name = "{name}"
seed = 7
experiments = 3
trials = 26
steps = 30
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


def grid_text(learner: str = "random", rewards: str = REWARDS, name: str = "engel2014") -> str:
    return GRID.format(learner=learner, rewards=rewards, name=name)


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

    def popen(self, *args: str, env: dict[str, str] | None = None, terminal: bool = False,
              **kwargs) -> subprocess.Popen:
        """``terminal``: start it as a shell in a terminal would, with Ctrl-C (SIGINT) at its
        default action. A test runner started in the background of a shell without job
        control (as a CI job may be) inherits SIGINT *ignored*, and rewardlab rightly keeps an
        inherited ignore (like any program run under ``nohup`` or ``cmd &``): a Ctrl-C test
        would then see a run that never stops."""
        if terminal:
            kwargs["preexec_fn"] = _default_sigint
        return subprocess.Popen([sys.executable, "-m", "bench", *map(str, args)], cwd=ROOT,
                                env={**self.env, **(env or {})}, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, **kwargs)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="session")
def cli(fault_env) -> CLI:
    return CLI(fault_env)


@pytest.fixture(scope="session")
def grids(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("grids")
    (d / "engel.toml").write_text(grid_text())
    return d


@pytest.fixture(scope="session")
def reference(cli, grids, tmp_path_factory) -> Path:
    """An undisturbed run of the grid (two workers, every log)."""
    out = tmp_path_factory.mktemp("reference")
    res = cli("run", grids / "engel.toml", "--out", out, "--workers", "2", "--progress", "none")
    assert res.returncode == 0, res.stderr
    assert res.stderr == "", res.stderr
    return out


def copy_results(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, symlinks=True)
    return dst
