"""Actions are checked (issue 25, What to build 5): a policy's None or NaN action is an error
record of its job, not a cell "ok" whose trials all diverged; numeric overflow warnings are
one line per cell."""

from __future__ import annotations

import json

import faultplugins
from conftest import grid_text
from faults_helpers import no_traceback

GRID = faultplugins.policy_grid(
    "acts", ["faultplugins:none_policy", "faultplugins:nan_policy", "builtins:print"])


def test_none_and_nan_actions_of_a_policy_are_error_records(cli, tmp_path):
    grid = tmp_path / "acts.toml"
    grid.write_text(GRID)
    out = tmp_path / "out"
    res = cli("run", grid, "--out", out, "--workers", "1", "--progress", "none",
              "--log", "none")
    assert res.returncode == 1, res.stderr[-3000:]
    no_traceback(res.stderr)
    assert ": ok" not in res.stdout, res.stdout
    index = json.loads((out / "acts" / "index.json").read_text())
    errors = {c["label"]: json.loads((out / "acts" / c["key"] / "errors.json").read_text())
              for c in index["cells"]}
    text = {label: " ".join(r["error"] for r in records) for label, records in errors.items()}
    assert len(text) == 3, text
    for label, message in text.items():
        if "nan_policy" in label:
            assert "returned a NaN action at trial 0, step 1" in message, message
        else:
            assert "returned None at trial 0, step 0" in message, (label, message)
    # nothing of a failed job is stored as a result
    assert not any((out / "acts").rglob("*.parquet"))


def test_numeric_overflow_warnings_are_one_line_per_cell(cli, tmp_path):
    """A reward that overflows at every step (in NumPy): one warning line per cell, no
    multi-line NumPy warnings; the trials are stored as diverged, the cells ok."""
    grid = tmp_path / "ovf.toml"
    grid.write_text(GRID.replace('name = "acts"', 'name = "ovf"')
                    .replace('name = "quadratic"', 'name = "overflow_test"')
                    .replace('learner.policy = ["faultplugins:none_policy", '
                             '"faultplugins:nan_policy", "builtins:print"]',
                             'learner.policy = ["learners.policy:arm_pd", '
                             '"learners.policy:unicycle_heading"]'))
    res = cli("run", grid, "--out", tmp_path / "out", "--workers", "2", "--progress", "none",
              "--log", "none")
    assert res.returncode == 0, res.stderr[-3000:]
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 2, res.stderr
    for line, policy in zip(lines, ("arm_pd", "unicycle_heading"), strict=True):
        assert line.startswith("rewardlab: warning: cell learner.policy=learners.policy:"
                               + policy), line
        assert "overflow encountered in multiply (" in line, line
    assert "RuntimeWarning" not in res.stderr
    assert res.stdout.count(": ok") == 2, res.stdout


def test_readers_fold_numeric_warnings_into_one_line_per_cell(cli, tmp_path):
    """The issue's ``reward.q = [1e308, 1e308]``: every trial diverges (stored as such, no
    warning in ``run``); ``report`` (the paper's figures too) and ``claims`` then summarise
    cells with no experiment left: at most one warning line per cell, naming it, and no
    NumPy warning text or traceback."""
    grid = tmp_path / "engel2014.toml"
    grid.write_text(grid_text(rewards='["quadratic", "sqrt"]').replace(
        '[reward]\nname = "quadratic"\n', '[reward]\nname = "quadratic"\nq = [1e308, 1e308]\n'))
    out = tmp_path / "out"
    res = cli("run", grid, "--out", out, "--workers", "1", "--progress", "none", "--log", "none")
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stderr == "", res.stderr
    report = cli("report", out, "-o", tmp_path / "report")
    claims = cli("claims", "engel2014", "--results", out, "--grid", "engel2014", "--seed", "7")
    for res in (report, claims):
        assert res.returncode == 0, res.stderr[-3000:]
        no_traceback(res.stderr)
        assert "RuntimeWarning" not in res.stderr and "  " not in res.stderr, res.stderr
    lines = report.stderr.splitlines()
    assert len(lines) == 2, report.stderr
    for line, reward in zip(lines, ("quadratic", "sqrt"), strict=True):
        assert line.startswith(f"rewardlab: warning: cell reward.name={reward}: numeric "
                               "warnings while summarising it (Mean of empty slice ("), line
        assert "no experiment is left once the diverged ones are set aside" in line, line
    assert (tmp_path / "report" / "fig3_8_step_responses.png").stat().st_size > 0
    assert len(claims.stderr.splitlines()) <= 2, claims.stderr


def test_reader_warnings_belong_to_the_innermost_subject():
    """In-process: NumPy warnings are counted under the cell or claim being summarised (or
    'the results' outside any), one line each, and nothing reaches stderr on the way."""
    import warnings
    from collections import Counter

    import numpy as np

    from bench.run import numeric
    counts: dict[str, Counter] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # a warning shown, not counted, would raise here
        with numeric.by_subject(counts):
            with numeric.about("cell a"):
                np.float64(1e308) * np.float64(10)
                with numeric.about("claim X"):
                    np.mean(np.array([]))
                np.float64(1e308) * np.float64(10)
            np.float64(-1e308) * np.float64(10)
    assert counts == {"cell a": Counter({"overflow encountered in scalar multiply": 2}),
                      "claim X": Counter({"Mean of empty slice": 1,
                                          "invalid value encountered in scalar divide": 1}),
                      "": Counter({"overflow encountered in scalar multiply": 1})}
    lines = numeric.reader_lines(counts)
    assert len(lines) == 3
    assert lines[0].startswith("rewardlab: warning: cell a: numeric warnings while summarising "
                               "it (overflow encountered in scalar multiply (2 times)): the "
                               "stored values overflow float64"), lines[0]
    assert "no experiment is left" in lines[1] and "its estimate and interval" in lines[1]
    assert lines[2].startswith("rewardlab: warning: the results: ")
