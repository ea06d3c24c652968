"""After ``rewardlab run smoke``: one .rrd and one .mcap per block of seeds, both decoded with the
libraries' own readers and compared value by value with the Parquet step and trial data."""

from __future__ import annotations

import json

import numpy as np
import pytest
from logs_helpers import (
    blueprint_rows,
    log_files,
    parquet,
    read_mcap,
    read_rrd,
    rerun_cli,
    seed_range,
)

from bench.logs import rerun_log
from bench.logs.files import pieces
from bench.run.executor import plan
from bench.store import results as store

SMOKE = {"experiments": 4, "trials": 3, "steps": 50, "cells": 6, "dt_ns": 20_000_000}


def cells(out):
    return [out / "smoke" / c["key"] for c in store.read_index(out, "smoke")]


def test_each_block_of_seeds_has_one_rrd_and_one_mcap(smoke):
    """One file per piece of the stored seeds (``bench.logs.files.pieces``), whatever the
    jobs: here two cells' seeds are split over two jobs, their file is written once both are
    stored."""
    seeds = list(range(SMOKE["experiments"]))
    jobs = plan({i: seeds for i in range(SMOKE["cells"])}, 2)
    assert len(jobs) > SMOKE["cells"]     # some cell's block spans jobs
    expected = {(i, f"seeds-{p[0]:06d}-{p[-1]:06d}") for i in range(SMOKE["cells"])
                for p in pieces(seeds)}
    for ext in ("rrd", "mcap"):
        found = set()
        for i, cell in enumerate(cells(smoke)):
            for p in sorted((cell / "logs").iterdir()):
                assert not p.name.startswith("."), f"stray file {p}"
                if p.suffix == f".{ext}":
                    found.add((i, p.stem))
        assert found == expected
    assert not list(smoke.rglob("*.tmp"))


def test_rrd_files_pass_rerun_verify(smoke):
    files = log_files(smoke, "rrd")
    res = rerun_cli("rrd", "verify", *map(str, files))
    assert res.returncode == 0, res.stderr + res.stdout
    assert f"{len(files)} files verified without error" in res.stdout + res.stderr


def test_rrd_holds_every_sample_equal_to_parquet(smoke):
    T, S, dt_ns = SMOKE["trials"], SMOKE["steps"], SMOKE["dt_ns"]
    for cell in cells(smoke):
        info = json.loads((cell / "trajectory_info.json").read_text())
        for path in sorted((cell / "logs").glob("*.rrd")):
            rec = read_rrd(path)
            assert rec["timelines"] == {"trial", "step", "time"}  # no log_time, no log_tick
            for seed in seed_range(path):
                steps, trials = parquet(cell, seed)
                e = rerun_log.exp_path(seed)
                trial, step = steps["trial"].astype(np.int64), steps["step"].astype(np.int64)
                acting = step < S  # the last row of a trial holds x_N only
                for name in info["state_names"]:
                    col = rec["data"][f"{e}/state/{name}"]
                    assert np.array_equal(col["trial"], trial)
                    assert np.array_equal(col["step"], step)
                    assert np.array_equal(col["time"], (trial * S + step) * dt_ns)
                    assert np.array_equal(col["values"], steps[f"state.{name}"], equal_nan=True)
                for entity, column in ([(f"action/{n}", f"action.{n}")
                                        for n in info["action_names"]]
                                       + [("reward", "reward")]
                                       + [(f"reward_components/{n}", f"reward.{n}")
                                          for n in info["component_names"]]):
                    col = rec["data"][f"{e}/{entity}"]
                    assert np.array_equal(col["trial"], trial[acting])
                    assert np.array_equal(col["step"], step[acting])
                    assert np.array_equal(col["values"], steps[column][acting], equal_nan=True)
                curve = rec["data"][f"{e}/learning/return"]
                assert np.array_equal(curve["trial"], np.arange(T))
                assert np.array_equal(curve["time"], (np.arange(T) + 1) * S * dt_ns)
                assert np.array_equal(curve["values"], trials["return"])
                assert np.array_equal(rec["data"][f"{e}/learning/discounted_return"]["values"],
                                      trials["discounted_return"])
                # and the learning curve is the per-trial sum of the logged rewards
                r = rec["data"][f"{e}/reward"]["values"].reshape(T, S)
                assert np.allclose(curve["values"], r.sum(axis=1))
            exps = {e.split("/")[2] for e in rec["data"]}
            assert exps == {f"{s:03d}" for s in seed_range(path)}


