"""``rewardlab report RESULTS [--grid NAME] [--paper PAPER] -o DIR``: a self-contained HTML page
and a Markdown twin, for the results of any grid.

Built from the results folder only (no rerun). For every grid: an overview of the learning
curves and, per cell, its learning curve with a 95 % bootstrap band, the final trial's
responses, the reward components, the final-trial and (where it applies) step-response tables
and its provenance (:mod:`reports.cells`); then the grid's provenance (grid file, versions,
commit) and the commands that reproduce it. When the grid is a paper's (its claims file names
it, or ``--paper`` is given for a paper-shaped grid of another name), the paper's sections are
added: the claims table and what the paper's module ``<package>.report`` supplies (see
:func:`paper_report`). A claim that cannot be evaluated on the stored results (e.g. too few
blocks, a missing cell) is an inconclusive verdict with its error; the rest of the report is
still built. The claims are
evaluated under the claims file's base seeds that are stored; the figures and per-cell sections
show the first of them.

Grid choice: ``--grid``; else the grid of ``--paper``; else the only grid in RESULTS (with
several, a one-line error lists them).
"""

from __future__ import annotations

import base64
import dataclasses
import html
import json
import sys
import time
from collections import Counter
from pathlib import Path
from types import ModuleType
from typing import Any

# ---------------------------------------------------------------- claims
# The only part of the report that uses bench.claims.engine: it evaluates a paper's claims on a grid
# and hands back what the report shows, already rendered.
from bench.claims import engine as claims  # noqa: E402 - kept with the section that uses it
from bench.errors import ResultsError
from bench.plan import catalog
from bench.run import numeric
from bench.store import atomic
from bench.store import results as store
from reports import cells as cell_sections
from reports import sensitivity


@dataclasses.dataclass
class ClaimsPart:
    """A paper's section, rendered: what the rest of the report shows of the claims."""

    paper: str
    title: str
    report: ModuleType | None  # the paper's report module (paper_report)
    heading: str
    note: str
    markdown: str
    html: str
    check: claims.Check
    seed: int | None           # the base seed whose cells the figures show
    cells: list[Any]           # the claims engine's cells of that seed (the paper's figures)


def paper_report(paper: str) -> ModuleType | None:
    """The module ``<package>.report`` of a registered paper, None if it has none. It may
    define ``HEADING`` (the claims section's title), ``NOTE`` (a paragraph before the claims),
    ``claims_extra(results, grid, check, cells) -> (markdown, html) | None`` (more after the
    claims tables) and ``figures_of(results, grid, cells, seed, out) -> [(file, caption)]`` (the
    paper's figures, drawn into ``out`` from the claims engine's cells of base seed ``seed``)."""
    pkg = catalog.papers().get(paper)
    return pkg.submodule("report") if pkg is not None else None


def reported(paper: str) -> bool:
    """Whether ``paper`` has report sections of its own (the nightly builds its report)."""
    return paper_report(paper) is not None


def paper_of_grid(grid: str) -> str | None:
    """The paper whose claims file names ``grid``, if any."""
    for paper in claims.papers():
        if claims.load_claims(paper).grid == grid:
            return paper
    return None


def paper_grid(paper: str) -> str:
    return claims.load_claims(paper).grid


def _claims_markdown(check: claims.Check) -> list[str]:
    """A table per base seed (with the n each verdict used), the verdicts across seeds with the
    recorded ones, and the notes."""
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


def _claims_html(check: claims.Check) -> str:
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
    stability = ("" if len(check.seeds) > 1 else
                 "<p>Only one base seed is stored: seed stability is not checked.</p>")
    return (f"{stability}<table><tr><th>claim</th><th>source</th><th>paper</th>{head}"
            "<th>band</th><th>verdict</th><th>recorded</th><th>n</th><th>reason / notes</th>"
            f"</tr>{rows}</table>")


