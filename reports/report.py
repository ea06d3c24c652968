"""``rewardlab report``: a self-contained HTML page and a Markdown twin from stored results.

Built from the results folder only (no rerun): the claims table (Tables 2 and 3 beside ours
for ``engel2014``; our thresholds for the navigation paper ``shaping``), the figures, and the
provenance (grid file, cell keys, versions, commit, commands). A claim that cannot be evaluated
on the stored results (e.g. too few blocks, a missing cell) is shown as such in the table; the
rest of the report is still built.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import json
import time
from pathlib import Path
from typing import Any

from bench import atomic, claims, store
from bench.errors import ResultsError
from bench.seeding import Role, generator

REPORTED = ("engel2014", "shaping")  # papers with figures (the nightly builds their reports)

NAV_NOTE = ("The paper gives no numbers and no experiment: claims N1–N3 are our measurable "
            "reading of its arguments, and every threshold (tolerance) below is ours, fixed "
            "before the grid was run.")


@dataclasses.dataclass
class FailedVerdict(claims.Verdict):
    """A claim whose evaluation raised on these results: shown, never counted as expected."""

    error: str = ""

    @property
    def expected(self) -> bool:
        return False

    @property
    def label(self) -> str:
        return "not evaluated (error)"


def evaluate(claims_file: claims.ClaimsFile, cells: list[Any]) -> list[claims.Verdict]:
    """:func:`bench.claims.evaluate` claim by claim: a claim that raises (too little data, a
    cell missing from the grid) becomes a :class:`FailedVerdict` instead of ending the report.
    Each claim draws from its own stream, so the verdicts equal ``claims.check``'s."""
    verdicts: list[claims.Verdict] = []
    for claim in claims_file.claims:
        try:
            verdicts += claims.evaluate(dataclasses.replace(claims_file, claims=(claim,)), cells)
        except Exception as err:  # noqa: BLE001 - any failure of one claim is reported
            msg = f"{type(err).__name__}: {err}"
            verdicts.append(FailedVerdict(claim, False, ours="(not evaluated)", ci="–",
                                          paper="–", tolerance=_tolerance(claim), detail=msg,
                                          error=msg))
    return verdicts


def _tolerance(claim: claims.Claim) -> str:
    return "–" if claim.tolerance is None else f"ours: {claim.tolerance:g}"


def _cells_by_reward(results: Path, grid: str) -> tuple[dict[str, Any], dict[str, dict]]:
    trajs, records = {}, {}
    for entry in store.read_index(results, grid):
        folder = store.grid_dir(results, grid) / entry["key"]
        record = store.read_cell(folder)
        name = record["document"]["reward"]["name"]
        if len(entry["axes"]) > 1 or name in trajs:
            continue  # ablation axes: the report shows the paper's cells
        trajs[name] = store.load_trajectories(folder)
        records[name] = record
    return trajs, records


def _provenance(results: Path, grid: str) -> dict[str, Any]:
    gdir = store.grid_dir(results, grid)
    metas = {}
    for entry in store.read_index(results, grid):
        meta_path = gdir / entry["key"] / "meta.json"
        if meta_path.exists():
            metas[entry["key"]] = store._read_json(meta_path)  # corrupt: one line, no traceback
    any_meta = next(iter(metas.values()), {})
    return {"grid_file": (gdir / "grid.toml").read_text() if (gdir / "grid.toml").exists()
            else "(missing)",
            "cells": store.read_index(results, grid),
            "versions": any_meta.get("versions", {}), "commit": any_meta.get("git_commit"),
            "platform": any_meta.get("platform"),
            "wall": {k: m.get("wall_time_s") for k, m in metas.items()}}


def build(results: Path, paper: str, out: Path) -> dict[str, Any]:
    """Write ``out/report.html``, ``out/report.md`` and the PNGs; returns what was written.

    All or nothing: the report is built in a temporary folder beside ``out`` and its files are
    then renamed into ``out``, the PNGs first and ``report.html`` last, so a failure part-way
    (a claim that raises, a full disk) leaves ``out`` as it was, never PNGs without the page."""
    import shutil
    import tempfile
    results, final = Path(results), Path(out)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=atomic.TMP_SUFFIX,
                                    dir=final.parent))
    except OSError as err:
        raise atomic.storage_error(err, final) or err from None
    try:
        res = _build(results, paper, tmp)
        final.mkdir(parents=True, exist_ok=True)
        names = sorted(p.name for p in tmp.iterdir())
        last = ("report.md", "claims.json", "report.html")
        for name in [n for n in names if n not in last] + [n for n in last if n in names]:
            (tmp / name).replace(final / name)
    except Exception as err:
        failure = atomic.storage_error(err, final)
        if failure is not None:
            raise failure from None
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    res["out"] = final
    return res


