"""``rewardlab report``: a self-contained HTML page and a Markdown twin from stored results.

Built from the results folder only (no rerun): the claims table (Tables 2 and 3 beside ours
for ``engel2014``; our thresholds for the navigation paper ``shaping``), the figures, and the
provenance (grid file, cell keys, versions, commit, commands). A claim that cannot be evaluated
on the stored results (e.g. too few blocks, a missing cell) is an inconclusive verdict with its
error in the table; the rest of the report is still built. The claims are evaluated under the
claims file's base seeds that are stored.
"""

from __future__ import annotations

import base64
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
            "reading of its arguments, and every threshold (tolerance) below is ours; the "
            "claims file says which choices were made before any run and which after a first "
            "one.")


def _cells_by_reward(results: Path, grid: str,
                     seed: int | None = None) -> tuple[dict[str, Any], dict[str, dict]]:
    trajs, records = {}, {}
    for entry in store.read_index(results, grid, seed):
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
    seeds = claims.stored_seeds(claims_file, results)
    cells_by_seed = {s: claims_file.module.load_cells(results, grid, s) for s in seeds}
    cells = cells_by_seed[seeds[0]]
    if not cells:
        raise ResultsError(f"no cells of grid {grid} under {results}", f"run rewardlab run {grid}")
    check = claims.check_loaded(claims_file, results, seeds=seeds, cells_by_seed=cells_by_seed)
    out.mkdir(parents=True, exist_ok=True)
    if navigation.is_navigation(claims_file):
        rng = generator(cells[0].base_seed, 0, Role.STATISTICS)
        figs = navigation.figures(results, grid, cells, rng, out)
    else:
        del cells  # the arm figures load the trajectories themselves
        figs = _arm_figures(results, grid, out, seeds[0])
    prov = _provenance(results, grid)
    md = _markdown(claims_file, check, figs, prov, results, grid)
    atomic.write_text(out / "report.md", md)
    atomic.write_text(out / "report.html", _html(claims_file, check, figs, prov, results,
                                                 grid, out))
    atomic.write_text(out / "claims.json", json.dumps(claims.as_json(check), indent=2) + "\n")
    return {"out": out, "figures": [f for f, _ in figs], "check": check,
            "seconds": time.perf_counter() - start}


def _arm_figures(results: Path, grid: str, out: Path,
                 seed: int | None = None) -> list[tuple[str, str]]:
    """Figs. 3-8 of the arm paper (engel2014) from the trajectories of its reward cells (under
    the first stored base seed of its claims file)."""
    from reports import figures
    trajs, records = _cells_by_reward(results, grid, seed)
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
    return ["pip install -c constraints.txt .",
            f"rewardlab run {grid} --claims --out {results}",
            f"rewardlab claims {paper} --results {results}",
            f"rewardlab report {results} --paper {paper} -o REPORT_DIR"]


def _claims_heading(claims_file) -> tuple[str, str]:
    """The claims section's heading and the note under it."""
    from reports import navigation
    if navigation.is_navigation(claims_file):
        return "Claims (the thresholds are ours: the paper gives no numbers)", NAV_NOTE
    return "Claims (Tables 2 and 3 beside ours)", ""


def _claims_markdown(check: claims.Check) -> list[str]:
    """The claims section: a table per base seed (with the n each verdict used), the verdicts
    across seeds with the recorded ones, and the notes."""
    lines = []
    for seed in check.seeds:
        title = f"Base seed {seed}" if seed is not None else "Verdicts"
        lines += [f"### {title}", "", claims.table([r.by_seed[seed] for r in check.results]),
                  ""]
    lines += ["### Verdicts across base seeds", ""]
    if len(check.seeds) < 2:
        lines += ["Only one base seed is stored: seed stability is not checked "
                  "(`rewardlab run GRID --seed N`).", ""]
    lines += [claims.summary_table(check), ""]
    for r in check.results:
        if r.claim.comment:
            lines.append(f"- **{r.claim.id}**: {r.claim.comment}")
        for seed, v in r.by_seed.items():
            if v.reasons:
                lines.append(f"- {r.claim.id} (seed {seed}): {v.reasons}")
    lines += ["", "Tolerances and their reasons:", ""]
    lines += [f"- {r.claim.id}: {r.claim.reason}" for r in check.results]
    return lines