def test_rrd_ids_and_properties(smoke):
    labels = {c["key"]: c["label"] for c in store.read_index(smoke, "smoke")}
    for cell in cells(smoke):
        record = store.read_cell(cell)
        for path in sorted((cell / "logs").glob("*.rrd")):
            seeds = seed_range(path)
            rec = read_rrd(path)
            app = rec["recording"].application_id
            assert app == rerun_log.application_id("smoke", record["key"], seeds[0], seeds[-1])
            assert all(c.isalnum() or c in "_-" for c in app)
            assert rec["recording"].recording_id == f"{record['key']}-seeds-" \
                                                    f"{seeds[0]:06d}-{seeds[-1]:06d}"
            props = rec["static"]["/__properties/cell"]  # one row, one value per component
            assert json.loads(props["config"][0][0]) == record
            assert (cell / "cell.json").read_text().strip() == props["config"][0][0]
            assert props["key"] == [[record["key"]]]
            job = rec["static"]["/__properties/job"]
            assert job["seeds"] == [seeds]
            assert job["log"] == [["all"]]
            assert json.loads(job["trajectory_info"][0][0]) == json.loads(
                (cell / "trajectory_info.json").read_text())
            assert rec["static"]["/__properties"]["RecordingInfo:name"] == [
                [f"smoke {labels[record['key']]} seeds {seeds[0]}-{seeds[-1]}"]]
            assert rec["static"][f"{rerun_log.exp_path(seeds[0])}/learning/return"][
                "SeriesLines:names"] == [[f"experiment {seeds[0]}"]]


def test_default_blueprint_shows_the_first_experiment_and_all_learning_curves(smoke):
    cell = cells(smoke)[0]
    path = sorted((cell / "logs").glob("*.rrd"))[0]
    seeds = seed_range(path)
    rec = read_rrd(path)
    (bp,) = rec["blueprints"]
    assert bp.application_id == rec["recording"].application_id
    rows = blueprint_rows(rec["blueprint_chunks"])
    assert all(set(c.timeline_names) == {"blueprint"} for c in rec["blueprint_chunks"])
    views = {r["ViewBlueprint:display_name"][0]: (path_, r) for path_, r in rows.items()
             if "ViewBlueprint:class_identifier" in r}
    e = rerun_log.exp_path(seeds[0])
    kinds = {name: r["ViewBlueprint:class_identifier"][0] for name, (_, r) in views.items()}
    assert kinds.pop(f"experiment {seeds[0]}: arm") == "2D"  # the picture of the arm
    assert set(kinds.values()) == {"TimeSeries"}
    origins = {name: r["ViewBlueprint:space_origin"][0] for name, (_, r) in views.items()}
    assert origins == {f"experiment {seeds[0]}: arm": f"{e}/arm",
                       f"experiment {seeds[0]}: state": f"{e}/state",
                       f"experiment {seeds[0]}: action": f"{e}/action",
                       f"experiment {seeds[0]}: reward": e,
                       f"learning curves: return per trial, experiments {seeds[0]}-{seeds[-1]}":
                           "/exp"}
    curves = [r for name, (_, r) in views.items() if name.startswith("learning")][0]
    path_ = [p for name, (p, _) in views.items() if name.startswith("learning")][0]
    assert rows[f"{path_}/ViewContents"]["ViewContents:query"] == [
        f"+ {rerun_log.exp_path(s)}/learning/return" for s in seeds]
    assert curves["ViewBlueprint:space_origin"] == ["/exp"]
    assert rows["/time_panel"]["TimePanelBlueprint:timeline"] == ["time"]


