"""Reports from stored results, and nightly runs with regression detection."""

import json
import re
from pathlib import Path

import pytest

from bench.claims import engine as claims
from bench.cli import main
from bench.plan.grid import Grid
from bench.run.executor import run_grid

ENGEL = (Path(__file__).parents[2] / "bench" / "papers" / "engel2014" / "grid.toml").read_text()


def small_engel(tmp_path: Path, learner: str = "random", extra: str = "") -> Path:
    """The engel2014 grid with few seeds and trials (the report needs the grid's name)."""
    text = re.sub(r'name = "mlac".*', f'name = "{learner}"{extra}', ENGEL)
    assert f'name = "{learner}"' in text
    text = re.sub(r"trials = \d+.*", "trials = 30",
                  text.replace("experiments = 50", "experiments = 6"))
    path = tmp_path / f"engel-{learner}{len(extra)}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rep")
    out = tmp / "results"
    run_grid(Grid.load(small_engel(tmp)), out, workers=1, progress="none")
    return out


def test_report_writes_html_markdown_and_figures(results, tmp_path):
    assert main(["report", str(results), "--paper", "engel2014", "-o", str(tmp_path)]) == 0
    for name in ("report.html", "report.md", "fig3_8_step_responses.png",
                 "fig7_learning_curves.png", "fig4_5_cumulative_parts.png",
                 "fig6_normalised_discounted.png"):
        assert (tmp_path / name).stat().st_size > 1000, name
    html = (tmp_path / "report.html").read_text()
    pngs = list(tmp_path.glob("*.png"))
    assert len(pngs) == 4 + 1 + 3  # the paper's figures, the overview, one per cell
    assert html.count("data:image/png;base64,") == len(pngs)  # self-contained
    md = (tmp_path / "report.md").read_text()
    assert "T3-quadratic" in md and "engel2014" in md and "```toml" in md


def test_report_numbers_equal_the_claims_command(results, tmp_path, capsys):
    main(["report", str(results), "--paper", "engel2014", "-o", str(tmp_path)])
    capsys.readouterr()
    main(["claims", "engel2014", "--results", str(results), "--seed", "2014"])
    printed = capsys.readouterr().out
    check = claims.check("engel2014", results, seeds=(2014,))
    table = claims.table([r.by_seed[2014] for r in check.results])
    assert table in printed
    assert table in (tmp_path / "report.md").read_text()
    stored = json.loads((tmp_path / "claims.json").read_text())
    assert stored == json.loads(json.dumps(claims.as_json(check)))
    assert "Only one base seed is stored" in (tmp_path / "report.md").read_text()


def test_claims_json_and_the_seed_it_lacks(results, capsys):
    assert main(["claims", "engel2014", "--results", str(results), "--seed", "2014",
                 "--format", "json"]) == 1  # nothing recorded for these results
    doc = json.loads(capsys.readouterr().out)
    assert doc["seeds"] == [2014] and len(doc["by_seed"]["2014"]) == len(doc["claims"])
    row = doc["by_seed"]["2014"][0]
    assert {"claim", "verdict", "n", "parts"} <= set(row)
    assert {"estimate", "low", "high", "band"} <= set(row["parts"][0])
    # The second base seed of the claims file was never run: one line, exit 2.
    assert main(["claims", "engel2014", "--results", str(results)]) == 2
    err = capsys.readouterr().err
    assert "base seed 77" in err and "--seed 77" in err and len(err.strip().splitlines()) == 1


def _forced_claims(tmp_path: Path, results: Path, factor: float) -> Path:
    """A claims file whose one claim is centred on our own value times ``factor``, recorded
    on these results (so a nightly checks it as recorded)."""
    from bench.papers.engel2014 import paper
    cells = paper.load_cells(results, "engel2014", 2014)
    quad = next(c for c in cells if c.axes["reward.name"] == "quadratic")
    ours = float(paper.steady_state_error(quad, {}).values.mean())
    path = tmp_path / f"claims-{factor}.toml"
    path.write_text(f'''paper = "engel2014"
title = "forced"
grid = "engel2014"
experiments = 6
seeds = [2014]
[reading]
normalisation = "minmax"
greedy_in_curve = false
[[claim]]
id = "forced"
kind = "within"
metric = "steady_state_error"
cells = {{ "reward.name" = "quadratic" }}
paper = {ours * factor}
tolerance = 0.5
reason = "a test claim"
''')
    claims.record(claims.check("engel2014", results, claims_file=path))
    return path


def test_nightly_twice_then_changed_cell_then_forced_claim(tmp_path, capsys):
    grid = small_engel(tmp_path)
    night = tmp_path / "nightly"
    # night 1 computes, with a claims file that holds on these results
    run_grid(Grid.load(grid), night / "results", workers=1, progress="none")
    holds = _forced_claims(tmp_path, night / "results", 1.0)
    args = ["nightly", str(grid), "--out", str(night), "--workers", "1", "--progress", "none",
            "--claims", f"engel2014={holds}"]
    assert main(args + ["--date", "2026-12-01"]) == 0
    before = {p: p.stat().st_mtime_ns for p in (night / "results").rglob("*.parquet")}
    assert main(args + ["--date", "2026-12-02"]) == 0
    out = capsys.readouterr().out
    assert "0 experiments computed" in out and "no regression" in out
    assert {p: p.stat().st_mtime_ns for p in (night / "results").rglob("*.parquet")} == before
    assert (night / "2026-12-02" / "engel2014" / "report.html").is_file()
    # a copy of the grid with a changed learner parameter: its cells are reported as changed
    changed = small_engel(tmp_path, "fixed", '\ngain = [10.0, 0.5]')
    run_grid(Grid.load(changed), night / "results", workers=1, progress="none")
    holds = _forced_claims(tmp_path, night / "results", 1.0)
    assert main(["nightly", str(changed), "--out", str(night), "--workers", "1", "--progress",
                 "none", "--date", "2026-12-03", "--claims", f"engel2014={holds}"]) == 0
    out = capsys.readouterr().out
    assert out.count("configuration changed") == 3
    # a claim forced to fail: its verdict changes, a regression, exit 1
    fails = tmp_path / "claims-fails.toml"
    text = holds.read_text()
    fails.write_text(re.sub(r"^paper = ([0-9.e+-]+)$",
                            lambda m: f"paper = {100 * float(m.group(1))}", text, flags=re.M))
    code = main(["nightly", str(changed), "--out", str(night), "--workers", "1", "--progress",
                 "none", "--date", "2026-12-04", "--claims", f"engel2014={fails}"])
    out = capsys.readouterr().out
    assert code == 1 and "REGRESSION: claim engel2014/forced: " in out and "-> deviates" in out
    summary = json.loads((night / "2026-12-04" / "summary.json").read_text())
    assert summary["previous"] == "2026-12-03" and summary["regressions"]


def test_nightly_tells_code_changes_from_configuration_changes():
    from bench import nightly
    old = {"claims": {}, "metrics": {"g": {"a": {"key": "k1", "config": "c1", "code": "x1"},
                                           "b": {"key": "k2", "config": "c2", "code": "x2"}}}}
    new = {"claims": {}, "metrics": {"g": {"a": {"key": "k3", "config": "c1", "code": "x9"},
                                           "b": {"key": "k4", "config": "c5", "code": "x2"}}}}
    regressions, changed = nightly.compare(old, new)
    assert not regressions
    assert changed == ["g [a]: code changed (k1 -> k3)", "g [b]: configuration changed (k2 -> k4)"]
