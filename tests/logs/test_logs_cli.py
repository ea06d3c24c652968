"""`run --log final` and `rewardlab view` (the no-display path prints the exact command)."""

from __future__ import annotations

import shlex
from pathlib import Path

import numpy as np
from logs_helpers import (
    arm_mcap_messages,
    blueprint_rows,
    log_files,
    parquet,
    read_mcap,
    read_rrd,
    rewardlab,
)

from bench.logs import rerun_log
from bench.store import results as store


def test_log_final_keeps_the_final_trial_and_every_learning_curve(tmp_path):
    out = tmp_path / "res"
    res = rewardlab("run", "smoke", "--out", str(out), "--workers", "1", "--experiments", "2",
                    "--progress", "none", "--log", "final")
    assert res.returncode == 0, res.stderr
    T, S = 3, 50
    for path in log_files(out, "mcap"):
        m = read_mcap(path)
        assert m["summary"].statistics.message_count == arm_mcap_messages(2, 1, T, S)
        steps = [d for _, s, *_, d in m["messages"] if s == "rewardlab.Step"]
        assert {d["trial"] for d in steps} == {T - 1}
        assert m["metadata"]["rewardlab"]["log"] == "final"
    for path in log_files(out, "rrd"):
        cell = path.parent.parent
        rec = read_rrd(path)
        st, tr = parquet(cell, 1)
        last = st["trial"] == T - 1
        phi = rec["data"]["/exp/001/state/phi"]
        assert np.array_equal(phi["trial"], np.full(S + 1, T - 1))
        assert np.array_equal(phi["values"], st["state.phi"][last], equal_nan=True)
        assert np.array_equal(rec["data"]["/exp/001/learning/return"]["values"], tr["return"])
        assert rec["static"]["/__properties/job"]["log"] == [["final"]]


def printed_command(res) -> list[str]:
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert lines[0].startswith("no display")
    return shlex.split(lines[-1])


def test_view_without_display_prints_the_command_for_every_recording(smoke):
    res = rewardlab("view", str(smoke))
    cmd = printed_command(res)
    assert Path(cmd[0]).name == "rerun"
    assert sorted(Path(p) for p in cmd[1:]) == log_files(smoke, "rrd")
    cell = smoke / "smoke" / store.read_index(smoke, "smoke")[0]["key"]
    cmd = printed_command(rewardlab("view", str(cell)))
    assert sorted(Path(p) for p in cmd[1:]) == sorted((cell / "logs").glob("*.rrd"))


def test_view_one_experiment_selects_it_with_a_blueprint(smoke):
    cell = smoke / "smoke" / store.read_index(smoke, "smoke")[0]["key"]
    cmd = printed_command(rewardlab("view", str(cell), "--experiment", "3"))
    rrd, rbl = (Path(p) for p in cmd[1:])
    assert rrd.parent == cell / "logs" and rrd.suffix == ".rrd" and rbl.suffix == ".rbl"
    first, last = (int(x) for x in rrd.stem.split("-")[1:])
    assert first <= 3 <= last
    from rerun.chunk import RrdReader
    reader = RrdReader(rbl)
    (bp,) = reader.blueprints()
    assert bp.application_id == read_rrd(rrd)["recording"].application_id
    rows = blueprint_rows(reader.stream(store=bp).to_chunks())
    origins = {r["ViewBlueprint:space_origin"][0] for r in rows.values()
               if "ViewBlueprint:space_origin" in r}
    e = rerun_log.exp_path(3)
    # the smoke grid's cells are arm cells: the blueprint shows the arm picture too
    assert origins == {f"{e}/state", f"{e}/action", f"{e}/arm", e, "/exp"}
    # the whole grid: one recording (and blueprint) per cell
    cmd = printed_command(rewardlab("view", str(smoke / "smoke"), "--experiment", "3"))
    assert len(cmd[1:]) == 2 * len(store.read_index(smoke, "smoke"))


def test_view_bad_input_exits_2_with_one_line(smoke, tmp_path):
    for args in ((str(tmp_path / "nowhere"),), (str(smoke), "--experiment", "99"),
                 (str(tmp_path),)):
        res = rewardlab("view", *args)
        assert res.returncode == 2, (args, res.stdout, res.stderr)
        assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    res = rewardlab("run", "smoke", "--log", "some")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
