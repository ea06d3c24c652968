"""The navigation (shaping) report: claims with our thresholds, paths, goal rates, R̄."""

import json
import re
from pathlib import Path

import pytest

from bench.claims import engine as claims
from bench.cli import main
from bench.plan.grid import Grid
from bench.run.executor import run_grid
from reports import report

# Named "shaping" so the paper's claims apply; no robotis cell, so some claims cannot be
# evaluated, and so few blocks that the others are noise: the report must still be built.
SMALL_SHAPING = """
name = "shaping"
seed = 5
experiments = 3
trials = 20
steps = 100
continuing = true
greedy_final = false

[plant]
name = "unicycle"

[learner]
name = "differential_ac"

[reward]
name = "sparse"

[grid]
reward.name = ["sparse", "shaped"]
learner = [{ name = "differential_ac" }, { name = "discounted_ac", gamma = 0.9 }]
"""

FIGURES = ("nav_paths.png", "nav_goal_rates.png", "nav_avg_reward.png")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("nav")
    grid = tmp / "shaping.toml"
    grid.write_text(SMALL_SHAPING)
    out = tmp / "results"
    run_grid(Grid.load(grid), out, workers=1, progress="none", log="none")
    return out


def test_shaping_is_reported_nightly():
    assert report.reported("shaping") and report.reported("engel2014")


def test_report_writes_html_markdown_and_navigation_figures(results, tmp_path, capsys):
    assert main(["report", str(results), "--paper", "shaping", "-o", str(tmp_path)]) == 0
    # the paper's 3 figures, the learning-curve overview and one figure per cell (4 cells)
    assert "8 figures" in capsys.readouterr().out
    for name in ("report.html", "report.md", *FIGURES):
        assert (tmp_path / name).stat().st_size > 1000, name
    html = (tmp_path / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(list(tmp_path.glob("*.png"))) == 8
    assert "the paper gives no numbers" in html
    md = (tmp_path / "report.md").read_text()
    assert "thresholds are ours" in md and "```toml" in md and 'name = "shaping"' in md
    assert "Tables 2 and 3" not in md
    for name in FIGURES:
        assert f"![{name}]({name})" in md


def test_claims_that_cannot_be_evaluated_are_shown_not_raised(results, tmp_path):
    # The grid has no robotis cell: those claims are inconclusive with their error.
    res = report.build(results, "shaping", tmp_path)
    by_id = {r.claim.id: r for r in res["check"].results}
    assert set(by_id) == {c.id for c in claims.load_claims("shaping").claims}
    failed = {i for i, r in by_id.items() if any(v.error for v in r.by_seed.values())}
    assert failed == {"N2-settled-robotis", "N2-matches-robotis", "N3-robotis"}
    assert all(by_id[i].verdict == "inconclusive" and not by_id[i].as_recorded for i in failed)
    md = (tmp_path / "report.md").read_text()
    assert "N3-robotis (seed None): not evaluated" in md
    stored = json.loads((tmp_path / "claims.json").read_text())
    errors = {v["claim"]: v["error"] for v in stored["by_seed"]["None"]}
    assert "robotis" in errors["N3-robotis"] and errors["N1"] == ""


def test_evaluated_claims_equal_the_claims_engine(results, tmp_path):
    check = claims.check("shaping", results, seeds=(None,))
    res = report.build(results, "shaping", tmp_path)
    assert [v.as_dict() for v in res["check"].verdicts] == [v.as_dict() for v in check.verdicts]
    table = claims.table(check.verdicts)
    assert table in (tmp_path / "report.md").read_text()


def test_navigation_figures_read_only_what_they_need(results, tmp_path, monkeypatch):
    # No figure loads whole trajectories (the full grid stores ~1.3 GB of states).
    from bench.store import results as store

    def forbidden(*args, **kwargs):
        raise AssertionError("load_trajectories called")

    monkeypatch.setattr(store, "load_trajectories", forbidden)
    monkeypatch.setattr(store, "load_steps", forbidden)
    res = report.build(results, "shaping", tmp_path)
    assert [f for f in res["figures"] if f.startswith("nav_")] == list(FIGURES)
    assert len(res["figures"]) == 1 + len(FIGURES) + 4  # overview, paper, one per cell


def test_paths_pick_the_differential_cells_and_label_learners(results):
    from bench.papers.shaping import figures as navigation
    cells = claims.load_claims("shaping").module.load_cells(results, "shaping", None)
    chosen = navigation._differential(cells)
    assert [navigation.reward_of(c) for c in chosen] == ["sparse", "shaped"]
    assert {navigation.learner_of(c) for c in chosen} == {"differential_ac"}
    assert "discounted_ac γ=0.9" in {navigation.learner_of(c) for c in cells}


def test_engel_report_still_builds_without_navigation_figures(tmp_path):
    engel = (Path(__file__).parents[2] / "bench" / "papers" / "engel2014" / "grid.toml")
    text = re.sub(r'name = "mlac".*', 'name = "random"', engel.read_text())
    text = re.sub(r"trials = \d+.*", "trials = 30",
                  text.replace("experiments = 50", "experiments = 4"))
    grid = tmp_path / "engel.toml"
    grid.write_text(text)
    out = tmp_path / "results"
    run_grid(Grid.load(grid), out, workers=1, progress="none", log="none")
    res = report.build(out, "engel2014", tmp_path / "rep")
    assert not any(f.startswith("nav_") for f in res["figures"])
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "Tables 2 and 3 beside ours" in md and "thresholds are ours" not in md
    assert not any(v.error for v in res["check"].verdicts)
    assert "Optimal-control reference" not in md  # no oracle results stored


def test_engel_report_shows_the_oracle_row_beside_tables_2_and_3(tmp_path, monkeypatch):
    monkeypatch.setenv("REWARDLAB_ORACLE_CACHE", str(tmp_path / "cache"))
    engel = (Path(__file__).parents[2] / "bench" / "papers" / "engel2014" / "grid.toml")
    text = re.sub(r'name = "mlac".*', 'name = "random"', engel.read_text())
    text = re.sub(r"(?m)^trials = \d+.*", "trials = 30",
                  re.sub(r"(?m)^experiments = \d+", "experiments = 4", text))
    (tmp_path / "engel.toml").write_text(text)
    oracle = (Path(__file__).parents[2] / "bench" / "papers" / "engel2014" / "oracle" / "grid.toml")
    # the contract checker's coarse grid: a few seconds per reward
    coarse = ('name = "oracle"\npoints = [24, 25]\nactions = 9\nsearch_actions = 9\n'
              'refine = 4\ntolerance = 1e-6')
    (tmp_path / "oracle.toml").write_text(oracle.read_text().replace('name = "oracle"', coarse))
    out = tmp_path / "results"
    for g in ("engel.toml", "oracle.toml"):
        run_grid(Grid.load(tmp_path / g), out, workers=1, progress="none", log="none")
    report.build(out, "engel2014", tmp_path / "rep")
    md = (tmp_path / "rep" / "report.md").read_text()
    section = md.split("### Optimal-control reference", 1)[1].split("\n\n")
    table = next(part for part in section if part.startswith("| reward"))
    rows = table.splitlines()[2:]  # below the header and its rule
    assert [r.split("|")[1].strip() for r in rows] == ["quadratic", "absolute", "sqrt"]
    assert "0.1416" in rows[0] and "rad" in rows[0].split("|")[4]
    assert "Optimal-control reference" in (tmp_path / "rep" / "report.html").read_text()
