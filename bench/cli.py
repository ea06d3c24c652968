"""``rewardlab``: run grids, list plugins, show cells.

Bad input prints one line on stderr naming the problem and the fix, exits 2, writes nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from bench.errors import RewardlabError

EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, instead of usage + message
        self.exit(EXIT_BAD_INPUT, f"rewardlab: error: {message}; see rewardlab "
                                  f"{self.prog.split()[-1] if ' ' in self.prog else ''} --help\n"
                  .replace("rewardlab  --help", "rewardlab --help"))


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="rewardlab", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("run", help="run a grid (a path or a built-in name: engel2014, smoke)")
    r.add_argument("grid")
    r.add_argument("--out", default="results", help="results folder (default: results)")
    r.add_argument("--workers", type=_positive, default=None,
                   help="worker processes (default: the number of cores)")
    r.add_argument("--experiments", type=_positive, default=None,
                   help="override the grid's number of experiments (seeds)")
    r.add_argument("--trials", type=_positive, default=None, help="override trials per experiment")
    r.add_argument("--steps", type=_positive, default=None, help="override steps per trial")
    r.add_argument("--force", action="store_true", help="recompute complete seeds too")
    r.add_argument("--progress", choices=("auto", "bar", "lines", "none"), default="auto")
    r.add_argument("--log", choices=("all", "final", "none"), default="all",
                   help="viewer logs (.rrd, .mcap) per job: every trial (all, the default), the "
                        "final trial and the learning curve (final), or none")
    r.add_argument("--no-rerun", action="store_true", help="write no Rerun recordings (.rrd)")
    r.add_argument("--no-mcap", action="store_true", help="write no MCAP files (.mcap)")
    r.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local worker processes (default) or a Dask cluster")
    r.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="with --executor dask: an existing scheduler (default: a LocalCluster)")

    sub.add_parser("list", help="the plugins, by kind, with their config fields and defaults")

    s = sub.add_parser("show", help="the expanded cells of a grid and their keys, without running")
    s.add_argument("grid")
    s.add_argument("--experiments", type=_positive, default=None)
    s.add_argument("--trials", type=_positive, default=None)
    s.add_argument("--steps", type=_positive, default=None)
    v = sub.add_parser("view", help="open a run's Rerun recordings in the Rerun viewer (or print "
                                    "the command when there is no display)")
    v.add_argument("path", metavar="RESULTS_DIR_OR_CELL",
                   help="a results folder, a grid folder OUT/<grid> or a cell folder")
    v.add_argument("--experiment", type=int, default=None, metavar="N",
                   help="show experiment (seed) N: its recordings, with a blueprint selecting it")
    c = sub.add_parser("claims", help="check a paper's claims against stored results")
    c.add_argument("paper", help="a paper folder under bench/papers (e.g. engel2014)")
    c.add_argument("--results", default="results", help="results folder (default: results)")
    c.add_argument("--grid", default=None,
                   help="check another grid's results (default: the paper's grid)")
    c.add_argument("--by", default=None, metavar="AXIS",
                   help="with --grid: check the claims once per value of this axis "
                        "(an ablation; prints a table, exit status 0)")
    rp = sub.add_parser("report", help="an HTML + Markdown report of a grid's stored results")
    rp.add_argument("results", help="the results folder (as given to run --out)")
    rp.add_argument("--grid", default=None,
                    help="the grid to report (default: --paper's grid, else the only grid in "
                         "RESULTS)")
    rp.add_argument("--paper", default=None,
                    help="add this paper's claims and figures (default: the paper whose grid "
                         "it is, if any)")
    rp.add_argument("-o", "--output", required=True, help="folder for report.html, .md, PNGs")
    n = sub.add_parser("nightly", help="run grids through the cache, report, compare with the "
                                       "previous night (exit 1 on a regression)")
    n.add_argument("grids", nargs="+")
    n.add_argument("--out", required=True, help="nightly folder (results/ and <date>/ inside)")
    n.add_argument("--force", action="store_true")
    n.add_argument("--date", default=None, help="the night's name (default: today, UTC)")
    n.add_argument("--workers", type=_positive, default=None)
    n.add_argument("--claims", action="append", default=[], metavar="PAPER=PATH",
                   help="check PAPER against another claims file")
    n.add_argument("--progress", choices=("auto", "bar", "lines", "none"), default="auto")
    n.add_argument("--log", choices=("all", "final", "none"), default="final",
                   help="viewer logs of the runs (default: final trial and learning curves)")
    return p


def _load_grid(args: argparse.Namespace):
    from bench.grid import Grid
    return Grid.load(args.grid).with_overrides(args.experiments, args.trials, args.steps)


def cmd_run(args: argparse.Namespace) -> int:
    from bench.executor import run_grid
    grid = _load_grid(args)
    if args.scheduler and args.executor != "dask":
        raise RewardlabError("--scheduler needs --executor dask", "add --executor dask")
    summary = run_grid(grid, Path(args.out), workers=args.workers, force=args.force,
                       progress=args.progress, log=args.log, rerun=not args.no_rerun,
                       mcap=not args.no_mcap, executor=args.executor, scheduler=args.scheduler)
    n_new = sum(len(v) for v in summary.computed.values())
    n_old = sum(summary.skipped.values())
    if n_new == 0 and not summary.failed:
        print(f"{grid.name}: all {len(summary.cells)} cells complete "
              f"({n_old} experiments already stored), nothing to compute")
    else:
        print(f"{grid.name}: computed {n_new} experiments, reused {n_old}, "
              f"in {summary.wall:.1f} s -> {Path(args.out) / grid.name}")
    for cell in summary.cells:
        errs = summary.errors.get(cell.key)
        state = f"FAILED ({len(errs)} job(s), see errors.json)" if errs else "ok"
        print(f"  {cell.key}  {cell.label}: {state}")
    if summary.failed:
        print(f"rewardlab: {sum(len(v) for v in summary.errors.values())} job(s) failed; "
              f"their error records are in the cells' errors.json", file=sys.stderr)
        return 1
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    from bench import registry
    from bench.config import describe_fields
    for kind in registry.KINDS:
        names = registry.available(kind)
        print(f"{kind}s:")
        if not names:
            print("  (none registered: is the project installed? pip install -e .)")
        for name in names:
            klass = registry.load(kind, name)
            print(f"  {name} (v{klass.VERSION}, {registry.target(kind, name)})")
            for field, tname, default in describe_fields(klass.Config):
                print(f"      {field}: {tname} = {default!r}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from bench.grid import resolve_all
    grid = _load_grid(args)
    cells = resolve_all(grid)
    print(f"grid {grid.name}: {len(cells)} cells x {grid.experiments} experiments x "
          f"{grid.trials} trials x {grid.steps} steps (base seed {grid.base_seed})")
    for cell in cells:
        doc = cell.document
        print(f"  {cell.key}  {cell.label}")
        for sec in ("plant", "reward", "learner"):
            part = doc[sec]
            params = ", ".join(f"{k}={v}" for k, v in part["config"].items())
            print(f"      {sec} {part['name']} v{part['version']}: {params}")
    return 0


def cmd_claims(args: argparse.Namespace) -> int:
    from bench import claims
    if args.by is not None:
        from bench import ablation
        rows = ablation.claims_by_axis(args.paper, Path(args.results),
                                       args.grid or claims.load_claims(args.paper).grid, args.by)
        print(ablation.table(rows, args.by))
        return 0
    claims_file, verdicts = claims.check(args.paper, Path(args.results), args.grid)
    print(f"{claims_file.paper}: {claims_file.title}")
    print(f"results: {Path(args.results) / (args.grid or claims_file.grid)}\n")
    print(claims.table(verdicts))
    notes = [v for v in verdicts if v.claim.status == "deviates" or not v.expected or v.detail]
    for v in notes:
        if v.claim.status == "deviates":
            print(f"\n{v.claim.id} deviates: {v.claim.deviation}")
        if v.detail:
            print(f"{v.claim.id}: {v.detail}")
    unexpected = [v.claim.id for v in verdicts if not v.expected]
    if unexpected:
        print(f"\nrewardlab: claims not as recorded: {', '.join(unexpected)} (a 'reproduces' "
              "claim that fails, or a 'deviates' claim that holds again: update claims.toml)",
              file=sys.stderr)
        return 1
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from bench.logs.view import view
    return view(Path(args.path), args.experiment)


def cmd_report(args: argparse.Namespace) -> int:
    from reports.report import build
    res = build(Path(args.results), args.paper, Path(args.output), grid=args.grid)
    print(f"report of grid {res['grid']}" + (f" (paper {res['paper']})" if res["paper"] else "")
          + f": {res['out'] / 'report.html'} and report.md, {len(res['figures'])} figures "
          f"({', '.join(res['figures'])}) in {res['seconds']:.1f} s")
    return 0


def cmd_nightly(args: argparse.Namespace) -> int:
    import datetime as dt

    from bench.nightly import nightly
    overrides = {}
    for item in args.claims:
        paper, sep, path = item.partition("=")
        if not sep or not path:
            raise RewardlabError(f"--claims '{item}' is not PAPER=PATH",
                                 "write e.g. --claims engel2014=my_claims.toml")
        overrides[paper] = Path(path)
    if args.date is not None:
        try:
            dt.date.fromisoformat(args.date)
        except ValueError:
            raise RewardlabError(f"--date '{args.date}' is not a date",
                                 "write YYYY-MM-DD") from None
    s = nightly(args.grids, Path(args.out), force=args.force, date=args.date,
                workers=args.workers, progress=args.progress, claims_files=overrides,
                log=args.log)
    computed = sum(n for g in s["grids"].values() for n in g["computed"].values())
    print(f"nightly {s['date']}: {len(s['grids'])} grid(s), {computed} experiments computed; "
          f"previous night: {s['previous'] or 'none'}")
    for path in s["reports"].values():
        print(f"  report: {path}")
    for line in s["changed"]:
        print(f"  changed: {line}")
    for line in s["regressions"]:
        print(f"  REGRESSION: {line}")
    for line in s["unexpected"]:
        print(f"  UNEXPECTED: {line}")
    if s["regressions"] or s["unexpected"] or s["failed_jobs"]:
        return 1
    print("  no regression")
    return 0


COMMANDS = {"run": cmd_run, "list": cmd_list, "show": cmd_show, "claims": cmd_claims,
            "report": cmd_report, "nightly": cmd_nightly, "view": cmd_view}


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("PYTHONHASHSEED", "0")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except RewardlabError as err:
        print(f"rewardlab: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("rewardlab: interrupted; complete seeds are stored, rerun to resume",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