def _claims_section(paper: str, results: Path, grid: str) -> ClaimsPart:
    """Evaluate ``paper``'s claims on the stored cells of ``grid`` (under the claims file's base
    seeds that are stored) and render them. A claim that cannot be evaluated on these results
    is an inconclusive verdict with its error."""
    cf = claims.load_claims(paper)
    seeds = claims.stored_seeds(cf, results, grid)
    cells_by_seed = {s: cf.module.load_cells(Path(results), grid, s) for s in seeds}
    if not cells_by_seed[seeds[0]]:
        raise ResultsError(f"no cells of grid {grid} under {results}", f"run rewardlab run {grid}")
    check = claims.check_loaded(cf, results, grid=grid, seeds=seeds,
                                cells_by_seed=cells_by_seed)
    rep = paper_report(cf.paper)
    heading = getattr(rep, "HEADING", "Claims")
    markdown, html_ = "\n".join(_claims_markdown(check)), _claims_html(check)
    extra = getattr(rep, "claims_extra", None)
    more = extra(results, grid, check, cells_by_seed[seeds[0]]) if extra else None
    if more is not None:
        markdown += "\n\n" + more[0]
        html_ += more[1]
    intro = (f"Experiments {cf.experiments}, reading {claims.reading_text(cf.reading)}, base "
             f"seeds {', '.join(str(s) for s in seeds)}.")
    return ClaimsPart(paper=cf.paper, title=cf.title, report=rep, heading=heading,
                      note=" ".join(x for x in (getattr(rep, "NOTE", ""), intro) if x),
                      markdown=markdown, html=html_,
                      check=check, seed=seeds[0], cells=cells_by_seed[seeds[0]])


# ---------------------------------------------------------------- grid choice

def grids_in(results: Path) -> list[str]:
    return sorted(p.parent.name for p in Path(results).glob("*/index.json"))


def choose_grid(results: Path, grid: str | None, paper: str | None) -> str:
    """``grid``, else ``paper``'s grid, else the only grid in ``results`` (module docstring)."""
    found = grids_in(results)
    if grid is None and paper is not None:
        grid = paper_grid(paper)
    if grid is None:
        if len(found) == 1:
            return found[0]
        if not found:
            raise ResultsError(f"no results under {results}",
                               "give the folder that run --out wrote (it holds <grid>/index.json)")
        raise ResultsError(f"{results} holds the results of {len(found)} grids: "
                           f"{', '.join(found)}", "choose one with --grid NAME")
    if grid not in found:
        raise ResultsError(f"no results for grid '{grid}' under {results}"
                           + (f" (it holds {', '.join(found)})" if found else ""),
                           f"run rewardlab run {grid} --out {results}, or choose another --grid")
    return grid


# ---------------------------------------------------------------- build

def build(results: Path, paper: str | None = None, out: Path | None = None,
          grid: str | None = None) -> dict[str, Any]:
    """Write ``out/report.html``, ``out/report.md`` and the PNGs; returns what was written.

    All or nothing: the report is built in a temporary folder beside ``out`` and its files are
    then renamed into ``out``, the PNGs first and ``report.html`` last, so a failure part-way
    (a claim that raises, a full disk) leaves ``out`` as it was, never PNGs without the page."""
    import shutil
    import tempfile
    if out is None:
        raise ResultsError("no output folder", "give -o DIR")
    results, final = Path(results), Path(out)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=atomic.TMP_SUFFIX,
                                    dir=final.parent))
    except OSError as err:
        raise atomic.storage_error(err, final) or err from None
    counts: dict[str, Counter] = {}
    try:
        with numeric.by_subject(counts):
            res = _build(results, paper, tmp, grid)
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
    for line in numeric.reader_lines(counts):
        print(line, file=sys.stderr)
    res["out"] = final
    return res


def _build(results: Path, paper: str | None, out: Path, grid: str | None) -> dict[str, Any]:
    start = time.perf_counter()
    grid = choose_grid(results, grid, paper)
    extra: list[tuple[str, str, str, list[tuple[str, str]]]] = []
    base = sensitivity.base_grid(grid)
    varied = paper_of_grid(base) if paper is None and base is not None else None
    if varied is not None:
        analysis = sensitivity.analyse(varied, results, grid)
        figs = sensitivity.figures(analysis, out)
        extra.append((*sensitivity.section(analysis, figs), figs))
    elif paper is None:
        paper = paper_of_grid(grid)
    part = _claims_section(paper, results, grid) if paper else None
    summaries = cell_sections.load_cells(results, grid, part.seed if part else None)
    if not summaries:
        raise ResultsError(f"no cells of grid {grid} under {results}", f"run rewardlab run {grid}")

    overview = [("learning_curves.png", cell_sections.learning_curves(
        summaries, out / "learning_curves.png"))]
    paper_figs: list[tuple[str, str]] = []
    draw = getattr(part.report, "figures_of", None) if part is not None else None
    if draw is not None:
        paper_figs = draw(results, grid, part.cells, part.seed, out)
    per_cell = []
    for i, cell in enumerate(summaries):
        name = f"cell{i + 1:02d}_{cell.key}.png"
        per_cell.append((cell, name, cell_sections.cell_figure(cell, out / name)))
    prov = _provenance(results, grid, summaries)
    commands = _commands(results, grid, part.paper if part else None, prov)
    md = _markdown(grid, results, part, overview, paper_figs, per_cell, prov, commands, extra)
    atomic.write_text(out / "report.md", md)
    atomic.write_text(out / "report.html", _html(grid, results, part, overview, paper_figs,
                                                 per_cell, prov, commands, out, extra))
    if part is not None:
        atomic.write_text(out / "claims.json",
                          json.dumps(claims.as_json(part.check), indent=2) + "\n")
    figures = ([f for f, _ in overview] + [f for f, _ in paper_figs]
               + [f for *_, figs in extra for f, _ in figs] + [f for _, f, _ in per_cell])
    return {"out": out, "grid": grid, "paper": part.paper if part else None,
            "figures": figures, "check": part.check if part else None,
            "seconds": time.perf_counter() - start}


