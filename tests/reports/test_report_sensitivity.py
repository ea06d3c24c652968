"""The sensitivity section of the report (reports/sensitivity.py) on a small copy of the
engel2014-sensitivity grid: its variants evaluated by the claims engine, a tornado figure per
claim, the verdict-change table, and its numbers checked against the stored trajectories."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from bench.claims import metrics
from bench.plan.grid import Grid
from bench.run.executor import run_grid
from bench.store import results as store
from reports import report, sensitivity

GRID = Path(__file__).parents[2] / "bench" / "papers" / "engel2014" / "sensitivity" / "grid.toml"
VARIANTS = '[{}, { "learner.sigma" = 0.5 }, { "learner.sigma" = 2.0 }]'


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("sensitivity")
    text = GRID.read_text()
    for key, value in (("experiments", 4), ("trials", 5), ("steps", 30)):
        text = re.sub(rf"(?m)^{key} = \d+", f"{key} = {value}", text)
    text, n = re.subn(r"variant = \[.*?\n\]", f"variant = {VARIANTS}", text, flags=re.S)
    assert n == 1
    (d / "grid.toml").write_text(text)
    run_grid(Grid.load(d / "grid.toml"), d / "out", workers=1, progress="none", log="none")
    return d / "out"


def test_every_variant_is_evaluated_on_its_own_cells(results):
    a = sensitivity.analyse("engel2014", results, "engel2014-sensitivity")
    assert [c.label for c in a.changes] == ["learner.sigma=0.5", "learner.sigma=2.0"]
    assert [c.side for c in a.changes] == ["lower", "higher"]
    assert a.baseline.label == "baseline" and a.experiments == 4
    ids = [c.id for c in a.claims]
    assert "T3-quadratic" in ids and all(set(ch.verdicts) == set(ids) for ch in a.changes)
    # the T3 estimate of each variant is the mean steady-state error of that variant's stored
    # quadratic cell, computed here from the trajectories directly
    for change, setting in ((a.baseline, {}), (a.changes[0], {"learner.sigma": 0.5}),
                            (a.changes[1], {"learner.sigma": 2.0})):
        entry = next(e for e in store.read_index(results, "engel2014-sensitivity")
                     if e["axes"] == {"reward.name": "quadratic", "variant": setting})
        traj = store.load_trajectories(store.grid_dir(results, "engel2014-sensitivity")
                                       / entry["key"])
        sse = metrics.steady_state_error(traj.states[~traj.diverged, -1, :, 0], np.pi / 2,
                                         last=25)
        part = change.verdicts["T3-quadratic"].parts[0]
        assert part.estimate == pytest.approx(float(np.mean(sse)), rel=1e-12)
    # sigma changes the learner's exploration, so the variants' numbers differ
    assert a.changes[0].verdicts["T3-quadratic"].parts[0].estimate != \
        a.changes[1].verdicts["T3-quadratic"].parts[0].estimate


def test_report_has_a_tornado_per_claim_and_the_verdict_change_table(results, tmp_path):
    res = report.build(results, None, tmp_path / "rep", grid="engel2014-sensitivity")
    a = sensitivity.analyse("engel2014", results, "engel2014-sensitivity")
    tornadoes = [f for f in res["figures"] if f.startswith("sensitivity_")]
    assert tornadoes == [f"sensitivity_{c.id}.png" for c in a.claims]
    for name in tornadoes:
        assert (tmp_path / "rep" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (tmp_path / "rep" / "report.md").read_text()
    section = md.split("## Sensitivity of the claims", 1)[1].split("\n## ", 1)[0]
    table = section.split("Verdict changes:", 1)[1].split("Estimates per change:", 1)[0]
    rows = [r for r in table.strip().splitlines()[2:]]
    assert [r.split("|")[1].strip() for r in rows] == [c.id for c in a.claims]
    for row, claim in zip(rows, a.claims):
        base = a.baseline.verdicts[claim.id]
        moved = [ch.label for ch in a.changes if ch.verdicts[claim.id].verdict != base.verdict]
        cell = row.split("|")[4]
        assert all(m in cell for m in moved) and (moved or "none" in cell)
    assert "Sensitivity of the claims" in (tmp_path / "rep" / "report.html").read_text()


def test_a_grid_without_variants_is_refused(tmp_path):
    from bench.errors import ResultsError
    text = re.sub(r"(?ms)^variant = \[.*?\n\]\n?", "", GRID.read_text())
    for key, value in (("experiments", 2), ("trials", 3), ("steps", 30)):
        text = re.sub(rf"(?m)^{key} = \d+", f"{key} = {value}", text)
    (tmp_path / "g.toml").write_text(text)
    run_grid(Grid.load(tmp_path / "g.toml"), tmp_path / "out", workers=1, progress="none",
             log="none")
    with pytest.raises(ResultsError, match="no 'variant' axis"):
        sensitivity.analyse("engel2014", tmp_path / "out", "engel2014-sensitivity")
