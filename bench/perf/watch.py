"""Performance regressions, night by night: the pytest-benchmark suite ``tests/perf``.

Each run executes the benchmarks with ``--benchmark-save`` into a file storage (the nightly
uses ``DIR/benchmarks``) and, when an earlier run of the same machine and interpreter is
stored there, compares with the latest one (``--benchmark-compare``) and fails on a
benchmark's :data:`STATISTIC` (of the CPU time per round) more than :data:`THRESHOLD_PCT`
percent slower, confirmed by a second run of that benchmark (``run``). The regressions come
back as lines in the style of the nightly's claim regressions::

    benchmark test_bench_llr.py::test_bench_llr_query_b50_n2000_k25: min 2.41 ms vs
    1.19 ms (+103 %, threshold +50 %)

The benchmarks need the source tree (``tests/perf`` next to ``bench``); without it a run
reports that it was skipped, not a regression.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent.parent
TESTS = ROOT / "tests" / "perf"
THRESHOLD_PCT = 50
"""A :data:`STATISTIC` more than this much slower than the previous run's is a regression.

50 % stays clear of the run-to-run spread of unchanged code (see :data:`STATISTIC`) and still
catches a 2x slowdown (+100 %) with margin."""
STATISTIC = "min"
"""The statistic compared: the fastest round's CPU time (``time.process_time``).

With other processes busy on the same cores (the test suite's second worker, another job of
the night), runs of unchanged code move the wall-clock median most, the CPU-time median less
(the cores share caches and memory) and the CPU-time minimum least; a slower code path moves
every round, the fastest included."""
ENV_ENABLE = "REWARDLAB_NIGHTLY_PERF"
"""``1`` makes ``rewardlab nightly`` run the benchmarks too (off by default: a few minutes)."""


@dataclass
class PerfRun:
    """One benchmark run: saved to ``saved``, compared with ``previous`` (None on the first)."""

    saved: Path | None
    previous: Path | None
    regressions: list[str] = field(default_factory=list)
    returncode: int = 0
    output: str = ""
    skipped: str | None = None

    @property
    def ok(self) -> bool:
        return self.skipped is not None or (self.returncode == 0 and not self.regressions)


def _runs(storage: Path) -> list[Path]:
    """Saved runs in the storage, oldest first (pytest-benchmark numbers them 0001_, 0002_…)."""
    return sorted(storage.glob("*/[0-9][0-9][0-9][0-9]_*.json"),
                  key=lambda p: (p.name.split("_", 1)[0], p.stat().st_mtime))


def _statistics(path: Path, statistic: str = STATISTIC) -> dict[str, float]:
    data = json.loads(path.read_text())
    return {b["fullname"]: float(b["stats"][statistic]) for b in data.get("benchmarks", [])}


def _fmt(seconds: float) -> str:
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6)):
        if seconds >= scale:
            return f"{seconds / scale:.3g} {unit}"
    return f"{seconds * 1e9:.3g} ns"


def compare(previous: Path, current: Path, threshold: float = THRESHOLD_PCT) -> list[str]:
    """Regression lines for every benchmark whose :data:`STATISTIC` grew by more than
    ``threshold`` % (one run each; ``run`` confirms them with a second)."""
    return [line for _, line in _regressed(_statistics(previous), _statistics(current),
                                           threshold)]


def _regressed(before: dict[str, float], now: dict[str, float],
               threshold: float) -> list[tuple[str, str]]:
    lines = []
    for name, value in sorted(now.items()):
        old = before.get(name)
        if old is None or old <= 0:
            continue
        change = value / old * 100.0 - 100.0
        if change > threshold:
            lines.append((name, f"benchmark {name.split('/')[-1]}: {STATISTIC} {_fmt(value)} "
                                f"vs {_fmt(old)} (+{change:.0f} %, threshold +{threshold:g} %)"))
    return lines


def _node(fullname: str, tests: Path) -> str:
    """pytest's node id of a benchmark from its saved ``fullname``."""
    file, _, rest = fullname.partition("::")
    path = ROOT / file if (ROOT / file).is_file() else tests / Path(file).name
    return f"{path}::{rest}"


