"""The ``policy`` learner: an external policy ("module:callable") evaluated by a grid, through
the CLI (run, claims, report), with its checks at config time and its batch-invariance rule."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench import checks
from bench.errors import ConfigError, ContractError
from bench.plan.grid import Grid, resolve_all
from bench.run import runner
from bench.run.executor import run_grid
from bench.store import results as store
from learners.policy import Policy, PolicyConfig, arm_pd

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
ENGEL = (ROOT / "bench" / "papers" / "engel2014" / "grid.toml").read_text()


def cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(HERE)])}
    return subprocess.run([sys.executable, "-m", "bench", *args], capture_output=True,
                          text=True, env=env, cwd=cwd)


def policy_grid(tmp: Path, policy: str, name: str = "engel2014-policy", extra: str = "",
                experiments: int = 4, trials: int = 3) -> Path:
    """The engel2014 grid with the policy learner (a paper-shaped grid of another name)."""
    text = re.sub(r'name = "mlac".*', f'name = "policy"\npolicy = "{policy}"{extra}', ENGEL)
    text = text.replace('name = "engel2014"', f'name = "{name}"')
    text, n = re.subn(r"(?m)^experiments = \d+", f"experiments = {experiments}", text)
    text, m = re.subn(r"(?m)^trials = \d+", f"trials = {trials}", text)
    assert n == m == 1, "the engel2014 grid no longer sets experiments and trials at the top"
    path = tmp / f"{name}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("policy")
    grid = policy_grid(tmp, "learners.policy:arm_pd")
    res = cli("run", str(grid), "--out", str(tmp / "res"), "--workers", "2", "--progress",
              "none", "--log", "final")
    assert res.returncode == 0, res.stderr
    return tmp / "res"


def test_the_stored_actions_are_the_policys(results):
    for entry in store.read_index(results, "engel2014-policy"):
        traj = store.load_trajectories(results / "engel2014-policy" / entry["key"])
        x = traj.states[:, :, :-1].reshape(-1, 2)
        want = np.clip(arm_pd(x), -10.0, 10.0).reshape(traj.actions.shape)
        assert np.array_equal(traj.actions, want)
        # the hand-written PD law holds the arm at the target (steady-state error ~ 0)
        assert np.abs(traj.states[:, -1, -25:, 0] - np.pi / 2).max() < 1e-6


def test_an_sb3_style_predict_object_is_called_per_row(tmp_path):
    import example_policies
    example_policies.model.calls.clear()
    grid = policy_grid(tmp_path, "example_policies:model", name="sb3", experiments=3,
                       trials=1)
    # Jobs run in child processes (bench.run.pool), so count the calls of an in-process run.
    for cell in resolve_all(Grid.load(grid)):
        runner.run(cell, [0, 1, 2])
    calls = example_policies.model.calls
    assert len(calls) == 3 * 3 * 100  # 3 cells x 3 rows x 100 steps, one row at a time
    assert set(calls) == {((1, 2), True)}
    run_grid(Grid.load(grid), tmp_path / "res", workers=1, progress="none", log="none")
    entry = store.read_index(tmp_path / "res", "sb3")[0]
    traj = store.load_trajectories(tmp_path / "res" / "sb3" / entry["key"])
    # float32 actions are stored as the float64 of the float32 values
    x = traj.states[:, :, :-1].reshape(-1, 2)
    want = arm_pd(x).astype(np.float32).astype(np.float64).reshape(traj.actions.shape)
    assert np.array_equal(traj.actions, np.clip(want, -10, 10))


def test_per_row_calls_keep_a_batch_dependent_policy_batch_invariant():
    from plants.unicycle import Unicycle  # seeds differ in their goals, so in their rows
    safe = PolicyConfig(policy="example_policies:batch_mean")
    checks.check_learner(Policy, safe, Unicycle, "sparse")  # per row: row i sees row i only
    with pytest.raises(ContractError, match="depends on the batch"):
        checks.check_learner(Policy, PolicyConfig(policy="example_policies:batch_mean",
                                                  batched=True), Unicycle, "sparse")


def test_a_wrong_shape_is_a_contract_error():
    from plants.arm import Arm
    arm = Arm(Arm.Config())
    learner = Policy(PolicyConfig(policy="example_policies:wrong_shape"), arm.state_spec,
                     arm.action_spec, [], [])
    with pytest.raises(ContractError, match=r"returned shape \(1, 3\).*expected \(1, 1\)"):
        learner.act(np.zeros((2, 2)), True)


def _arm_policy(name):
    from plants.arm import Arm
    arm = Arm(Arm.Config())
    return Policy(PolicyConfig(policy=f"example_policies:{name}"), arm.state_spec,
                  arm.action_spec, [], [])


@pytest.mark.parametrize(("name", "message"), [
    ("returns_none", r"returned None at trial 4, step 0"),
    ("returns_text", r"returned a non-numeric action at trial 4, step 0 \(str:"),
    ("nan_from_step_3", r"returned a NaN action at trial 4, step 1"),
])
def test_a_none_text_or_nan_action_is_a_contract_error_naming_trial_and_step(name, message):
    """A policy's NaN is its bug (it learns nothing), stopped before the plant sees it."""
    learner = _arm_policy(name)
    learner.reset_trial(4, True)
    with pytest.raises(ContractError, match=message):
        for _ in range(3):
            learner.act(np.zeros((2, 2)), True)   # two rows: the policy's third call is step 1


