"""``rewardlab report RESULTS [--grid NAME]`` on grids that are no paper's: smoke, a
navigation grid; the per-cell numbers against bench.claims.stats / bench.claims.metrics, the grid choice and
the printed reproduce command."""

from __future__ import annotations

import shlex

import numpy as np
import pytest

from bench.claims import metrics
from bench.cli import main
from bench.plan.grid import Grid
from bench.run.executor import run_grid
from bench.store import results as store
from reports import cells as cell_sections
from reports import report

NAV = """
name = "navrep"
seed = 5
experiments = 3
trials = 4
steps = 100
continuing = true
greedy_final = false

[plant]
name = "unicycle"

[learner]
name = "differential_ac"

[reward]
name = "shaped"

[grid]
reward.name = ["sparse", "shaped"]
"""


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("any") / "results"
    run_grid(Grid.load("smoke").with_overrides(experiments=3), out, workers=1, progress="none",
             log="none")
    return out


def test_smoke_report_writes_html_markdown_and_a_figure_per_cell(results, tmp_path, capsys):
    assert main(["report", str(results), "-o", str(tmp_path)]) == 0  # the only grid: smoke
    printed = capsys.readouterr().out
    assert printed.startswith("report of grid smoke:") and "7 figures" in printed
    index = store.read_index(results, "smoke")
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == sorted(["learning_curves.png"] + [f"cell{i + 1:02d}_{c['key']}.png"
                                                      for i, c in enumerate(index)])
    for name in pngs:
        assert (tmp_path / name).stat().st_size > 5000, name
    html = (tmp_path / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(pngs)
    md = (tmp_path / "report.md").read_text()
    for c in index:
        assert f"### `{c['key']}` {c['label']}" in md
    assert md.count("step response of the final trial") == 6  # every smoke cell is the arm
    assert "Claims" not in md and not (tmp_path / "claims.json").exists()
    assert "quadratic v1: p=[0.0], q=[5.0, 0.1]" in md  # provenance: plugins and versions


def test_per_cell_numbers_are_bench_stats_and_bench_metrics(results):
    for entry in store.read_index(results, "smoke"):
        folder = results / "smoke" / entry["key"]
        cell = cell_sections.load_cell(folder, entry["label"])
        traj = store.load_trajectories(folder)
        assert np.array_equal(cell.returns, traj.returns)
        assert np.array_equal(cell.final_states, traj.states[:, -1])
        for name, part in traj.components.items():
            assert np.allclose(cell.parts[name], part.sum(axis=2))
        mean, lo, hi = cell_sections.learning_band(cell)
        assert np.array_equal(mean, traj.returns.mean(axis=0))
        assert np.all((lo <= mean + 1e-9) & (mean <= hi + 1e-9))
        rows = cell_sections.step_response_rows(cell)
        sr = metrics.step_response_metrics(traj.states[:, -1, :, 0], np.pi, np.pi / 2, 0.02)
        for key in ("rise_time", "settling_time", "overshoot", "reach_time"):
            v = getattr(sr, key)
            v = v[np.isfinite(v)]
            assert rows[key][3] == v.size
            if v.size:
                assert np.isclose(rows[key][0], v.mean())


def test_the_reproduce_command_reproduces_the_results(results, tmp_path):
    report.build(results, None, tmp_path / "rep")
    md = (tmp_path / "rep" / "report.md").read_text()
    run = next(line for line in md.splitlines() if line.startswith("rewardlab run "))
    args = shlex.split(run)[1:]
    assert args[:2] == ["run", "smoke"] and "--experiments" in args  # 3 of the grid's 4
    args[args.index("--out") + 1] = str(tmp_path / "again")
    assert main(args + ["--progress", "none", "--log", "none"]) == 0
    for entry in store.read_index(results, "smoke"):
        a = store.load_trajectories(results / "smoke" / entry["key"])
        b = store.load_trajectories(tmp_path / "again" / "smoke" / entry["key"])
        assert np.array_equal(a.states, b.states) and np.array_equal(a.actions, b.actions)


def test_a_navigation_grid_gets_the_generic_sections_without_whole_trajectories(
        tmp_path, monkeypatch):
    grid = tmp_path / "navrep.toml"
    grid.write_text(NAV)
    out = tmp_path / "results"
    run_grid(Grid.load(grid), out, workers=1, progress="none", log="none")

    def forbidden(*args, **kwargs):
        raise AssertionError("whole trajectories loaded")

    monkeypatch.setattr(store, "load_trajectories", forbidden)
    res = report.build(out, None, tmp_path / "rep")
    assert res["paper"] is None and len(res["figures"]) == 3
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "step response" not in md  # no angle set-point: the table does not apply
    assert "| goal events |" in md and "| collision events |" in md


def test_several_grids_need_grid_and_a_missing_one_is_named(results, tmp_path, capsys):
    other = results.parent / "two"
    run_grid(Grid.load("smoke").with_overrides(experiments=2, trials=1), other,
             workers=1, progress="none", log="none")
    grid = tmp_path / "g.toml"
    grid.write_text(NAV.replace('"navrep"', '"nav2"').replace("trials = 4", "trials = 1"))
    run_grid(Grid.load(grid), other, workers=1, progress="none", log="none")
    capsys.readouterr()
    assert main(["report", str(other), "-o", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "2 grids: nav2, smoke" in err and "--grid" in err
    assert main(["report", str(other), "--grid", "nope", "-o", str(tmp_path / "x")]) == 2
    assert "no results for grid 'nope'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert main(["report", str(other), "--grid", "nav2", "-o", str(tmp_path / "y")]) == 0
