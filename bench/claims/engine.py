"""Published claims against our results: ``claims.toml`` → three-way verdicts.

A paper's folder (:mod:`bench.plan.catalog`: the package registered in ``rewardlab.papers``) holds
``grid.toml``, the paper module (:mod:`bench.claims.paper`) and ``claims.toml``::

    paper = "mypaper"
    grid = "mypaper"              # the grid whose results the claims read
    experiments = 200             # the first 200 seeds of each base seed (the grid may hold more)
    seeds = [2014, 77]            # base seeds: a verdict counts only if it is the same under each
    [reading]                     # the paper module's named reading of its definitions
    normalisation = "minmax"
    [[claim]]
    id = "T3-quadratic"           # kind, metric, cells, paper, unit, tolerance, reason, ...
    [claim.recorded]              # written by `rewardlab claims PAPER --record`, never by hand
    [quick]                       # a smaller budget: the paper-claims suite of `pytest` (CI)
    experiments = 30
    seeds = [2014]
    [claim.recorded_quick]        # written by `rewardlab claims PAPER --quick --record`

The *full* budget (``experiments``, ``seeds``) is the one whose verdicts count: the nightly,
``rewardlab claims`` and ``rewardlab run PAPER --claims`` use it. The *quick* budget is what a
test session can afford (the CI's whole run must stay under 15 minutes); its verdicts have wider
CIs (more of them inconclusive) and are recorded on their own, so that the suite still catches a
claim that starts or stops reproducing, or drifts, at that budget.

Each claim is evaluated under each base seed (:func:`evaluate`): its kind
(:mod:`bench.claims.kinds`, or the paper's own) gives parts with 95 % bootstrap CIs and bands, and
:mod:`bench.claims.verdicts` turns them into ``reproduces`` / ``deviates`` / ``inconclusive`` (with the
n that would decide it). Across seeds, a claim whose verdicts differ is ``seed-sensitive``.

The recorded expectation of a claim is its verdict, and per seed its verdict, estimates and CIs,
as measured when recorded. A claim is *as recorded* when its verdict is the same and every
estimate lies inside its recorded CI: so a deviating claim cannot get worse silently, and the
paper-claims suite and ``rewardlab claims`` (exit 1) fail otherwise. Claims are checked on stored
results only.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomlkit

from bench.claims import paper as paper_mod
from bench.claims.kinds import CORE, Context, fmt
from bench.claims.verdicts import INCONCLUSIVE, RECORDABLE, Part, across_seeds, combine
from bench.errors import ResultsError, RewardlabError, did_you_mean
from bench.plan import catalog
from bench.plan.seeding import Role, generator
from bench.run import numeric
from bench.store import atomic, meta
from bench.store import results as store

CLAIM_KEYS = ("id", "kind", "metric", "cells", "paper", "unit", "tolerance", "reason",
              "source", "statement", "comment", "recorded", "recorded_quick")
TOP_KEYS = ("paper", "title", "grid", "metrics", "experiments", "seeds", "reading", "claim",
            "recorded", "quick", "recorded_quick")
TIERS = ("full", "quick")
"""The budgets of a claims file: ``full`` (top-level experiments and seeds) and ``quick``."""
N_RESAMPLES = 4000


class ClaimsError(RewardlabError):
    """A claims file that cannot be read or validated."""


# ---------------------------------------------------------------- claims file

@dataclass(frozen=True)
class Claim:
    id: str
    kind: str
    metric: str
    cells: tuple[dict[str, Any], ...]
    reason: str
    paper: Any = None
    unit: str = ""
    tolerance: float | None = None
    source: str = ""
    statement: str = ""
    comment: str = ""
    recorded: dict[str, Any] | None = None


@dataclass(frozen=True)
class ClaimsFile:
    paper: str
    title: str
    grid: str
    experiments: int | None
    seeds: tuple[int, ...]
    reading: dict[str, Any]
    claims: tuple[Claim, ...]
    path: Path
    module: paper_mod.Paper
    tier: str = "full"

    @property
    def recorded_key(self) -> str:
        """Where this tier's recorded verdicts live in each claim's table."""
        return "recorded" if self.tier == "full" else f"recorded_{self.tier}"

    def kind(self, name: str) -> Any:
        return self.module.kinds.get(name) or CORE[name]

    @property
    def kinds(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys([*CORE, *self.module.kinds]))


def claims_path(paper: str) -> Path:
    pkg = catalog.papers().get(paper)
    if pkg is None or not pkg.claims.is_file():
        known = papers()
        raise ClaimsError(f"no claims for paper '{paper}'.{did_you_mean(paper, known)}",
                          f"Papers with claims: {', '.join(known) or '(none)'}")
    return pkg.claims


def papers() -> list[str]:
    """The registered papers (:mod:`bench.plan.catalog`) that have a claims file."""
    return [name for name, pkg in catalog.papers().items() if pkg.claims.is_file()]


def _reading(doc: dict[str, Any], module: paper_mod.Paper, where: str) -> dict[str, Any]:
    raw = doc.get("reading", {})
    if not isinstance(raw, dict):
        raise ClaimsError(f"{where}: 'reading' must be a table", "write [reading]")
    for key in raw:
        if key not in module.readings:
            raise ClaimsError(f"{where}: unknown reading '{key}'."
                              f"{did_you_mean(key, module.readings)}",
                              f"readings of {module.name}: "
                              f"{', '.join(module.readings) or '(none)'}")
    reading = {}
    for key, choices in module.readings.items():
        if key not in raw:
            raise ClaimsError(f"{where}: [reading] must name '{key}'",
                              f"write {key} = one of {', '.join(map(repr, choices))}")
        if raw[key] not in choices:
            raise ClaimsError(f"{where}: reading {key} = {raw[key]!r} is not one of "
                              f"{', '.join(map(repr, choices))}", "pick one of them")
        reading[key] = raw[key]
    return reading


def _budget(table: dict[str, Any], where: str) -> tuple[int | None, list[int]]:
    experiments = table.get("experiments")
    if experiments is not None and (isinstance(experiments, bool)
                                    or not isinstance(experiments, int) or experiments < 2):
        raise ClaimsError(f"{where}: 'experiments' must be an integer >= 2, got "
                          f"{experiments!r}", "write experiments = 200")
    seeds = table.get("seeds", [])
    if not isinstance(seeds, list) or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds) \
            or len(set(seeds)) != len(seeds) or ("seeds" in table and not seeds):
        raise ClaimsError(f"{where}: 'seeds' must be a list of distinct non-negative "
                          f"integers, got {seeds!r}", "write seeds = [2014, 77]")
    return experiments, seeds


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _claim_values(raw: dict[str, Any], at: str) -> None:
    """The types and ranges of a claim's own values: a tolerance or a paper value that is not
    a finite number (``inf`` makes every band contain everything) would decide a verdict by
    the file instead of by the results."""
    for key in ("id", "kind", "metric", "reason", "unit", "source", "statement", "comment"):
        if key in raw and not isinstance(raw[key], str):
            raise ClaimsError(f"{at}: '{key}' must be a string, got {raw[key]!r}",
                              f'write {key} = "..."')
    if not raw["id"]:
        raise ClaimsError(f"{at}: 'id' is empty", 'write id = "T3-quadratic"')
    cells = raw["cells"]
    if not (isinstance(cells, dict) or (isinstance(cells, list) and cells
                                        and all(isinstance(c, dict) for c in cells))):
        raise ClaimsError(f"{at}: 'cells' must be a table of axis values or a list of them, "
                          f"got {cells!r}", 'write cells = { "reward.name" = "quadratic" }')
    for key, fix in (("paper", "write the paper's value, e.g. paper = 0.1416"),
                     ("tolerance", "write a relative tolerance > 0, e.g. tolerance = 0.5")):
        if key not in raw:
            continue
        value = raw[key]
        if not _is_number(value) or not math.isfinite(value):
            raise ClaimsError(f"{at}: '{key}' must be a finite number, got {value!r}", fix)
        if key == "tolerance" and value <= 0:
            raise ClaimsError(f"{at}: 'tolerance' must be > 0, got {value!r}", fix)


def _recorded_values(rec: dict[str, Any], at: str, key: str) -> None:
    """The shape of a recorded expectation (written by ``--record``): per base seed a verdict,
    its parts' names and their estimates and CI bounds, one number each."""
    fix = "rerun rewardlab claims PAPER --record (never edit it by hand)"
    seeds = rec.get("seeds", [])
    if not isinstance(seeds, list) or not all(isinstance(s, dict) for s in seeds):
        raise ClaimsError(f"{at}: '{key}.seeds' must be a list of tables", fix)
    for s in seeds:
        names = s.get("parts", [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise ClaimsError(f"{at}: '{key}' parts must be a list of names", fix)
        for column in ("estimate", "low", "high"):
            values = s.get(column, [])
            if not isinstance(values, list) or len(values) > len(names) or not all(
                    _is_number(v) for v in values):
                raise ClaimsError(f"{at}: '{key}' {column} must be a list of numbers, one per "
                                  f"part, got {values!r}", fix)


def load_claims(paper: str, path: Path | None = None, tier: str = "full") -> ClaimsFile:
    """The claims file of ``paper`` (or ``path``) under budget ``tier`` (:data:`TIERS`)."""
    if tier not in TIERS:
        raise ClaimsError(f"unknown claims budget '{tier}'", f"use one of {', '.join(TIERS)}")
    path = Path(path or claims_path(paper))
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ClaimsError(f"cannot read claims file {path}: {err}", "fix the file") from None
    where = str(path)
    for key in doc:
        if key not in TOP_KEYS:
            raise ClaimsError(f"{where}: unknown key '{key}'.{did_you_mean(key, TOP_KEYS)}",
                              f"Known keys: {', '.join(TOP_KEYS)}")
    name = doc.get("paper", paper)
    module = paper_mod.load(name, doc.get("metrics"))
    experiments, seeds = _budget(doc, where)
    quick = doc.get("quick", {})
    if not isinstance(quick, dict) or set(quick) - {"experiments", "seeds"}:
        raise ClaimsError(f"{where}: [quick] takes experiments and seeds only",
                          "write [quick] experiments = 30, seeds = [2014]")
    quick_budget = _budget(quick, f"{where} [quick]")
    if tier == "quick":
        if "experiments" not in quick:
            raise ClaimsError(f"{where} has no [quick] budget",
                              "add [quick] with experiments = N and seeds = [...]")
        experiments = quick_budget[0]
        seeds = quick_budget[1] or seeds
    recorded_key = "recorded" if tier == "full" else f"recorded_{tier}"
    reading = _reading(doc, module, where)
    kinds = {**CORE, **module.kinds}
    claims, seen = [], set()
    for i, raw in enumerate(doc.get("claim", [])):
        at = f"{where} claim {i + 1}"
        for key in raw:
            if key not in CLAIM_KEYS:
                hint = (" Statuses are no longer typed: run rewardlab claims PAPER --record"
                        if key in ("status", "deviation") else did_you_mean(key, CLAIM_KEYS))
                raise ClaimsError(f"{at}: unknown key '{key}'.{hint}",
                                  f"Known keys: {', '.join(CLAIM_KEYS)}")
        for key in ("id", "kind", "metric", "cells", "reason"):
            if key not in raw:
                raise ClaimsError(f"{at}: missing '{key}'", f"add {key} = ...")
        _claim_values(raw, at)
        if raw["kind"] not in kinds:
            raise ClaimsError(f"{at}: unknown kind '{raw['kind']}'."
                              f"{did_you_mean(raw['kind'], kinds)}",
                              f"use one of {', '.join(kinds)}")
        if raw["metric"] not in module.metrics:
            raise ClaimsError(f"{at}: unknown metric '{raw['metric']}'."
                              f"{did_you_mean(raw['metric'], module.metrics)}",
                              f"use one of {', '.join(module.metrics)}")
        for key in getattr(kinds[raw["kind"]], "requires", ()):
            if key not in raw:
                raise ClaimsError(f"{at}: a '{raw['kind']}' claim needs '{key}'",
                                  f"add {key} = ... (fixed before running)")
        if raw["id"] in seen:
            raise ClaimsError(f"{at}: duplicate id '{raw['id']}'", "give each claim its id")
        seen.add(raw["id"])
        for k in ("recorded", "recorded_quick"):
            rec = raw.get(k)
            if rec is not None and (not isinstance(rec, dict)
                                    or rec.get("verdict") not in RECORDABLE):
                raise ClaimsError(f"{at}: '{k}' is not a recorded verdict",
                                  "rerun rewardlab claims PAPER --record (never edit it by hand)")
            if rec is not None:
                _recorded_values(rec, at, k)
        recorded = raw.get(recorded_key)
        cells = raw["cells"] if isinstance(raw["cells"], list) else [raw["cells"]]
        claims.append(Claim(id=raw["id"], kind=raw["kind"], metric=raw["metric"],
                            cells=tuple(cells), reason=raw["reason"], paper=raw.get("paper"),
                            unit=raw.get("unit", ""), tolerance=raw.get("tolerance"),
                            source=raw.get("source", ""), statement=raw.get("statement", ""),
                            comment=raw.get("comment", ""), recorded=recorded))
    if not claims:
        raise ClaimsError(f"{path} holds no [[claim]]", "add claims")
    return ClaimsFile(paper=name, title=doc.get("title", ""), grid=doc.get("grid", name),
                      experiments=experiments, seeds=tuple(seeds), reading=reading,
                      claims=tuple(claims), path=path, module=module, tier=tier)


# ---------------------------------------------------------------- evaluation

@dataclass
class Verdict:
    """A claim under one base seed."""

    claim: Claim
    seed: int | None
    parts: list[Part]
    verdict: str
    needs: int | None
    paper: str
    detail: str = ""
    warning: str = ""
    """Why the verdict was made inconclusive whatever its CIs (too few experiments)."""
    error: str = ""
    """The claim could not be evaluated on these results (then the verdict is inconclusive)."""

    @property
    def n(self) -> int:
        return min((p.n for p in self.parts), default=0)

    @property
    def ours(self) -> str:
        def unit(p: Part) -> str:
            return self.claim.unit if p.unit is None else p.unit
        if len(self.parts) == 1:
            return fmt(self.parts[0].estimate, unit(self.parts[0]))
        return "; ".join(f"{p.name} {fmt(p.estimate, unit(p))}" for p in self.parts)

    @property
    def ci(self) -> str:
        def one(p: Part) -> str:
            if math.isnan(p.low) or math.isnan(p.high):
                return "n.a."
            return f"[{fmt(p.low)}, {fmt(p.high)}]"
        return "; ".join(one(p) for p in self.parts)

    @property
    def band(self) -> str:
        return "; ".join(p.band.text() for p in self.parts)

    @property
    def label(self) -> str:
        if self.verdict == INCONCLUSIVE and self.needs:
            return f"inconclusive (needs ≈ {self.needs})"
        return self.verdict

    @property
    def reasons(self) -> str:
        notes = [self.error, self.warning] + [f"{p.name}: {p.reason}" for p in self.parts
                                              if p.reason]
        return "; ".join(n for n in notes if n)

    def as_dict(self) -> dict[str, Any]:
        return {"claim": self.claim.id, "seed": self.seed, "verdict": self.verdict,
                "needs": self.needs, "n": self.n, "paper": self.paper,
                "parts": [{"name": p.name, "estimate": _num(p.estimate), "low": _num(p.low),
                           "high": _num(p.high),
                           "band": [_num(p.band.low), _num(p.band.high), p.band.low_open,
                                    p.band.high_open],
                           "verdict": p.verdict, "n": p.n, "defined": p.defined,
                           "reason": p.reason} for p in self.parts],
                "detail": self.detail, "warning": self.warning, "error": self.error}


def _num(x: float) -> float | str | None:
    """JSON has no NaN or inf: NaN → null, ±inf → "inf"/"-inf"."""
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, float) and math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return float(x)


def _rng(claim: Claim, base_seed: int) -> np.random.Generator:
    stable = int.from_bytes(hashlib.sha256(claim.id.encode()).digest()[:4], "little")
    return generator(base_seed, stable, Role.STATISTICS)


def evaluate(claims: ClaimsFile, cells: list[paper_mod.Cell], seed: int | None = None,
             reading: dict[str, Any] | None = None,
             n_resamples: int = N_RESAMPLES) -> list[Verdict]:
    """Every claim on ``cells`` (the grid's cells under one base seed), restricted to the first
    ``claims.experiments`` seeds. A claim that raises on these results (a missing cell, too
    little data) is an inconclusive verdict with the error, never a pass."""
    if not cells:
        raise ResultsError("no cells in the results", "run the grid first")
    n = claims.experiments
    warning = ""
    if n is not None:
        have = min(int((c.seeds < n).sum()) for c in cells)
        if have < n:
            warning = (f"only {have} of the {n} experiments the claims file asks for are "
                       f"stored: run the grid with --experiments {n}")
        cells = [c.first(n) for c in cells]
    base = cells[0].base_seed
    out = []
    for claim in claims.claims:
        ctx = Context(cells=cells, paper=claims.module, reading=reading or claims.reading,
                      rng=_rng(claim, base), n_resamples=n_resamples)
        try:
            with numeric.about(f"claim {claim.id}"):
                outcome = claims.kind(claim.kind)(claim, ctx)
        except RewardlabError as err:
            out.append(Verdict(claim, seed, [], INCONCLUSIVE, None, paper="–",
                               warning=warning, error=f"not evaluated: {err}"))
            continue
        verdict, needs = combine(outcome.parts)
        if warning:
            verdict, needs = INCONCLUSIVE, (n if verdict != INCONCLUSIVE else needs)
        out.append(Verdict(claim, seed, outcome.parts, verdict, needs, outcome.paper,
                           outcome.detail, warning))
    return out


@dataclass
class ClaimResult:
    """A claim under every base seed: the verdict that counts, and how it compares with the
    recorded expectation."""

    claim: Claim
    by_seed: dict[int | None, Verdict]
    reading: dict[str, Any]
    experiments: int | None
    problems: list[str] = field(default_factory=list)
    tier: str = "full"

    @property
    def verdict(self) -> str:
        return across_seeds([v.verdict for v in self.by_seed.values()])

    @property
    def as_recorded(self) -> bool:
        return not self.problems


def reading_text(reading: dict[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in reading.items()) or "(none)"


def compare(result: ClaimResult) -> list[str]:
    """Why a claim's result is not as recorded (empty: it is)."""
    rec = result.claim.recorded
    cid = result.claim.id
    if rec is None:
        flag = "" if result.tier == "full" else f"--{result.tier} "
        return [f"{cid}: no recorded verdict yet (rewardlab claims PAPER {flag}--record)"]
    problems = []
    if rec.get("verdict") != result.verdict:
        problems.append(f"{cid}: verdict {result.verdict}, recorded {rec.get('verdict')}")
    if rec.get("reading") != reading_text(result.reading):
        problems.append(f"{cid}: evaluated under reading {reading_text(result.reading)}, "
                        f"recorded under {rec.get('reading')}")
    if rec.get("experiments") != result.experiments:
        problems.append(f"{cid}: evaluated with experiments = {result.experiments}, recorded "
                        f"with {rec.get('experiments')}")
    by_seed = {r.get("seed"): r for r in rec.get("seeds", [])}
    for seed, v in result.by_seed.items():
        r = by_seed.get(seed)
        if r is None:
            problems.append(f"{cid}: base seed {seed} was not recorded")
            continue
        if r.get("verdict") != v.verdict:
            problems.append(f"{cid} (seed {seed}): verdict {v.verdict}, recorded "
                            f"{r.get('verdict')}")
        names, lows, highs = r.get("parts", []), r.get("low", []), r.get("high", [])
        recorded_estimates = r.get("estimate", [])
        for p in v.parts:
            if p.name not in names:
                problems.append(f"{cid} (seed {seed}): part {p.name} was not recorded")
                continue
            j = names.index(p.name)
            low, high = float(lows[j]), float(highs[j])
            # A percentile CI of a skewed statistic (a ratio, a drift) can exclude its own
            # point estimate: the recorded range is the CI together with the recorded estimate,
            # so results as they were recorded are as recorded.
            if j < len(recorded_estimates) and not math.isnan(float(recorded_estimates[j])):
                low = min(low, float(recorded_estimates[j]))
                high = max(high, float(recorded_estimates[j]))
            est = p.estimate
            inside = (math.isnan(est) and math.isnan(low)) or (low <= est <= high)
            if not inside:
                problems.append(f"{cid} (seed {seed}): {p.name} = {fmt(est)} left its recorded "
                                f"CI [{fmt(low)}, {fmt(high)}]")
    return problems


@dataclass
class Check:
    claims: ClaimsFile
    grid: str
    seeds: tuple[int | None, ...]
    results: list[ClaimResult]

    @property
    def verdicts(self) -> list[Verdict]:
        return [v for r in self.results for v in r.by_seed.values()]

    @property
    def unexpected(self) -> list[str]:
        return [p for r in self.results for p in r.problems]


def check(paper: str, results: Path, grid: str | None = None,
          seeds: tuple[int, ...] | None = None, reading: dict[str, Any] | None = None,
          claims_file: Path | None = None, tier: str = "full") -> Check:
    """The claims of ``paper`` on stored results, under each base seed of the claims file's
    budget ``tier`` (or ``seeds``; for another ``grid``, e.g. an ablation, the seed it was last
    run with)."""
    cf = load_claims(paper, claims_file, tier)
    return check_loaded(cf, results, grid, seeds, reading)


def check_loaded(cf: ClaimsFile, results: Path, grid: str | None = None,
                 seeds: tuple[int, ...] | None = None,
                 reading: dict[str, Any] | None = None,
                 cells_by_seed: dict[int | None, list[paper_mod.Cell]] | None = None) -> Check:
    grid = grid or cf.grid
    if seeds is None:
        seeds = cf.seeds if (grid == cf.grid and cf.seeds) else (None,)
    reading = reading or cf.reading
    if cells_by_seed is None:
        cells_by_seed = {s: cf.module.load_cells(Path(results), grid, s) for s in seeds}
    per_seed = {s: evaluate(cf, cells_by_seed[s], s, reading) for s in seeds}
    out = []
    for i, claim in enumerate(cf.claims):
        res = ClaimResult(claim, {s: per_seed[s][i] for s in seeds}, reading, cf.experiments,
                          tier=cf.tier)
        res.problems = compare(res)
        out.append(res)
    return Check(cf, grid, tuple(seeds), out)


def under_readings(cf: ClaimsFile, results: Path,
                   seeds: tuple[int, ...] | None = None) -> list[tuple[dict[str, Any], Check]]:
    """The claims under every combination of the paper's readings, from the stored results
    (the cells are read once)."""
    seeds = seeds or cf.seeds or (None,)
    cells = {s: cf.module.load_cells(Path(results), cf.grid, s) for s in seeds}
    keys = list(cf.module.readings)
    out = []
    for combo in itertools.product(*(cf.module.readings[k] for k in keys)):
        reading = dict(zip(keys, combo))
        out.append((reading, check_loaded(cf, results, seeds=seeds, reading=reading,
                                          cells_by_seed=cells)))
    return out


# ---------------------------------------------------------------- recording

def record(check_: Check, path: Path | None = None) -> Path:
    """Write each claim's verdict, and per seed its verdicts, estimates and CIs, into the claims
    file (``[claim.recorded]``, or ``[claim.recorded_quick]`` for the quick budget), keeping
    everything else of the file as it is."""
    cf = check_.claims
    if check_.grid != cf.grid or tuple(check_.seeds) != cf.seeds:
        raise ClaimsError(f"only the claims' own grid ({cf.grid}) under its base seeds "
                          f"{list(cf.seeds)} can be recorded", "drop --grid and --seed")
    path = Path(path or cf.path)
    doc = tomlkit.parse(path.read_text(encoding="utf-8"))
    by_id = {r.claim.id: r for r in check_.results}
    for table in doc["claim"]:
        res = by_id[table["id"]]
        rec = tomlkit.table()
        rec.add(tomlkit.comment("written by rewardlab claims --record; do not edit"))
        rec["verdict"] = res.verdict
        rec["experiments"] = res.experiments if res.experiments is not None else 0
        rec["reading"] = reading_text(res.reading)
        seeds = tomlkit.aot()
        for seed, v in res.by_seed.items():
            t = tomlkit.table()
            t["seed"] = seed if seed is not None else -1
            t["verdict"] = v.verdict
            t["n"] = v.n
            t["parts"] = [p.name for p in v.parts]
            t["estimate"] = [float(p.estimate) for p in v.parts]
            t["low"] = [float(p.low) for p in v.parts]
            t["high"] = [float(p.high) for p in v.parts]
            seeds.append(t)
        rec["seeds"] = seeds
        table[cf.recorded_key] = rec
    stamp = tomlkit.table()
    stamp["date"] = dt.datetime.now(dt.timezone.utc).date().isoformat()
    stamp["commit"] = meta.git_commit() or "unknown"
    stamp["grid"] = check_.grid
    stamp["experiments"] = cf.experiments or 0
    stamp["seeds"] = list(cf.seeds)
    doc[cf.recorded_key] = stamp
    atomic.write_text(path, tomlkit.dumps(doc))
    load_claims(cf.paper, path, cf.tier)  # what was written reads back
    return path


# ---------------------------------------------------------------- rendering

def _md_table(rows: list[tuple[str, ...]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |" for r in rows]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


def table(verdicts: list[Verdict]) -> str:
    """One base seed's claims as Markdown (claim, paper, ours, 95 % CI, band, verdict, n)."""
    rows = [("claim", "paper", "ours", "95 % CI", "band", "verdict", "n")]
    rows += [(v.claim.id, v.paper, v.ours, v.ci, v.band, v.label, str(v.n)) for v in verdicts]
    return _md_table(rows)


def summary_table(check_: Check) -> str:
    """The verdict that counts per claim: each seed's, across seeds, and the recorded one."""
    head = ("claim", *[f"seed {s}" if s is not None else "verdict" for s in check_.seeds],
            "verdict", "recorded", "as recorded")
    rows = [head]
    for r in check_.results:
        rec = (r.claim.recorded or {}).get("verdict", "(none)")
        rows.append((r.claim.id, *[r.by_seed[s].verdict for s in check_.seeds], r.verdict,
                     rec, "yes" if r.as_recorded else "NO"))
    return _md_table(rows)


def as_json(check_: Check) -> dict[str, Any]:
    cf = check_.claims
    return {"paper": cf.paper, "grid": check_.grid, "experiments": cf.experiments,
            "reading": dict(check_.results[0].reading) if check_.results else {},
            "seeds": [s for s in check_.seeds],
            "by_seed": {str(s): [r.by_seed[s].as_dict() for r in check_.results]
                        for s in check_.seeds},
            "claims": [{"claim": r.claim.id, "verdict": r.verdict,
                        "recorded": (r.claim.recorded or {}).get("verdict"),
                        "as_recorded": r.as_recorded, "problems": r.problems}
                       for r in check_.results]}


def text_report(check_: Check, results: Path) -> str:
    cf = check_.claims
    lines = [f"{cf.paper}: {cf.title}",
             f"results: {Path(results) / check_.grid}; experiments "
             f"{cf.experiments if cf.experiments else '(all stored)'}; reading "
             f"{reading_text(check_.results[0].reading if check_.results else cf.reading)}", ""]
    for s in check_.seeds:
        lines += [f"base seed {s}:" if s is not None else "verdicts:", "",
                  table([r.by_seed[s] for r in check_.results]), ""]
    if len(check_.seeds) > 1 or check_.seeds != (None,):
        lines += ["verdicts (a verdict counts only if it is the same under every base seed):",
                  "", summary_table(check_), ""]
    notes = []
    for s in check_.seeds:
        warning = next((r.by_seed[s].warning for r in check_.results if r.by_seed[s].warning),
                       "")
        if warning:
            where = f"base seed {s}: " if s is not None else ""
            notes.append(f"- {where}{warning}; every verdict is inconclusive")
    for r in check_.results:
        for s, v in r.by_seed.items():
            reasons = "; ".join(x for x in [v.error] + [f"{p.name}: {p.reason}"
                                                        for p in v.parts if p.reason] if x)
            text = "; ".join(x for x in (reasons, v.detail) if x)
            if text:
                notes.append(f"- {r.claim.id}" + (f" (seed {s})" if s is not None else "")
                             + f": {text}")
        if r.claim.comment:
            notes.append(f"- {r.claim.id}: {r.claim.comment}")
    if notes:
        lines += ["notes:", *notes]
    return "\n".join(lines).rstrip()


def readings_table(rows: list[tuple[dict[str, Any], Check]], cf: ClaimsFile) -> str:
    """One row per claim, one column per reading: the verdict across seeds (and the first
    seed's estimate); the claims file's own reading is marked with *."""
    def name(reading: dict[str, Any]) -> str:
        mark = "*" if reading == cf.reading else ""
        return mark + "/".join(str(v).lower() for v in reading.values())
    head = ("claim", *[name(r) for r, _ in rows])
    body = [head]
    for i, claim in enumerate(cf.claims):
        cells = []
        for _, chk in rows:
            res = chk.results[i]
            first = next(iter(res.by_seed.values()))
            est = first.parts[0].estimate if len(first.parts) == 1 else None
            cells.append(res.verdict + (f" {fmt(est)}" if est is not None else ""))
        body.append((claim.id, *cells))
    keys = " / ".join(cf.module.readings)
    return (f"claims of {cf.paper} under every reading ({keys}; * = the claims file's; "
            f"verdict across base seeds {list(rows[0][1].seeds)}, estimate of the first):\n\n"
            + _md_table(body))


def sizes_table(check_: Check) -> str:
    """Per claim part at the stored n: the CI half-width and, for a ``within`` claim, the n at
    which the half-width would be a quarter of the band's width (half-widths shrink like
    1/√n: an estimate)."""
    rows = [("claim", "seed", "part", "n", "CI half-width", "band width", "n for ¼ band")]
    for r in check_.results:
        for s, v in r.by_seed.items():
            for p in v.parts:
                half = (p.high - p.low) / 2.0
                width = p.band.high - p.band.low
                need = "–"
                if math.isfinite(half) and math.isfinite(width) and width > 0 and half > 0:
                    need = str(math.ceil(p.n * (half / (width / 4.0)) ** 2))
                rows.append((r.claim.id, str(s), p.name, str(p.n), fmt(half),
                             fmt(width) if math.isfinite(width) else "–", need))
    return _md_table(rows)


def stored_seeds(cf: ClaimsFile, results: Path, grid: str | None = None) -> tuple[int | None, ...]:
    """The claims file's base seeds that have results under ``results`` (in the file's order),
    or ``(None,)`` (the grid as last run) when it names none or none is stored: for readers
    that show what is there (report, nightly) rather than insist on every seed."""
    grid = grid or cf.grid
    have = []
    for s in cf.seeds:
        try:
            store.read_index(Path(results), grid, s)
        except RewardlabError:
            continue
        have.append(s)
    return tuple(have) if have else (None,)


def for_grid(grid_name: str, tier: str = "full") -> list[ClaimsFile]:
    """The built-in claims files that check ``grid_name`` (under budget ``tier``)."""
    return [cf for cf in (load_claims(p, tier=tier) for p in papers()) if cf.grid == grid_name]


def runs_for(grid: Any, claims_files: list[ClaimsFile]) -> list[Any]:
    """The runs of ``grid`` (a :class:`bench.plan.grid.Grid`) that its claims need: each claims
    file's base seeds (the grid's own first), each with at least the grid's and the claims
    files' number of experiments."""
    experiments = max([grid.experiments] + [cf.experiments or 0 for cf in claims_files])
    seeds = [grid.base_seed] + [s for cf in claims_files for s in cf.seeds]
    return [grid.with_overrides(experiments=experiments, seed=s) for s in dict.fromkeys(seeds)]