def _pytest(targets: list[str], storage: Path, name: str, select: str | None,
            env: dict[str, str] | None, compare_with: bool) -> subprocess.CompletedProcess:
    # one process (-n 0 --dist no: the suite's own addopts spread tests over every core, and
    # pytest-benchmark measures nothing under xdist)
    cmd = [sys.executable, "-m", "pytest", *targets, "-q", "-p", "no:cacheprovider",
           "-n", "0", "--dist", "no",
           "--benchmark-enable", "--benchmark-only", "--benchmark-warmup=on",
           "--benchmark-min-rounds=15", "--benchmark-timer=time.process_time",
           f"--benchmark-storage=file://{storage}",
           f"--benchmark-save={name}", "--benchmark-columns=min,median,max,rounds"]
    if select:
        cmd += ["-k", select]
    if compare_with:
        cmd += ["--benchmark-compare"]
    # not an xdist worker's environment either (the suite runs this from one): pytest-benchmark
    # reads PYTEST_XDIST_WORKER and would disable every benchmark
    base = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_XDIST")}
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                          env={**base, **(env or {})})


def run(storage: Path, name: str, threshold: int = THRESHOLD_PCT, select: str | None = None,
        env: dict[str, str] | None = None, tests: Path = TESTS) -> PerfRun:
    """Run the benchmarks, save them as ``name`` in ``storage``, compare with the latest
    earlier run there (if any).

    A benchmark over the threshold is run a second time (into a scratch storage) and counts
    as a regression only if the better of its two runs still is: the machine's cores change
    speed from minute to minute, which a slower code path does not escape but a one-off slow
    phase does.
    ``returncode`` is pytest's, or 1 for a confirmed regression."""
    storage = Path(storage).resolve()
    if not tests.is_dir():
        return PerfRun(None, None, skipped=f"no benchmarks at {tests} (not a source tree)")
    storage.mkdir(parents=True, exist_ok=True)
    earlier = _runs(storage)
    previous = earlier[-1] if earlier else None
    proc = _pytest([str(tests)], storage, name, select, env, previous is not None)
    saved = next((p for p in reversed(_runs(storage)) if p not in earlier), None)
    result = PerfRun(saved, previous, returncode=proc.returncode,
                     output=proc.stdout + proc.stderr)
    if proc.returncode != 0:
        tail = (proc.stdout + proc.stderr).strip().splitlines()[-1:] or [""]
        result.regressions = [f"benchmark run failed (pytest exit {proc.returncode}): {tail[0]}"]
        return result
    if previous is None or saved is None:
        return result
    before, now = _statistics(previous), _statistics(saved)
    over = _regressed(before, now, threshold)
    if over:
        with tempfile.TemporaryDirectory() as scratch:
            again = _pytest([_node(n, tests) for n, _ in over], Path(scratch), name, None, env,
                            False)
            result.output += again.stdout + again.stderr
            runs = _runs(Path(scratch))
            if again.returncode == 0 and runs:
                second = _statistics(runs[-1])
                now = {k: min(v, second.get(k, v)) for k, v in now.items()}
            over = _regressed(before, now, threshold)
    result.regressions = [line for _, line in over]
    if over:
        result.returncode = 1
    return result


def nightly(out: Path, date: str, enabled: bool | None = None) -> list[str]:
    """The nightly's hook: the benchmarks of this night into ``out/benchmarks`` (saved as the
    date) compared with the previous night; returns the regression lines (none when switched
    off: ``enabled``, default the environment variable :data:`ENV_ENABLE`)."""
    if enabled is None:
        enabled = os.environ.get(ENV_ENABLE, "").strip().lower() in ("1", "true", "yes", "on")
    if not enabled:
        return []
    res = run(Path(out) / "benchmarks", date)
    if res.skipped:
        print(f"benchmarks skipped: {res.skipped}", file=sys.stderr)
    return res.regressions