def _build(results: Path, paper: str, out: Path) -> dict[str, Any]:
    from reports import navigation
    start = time.perf_counter()
    claims_file = claims.load_claims(paper)
    grid = claims_file.grid
    cells = claims.cells_for(claims_file, results)
    if not cells:
        raise ResultsError(f"no cells of grid {grid} under {results}", f"run rewardlab run {grid}")
    verdicts = evaluate(claims_file, cells)
    out.mkdir(parents=True, exist_ok=True)
    if navigation.is_navigation(claims_file):
        first = cells[0].document
        rng = generator(int(first["schedule"]["base_seed"]), 0, Role.STATISTICS)
        figs = navigation.figures(results, grid, cells, rng, out)
    else:
        del cells  # the arm figures load the trajectories themselves
        figs = _arm_figures(results, grid, out)
    prov = _provenance(results, grid)
    md = _markdown(claims_file, verdicts, figs, prov, results, grid)
    atomic.write_text(out / "report.md", md)
    atomic.write_text(out / "report.html", _html(claims_file, verdicts, figs, prov, results,
                                                 grid, out))
    atomic.write_text(out / "claims.json", json.dumps(
        [{"id": v.claim.id, "holds": v.holds, "status": v.claim.status, "ours": v.ours,
          "ci": v.ci, "paper": v.paper, "values": v.values,
          **({"error": v.error} if isinstance(v, FailedVerdict) else {})} for v in verdicts],
        indent=2, default=float) + "\n")
    return {"out": out, "figures": [f for f, _ in figs], "verdicts": verdicts,
            "seconds": time.perf_counter() - start}


def _arm_figures(results: Path, grid: str, out: Path) -> list[tuple[str, str]]:
    """Figs. 3-8 of the arm paper (engel2014) from the trajectories of its reward cells."""
    from reports import figures
    trajs, records = _cells_by_reward(results, grid)
    if not trajs:
        raise ResultsError(f"no cells of grid {grid} under {results}", f"run rewardlab run {grid}")
    first = next(iter(records.values()))["document"]
    target = float(first["reward"]["config"]["target"][0])
    q = tuple(first["reward"]["config"]["q"])
    gamma = float(first["schedule"]["discount"])
    rng = generator(int(first["schedule"]["base_seed"]), 0, Role.STATISTICS)
    figs: list[tuple[str, str]] = []

    def fig(name: str, draw: Any, *args: Any) -> None:
        path = out / name
        caption = draw(*args, path)
        figs.append((name, caption))

    fig("fig3_8_step_responses.png", figures.step_responses, trajs, target)
    fig("fig7_learning_curves.png", figures.learning_curves, trajs, rng)
    if "quadratic" in trajs:
        fig("fig4_5_cumulative_parts.png", figures.cumulative_parts, trajs["quadratic"], target,
            gamma)
        fig("fig6_normalised_discounted.png", figures.normalised_discounted_rewards,
            trajs["quadratic"], target, q, gamma)
    return figs


def _commands(results: Path, grid: str, paper: str) -> list[str]:
    return ["pip install -c constraints.txt .", f"rewardlab run {grid} --out {results}",
            f"rewardlab claims {paper} --results {results}",
            f"rewardlab report {results} --paper {paper} -o REPORT_DIR"]


def _claims_heading(claims_file) -> tuple[str, str]:
    """The claims section's heading and the note under it."""
    from reports import navigation
    if navigation.is_navigation(claims_file):
        return "Claims (the thresholds are ours: the paper gives no numbers)", NAV_NOTE
    return "Claims (Tables 2 and 3 beside ours)", ""


