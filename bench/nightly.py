"""``rewardlab nightly``: run grids through the cache, report, and compare with the last night.

Layout under ``--out DIR``::

    DIR/results/                 the results store shared by all nights (the cache)
    DIR/<date>/summary.json      what this night measured (claims, per-cell metrics with CIs)
    DIR/<date>/<paper>/          the report of each paper whose grid ran (report.html, .md, PNGs)

A paper's grid runs under every base seed of its claims file, with at least the claims file's
number of experiments, so its claims are checked as ``rewardlab claims`` checks them.

A regression is a claim whose verdict (reproduces / deviates / inconclusive / seed-sensitive)
changed since the previous night, or a metric of an unchanged cell whose 95 % CI no longer
overlaps the previous night's. Cells whose key changed (same axis values) are listed, not
compared: "code changed" when only the code fingerprints of the cell changed (a formula edited,
the harness changed), "configuration changed" when its parameters, versions or schedule did.
Regressions, and claims that are not as recorded in their claims file, make the command exit 1.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from bench.claims import engine as claims
from bench.claims import stats
from bench.config import canonical_json
from bench.perf import watch as perfwatch
from bench.plan.grid import Grid
from bench.plan.seeding import Role, generator
from bench.run.executor import check_out, run_grid
from bench.store import atomic, lock, schema
from bench.store import results as store
from reports.report import build, reported

LAST_TRIALS = 25


def _digest(document: dict[str, Any]) -> str:
    return hashlib.sha256(canonical_json(document).encode("ascii")).hexdigest()[:16]


def cell_metrics(results: Path, grid: str, base_seed: int) -> dict[str, dict[str, Any]]:
    """Key metrics of every cell (any plant) under ``base_seed``: the mean return over the last
    trials, with CI; the digests of the cell's configuration and of its code."""
    out = {}
    for entry in store.read_index(results, grid, base_seed):
        folder = store.grid_dir(results, grid) / entry["key"]
        trials = store.load_trials(folder)
        if trials.empty:
            continue
        document = store.read_cell(folder)["document"]
        config = {k: v for k, v in document.items() if k != "code"}
        last = trials[trials["trial"] >= trials["trial"].max() - LAST_TRIALS + 1]
        per_seed = last.groupby("seed")["return"].mean()
        values = per_seed[np.isfinite(per_seed)].to_numpy()
        metric: dict[str, Any] = {"label": entry["label"], "key": entry["key"],
                                  "config": _digest(config),
                                  "code": _digest(document.get("code", {})),
                                  "experiments": int(per_seed.size)}
        if values.size >= 2:
            iv = stats.bootstrap_ci(values, generator(base_seed, 0, Role.STATISTICS),
                                    n_resamples=2000)
            metric["final_return"] = [iv.estimate, iv.low, iv.high]
        out[entry["label"]] = metric
    return out


def _previous(out: Path, date: str) -> tuple[str, dict[str, Any]] | None:
    """The latest readable summary up to ``date``; a corrupt one (a night killed before the
    summaries were written atomically, a disk that lied) is skipped with a warning line, so it
    never blocks the nights after it."""
    nights = sorted(p.parent.name for p in out.glob("*/summary.json") if p.parent.name <= date)
    for name in reversed(nights):
        path = out / name / "summary.json"
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as err:
            doc, why = None, type(err).__name__
        else:
            why = schema.problem(doc, schema.SUMMARY)
            if why is None:
                return name, doc
        print(f"rewardlab: warning: skipping the corrupt summary {path} ({why}); comparing "
              f"with the night before it", file=sys.stderr)
    return None


def _overlap(a: list[float], b: list[float]) -> bool:
    return not (a[2] < b[1] or b[2] < a[1])


def compare(previous: dict[str, Any], current: dict[str, Any]) -> tuple[list[str], list[str]]:
    """(regressions, changed cells) between two summaries."""
    regressions, changed = [], []
    for paper, now in current["claims"].items():
        before = previous.get("claims", {}).get(paper, {})
        for cid, v in now.items():
            old = before.get(cid, {}).get("verdict")
            if old is not None and old != v["verdict"]:
                regressions.append(f"claim {paper}/{cid}: {old} -> {v['verdict']}")
    for grid, cells in current["metrics"].items():
        before = previous.get("metrics", {}).get(grid, {})
        for label, m in cells.items():
            old = before.get(label)
            if old is None:
                continue
            if old["key"] != m["key"]:
                # Not like for like: a changed cell is reported, not a regression.
                what = ("code changed" if old.get("config") == m.get("config")
                        else "configuration changed")
                changed.append(f"{grid} [{label}]: {what} ({old['key']} -> {m['key']})")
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
            wait: float = 0.0, perf: bool | None = None) -> dict[str, Any]:
    out = Path(out)
    date = date or dt.datetime.now(dt.timezone.utc).date().isoformat()
    loaded = [Grid.load(g) for g in grids]  # every grid validated before anything runs
    check_out(out)
    # One night at a time per folder: it writes DIR/<date>/ besides the grids' results (which
    # run_grid locks on its own).
    with lock.locked(out, wait=wait, what="nightly folder"):
        return _night(loaded, out, date, force, workers, progress, claims_files, log, perf)


def _night(loaded: list[Grid], out: Path, date: str, force: bool, workers: int | None,
           progress: str, claims_files: dict[str, Path] | None, log: str,
           perf: bool | None = None) -> dict[str, Any]:
    results = out / "results"
    night = out / date
    summary: dict[str, Any] = {"date": date, "grids": {}, "claims": {}, "metrics": {},
                               "reports": {}}
    failed = False
    papers = [claims.load_claims(p, (claims_files or {}).get(p)) for p in claims.papers()]
    for grid in loaded:
        mine = [cf for cf in papers if cf.grid == grid.name]
        computed: dict[str, int] = {}
        reused: dict[str, int] = {}
        errors: dict[str, int] = {}
        for variant in claims.runs_for(grid, mine):
            run = run_grid(variant, results, workers=workers, force=force, progress=progress,
                           log=log)
            failed |= run.failed
            for k, v in run.computed.items():
                computed[k] = computed.get(k, 0) + len(v)
            for k, v in run.skipped.items():
                reused[k] = reused.get(k, 0) + v
            for k, v in run.errors.items():
                errors[k] = errors.get(k, 0) + len(v)
        summary["grids"][grid.name] = {"computed": computed, "reused": reused, "errors": errors}
        summary["metrics"][grid.name] = cell_metrics(results, grid.name, grid.base_seed)
        for cf in mine:
            check = claims.check_loaded(cf, results)
            summary["claims"][cf.paper] = {
                r.claim.id: {"verdict": r.verdict, "as_recorded": r.as_recorded,
                             "recorded": (r.claim.recorded or {}).get("verdict"),
                             "problems": r.problems,
                             "by_seed": {str(s): {"verdict": v.verdict, "ours": v.ours,
                                                  "ci": v.ci, "n": v.n}
                                         for s, v in r.by_seed.items()}}
                for r in check.results}
            if reported(cf.paper):
                build(results, cf.paper, night / cf.paper)
                summary["reports"][cf.paper] = str(night / cf.paper / "report.html")
    prev = _previous(out, date)
    regressions, changed = compare(prev[1], summary) if prev else ([], [])
    regressions += perfwatch.nightly(out, date, perf)  # benchmarks vs last night (opt-in)
    unexpected = [f"claim {p}/{cid}: not as recorded: {'; '.join(v['problems'])}"
                  for p, cs in summary["claims"].items() for cid, v in cs.items()
                  if not v["as_recorded"]]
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
