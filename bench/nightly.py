"""``rewardlab nightly``: run grids through the cache, report, and compare with the last night.

Layout under ``--out DIR``::

    DIR/results/                 the results store shared by all nights (the cache)
    DIR/<date>/summary.json      what this night measured (claims, per-cell metrics with CIs)
    DIR/<date>/<paper>/          the report of each paper whose grid ran (report.html, .md, PNGs)

A regression is a claim whose verdict changed since the previous night, or a metric of an
unchanged cell whose 95 % CI no longer overlaps the previous night's; cells whose configuration
changed (same axis values, another key) are listed as changed, not compared. Regressions, and claims that disagree with their
recorded status, make the command exit 1.
"""

from __future__ import annotations

import datetime as dt
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from bench import atomic, claims, perfwatch, stats, store
from bench.executor import run_grid
from bench.grid import Grid
from bench.seeding import Role, generator

LAST_TRIALS = 25


def cell_metrics(results: Path, grid: str, base_seed: int) -> dict[str, dict[str, Any]]:
    """Key metrics of every cell (any plant): the mean return over the last trials, with CI."""
    out = {}
    for entry in store.read_index(results, grid):
        folder = store.grid_dir(results, grid) / entry["key"]
        trials = store.load_trials(folder)
        if trials.empty:
            continue
        last = trials[trials["trial"] >= trials["trial"].max() - LAST_TRIALS + 1]
        per_seed = last.groupby("seed")["return"].mean()
        values = per_seed[np.isfinite(per_seed)].to_numpy()
        metric: dict[str, Any] = {"label": entry["label"], "key": entry["key"],
                                  "experiments": int(per_seed.size)}
        if values.size >= 2:
            iv = stats.bootstrap_ci(values, generator(base_seed, 0, Role.STATISTICS), n_resamples=2000)
            metric["final_return"] = [iv.estimate, iv.low, iv.high]
        out[entry["label"]] = metric
    return out


def _previous(out: Path, date: str) -> tuple[str, dict[str, Any]] | None:
    nights = sorted(p.parent.name for p in out.glob("*/summary.json") if p.parent.name <= date)
    if not nights:
        return None
    name = nights[-1]
    return name, json.loads((out / name / "summary.json").read_text())


def _overlap(a: list[float], b: list[float]) -> bool:
    return not (a[2] < b[1] or b[2] < a[1])


def compare(previous: dict[str, Any], current: dict[str, Any]) -> tuple[list[str], list[str]]:
    """(regressions, changed cells) between two summaries."""
    regressions, changed = [], []
    for paper, now in current["claims"].items():
        before = previous.get("claims", {}).get(paper, {})
        for cid, v in now.items():
            if cid in before and before[cid]["holds"] != v["holds"]:
                regressions.append(f"claim {paper}/{cid}: {'holds' if before[cid]['holds'] else 'fails'}"
                                   f" -> {'holds' if v['holds'] else 'fails'} ({v['ours']})")
    for grid, cells in current["metrics"].items():
        before = previous.get("metrics", {}).get(grid, {})
        for label, m in cells.items():
            old = before.get(label)
            if old is None:
                continue
            if old["key"] != m["key"]:
                # Not like for like: a changed configuration is reported, not a regression.
                changed.append(f"{grid} [{label}]: configuration changed "
                               f"({old['key']} -> {m['key']})")
                continue
            if "final_return" in m and "final_return" in old and not _overlap(
                    m["final_return"], old["final_return"]):
                regressions.append(
                    f"{grid} [{label}] final_return {m['final_return'][0]:.4g} "
                    f"[{m['final_return'][1]:.4g}, {m['final_return'][2]:.4g}] vs "
                    f"{old['final_return'][0]:.4g} [{old['final_return'][1]:.4g}, "
                    f"{old['final_return'][2]:.4g}]: CIs do not overlap")
    return regressions, changed


def nightly(grids: list[str], out: Path, force: bool = False, date: str | None = None,
            workers: int | None = None, progress: str = "auto",
            claims_files: dict[str, Path] | None = None, log: str = "final",
            perf: bool | None = None) -> dict[str, Any]:
    from reports.report import REPORTED, build
    out = Path(out)
    date = date or dt.datetime.now(dt.timezone.utc).date().isoformat()
    loaded = [Grid.load(g) for g in grids]  # every grid validated before anything runs
    results = out / "results"
    night = out / date
    summary: dict[str, Any] = {"date": date, "grids": {}, "claims": {}, "metrics": {},
                               "reports": {}}
    failed = False
    for grid in loaded:
        run = run_grid(grid, results, workers=workers, force=force, progress=progress, log=log)
        failed |= run.failed
        summary["grids"][grid.name] = {
            "computed": {k: len(v) for k, v in run.computed.items()},
            "reused": run.skipped, "errors": {k: len(v) for k, v in run.errors.items()}}
        summary["metrics"][grid.name] = cell_metrics(results, grid.name, grid.base_seed)
        for paper_dir in sorted(p.parent for p in claims.PAPERS.glob("*/claims.toml")):
            paper = paper_dir.name
            cf = claims.load_claims(paper, (claims_files or {}).get(paper))
            if cf.grid != grid.name:
                continue
            verdicts = claims.evaluate(cf, claims.cells_for(cf, results, grid.name))
            summary["claims"][paper] = {
                v.claim.id: {"holds": v.holds, "expected": v.expected, "status": v.claim.status,
                             "ours": v.ours, "ci": v.ci} for v in verdicts}
            if paper in REPORTED:
                build(results, paper, night / paper)
                summary["reports"][paper] = str(night / paper / "report.html")
    prev = _previous(out, date)
    regressions, changed = compare(prev[1], summary) if prev else ([], [])
    regressions += perfwatch.nightly(out, date, perf)  # benchmarks vs last night (opt-in)
    unexpected = [f"claim {p}/{cid}: status {v['status']} but it "
                  f"{'holds' if v['holds'] else 'fails'}"
                  for p, cs in summary["claims"].items() for cid, v in cs.items()
                  if not v["expected"]]
    summary.update(previous=prev[0] if prev else None, regressions=regressions, changed=changed,
                   unexpected=unexpected, failed_jobs=failed)
    atomic.write_text(night / "summary.json", json.dumps(summary, indent=2, default=_json) + "\n")
    return summary


def _json(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    raise TypeError(type(x))
