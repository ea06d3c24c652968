"""Results folders from elsewhere (issue 25, points 1 and 2): no path read from a results file
makes a reader open a file outside its folder. A file planted outside the results, with
contents found nowhere else, must not show in any output; every reader reports the damage on
one line; ``run`` repairs it and ``verify`` then passes."""

from __future__ import annotations

import hashlib
import json
import shutil

import pytest
from conftest import copy_results, grid_text
from faults_helpers import no_traceback, one_line_error

SECRET = "planted-outside-7f3a9c"


@pytest.fixture(scope="module")
def fresh(cli, tmp_path_factory):
    """One small run (--log none) to copy for each tamper."""
    out = tmp_path_factory.mktemp("tamper-src")
    grid = out.parent / "tamper.toml"
    grid.write_text(grid_text(rewards='["quadratic", "absolute"]'))
    res = cli("run", grid, "--out", out / "results", "--log", "none", "--progress", "none")
    assert res.returncode == 0, res.stderr
    return grid, out / "results"


def _setup(fresh, tmp_path):
    grid, src = fresh
    results = copy_results(src, tmp_path / "results")
    secret = tmp_path / "outside" / "secret.txt"
    secret.parent.mkdir()
    secret.write_text(SECRET * 10)
    index = json.loads((results / "engel2014" / "index.json").read_text())
    return grid, results, secret, index


def _no_secret(*outputs):
    for text in outputs:
        assert SECRET not in text and str(len(SECRET * 10)) + " bytes" not in text, text


@pytest.mark.parametrize("how", ["relative", "absolute"])
def test_a_manifest_entry_outside_the_cell_is_damage_not_a_file_to_read(cli, fresh, tmp_path,
                                                                       how):
    grid, results, secret, index = _setup(fresh, tmp_path)
    cell = results / "engel2014" / index["cells"][0]["key"]
    manifest = json.loads((cell / "manifest.json").read_text())
    data = secret.read_bytes()
    key = (("../" * 8) + str(secret).lstrip("/")) if how == "relative" else str(secret)
    manifest["files"][key] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    (cell / "manifest.json").write_text(json.dumps(manifest))
    res = cli("verify", results)
    no_traceback(res.stdout, res.stderr)
    _no_secret(res.stdout, res.stderr)
    assert res.returncode == 1, (res.stdout, res.stderr)
    assert "names a path outside its cell folder" in res.stdout + res.stderr
    if how == "relative":  # a reader (the report) names the damage too
        report = cli("report", results, "-o", tmp_path / "report")
        no_traceback(report.stdout, report.stderr)
        _no_secret(report.stdout, report.stderr)
        one_line_error(report, "outside its cell folder")
    # run recomputes the cell's seeds and rewrites the manifest; then everything reads
    rerun = cli("run", grid, "--out", results, "--log", "none", "--progress", "none")
    assert rerun.returncode == 0, rerun.stderr
    assert cli("verify", results).returncode == 0
    assert key not in json.loads((cell / "manifest.json").read_text())["files"]


def test_an_index_key_outside_the_grid_is_damage_for_every_reader(cli, fresh, tmp_path):
    grid, results, secret, index = _setup(fresh, tmp_path)
    # a copy of a real cell, outside the results, under the index's first label
    evil = tmp_path / "outside" / "evilcell"
    shutil.copytree(results / "engel2014" / index["cells"][0]["key"], evil)
    (evil / "SECRET.txt").write_text(SECRET)
    index["cells"][0]["key"] = "../../outside/evilcell"
    (results / "engel2014" / "index.json").write_text(json.dumps(index))
    res = cli("report", results, "-o", tmp_path / "rep")
    no_traceback(res.stdout, res.stderr)
    _no_secret(res.stdout, res.stderr)
    one_line_error(res, "index.json is corrupt", "expected a cell key")
    assert not (tmp_path / "rep").exists()
    res = cli("verify", results)
    assert res.returncode == 1 and "not a valid index" in res.stdout + res.stderr
    rerun = cli("run", grid, "--out", results, "--log", "none", "--progress", "none")
    assert rerun.returncode == 0, rerun.stderr
    assert cli("verify", results).returncode == 0
    fixed = json.loads((results / "engel2014" / "index.json").read_text())
    assert all(c["key"] != "../../outside/evilcell" for c in fixed["cells"])
    ok = cli("report", results, "-o", tmp_path / "rep2")
    assert ok.returncode == 0, ok.stderr


def test_an_index_listing_a_missing_cell_and_a_bad_key_in_another_run(cli, fresh, tmp_path):
    """A key of the right form whose folder is not there, and a foreign entry under another
    base seed's run (kept by ``run`` for other seeds): verify names both, run drops the
    foreign one."""
    grid, results, secret, index = _setup(fresh, tmp_path)
    index["cells"].append({**index["cells"][0], "key": "0" * 16})
    index["runs"]["99"] = [{"key": "../x", "label": "x", "axes": {}}]
    (results / "engel2014" / "index.json").write_text(json.dumps(index))
    res = cli("verify", results)
    assert res.returncode == 1
    assert "lists cell 0000000000000000" in res.stdout + res.stderr
    rerun = cli("run", grid, "--out", results, "--log", "none", "--progress", "none")
    assert rerun.returncode == 0, rerun.stderr
    fixed = json.loads((results / "engel2014" / "index.json").read_text())
    assert "99" not in fixed["runs"]
    assert cli("verify", results).returncode == 0