# ---------------------------------------------------------------- provenance

def _provenance(results: Path, grid: str, summaries: list[Any]) -> dict[str, Any]:
    gdir = store.grid_dir(results, grid)
    source = (gdir / "grid.toml").read_text() if (gdir / "grid.toml").exists() else None
    any_meta = next((c.meta for c in summaries if c.meta), {})
    return {"grid_file": source or "(missing)", "grid_source": source,
            "versions": any_meta.get("versions", {}), "commit": any_meta.get("git_commit"),
            "platform": any_meta.get("platform"),
            "experiments": min(len(c.seeds) for c in summaries),
            "trials": summaries[0].trials, "steps": summaries[0].steps}


def _run_command(results: Path, grid: str, prov: dict[str, Any]) -> str:
    """``rewardlab run`` of the stored grid file, with the overrides the stored cells show."""
    from bench.plan.grid import Grid
    source = prov["grid_source"]
    builtin = catalog.grids().get(grid)
    if source is not None and builtin is not None and builtin.read_text() == source:
        spec = grid
    else:
        spec = str(store.grid_dir(results, grid) / "grid.toml")
    cmd = f"rewardlab run {spec} --out {results}"
    try:
        g = Grid.parse(source, spec) if source else None
    except Exception:  # noqa: BLE001 - a stored grid file that no longer parses: no overrides
        g = None
    for key in ("experiments", "trials", "steps"):
        if g is None or getattr(g, key) != prov[key]:
            cmd += f" --{key} {prov[key]}"
    return cmd


def _commands(results: Path, grid: str, paper: str | None, prov: dict[str, Any]) -> list[str]:
    commit = prov["commit"]
    out = [f"git checkout {commit.removesuffix('-dirty')}" if commit else
           "# commit unknown (not run from a git checkout)",
           "pip install -c constraints.txt .",
           f"rewardlab run {grid} --claims --out {results}" if paper and paper_grid(paper) == grid
           else _run_command(results, grid, prov)]
    if paper:
        out.append(f"rewardlab claims {paper} --results {results}"
                   + ("" if paper_grid(paper) == grid else f" --grid {grid}"))
    out.append(f"rewardlab report {results} --grid {grid}"
               + (f" --paper {paper}" if paper and paper_grid(paper) != grid else "")
               + " -o REPORT_DIR")
    return out


def _plugins(cell: Any) -> list[tuple[str, str]]:
    doc = cell.document
    rows = []
    for sec in ("plant", "reward", "learner"):
        part = doc[sec]
        params = ", ".join(f"{k}={v}" for k, v in part["config"].items())
        rows.append((sec, f"{part['name']} v{part['version']}: {params}"))
    sched = doc["schedule"]
    rows.append(("schedule", ", ".join(f"{k}={v}" for k, v in sched.items())))
    meta = cell.meta
    rows.append(("run", f"commit {meta.get('git_commit')}, {len(cell.seeds)} experiments "
                        f"stored, wall time {meta.get('wall_time_s')} s"))
    return rows


def _tables(cell: Any) -> list[tuple[str, list[tuple[str, str]]]]:
    """(title, [(row name, value)]) of a cell's tables."""
    E = len(cell.seeds)
    out = [("final trial: mean [95 % CI] over experiments",
            [(k, cell_sections.fmt(*v, of=E)) for k, v in cell_sections.final_rows(cell).items()]
            + [("diverged experiments", f"{int(cell.diverged.sum())} of {E}")])]
    if cell_sections.step_response_applies(cell):
        rows = cell_sections.step_response_rows(cell)
        ok = int((~cell.diverged).sum())
        out.append(("step response of the final trial (first state column; "
                    "bench.claims.metrics.step_response_metrics): mean [95 % CI]",
                    [(f"{label} [{unit}]", cell_sections.fmt(*rows[k], of=ok))
                     for k, label, unit in cell_sections.STEP_COLUMNS]))
    return out


# ---------------------------------------------------------------- rendering

def _title(grid: str, part: ClaimsPart | None) -> str:
    return f"{part.title} (grid {grid})" if part else f"rewardlab report: grid {grid}"