def test_an_infinite_action_is_clipped_to_the_bounds():
    learner = _arm_policy("huge")
    learner.reset_trial(0, True)
    assert learner.act(np.zeros((2, 2)), True).tolist() == [[10.0], [10.0]]


@pytest.mark.parametrize(("policy", "message"), [
    ("no_colon", "is not 'module:callable'"),
    ("no_such_module_xyz:f", "cannot import module 'no_such_module_xyz'"),
    ("learners.policy:arm_pdd", "has no 'arm_pdd'. Did you mean 'arm_pd'"),
    ("example_policies:Sb3Like", "is a class"),
    ("example_policies:not_callable", "neither callable nor with a predict method"),
])
def test_a_bad_policy_string_is_one_line_exit_2_nothing_written(tmp_path, policy, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        PolicyConfig(policy=policy)
    grid = policy_grid(tmp_path, policy, name="bad")
    res = cli("run", str(grid), "--out", str(tmp_path / "res"), "--progress", "none")
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and message in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "res").exists()


def test_version_is_part_of_the_cell_key(tmp_path):
    from bench.plan.grid import resolve_all
    a = resolve_all(Grid.load(policy_grid(tmp_path, "learners.policy:arm_pd", name="a")))
    b = resolve_all(Grid.load(policy_grid(tmp_path, "learners.policy:arm_pd", name="b",
                                          extra='\nversion = "2"')))
    assert {c.key for c in a}.isdisjoint(c.key for c in b)
def test_claims_and_report_work_on_a_policy_grid(results, tmp_path):
    res = cli("claims", "engel2014", "--results", str(results), "--grid", "engel2014-policy")
    assert res.returncode in (0, 1), res.stderr  # 1: claims not as recorded (it learns nothing)
    assert "| T3-quadratic" in res.stdout and "Traceback" not in res.stderr
    # another grid's claims run under the seed it was run with: no "base seed None" anywhere
    assert "only 4 of the 200 experiments" in res.stdout and "None" not in res.stdout
    res = cli("report", str(results), "--grid", "engel2014-policy", "--paper", "engel2014",
              "-o", str(tmp_path / "rep"))
    assert res.returncode == 0, res.stderr
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "T3-quadratic" in md and "learners.policy:arm_pd" in md
    assert (tmp_path / "rep" / "fig3_8_step_responses.png").stat().st_size > 1000


