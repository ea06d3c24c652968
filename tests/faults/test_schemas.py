"""Results files that parse but have the wrong shape (issue 25, point 2): for every file and
every tamper of the table, ``verify`` fails (one line per problem) exactly when ``run`` has
something to repair, and after ``run`` ``verify`` passes and every reader works. The commands
run in this process (``bench.cli.main``): a tamper costs no interpreter start-up."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import copy_results, grid_text
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.cli import main
from bench.store import results as store
from bench.store import schema
from reports.cells import load_cell

GRID = "engel2014"


def _set(path: tuple, value):
    def tamper(doc):
        node = doc
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = value
        return doc
    return tamper


def _drop(name: str):
    def tamper(doc):
        del doc[name]
        return doc
    return tamper


def _all_null(doc):
    return {k: None for k in doc}


def _other_key(doc, other):
    return {**doc, "key": other}


# (file, tamper name, tamper: the parsed document -> the document written back); the whole
# report is built after the repair for the cases of REPORTED (see _readers_work)
TAMPERS = [
    ("index.json", "key 5", _set(("cells", 0, "key"), 5)),
    ("index.json", "[1]", lambda d: [1]),
    ("index.json", "all null", _all_null),
    ("index.json", "label a list", _set(("cells", 1, "label"), [1])),
    ("cell.json", "no key", _drop("key")),
    ("cell.json", "[1]", lambda d: [1]),
    ("cell.json", "all null", _all_null),
    ("cell.json", "steps 'x'", _set(("document", "schedule", "steps"), "x")),
    ("cell.json", "key of another cell", _other_key),
    ("meta.json", "[1]", lambda d: [1]),
    ("meta.json", "all null", _all_null),
    ("meta.json", "versions a string", _set(("versions",), "x")),
    ("trajectory_info.json", "[1]", lambda d: [1]),
    ("trajectory_info.json", "all null", _all_null),
    ("trajectory_info.json", "steps 'x'", _set(("steps",), "x")),
    ("trajectory_info.json", "state names not strings", _set(("state_names",), [1, 2])),
    ("manifest.json", "[1]", lambda d: [1]),
    ("manifest.json", "bytes 'x'", lambda d: {"files": {k: {**v, "bytes": "x"}
                                                        for k, v in d["files"].items()}}),
    ("errors.json", "[1]", None),
    ("errors.json", "all null", None),
]
REPORTED = {("meta.json", "all null"), ("cell.json", "steps 'x'")}


@pytest.fixture(scope="module")
def fresh(cli, tmp_path_factory):
    """One small run (--log none) to copy for each tamper."""
    out = tmp_path_factory.mktemp("schema-src")
    grid = out.parent / "schemas.toml"
    grid.write_text(grid_text(rewards='["quadratic", "absolute"]'))
    res = cli("run", grid, "--out", out / "results", "--log", "none", "--progress", "none")
    assert res.returncode == 0, res.stderr
    return grid, out / "results"


def _cli(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err, out + err
    return code, out, err


def _run(capsys, grid, results) -> str:
    code, out, err = _cli(capsys, "run", grid, "--out", results, "--log", "none",
                          "--progress", "none", "--workers", "1")
    assert code == 0, err
    return out


def _readers_work(capsys, grid, results, report: Path | None) -> None:
    """``claims``, the report's reader of every cell, and (``report``) the whole report: its
    figures take seconds, so the table asks for it where the report reads the tampered file
    beyond :func:`reports.cells.load_cell`."""
    code, out, err = _cli(capsys, "claims", GRID, "--results", results, "--grid", GRID,
                          "--seed", "7")
    assert code in (0, 1), err  # 1: a claim not reproduced by a 3-experiment grid
    assert err == "", err
    for entry in store.read_index(results, GRID):
        cell = load_cell(results / GRID / entry["key"], entry["label"])
        assert cell.key == entry["key"] and cell.steps == 30
    if report is not None:
        code, out, err = _cli(capsys, "report", results, "-o", report)
        assert code == 0, err


def test_an_untouched_copy_verifies_and_run_repairs_nothing(capsys, fresh, tmp_path):
    grid, src = fresh
    results = copy_results(src, tmp_path / "results")
    code, out, err = _cli(capsys, "verify", results)
    assert code == 0, out + err
    out = _run(capsys, grid, results)
    assert "repaired" not in out and "rewrote" not in out, out


@pytest.mark.parametrize("name,what,tamper", TAMPERS, ids=[f"{n}-{w}" for n, w, _ in TAMPERS])
def test_verify_fails_exactly_when_run_repairs(capsys, fresh, tmp_path, name, what, tamper):
    grid, src = fresh
    results = copy_results(src, tmp_path / "results")
    gdir = results / GRID
    keys = [c["key"] for c in json.loads((gdir / "index.json").read_text())["cells"]]
    path = gdir / name if name == "index.json" else gdir / keys[0] / name
    before = path.read_text() if path.exists() else None
    if name == "errors.json":
        doc = [1] if what == "[1]" else [{"seeds": None, "error": None}]
    elif what == "key of another cell":
        doc = tamper(json.loads(before), keys[1])
    else:
        doc = tamper(json.loads(before))
    path.write_text(json.dumps(doc))

    code, out, err = _cli(capsys, "verify", results)
    assert code == 1, (out, err)
    problems = [line for line in out.splitlines() if str(path) in line]
    assert len(problems) == 1, out  # one line for the one damaged file
    if name != "errors.json":  # no reader reads errors.json; the others name the file
        args = (("report", results, "-o", tmp_path / "bad-report") if name == "meta.json" else
                ("claims", GRID, "--results", results, "--grid", GRID, "--seed", "7"))
        code, out, err = _cli(capsys, *args)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and name in lines[0], err

    ran = _run(capsys, grid, results)
    if name in ("cell.json", "meta.json", "trajectory_info.json"):
        assert f"rewrote {name}" in ran, ran
    code, out, err = _cli(capsys, "verify", results)
    assert code == 0, out + err
    if name in ("index.json", "cell.json", "trajectory_info.json") and before is not None:
        assert path.read_text() == before  # rewritten exactly as the run wrote it
    elif name == "meta.json":
        assert json.loads(path.read_text())["repaired"] is True
    elif name == "errors.json":
        assert not path.exists()  # no job failed in this run
    _readers_work(capsys, grid, results,
                  tmp_path / "report" if (name, what) in REPORTED else None)


# ---------------------------------------------------------------- the checker itself

JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False)
                    | st.text(max_size=5),
                    lambda inner: st.lists(inner, max_size=3)
                    | st.dictionaries(st.text(max_size=5), inner, max_size=3), max_leaves=12)


@settings(max_examples=150, deadline=None)
@given(value=JSON, name=st.sampled_from(sorted(schema.FILES)))
def test_any_json_value_gets_a_verdict_naming_a_field(value, name):
    why = schema.problem(value, schema.FILES[name])
    assert why is None or (isinstance(why, str) and ": " in why and "\n" not in why)


def test_the_checker_names_the_field():
    info = {"dt": 0.01, "state_names": ["q"], "state_units": ["rad"], "action_names": ["u"],
            "action_units": ["N m"], "component_names": [], "trials": 3, "steps": 5}
    assert schema.problem(info, schema.TRAJECTORY_INFO) is None
    assert schema.problem({**info, "trials": True}, schema.TRAJECTORY_INFO).startswith("trials:")
    assert schema.problem({**info, "state_names": ["q", 2]},
                          schema.TRAJECTORY_INFO).startswith("state_names[1]:")
    del info["dt"]
    assert schema.problem(info, schema.TRAJECTORY_INFO) == "dt: missing"
    assert schema.problem({"files": {"a": {"sha256": "0" * 64, "bytes": -1}}},
                          schema.MANIFEST).startswith("files.a.bytes:")
    assert schema.problem([1], schema.META).startswith("the file: expected an object")


def test_a_night_summary_of_the_wrong_shape_is_skipped(tmp_path, capsys):
    from bench import nightly
    good = {"claims": {"engel2014": {"T1": {"verdict": "reproduced"}}},
            "metrics": {"g": {"a": {"key": "0" * 16, "config": "c",
                                    "final_return": [1.0, 0.5, 1.5]}}}}
    bad = {**good, "metrics": {"g": {"a": {"key": "0" * 16, "final_return": [1.0]}}}}
    for date, doc in (("2026-12-01", good), ("2026-12-02", bad)):
        (tmp_path / date).mkdir()
        (tmp_path / date / "summary.json").write_text(json.dumps(doc))
    assert nightly._previous(tmp_path, "2026-12-03") == ("2026-12-01", good)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "metrics.g.a.final_return: expected [estimate, low, high]" in err[0]