def test_mcap_holds_every_sample_equal_to_parquet(smoke):
    T, S, dt_ns = SMOKE["trials"], SMOKE["steps"], SMOKE["dt_ns"]
    for cell in cells(smoke):
        info = json.loads((cell / "trajectory_info.json").read_text())
        record = store.read_cell(cell)
        for path in sorted((cell / "logs").glob("*.mcap")):
            seeds = seed_range(path)
            m = read_mcap(path)
            stats = m["summary"].statistics
            n_step, n_trial = len(seeds) * T * (S + 1), len(seeds) * T
            n_foxglove = T * (S + 1) + len(seeds)  # transforms per row, one scene per exp.
            assert stats.message_count == len(m["messages"]) == n_step + n_trial + n_foxglove
            assert len(m["streamed"]) == stats.message_count
            assert stats.chunk_count >= 1
            assert {c.compression for c in m["summary"].chunk_indexes} == {"zstd"}
            assert {s.encoding for s in m["summary"].schemas.values()} == {"jsonschema",
                                                                          "protobuf"}
            json_topics = [f"/exp/{s:03d}/step" for s in seeds] + \
                [f"/exp/{s:03d}/learning" for s in seeds]
            fox_topics = ["/arm/transforms"] + [f"/exp/{s:03d}/arm" for s in seeds]
            assert sorted(c.topic for c in m["summary"].channels.values()) == sorted(
                json_topics + fox_topics)
            for c in m["summary"].channels.values():
                assert c.message_encoding == ("json" if c.topic in json_topics else "protobuf")
            times = [msg[2] for msg in m["messages"]]
            assert times == sorted(times) == [t for _, t, _ in m["streamed"]]
            meta = m["metadata"]["rewardlab"]
            assert json.loads(meta["cell"]) == record
            assert json.loads(meta["seeds"]) == seeds
            assert json.loads(meta["versions"])["mcap"]
            assert meta["log"] == "all"
            by_topic: dict[str, list] = {}
            for topic, schema, log_time, pub, seq, data in m["messages"]:
                assert pub == log_time
                by_topic.setdefault(topic, []).append((schema, log_time, seq, data))
            for seed in seeds:
                steps, trials = parquet(cell, seed)
                rows = by_topic[f"/exp/{seed:03d}/step"]
                assert len(rows) == T * (S + 1)
                assert {r[0] for r in rows} == {"rewardlab.Step"}
                for col, (schema, log_time, seq, msg) in enumerate(rows):
                    t, k = int(steps["trial"][col]), int(steps["step"][col])
                    assert (msg["trial"], msg["step"], seq) == (t, k, col)
                    assert log_time == (t * S + k) * dt_ns

                def column(get):
                    return np.array([np.nan if get(r[3]) is None else get(r[3]) for r in rows])

                for n in info["state_names"]:
                    assert np.array_equal(column(lambda d: d["state"][n]), steps[f"state.{n}"],
                                          equal_nan=True)
                for n in info["action_names"]:
                    assert np.array_equal(column(lambda d: d["action"][n]), steps[f"action.{n}"],
                                          equal_nan=True)
                assert np.array_equal(column(lambda d: d["reward"]), steps["reward"],
                                      equal_nan=True)
                for n in info["component_names"]:
                    assert np.array_equal(column(lambda d: d["reward_components"][n]),
                                          steps[f"reward.{n}"], equal_nan=True)
                curve = by_topic[f"/exp/{seed:03d}/learning"]
                assert [r[3]["trial"] for r in curve] == list(range(T))
                assert [r[1] for r in curve] == [(t + 1) * S * dt_ns for t in range(T)]
                assert np.array_equal([r[3]["return"] for r in curve], trials["return"])
                assert np.array_equal([r[3]["discounted_return"] for r in curve],
                                      trials["discounted_return"])
                assert [r[3]["diverged"] for r in curve] == list(trials["diverged"])


def test_mcap_schemas_describe_the_messages(smoke):
    path = log_files(smoke, "mcap")[0]
    m = read_mcap(path)
    schemas = {s.name: json.loads(s.data) for s in m["summary"].schemas.values()
               if s.encoding == "jsonschema"}
    assert set(schemas) == {"rewardlab.Step", "rewardlab.Trial"}
    assert {s.name for s in m["summary"].schemas.values() if s.encoding == "protobuf"} == {
        "foxglove.FrameTransforms", "foxglove.SceneUpdate"}
    step = schemas["rewardlab.Step"]
    msg = next(d for _, s, *_, d in m["messages"] if s == "rewardlab.Step")
    assert set(step["properties"]) == set(msg)
    for key in ("state", "action", "reward_components"):
        assert set(step["properties"][key]["properties"]) == set(msg[key])
    trial = schemas["rewardlab.Trial"]
    msg = next(d for _, s, *_, d in m["messages"] if s == "rewardlab.Trial")
    assert set(trial["properties"]) == set(msg)
    assert m["header"].profile == ""
    assert "mcap-python" in m["header"].library


@pytest.mark.parametrize("fmt", ["rrd", "mcap"])
def test_no_file_holds_a_seed_twice(smoke, fmt):
    for cell in cells(smoke):
        seen = [s for p in (cell / "logs").glob(f"*.{fmt}") for s in seed_range(p)]
        assert sorted(seen) == list(range(SMOKE["experiments"]))


def test_mcap_is_read_by_a_second_implementation(smoke):
    """Rerun's MCAP reader (the Rust mcap crate) agrees with the file's own summary."""
    from rerun.chunk import McapReader
    T, S = SMOKE["trials"], SMOKE["steps"]
    for path in log_files(smoke, "mcap"):
        seeds = seed_range(path)
        info = McapReader(path, timeline_type="duration_ns").info()
        assert info.summary_source == "embedded" and info.statistics_present
        assert info.message_count == len(seeds) * T * (S + 2) + T * (S + 1) + len(seeds)
        assert info.metadata_count == 1 and info.schema_count == 4
        assert not info.chunks.has_overlapping_time_ranges
        counts = {c.topic: c.message_count for c in info.channels}
        assert counts == {**{f"/exp/{s:03d}/step": T * (S + 1) for s in seeds},
                          **{f"/exp/{s:03d}/learning": T for s in seeds},
                          "/arm/transforms": T * (S + 1),
                          **{f"/exp/{s:03d}/arm": 1 for s in seeds}}
        step = next(c for c in info.channels if c.topic.endswith("/step"))
        low, high = step.frequency_hz
        assert 50 <= low <= high <= 51  # dt = 0.02 s: a trial plays back in real time
