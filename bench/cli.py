"""``rewardlab``: run grids, list plugins, show cells.

Bad input prints one line on stderr naming the problem and the fix, exits 2, writes nothing.

Each command imports the modules that do its work when it runs (the lines marked "lazy"):
between them they bring numpy, numba, pyarrow, scipy, matplotlib, the entry-point machinery
and the file utilities, whose import would otherwise delay ``rewardlab --help`` and every
other command.
"""

from __future__ import annotations

import argparse
import datetime as dt
import errno
import json
import os
import signal
import sys
import threading
from collections import Counter
from pathlib import Path

from bench.errors import PluginError, RewardlabError
from bench.run import numeric

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130   # 128 + SIGINT
EXIT_TERMINATED = 143    # 128 + SIGTERM
EXIT_BROKEN_PIPE = 141   # 128 + SIGPIPE: what `seq 9999 | head -1` gives seq
DEBUG_ENV = "REWARDLAB_DEBUG"   # set: show the traceback of a storage error too


class Terminated(BaseException):
    """SIGTERM, raised where the main thread is, so that every ``finally`` runs: workers and
    writer processes are stopped, temporary files removed, the lock released."""


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number of seconds") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number above 0, got {text}")
    return value


def _nonnegative_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number of seconds") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return value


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


def _non_negative(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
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
    r.add_argument("--seed", type=_non_negative, default=None, metavar="N",
                   help="override the grid's base seed (a second seed for the seed-stability "
                        "check; both sets of results are kept)")
    r.add_argument("--force", action="store_true", help="recompute complete seeds too")
    r.add_argument("--claims", action="store_true",
                   help="run what the grid's paper claims need: every base seed of its claims "
                        "file, with the claims file's number of experiments")
    r.add_argument("--quick", action="store_true",
                   help="with --claims: the claims file's quick budget (what the test suite runs)")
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
    r.add_argument("--wait", type=_nonnegative_seconds, default=0.0, metavar="SECONDS",
                   help="if another rewardlab process writes this grid's results folder, wait "
                        "up to SECONDS for it (default: 0, exit 2 at once)")
    r.add_argument("--job-timeout", type=_positive_seconds, default=None, metavar="SECONDS",
                   help="stop a job (an error record of its cell) after SECONDS without "
                        "progress, compilation included (default: from the job's size, "
                        "never less than 15 minutes; either executor)")
    r.add_argument("--memory-limit", default=None, metavar="SIZE",
                   help="refuse jobs estimated to need more memory, e.g. 8GiB (default: "
                        "$REWARDLAB_MEMORY_LIMIT, else 80%% of the RAM)")

    sub.add_parser("list", help="the plugins, by kind, with their config fields and defaults")

    s = sub.add_parser("show", help="the expanded cells of a grid and their keys, without running")
    s.add_argument("grid")
    s.add_argument("--experiments", type=_positive, default=None)
    s.add_argument("--trials", type=_positive, default=None)
    s.add_argument("--steps", type=_positive, default=None)
    s.add_argument("--seed", type=_non_negative, default=None, metavar="N")
    vf = sub.add_parser("verify", help="check every stored file of a results folder against "
                                       "its manifest (sha256), Parquet page checksums, logs")
    vf.add_argument("results", help="a results folder, a grid folder OUT/<grid> or a cell folder")
    v = sub.add_parser("view", help="open a run's Rerun recordings in the Rerun viewer (or print "
                                    "the command when there is no display)")
    v.add_argument("path", metavar="RESULTS_DIR_OR_CELL",
                   help="a results folder, a grid folder OUT/<grid> or a cell folder")
    v.add_argument("--experiment", type=int, default=None, metavar="N",
                   help="show experiment (seed) N: its recordings, with a blueprint selecting it")
    c = sub.add_parser("claims", help="check a paper's claims against stored results: three-way "
                                      "verdicts under each base seed of its claims file")
    c.add_argument("paper", help="a registered paper (entry-point group rewardlab.papers, "
                                  "e.g. engel2014)")
    c.add_argument("--results", default="results", help="results folder (default: results)")
    c.add_argument("--grid", default=None,
                   help="check another grid's results (default: the paper's grid)")
    c.add_argument("--by", default=None, metavar="AXIS",
                   help="with --grid: check the claims once per value of this axis "
                        "(an ablation; prints a table, exit status 0)")
    c.add_argument("--seed", type=_non_negative, action="append", default=None, metavar="N",
                   help="evaluate under this base seed only (repeatable; default: the claims "
                        "file's seeds)")
    c.add_argument("--readings", action="store_true",
                   help="each claim's verdict under every reading of the paper's definitions, "
                        "from the stored results (exit status 0)")
    c.add_argument("--sizes", action="store_true",
                   help="per claim, the CI half-width at the stored n and the n a 'within' "
                        "claim needs for a half-width of a quarter of its band (exit status 0)")
    c.add_argument("--format", choices=("text", "json"), default="text",
                   help="json: the table (claim, estimate, CI, band, verdict, n, recorded)")
    c.add_argument("--record", action="store_true",
                   help="write the verdicts, estimates and CIs into the claims file as its "
                        "recorded expectations")
    c.add_argument("--claims-file", default=None, metavar="PATH",
                   help="use this claims file for PAPER (default: the paper folder's)")
    c.add_argument("--quick", action="store_true",
                   help="the claims file's quick budget ([quick]: the paper-claims suite's "
                        "experiments and seeds) and its recorded verdicts")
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
    n.add_argument("--wait", type=_nonnegative_seconds, default=0.0, metavar="SECONDS",
                   help="if another nightly uses this folder, wait up to SECONDS for it "
                        "(default: 0, exit 2 at once)")
    return p


def _load_grid(args: argparse.Namespace):
    from bench.plan.grid import Grid  # lazy: see the module docstring
    return Grid.load(args.grid).with_overrides(args.experiments, args.trials, args.steps,
                                               getattr(args, "seed", None))


def cmd_run(args: argparse.Namespace) -> int:
    grid = _load_grid(args)
    if args.scheduler and args.executor != "dask":
        raise RewardlabError("--scheduler needs --executor dask", "add --executor dask")
    runs = [grid]
    if args.quick and not args.claims:
        raise RewardlabError("--quick goes with --claims", "add --claims")
    if args.claims:
        from bench.claims import engine as claims  # lazy: see the module docstring
        if args.seed is not None or args.experiments is not None:
            raise RewardlabError("--claims sets the base seeds and experiments itself",
                                 "drop --seed/--experiments, or drop --claims")
        papers = claims.for_grid(grid.name, "quick" if args.quick else "full")
        if not papers:
            raise RewardlabError(f"no claims file checks grid '{grid.name}'",
                                 f"papers with claims: {', '.join(claims.papers())}")
        runs = claims.runs_for(grid, papers)
    status = 0
    for run in runs:
        status = max(status, _run_one(run, args))
    return status


def _run_one(grid, args: argparse.Namespace) -> int:
    from bench.run.executor import run_grid  # lazy: see the module docstring
    summary = run_grid(grid, Path(args.out), workers=args.workers, force=args.force,
                       progress=args.progress, log=args.log, rerun=not args.no_rerun,
                       mcap=not args.no_mcap, executor=args.executor, scheduler=args.scheduler,
                       wait=args.wait, memory_limit=args.memory_limit,
                       job_timeout=args.job_timeout)
    n_new = sum(len(v) for v in summary.computed.values())
    n_old = sum(summary.skipped.values())
    seed = f" (base seed {grid.base_seed})"
    if n_new == 0 and not summary.failed:
        print(f"{grid.name}{seed}: all {len(summary.cells)} cells complete "
              f"({n_old} experiments already stored), nothing to compute")
    else:
        print(f"{grid.name}{seed}: computed {n_new} experiments, reused {n_old}, "
              f"in {summary.wall:.1f} s -> {Path(args.out) / grid.name}")
    if summary.retried:
        print(f"  {summary.retried} job(s) run again after their worker process died")
    for cell in summary.cells:
        errs = summary.errors.get(cell.key)
        log_errs = summary.log_errors.get(cell.key)
        state = f"FAILED ({len(errs)} job(s), see errors.json)" if errs else "ok"
        if log_errs:
            state += f" ({len(log_errs)} log file(s) not written, see errors.json)"
        fixed = summary.repaired.get(cell.key)
        if fixed:
            state += f" (rewrote {', '.join(fixed)})"
        print(f"  {cell.key}  {cell.label}: {state}")
    if summary.failed:
        print(f"rewardlab: {sum(len(v) for v in summary.errors.values())} job(s) failed; "
              f"their error records are in the cells' errors.json", file=sys.stderr)
        return 1
    if summary.log_errors:
        print(f"rewardlab: {sum(len(v) for v in summary.log_errors.values())} log file(s) "
              f"could not be written (see the cells' errors.json); the results are complete, "
              f"rerun to write them", file=sys.stderr)
        return 1
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    from bench.config import describe_fields  # lazy: see the module docstring
    from bench.plan import registry  # lazy: see the module docstring
    broken: list[str] = []
    for kind in registry.KINDS:
        names = registry.available(kind)
        print(f"{kind}s:")
        if not names:
            print("  (none registered: is the project installed? pip install -e .)")
        for name in names:
            try:  # one broken plugin must not hide the others
                klass = registry.load(kind, name)
                fields = describe_fields(klass.Config)
            except PluginError as err:
                print(f"  {name} ({registry.target(kind, name)}): BROKEN: {err.problem}")
                broken.append(f"{kind} '{name}'")
                continue
            except Exception as err:  # noqa: BLE001 - e.g. a Config that is not a dataclass
                print(f"  {name} ({registry.target(kind, name)}): BROKEN: "
                      f"{type(err).__name__}: {err}")
                broken.append(f"{kind} '{name}'")
                continue
            print(f"  {name} (v{klass.VERSION}, {registry.target(kind, name)})")
            for field, tname, default in fields:
                print(f"      {field}: {tname} = {default!r}")
    if broken:
        sys.stdout.flush()
        raise RewardlabError(f"{len(broken)} installed plugin(s) failed to load: "
                             f"{', '.join(broken)} (marked BROKEN above)",
                             "fix or reinstall the package that provides them")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from bench.plan import validate  # lazy: see the module docstring
    from bench.plan.grid import resolve_all  # lazy: see the module docstring
    from bench.run.executor import plan  # lazy: see the module docstring
    grid = _load_grid(args)
    cells = resolve_all(grid)
    # what run refuses at plan time, show refuses too (one job per cell: the smallest plan)
    probes = validate.check_plugins(cells)
    limit = validate.memory_limit()
    validate.check_memory_early(cells, probes, grid.experiments, limit)
    validate.check_memory(cells, probes, plan({i: list(range(grid.experiments))
                                               for i in range(len(cells))}, 1), 1, limit)
    print(f"grid {grid.name}: {len(cells)} cells x {grid.experiments} experiments x "
          f"{grid.trials} trials x {grid.steps} steps (base seed {grid.base_seed})")
    for cell in cells:
        doc = cell.document
        print(f"  {cell.key}  {cell.label}")
        for sec in ("plant", "reward", "learner"):
            part = doc[sec]
            params = ", ".join(f"{k}={v}" for k, v in part["config"].items())
            print(f"      {sec} {part['name']} v{part['version']}: {params}")
        print("      code " + ", ".join(f"{k} {v[:12]}" for k, v in doc["code"].items()))
    return 0


def cmd_claims(args: argparse.Namespace) -> int:
    counts: dict[str, Counter] = {}
    with numeric.by_subject(counts):
        status = _claims(args)
    for line in numeric.reader_lines(counts):
        print(line, file=sys.stderr)
    return status


def _claims(args: argparse.Namespace) -> int:
    from bench.claims import engine as claims  # lazy: see the module docstring
    results = Path(args.results)
    path = Path(args.claims_file) if args.claims_file else None
    seeds = tuple(args.seed) if args.seed else None
    tier = "quick" if args.quick else "full"
    if args.by is not None:
        from bench.claims import ablation  # lazy: see the module docstring
        cf = claims.load_claims(args.paper, path, tier)
        rows = ablation.claims_by_axis(cf, results, args.grid or cf.grid, args.by)
        print(ablation.table(rows, args.by))
        return 0
    if args.readings:
        cf = claims.load_claims(args.paper, path, tier)
        print(claims.readings_table(claims.under_readings(cf, results, seeds), cf))
        return 0
    check = claims.check(args.paper, results, args.grid, seeds, claims_file=path, tier=tier)
    if args.sizes:
        print(claims.sizes_table(check))
        return 0
    if args.format == "json":
        print(json.dumps(claims.as_json(check), indent=2))
    else:
        print(claims.text_report(check, results))
    if args.record:
        written = claims.record(check, path)
        print(f"recorded {len(check.results)} claims in {written}", file=sys.stderr)
        return 0
    if check.unexpected and args.grid is None:
        ids = [r.claim.id for r in check.results if not r.as_recorded]
        print(f"rewardlab: {len(ids)} claim(s) not as recorded ({', '.join(ids)}): see "
              f"'as recorded' above; if the change is intended, rewardlab claims {args.paper} "
              f"{'--quick ' if args.quick else ''}--record", file=sys.stderr)
        return 1
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    from bench.store.verify import verify  # lazy: see the module docstring
    report = verify(Path(args.results))
    for path, why in report.problems:
        print(f"damaged: {path}: {why}")
    print(f"verify: {report.files} recorded files in {report.cells} cells checked, "
          f"{len(report.problems)} problem(s)" + ("" if report.ok else
                                                  "; rerun the grid to repair them"))
    return 0 if report.ok else 1


def cmd_view(args: argparse.Namespace) -> int:
    from bench.logs.view import view  # lazy: see the module docstring
    return view(Path(args.path), args.experiment)


def cmd_report(args: argparse.Namespace) -> int:
    from reports.report import build  # lazy: see the module docstring
    res = build(Path(args.results), args.paper, Path(args.output), grid=args.grid)
    print(f"report of grid {res['grid']}" + (f" (paper {res['paper']})" if res["paper"] else "")
          + f": {res['out'] / 'report.html'} and report.md, {len(res['figures'])} figures "
          f"({', '.join(res['figures'])}) in {res['seconds']:.1f} s")
    return 0


def cmd_nightly(args: argparse.Namespace) -> int:
    from bench.nightly import nightly  # lazy: see the module docstring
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
                log=args.log, wait=args.wait)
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
            "report": cmd_report, "nightly": cmd_nightly, "view": cmd_view,
            "verify": cmd_verify}


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _os_error(err: OSError) -> str:
    """An OSError that escaped the commands (a folder that cannot be created, a file that
    cannot be read) as one line naming the path and the fix."""
    from bench.store.atomic import STORAGE_ERRNOS  # lazy: see the module docstring
    where = err.filename or ""
    what = err.strerror or str(err)
    fix = STORAGE_ERRNOS.get(err.errno or -1, "check the path and its permissions")
    name = errno.errorcode.get(err.errno or -1, "")
    return _one_line(f"{where}: {what}{f' ({name})' if name else ''}; {fix}"
                     if where else f"{what}; {fix}")