def _markdown(grid, results, part, overview, paper_figs, per_cell, prov, commands,
              extra=()) -> str:
    lines = [f"# {_title(grid, part)}", "",
             f"Grid `{grid}`, results `{results}`: {len(per_cell)} cells x "
             f"{prov['experiments']} experiments x {prov['trials']} trials x {prov['steps']} "
             "steps." + (f" Paper `{part.paper}`." if part else ""), ""]
    if part is not None:
        lines += [f"## {part.heading}", ""]
        lines += [part.note, ""] if part.note else []
        lines += [part.markdown, ""]
    for heading, md, _, figs in extra:
        lines += [f"## {heading}", "", md, ""]
        for name, caption in figs:
            lines += [f"![{name}]({name})", "", caption, ""]
    lines += ["## Figures", ""]
    for name, caption in overview + paper_figs:
        lines += [f"![{name}]({name})", "", caption, ""]
    lines += ["## Cells", ""]
    for cell, name, caption in per_cell:
        lines += [f"### `{cell.key}` {cell.label}", "", f"![{name}]({name})", "", caption, ""]
        for title, rows in _tables(cell):
            lines += [f"{title}:", "", "| | |", "|---|---|"]
            lines += [f"| {k} | {v} |" for k, v in rows] + [""]
        lines += ["Provenance:", ""] + [f"- {k}: {v}" for k, v in _plugins(cell)] + [""]
    lines += ["## Provenance", "", f"- commit: `{prov['commit']}`",
              f"- platform: {prov['platform']}",
              "- versions: " + ", ".join(f"{k} {v}" for k, v in sorted(prov["versions"].items())),
              "", "Grid file:", "", "```toml", prov["grid_file"].rstrip(), "```", "",
              "Reproduce:", "", "```bash", *commands, "```", ""]
    return "\n".join(lines)


def _html(grid, results, part, overview, paper_figs, per_cell, prov, commands, out,
          extra=()) -> str:
    e = html.escape

    def figure(name: str, caption: str) -> str:
        data = base64.b64encode((out / name).read_bytes()).decode()
        return (f"<figure><img src='data:image/png;base64,{data}' alt='{e(name)}'>"
                f"<figcaption>{e(caption)}</figcaption></figure>")

    def table(rows: list[tuple[str, str]]) -> str:
        return "<table>" + "".join(f"<tr><td>{e(k)}</td><td>{e(v)}</td></tr>"
                                   for k, v in rows) + "</table>"

    claims_html = ""
    if part is not None:
        claims_html = (f"<h2>{e(part.heading)}</h2>"
                       + (f"<p>{e(part.note)}</p>" if part.note else "") + part.html)
    claims_html += "".join(f"<h2>{e(heading)}</h2>{body}" + "".join(figure(n, c) for n, c in figs)
                           for heading, _, body, figs in extra)
    cells_html = "".join(
        f"<h3><code>{e(cell.key)}</code> {e(cell.label)}</h3>{figure(name, caption)}"
        + "".join(f"<p>{e(title)}</p>{table(rows)}" for title, rows in _tables(cell))
        + f"<p>provenance</p>{table(_plugins(cell))}" for cell, name, caption in per_cell)
    versions = ", ".join(f"{e(k)} {e(str(v))}" for k, v in sorted(prov["versions"].items()))
    summary = (f"Grid <code>{e(grid)}</code>, results <code>{e(str(results))}</code>: "
               f"{len(per_cell)} cells x {prov['experiments']} experiments x {prov['trials']} "
               f"trials x {prov['steps']} steps."
               + (f" Paper <code>{e(part.paper)}</code>." if part else ""))
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{e(_title(grid, part))}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}
table{{border-collapse:collapse;font-size:0.85em}}td,th{{border:1px solid #ccc;padding:4px}}
tr.bad{{background:#fde8e8}}tr.ok{{background:#eefbea}}img{{max-width:100%}}
figure{{margin:1.5em 0}}pre{{background:#f6f6f6;padding:1em;overflow:auto}}</style></head>
<body><h1>{e(_title(grid, part))}</h1>
<p>{summary}</p>
{claims_html}
<h2>Figures</h2>{"".join(figure(n, c) for n, c in overview + paper_figs)}
<h2>Cells</h2>{cells_html}
<h2>Provenance</h2><p>commit <code>{e(str(prov['commit']))}</code>; {e(str(prov['platform']))};
{versions}</p>
<h3>Grid file</h3><pre>{e(prov['grid_file'])}</pre>
<h3>Reproduce</h3><pre>{e(chr(10).join(commands))}</pre></body></html>
"""