def _markdown(claims_file, check, figs, prov, results, grid) -> str:
    heading, note = _claims_heading(claims_file)
    lines = [f"# {claims_file.title}", "", f"Paper `{claims_file.paper}`, grid `{grid}`, "
             f"results `{results}`, experiments {claims_file.experiments}, reading "
             f"{claims.reading_text(claims_file.reading)}.", "", f"## {heading}", ""]
    lines += [note, ""] if note else []
    lines += _claims_markdown(check)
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


def _html(claims_file, check, figs, prov, results, grid, out) -> str:
    e = html.escape
    head = "".join(f"<th>seed {e(str(s))}: ours</th><th>95 % CI</th><th>verdict</th>"
                   for s in check.seeds)
    rows = ""
    for r in check.results:
        first = next(iter(r.by_seed.values()))
        per_seed = "".join(f"<td>{e(v.ours)}</td><td>{e(v.ci)}</td><td>{e(v.label)}</td>"
                           for v in r.by_seed.values())
        why = "; ".join(x for x in (r.claim.comment, *[v.reasons for v in r.by_seed.values()])
                        if x) or r.claim.reason
        rec = (r.claim.recorded or {}).get("verdict", "(none)")
        rows += (f"<tr class='{'ok' if r.as_recorded else 'bad'}'><td>{e(r.claim.id)}</td>"
                 f"<td>{e(r.claim.source)}</td><td>{e(first.paper)}</td>{per_seed}"
                 f"<td>{e(first.band)}</td><td><b>{e(r.verdict)}</b></td><td>{e(rec)}</td>"
                 f"<td>{first.n}</td><td>{e(why)}</td></tr>")
    heading, note = _claims_heading(claims_file)
    images = "".join(
        f"<figure><img src='data:image/png;base64,"
        f"{base64.b64encode((out / name).read_bytes()).decode()}' alt='{e(name)}'>"
        f"<figcaption>{e(caption)}</figcaption></figure>" for name, caption in figs)
    cells = "".join(f"<li><code>{e(c['key'])}</code> {e(c['label'])}</li>" for c in prov["cells"])
    versions = ", ".join(f"{e(k)} {e(str(v))}" for k, v in sorted(prov["versions"].items()))
    commands = "\n".join(_commands(results, grid, claims_file.paper))
    stability = ("" if len(check.seeds) > 1 else
                 "<p>Only one base seed is stored: seed stability is not checked.</p>")
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{e(claims_file.title)}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto}}
table{{border-collapse:collapse;font-size:0.8em}}td,th{{border:1px solid #ccc;padding:4px}}
tr.bad{{background:#fde8e8}}tr.ok{{background:#eefbea}}img{{max-width:100%}}
figure{{margin:1.5em 0}}pre{{background:#f6f6f6;padding:1em;overflow:auto}}</style></head>
<body><h1>{e(claims_file.title)}</h1>
<p>Paper <code>{e(claims_file.paper)}</code>, grid <code>{e(grid)}</code>,
results <code>{e(str(results))}</code>, experiments {e(str(claims_file.experiments))},
reading {e(claims.reading_text(claims_file.reading))}.</p>
<h2>{e(heading)}</h2>{f"<p>{e(note)}</p>" if note else ""}{stability}
<table><tr><th>claim</th><th>source</th><th>paper</th>{head}<th>band</th><th>verdict</th>
<th>recorded</th><th>n</th><th>reason / notes</th></tr>{rows}</table>
<h2>Figures</h2>{images}
<h2>Provenance</h2><p>commit <code>{e(str(prov['commit']))}</code>; {e(str(prov['platform']))};
{versions}</p><ul>{cells}</ul>
<h3>Grid file</h3><pre>{e(prov['grid_file'])}</pre>
<h3>Reproduce</h3><pre>{e(commands)}</pre></body></html>
"""