def _stop_signals(signum: int, frame: object) -> None:
    # First signal: stop everything through the normal unwinding (finally blocks stop the
    # workers and writer processes). Later ones are ignored so that the unwinding itself is
    # never interrupted half-way (which is where stray tracebacks came from).
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    if signum == signal.SIGTERM:
        raise Terminated()
    raise KeyboardInterrupt()


def _install_signals() -> dict[int, object]:
    if threading.current_thread() is not threading.main_thread():
        return {}
    saved = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        saved[sig] = signal.getsignal(sig)
        if saved[sig] in (signal.SIG_IGN,):  # e.g. nohup, or a parent that ignores it
            continue
        signal.signal(sig, _stop_signals)
    return saved


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("PYTHONHASHSEED", "0")
    parser = build_parser()
    args = parser.parse_args(argv)
    saved = _install_signals()
    try:
        code = COMMANDS[args.command](args)
        sys.stdout.flush()  # a closed pipe shows up here, inside the handlers below
        return code
    except RewardlabError as err:
        print(f"rewardlab: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # `rewardlab list | head -1`: the reader has what it wanted. Like any Unix tool
        # stopped by SIGPIPE: no message, status 141; stdout goes to /dev/null so that the
        # interpreter's final flush does not complain either.
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except OSError as err:
        if os.environ.get(DEBUG_ENV):
            raise
        print(f"rewardlab: error: {_os_error(err)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("rewardlab: interrupted; complete seeds are stored, rerun to resume",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except Terminated:
        print("rewardlab: terminated (SIGTERM); complete seeds are stored, rerun to resume",
              file=sys.stderr)
        return EXIT_TERMINATED
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    raise SystemExit(main())
