"""A paper from another distribution: found through the ``rewardlab.papers`` entry point.

The fixture ``tests/fixtures/thirdpaper`` is a package (its grid, claims, one metric, one
figure) beside a ``thirdpaper-0.1.dist-info`` whose ``entry_points.txt`` registers it; on the
PYTHONPATH of a CLI subprocess, importlib.metadata finds it as an installed distribution. The
harness files never name it.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]
FIXTURE = ROOT / "tests" / "fixtures" / "thirdpaper"


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The fixture copied into a temporary site folder (``--record`` writes its claims file)
    and an environment whose PYTHONPATH holds that folder."""
    site = tmp_path_factory.mktemp("site")
    for item in FIXTURE.iterdir():
        shutil.copytree(item, site / item.name)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(site), *filter(None, [os.environ.get("PYTHONPATH")])]))
    return site, env


def rewardlab(args, env, cwd):
    return subprocess.run([sys.executable, "-m", "bench", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_harness_files_do_not_name_the_third_paper():
    hits = subprocess.run(["git", "grep", "-l", "-i", "thirdpaper", "--", "bench", "reports",
                           "plants", "rewards", "learners", "pyproject.toml"],
                          cwd=ROOT, capture_output=True, text=True)
    assert hits.returncode == 1 and hits.stdout == "", hits.stdout


def test_run_claims_report_of_a_paper_from_another_distribution(installed, tmp_path):
    site, env = installed
    without = rewardlab(["run", "thirdpaper", "--out", "res"], dict(os.environ), tmp_path)
    assert without.returncode == 2 and "no grid file 'thirdpaper'" in without.stderr

    run = rewardlab(["run", "thirdpaper", "--out", "res", "--log", "none", "--progress",
                     "none"], env, tmp_path)
    assert run.returncode == 0, run.stderr
    assert len(list((tmp_path / "res" / "thirdpaper").glob("*/cell.json"))) == 2

    record = rewardlab(["claims", "thirdpaper", "--results", "res", "--record"], env, tmp_path)
    assert record.returncode == 0, record.stderr
    assert "C1-closer" in record.stdout
    assert "[claim.recorded]" in (site / "thirdpaper" / "claims.toml").read_text()
    check = rewardlab(["claims", "thirdpaper", "--results", "res"], env, tmp_path)
    assert check.returncode == 0, check.stdout + check.stderr

    report = rewardlab(["report", "res", "-o", "rep"], env, tmp_path)
    assert report.returncode == 0, report.stderr
    assert "(paper thirdpaper)" in report.stdout
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## Claims of the third paper" in md and "C1-closer" in md
    assert "![third_final_angles.png](third_final_angles.png)" in md
    assert (tmp_path / "rep" / "third_final_angles.png").stat().st_size > 1000
    # the report's reproduce commands name the built-in grid, as for the project's papers
    assert "rewardlab run thirdpaper --claims --out res" in md
