"""Case 8: no stray traceback: a closed pipe, an installed plugin that does not import, a
corrupt trajectory_info.json under view (the signal cases are in test_workers.py)."""

from __future__ import annotations

import json

from conftest import copy_results
from faults_helpers import one_line_error


def test_list_into_a_closed_pipe_is_silent(cli):
    proc = cli.popen("list")
    try:
        first = proc.stdout.readline()
        proc.stdout.close()  # like `| head -1`
        _, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert first == "plants:\n"
    assert stderr == "", stderr  # no BrokenPipeError, no "Exception ignored"
    assert proc.returncode == 141  # as a Unix tool stopped by SIGPIPE


def test_list_with_a_broken_plugin_lists_the_rest(cli):
    res = cli("list", timeout=60)
    one_line_error(res, "1 installed plugin(s) failed to load: learner 'broken_import_test'",
                   "fix or reinstall")
    assert ("  broken_import_test (faultplugins_missing:Nothing): BROKEN: learner "
            "'broken_import_test' failed to import") in res.stdout
    for name in ("arm", "unicycle", "quadratic", "mlac", "sac", "fixed", "segv_test"):
        assert f"  {name} (v" in res.stdout


def test_view_with_a_corrupt_trajectory_info(cli, reference, tmp_path):
    out = copy_results(reference, tmp_path / "out")
    key = json.loads((out / "engel2014" / "index.json").read_text())["cells"][0]["key"]
    (out / "engel2014" / key / "trajectory_info.json").write_text("{nope")
    res = cli("view", out / "engel2014" / key, "--experiment", "1", timeout=60)
    one_line_error(res, "trajectory_info.json is corrupt", "rerun `rewardlab run`")
