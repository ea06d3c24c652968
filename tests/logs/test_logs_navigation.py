"""Navigation logs (bench.logs.nav): a small continuing-navigation grid through ``bench.cli.main``, the
ROS 2 pose/goal messages read back with mcap-ros2-support's decoder and the 2-D points and
paths read back with ``rerun.chunk.RrdReader``, compared with the Parquet states."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from logs_helpers import parquet, read_rrd, rerun_cli, seed_range

from bench import cli
from bench.logs import JobContext, mcap_log, nav, rerun_log, scenes
from bench.store import results as store

GRID = """
name = "navlog"
seed = 5
experiments = 3
trials = 3
steps = 200
discount = 0.99
continuing = true
greedy_final = false

[plant]
name = "unicycle"

[learner]
name = "differential_ac"

[reward]
name = "shaped"
"""
T, S, DT_NS = 3, 200, 100_000_000


@pytest.fixture(scope="module")
def nav_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("nav-logs")
    grid = root / "grid.toml"
    grid.write_text(GRID)
    out = root / "out"
    assert cli.main(["run", str(grid), "--out", str(out), "--progress", "none"]) == 0
    (entry,) = store.read_index(out, "navlog")
    return out / "navlog" / entry["key"]


def read_ros(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()], validate_crcs=True)
        summary = reader.get_summary()
        ros = [c.topic for c in summary.channels.values() if c.message_encoding == "cdr"]
        msgs = [(c.topic, s.name, m.log_time, m.sequence, d) for s, c, m, d in
                reader.iter_decoded_messages(topics=ros)]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return summary, msgs, meta


def test_mcap_poses_and_goals_are_the_parquet_states(nav_run):
    files = sorted(p for p in (nav_run / "logs").glob("*.mcap") if ".ros2." not in p.name)
    assert [s for p in files for s in seed_range(p)] == [0, 1, 2]
    for path in files:
        summary, msgs, meta = read_ros(path)
        seeds = seed_range(path)
        chans = {c.topic: c for c in summary.channels.values()}
        schemas = summary.schemas
        for seed in seeds:
            e = f"/exp/{seed:03d}"
            assert schemas[chans[f"{e}/pose"].schema_id].name == "geometry_msgs/msg/PoseStamped"
            assert schemas[chans[f"{e}/goal"].schema_id].name == "geometry_msgs/msg/PointStamped"
            assert schemas[chans[f"{e}/pose"].schema_id].encoding == "ros2msg"
            assert chans[f"{e}/step"].message_encoding == "json"  # the JSON channels stay
            steps, _ = parquet(nav_run, seed)
            trial, k = steps["trial"].astype(np.int64), steps["step"].astype(np.int64)
            t_ns = (trial * S + k) * DT_NS
            poses = [m for m in msgs if m[0] == f"{e}/pose"]
            assert len(poses) == T * (S + 1)  # stride 1 for this schedule
            assert [m[3] for m in poses] == list(range(len(poses)))
            stamps = [m[4].header.stamp.sec * 10**9 + m[4].header.stamp.nanosec for m in poses]
            assert stamps == [m[2] for m in poses] == list(t_ns)
            assert {m[4].header.frame_id for m in poses} == {"arena"}
            p = np.array([[m[4].pose.position.x, m[4].pose.position.y, m[4].pose.position.z]
                          for m in poses])
            q = np.array([[m[4].pose.orientation.x, m[4].pose.orientation.y,
                           m[4].pose.orientation.z, m[4].pose.orientation.w] for m in poses])
            assert np.array_equal(p[:, 0], steps["state.x"])
            assert np.array_equal(p[:, 1], steps["state.y"])
            assert not p[:, 2].any() and not q[:, :2].any()
            theta = 2 * np.arctan2(q[:, 2], q[:, 3])
            assert np.allclose(np.angle(np.exp(1j * (theta - steps["state.theta"]))), 0,
                               atol=1e-12)
            # goals: latest-at at every row gives the Parquet goal
            goals = [m for m in msgs if m[0] == f"{e}/goal"]
            assert [m[3] for m in goals] == list(range(len(goals)))
            g_t = np.array([m[2] for m in goals])
            g = np.array([[m[4].point.x, m[4].point.y] for m in goals])
            assert set((trial * S)[k == 0] * DT_NS) <= set(g_t)  # each trial starts with one
            latest = np.searchsorted(g_t, t_ns, side="right") - 1
            # rows of two trials share a time (k = S of t and k = 0 of t + 1): same goal there
            assert np.array_equal(g[latest, 0], steps["state.goal_x"])
            assert np.array_equal(g[latest, 1], steps["state.goal_y"])
            changes = np.count_nonzero(np.diff(steps["state.goal_x"].reshape(T, S + 1)) != 0)
            assert len(goals) <= T + changes + T  # no goal message without a change
        nmeta = json.loads(meta["rewardlab"]["navigation"])
        assert nmeta["pose_every_steps"] == 1 and nmeta["arena_half"] == 2.0
        times = [m[2] for m in msgs]
        assert times == sorted(times)


def test_mcap_is_read_by_rerun_too(nav_run):
    from rerun.chunk import McapReader
    for path in sorted(p for p in (nav_run / "logs").glob("*.mcap") if ".ros2." not in p.name):
        info = McapReader(path, timeline_type="duration_ns").info()
        counts = {c.topic: c.message_count for c in info.channels}
        for s in seed_range(path):
            assert counts[f"/exp/{s:03d}/pose"] == T * (S + 1)
            assert counts[f"/exp/{s:03d}/step"] == T * (S + 1)


def test_rrd_points_and_paths_are_the_parquet_states(nav_run):
    from rerun.chunk import RrdReader
    for path in sorted((nav_run / "logs").glob("*.rrd")):
        reader = RrdReader(path)
        (rec,) = reader.recordings()
        got: dict[str, dict[str, list]] = {}
        static: dict[str, dict[str, list]] = {}
        for chunk in reader.stream(store=rec).to_chunks():
            if "/nav" not in chunk.entity_path and not chunk.entity_path.startswith("/arena"):
                continue
            batch = chunk.to_record_batch()
            cols = {n: batch.column(i) for i, n in enumerate(batch.schema.names)
                    if not n.startswith("rerun.controls")}
            into = (static if chunk.is_static else got).setdefault(chunk.entity_path, {})
            for n, c in cols.items():
                into.setdefault(n, []).extend(c.to_pylist())
        walls = np.array(static["/arena/walls"]["LineStrips2D:strips"][0][0])
        assert np.array_equal(np.abs(walls), np.full((5, 2), 2.0))
        assert static["/arena"]["Transform3D:scale"] == [[[1.0, -1.0, 1.0]]]
        assert "/arena/obstacles" not in static
        for seed in seed_range(path):
            e = rerun_log.exp_path(seed)
            steps, _ = parquet(nav_run, seed)
            robot = got[f"{e}/nav/robot"]
            order = np.lexsort((robot["step"], robot["trial"]))
            xy = np.array([r[0] for r in robot["Points2D:positions"]])[order]
            # Rerun stores f32 positions
            assert np.array_equal(xy[:, 0], steps["state.x"].astype(np.float32))
            assert np.array_equal(xy[:, 1], steps["state.y"].astype(np.float32))
            assert np.array_equal(np.array(robot["trial"])[order], steps["trial"])
            t = np.array(robot["time"], dtype="timedelta64[ns]").astype(np.int64)[order]
            assert np.array_equal(t, (steps["trial"].astype(np.int64) * S + steps["step"])
                                  * DT_NS)
            head = got[f"{e}/nav/heading"]
            vec = np.array([r[0] for r in head["Arrows2D:vectors"]])[
                np.lexsort((head["step"], head["trial"]))]
            assert np.allclose(np.arctan2(vec[:, 1], vec[:, 0]), steps["state.theta"],
                               atol=1e-6)
            paths = got[f"{e}/nav/path"]
            assert sorted(paths["trial"]) == list(range(T)) and set(paths["step"]) == {0}
            for trial, strips in zip(paths["trial"], paths["LineStrips2D:strips"]):
                (strip,) = strips
                rows = steps["trial"] == trial
                want = np.column_stack([steps["state.x"][rows], steps["state.y"][rows]])
                assert np.array_equal(np.array(strip), want.astype(np.float32))
            goal = got[f"{e}/nav/goal"]
            g = np.array([r[0] for r in goal["Points2D:positions"]])
            gt = np.array(goal["trial"]) * S + np.array(goal["step"])
            o = np.argsort(gt, kind="stable")
            rowt = steps["trial"].astype(np.int64) * S + steps["step"]
            latest = o[np.searchsorted(gt[o], rowt, side="right") - 1]
            assert np.array_equal(g[latest, 0], steps["state.goal_x"].astype(np.float32))
            assert static[f"{e}/nav/goal"]["Points2D:radii"] == [[0.2]] or np.isclose(
                static[f"{e}/nav/goal"]["Points2D:radii"][0][0], 0.2)


def test_rrd_blueprint_shows_the_arena_from_above(nav_run):
    from logs_helpers import blueprint_rows
    path = sorted((nav_run / "logs").glob("*.rrd"))[0]
    rec = read_rrd(path)
    rows = blueprint_rows(rec["blueprint_chunks"])
    views = {r["ViewBlueprint:display_name"][0]: (p, r) for p, r in rows.items()
             if "ViewBlueprint:class_identifier" in r}
    p, arena = views["experiment 0: arena"]
    assert arena["ViewBlueprint:class_identifier"] == ["2D"]
    assert arena["ViewBlueprint:space_origin"] == ["/"]
    assert rows[f"{p}/ViewContents"]["ViewContents:query"] == ["+ /arena/**",
                                                               "+ /exp/000/nav/**"]
    assert rec["timelines"] == {"trial", "step", "time"}
    res = rerun_cli("rrd", "verify", str(path))
    assert res.returncode == 0, res.stderr + res.stdout


def test_long_schedules_decimate_the_poses(nav_run, tmp_path, monkeypatch):
    """stride = ceil(logged rows per experiment / POSE_ROWS); goals are never decimated."""
    assert nav.stride(200, 1000) == 5 and nav.stride(1, 1000) == 1  # shaping: all / final
    monkeypatch.setattr(nav, "POSE_ROWS", 100)
    every = math.ceil(T * (S + 1) / 100)
    traj = store.load_trajectories(nav_run, [0, 1])
    record = store.read_cell(nav_run)
    from bench.config import canonical_json
    ctx = JobContext(grid="navlog", key=record["key"], label="x",
                     cell_json=canonical_json(record), first=0, last=1, mode="all",
                     versions={"rewardlab": "test"})
    mcap_log.write(tmp_path / "a.mcap", traj, ctx)
    _, msgs, _ = read_ros(tmp_path / "a.mcap")
    poses = [m for m in msgs if m[0] == "/exp/001/pose"]
    assert len(poses) == T * len(range(0, S + 1, every))
    steps, _ = parquet(nav_run, 1)
    keep = steps["step"] % every == 0
    assert np.array_equal([m[4].pose.position.x for m in poses], steps["state.x"][keep])
    rerun_log.write(tmp_path / "a.rrd", traj, ctx)
    rec = read_rrd(tmp_path / "a.rrd")
    assert rec["timelines"] == {"trial", "step", "time"}
    ctx_final = JobContext(**{**ctx.__dict__, "mode": "final"})
    mcap_log.write(tmp_path / "f.mcap", traj, ctx_final)
    _, msgs, _ = read_ros(tmp_path / "f.mcap")
    poses = [m for m in msgs if m[0] == "/exp/000/pose"]
    assert len(poses) == len(range(0, S + 1, math.ceil((S + 1) / 100)))
    assert all(m[2] >= (T - 1) * S * DT_NS for m in poses)


def test_the_plant_describes_its_arena():
    record = {"document": {"plant": {"name": "unicycle", "config": {
        "arena": 3.0, "goal_range": 1.0, "obstacles": True, "obstacle_radius": 0.1,
        "goal_radius": 0.25}}}}
    info = {"state_names": ["x", "y", "theta", "goal_x", "goal_y", "goal_d0"],
            "action_names": ["omega"]}
    sc = scenes.view(info, json.dumps(record))
    assert isinstance(sc, scenes.ArenaView)
    assert (sc.x, sc.y, sc.theta, sc.goal_x, sc.goal_y) == (0, 1, 2, 3, 4)
    assert sc.half == 1.5 and sc.goal_radius == 0.25
    assert sorted(sc.obstacles) == sorted((a, b, 0.1) for a, b in
                                          ((0.6, 0.6), (-0.6, 0.6), (-0.6, -0.6), (0.6, -0.6)))
    assert (sc.turn, sc.speed, sc.fixed_speed) == (0, None, 0.15)
    record["document"]["plant"]["config"].update(obstacles=False, control="omega_v")
    sc = scenes.view({**info, "action_names": ["omega", "v"]}, json.dumps(record))
    assert sc.obstacles == () and (sc.turn, sc.speed) == (0, 1)
    nav.check()  # the columnar CDR is mcap-ros2-support's