def _markdown(claims_file, verdicts, figs, prov, results, grid) -> str:
    heading, note = _claims_heading(claims_file)
    lines = [f"# {claims_file.title}", "", f"Paper `{claims_file.paper}`, grid `{grid}`, "
             f"results `{results}`.", "", f"## {heading}", ""]
    lines += [note, ""] if note else []
    lines += [claims.table(verdicts), ""]
    for v in verdicts:
        if isinstance(v, FailedVerdict):
            lines += [f"- **{v.claim.id} could not be evaluated** on these results: {v.error}"]
        elif v.claim.status == "deviates":
            lines += [f"- **{v.claim.id} deviates**: {v.claim.deviation}"]
    lines += ["", "Tolerances and their reasons:", ""]
    lines += [f"- {v.claim.id}: {v.tolerance}; {v.claim.reason}" for v in verdicts]
    lines += ["", "## Figures", ""]
    for name, caption in figs:
        lines += [f"![{name}]({name})", "", caption, ""]
    lines += ["## Provenance", "", f"- commit: `{prov['commit']}`",
              f"- platform: {prov['platform']}",
              "- versions: " + ", ".join(f"{k} {v}" for k, v in sorted(prov["versions"].items())),
              "", "Cells:", ""]
    lines += [f"- `{c['key']}` {c['label']}" for c in prov["cells"]]
    lines += ["", "Grid file:", "", "```toml", prov["grid_file"].rstrip(), "```", "",
              "Reproduce:", "", "```bash", *_commands(results, grid, claims_file.paper), "```",
              ""]
    return "\n".join(lines)


def _why(v: claims.Verdict) -> str:
    if isinstance(v, FailedVerdict):
        return f"not evaluated: {v.error}"
    return v.claim.deviation if v.claim.status == "deviates" else v.claim.reason


def _html(claims_file, verdicts, figs, prov, results, grid, out) -> str:
    e = html.escape
    rows = "".join(
        f"<tr class='{'ok' if v.expected else 'bad'}'><td>{e(v.claim.id)}</td>"
        f"<td>{e(v.claim.source)}</td><td>{e(v.paper)}</td><td>{e(v.ours)}</td>"
        f"<td>{e(v.ci)}</td><td>{e(v.tolerance)}</td><td>{e(v.label)}</td>"
        f"<td>{e(_why(v))}</td></tr>" for v in verdicts)
    heading, note = _claims_heading(claims_file)
    images = "".join(
        f"<figure><img src='data:image/png;base64,"
        f"{base64.b64encode((out / name).read_bytes()).decode()}' alt='{e(name)}'>"
        f"<figcaption>{e(caption)}</figcaption></figure>" for name, caption in figs)
    cells = "".join(f"<li><code>{e(c['key'])}</code> {e(c['label'])}</li>" for c in prov["cells"])
    versions = ", ".join(f"{e(k)} {e(str(v))}" for k, v in sorted(prov["versions"].items()))
    commands = "\n".join(_commands(results, grid, claims_file.paper))
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{e(claims_file.title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}
table{{border-collapse:collapse;font-size:0.85em}}td,th{{border:1px solid #ccc;padding:4px}}
tr.bad{{background:#fde8e8}}tr.ok{{background:#eefbea}}img{{max-width:100%}}
figure{{margin:1.5em 0}}pre{{background:#f6f6f6;padding:1em;overflow:auto}}</style></head>
<body><h1>{e(claims_file.title)}</h1>
<p>Paper <code>{e(claims_file.paper)}</code>, grid <code>{e(grid)}</code>,
results <code>{e(str(results))}</code>.</p>
<h2>{e(heading)}</h2>{f"<p>{e(note)}</p>" if note else ""}
<table><tr><th>claim</th><th>source</th><th>paper</th><th>ours</th><th>95 % CI</th>
<th>tolerance</th><th>verdict</th><th>reason / deviation</th></tr>{rows}</table>
<h2>Figures</h2>{images}
<h2>Provenance</h2><p>commit <code>{e(str(prov['commit']))}</code>; {e(str(prov['platform']))};
{versions}</p><ul>{cells}</ul>
<h3>Grid file</h3><pre>{e(prov['grid_file'])}</pre>
<h3>Reproduce</h3><pre>{e(commands)}</pre></body></html>
"""
