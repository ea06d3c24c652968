"""The nightly's performance check (``bench.perf.watch``) catches a 2× slower LLR query.

Three benchmark runs of the LLR query benchmark into one storage, as three nights: the
first saves a baseline (nothing to compare), an unchanged rerun compares clean, and a rerun
with every ``LLR.query`` made twice as slow in CPU time (``REWARDLAB_PERF_SLOWDOWN``, read by
``tests/perf/conftest.py``) fails the comparison with a regression line naming the benchmark.
The threshold is ``perfwatch.THRESHOLD_PCT`` (50 %, see its docstring for the measured
spread it was chosen from).
"""

from __future__ import annotations

import os

import pytest

from bench.perf import watch as perfwatch

SELECT = "test_bench_llr_query_b50_n2000_k25"

# Whether a 2x slower query is seen depends on the machine's speed and load, so this check runs
# with the nightly's benchmarks (the same switch), not in CI; the comparison and confirmation
# logic is tested without timing below.
timed = pytest.mark.skipif(os.environ.get(perfwatch.ENV_ENABLE) != "1",
                           reason=f"a timed check: runs with {perfwatch.ENV_ENABLE}=1 (nightly)")


@timed
def test_a_2x_slower_llr_query_fails_the_comparison_and_a_rerun_does_not(tmp_path):
    storage = tmp_path / "benchmarks"
    first = perfwatch.run(storage, "night1", select=SELECT)
    assert first.returncode == 0, first.output[-3000:]
    assert first.saved is not None and first.previous is None and first.ok
    same = perfwatch.run(storage, "night2", select=SELECT)
    assert same.previous == first.saved
    assert same.ok, same.regressions + [same.output[-3000:]]
    slow = perfwatch.run(storage, "night3", select=SELECT,
                         env={"REWARDLAB_PERF_SLOWDOWN": "llr_query=2"})
    assert slow.previous == same.saved
    assert not slow.ok and slow.returncode != 0
    assert len(slow.regressions) == 1
    assert slow.regressions[0].startswith(f"benchmark test_bench_llr.py::{SELECT}: min ")
    assert "threshold +50 %" in slow.regressions[0]


def test_compare_lines(tmp_path):
    import json
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"benchmarks": [{"fullname": "x.py::t1", "stats": {"min": 1e-3}},
                                            {"fullname": "x.py::t2", "stats": {"min": 2.0}}]}))
    b.write_text(json.dumps({"benchmarks": [{"fullname": "x.py::t1", "stats": {"min": 1.4e-3}},
                                            {"fullname": "x.py::t2", "stats": {"min": 5.0}},
                                            {"fullname": "x.py::t3", "stats": {"min": 9.0}}]}))
    assert perfwatch.compare(a, b) == [
        "benchmark x.py::t2: min 5 s vs 2 s (+150 %, threshold +50 %)"]
    assert perfwatch.compare(a, b, threshold=30) == [
        "benchmark x.py::t1: min 1.4 ms vs 1 ms (+40 %, threshold +30 %)",
        "benchmark x.py::t2: min 5 s vs 2 s (+150 %, threshold +30 %)"]


def test_nightly_hook_is_off_unless_asked(tmp_path, monkeypatch):
    monkeypatch.delenv(perfwatch.ENV_ENABLE, raising=False)
    assert perfwatch.nightly(tmp_path, "2026-01-01") == []
    assert not (tmp_path / "benchmarks").exists()


def _fake_pytest(values):
    """A stand-in for ``perfwatch._pytest`` that saves the next of ``values`` as the min of
    one benchmark (pytest-benchmark's file layout), so that the confirmation logic is tested
    without timing anything."""
    import json
    import subprocess
    calls = []

    def fake(targets, storage, name, select, env, compare_with):
        calls.append(targets)
        folder = storage / "Linux-test"
        folder.mkdir(parents=True, exist_ok=True)
        number = len(list(folder.glob("*.json"))) + 1
        (folder / f"{number:04d}_{name}.json").write_text(json.dumps({"benchmarks": [
            {"fullname": "tests/perf/test_bench_llr.py::t", "stats": {"min": values.pop(0)}}]}))
        return subprocess.CompletedProcess([], 0, "", "")
    return fake, calls


@pytest.mark.parametrize("second, regressed", [(1.1e-3, False), (2.2e-3, True)])
def test_a_regression_counts_only_if_a_second_run_confirms_it(tmp_path, monkeypatch, second,
                                                                regressed):
    storage = tmp_path / "benchmarks"
    fake, calls = _fake_pytest([1e-3, 2e-3, second])
    monkeypatch.setattr(perfwatch, "_pytest", fake)
    assert perfwatch.run(storage, "night1", tests=tmp_path).ok
    res = perfwatch.run(storage, "night2", tests=tmp_path)        # +100 %, then run again
    assert len(calls) == 3 and calls[2] == [f"{perfwatch.ROOT}/tests/perf/test_bench_llr.py::t"]
    assert res.ok is not regressed and (res.returncode != 0) is regressed
    if regressed:       # the better of the two runs is reported
        assert res.regressions == [
            "benchmark test_bench_llr.py::t: min 2 ms vs 1 ms (+100 %, threshold +50 %)"]
