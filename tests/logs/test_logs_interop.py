"""Logs that open natively elsewhere: the Foxglove messages decoded with protobuf from the
schemas stored in the file, the ROS 2 bag read by a ROS 2 bag reader (rosbags), the Foxglove
layout, the Rerun picture of the arm; all compared with the Parquet data. Also the companion
files' coverage rules and byte-determinism."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from logs_helpers import log_files, parquet, read_rrd, rewardlab, seed_range

from bench import cli
from bench.logs import protobuf, ros2bag
from bench.store import results as store

T, S, DT_NS = 3, 50, 20_000_000
NAV = """
name = "navfox"
seed = 3
experiments = 3
trials = 2
steps = 150
discount = 0.99
continuing = true
greedy_final = false

[plant]
name = "unicycle"
obstacles = true

[learner]
name = "random"

[reward]
name = "shaped"
"""
NT, NS, NAV_DT = 2, 150, 100_000_000


def decoder(schema):
    """A protobuf message class from a schema record (a FileDescriptorSet), as Foxglove does."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def protobuf_messages(path):
    from mcap.reader import make_reader
    out: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        classes = {}
        for schema, channel, msg in reader.iter_messages():
            if channel.message_encoding != "protobuf":
                continue
            assert schema.encoding == "protobuf"
            cls = classes.setdefault(schema.id, decoder(schema))
            out.setdefault(channel.topic, []).append((msg.log_time, schema.name,
                                                      cls.FromString(msg.data)))
    return out


def cells(out, grid):
    return [out / grid / c["key"] for c in store.read_index(out, grid)]


@pytest.fixture(scope="module")
def nav_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("navfox")
    (root / "grid.toml").write_text(NAV)
    assert cli.main(["run", str(root / "grid.toml"), "--out", str(root / "out"), "--progress",
                     "none", "--workers", "1"]) == 0
    return root / "out" / "navfox" / store.read_index(root / "out", "navfox")[0]["key"]


# ---------------------------------------------------------------- Foxglove, the arm

def test_arm_mcap_holds_the_link_in_foxglove_schemas(smoke):
    for cell in cells(smoke, "smoke"):
        record = store.read_cell(cell)
        ell = record["document"]["plant"]["config"]["l"]
        target = record["document"]["reward"]["config"]["target"][0]
        for path in sorted(cell.glob("logs/seeds-*.mcap")):
            seeds = seed_range(path)
            msgs = protobuf_messages(path)
            tf = msgs["/arm/transforms"]
            assert {name for _, name, _ in tf} == {"foxglove.FrameTransforms"}
            assert len(tf) == T * (S + 1)
            for seed_index, seed in enumerate(seeds):
                steps, _ = parquet(cell, seed)
                phi = steps["state.phi"]
                rows = [m.transforms[seed_index] for _, _, m in tf]
                assert {(r.parent_frame_id, r.child_frame_id) for r in rows} == {
                    ("arm", f"exp_{seed:03d}/link")}
                t_ns = [r.timestamp.seconds * 10**9 + r.timestamp.nanos for r in rows]
                want_t = (steps["trial"].astype(np.int64) * S + steps["step"]) * DT_NS
                assert t_ns == [t for t, _, _ in tf] == list(want_t)
                q = np.array([[r.rotation.x, r.rotation.y, r.rotation.z, r.rotation.w]
                              for r in rows])
                assert np.array_equal(q[:, 1], np.sin(phi / 2))  # about y by phi, exactly
                assert np.array_equal(q[:, 3], np.cos(phi / 2))
                assert not q[:, [0, 2]].any()
                assert all(r.HasField("translation") and r.translation.z == 0 for r in rows)
                ((t0, name, scene),) = msgs[f"/exp/{seed:03d}/arm"]
                assert name == "foxglove.SceneUpdate" and t0 == 0
                link, goal = scene.entities
                assert link.frame_id == f"exp_{seed:03d}/link" and link.frame_locked
                assert link.cubes[0].size.z == ell and link.cubes[0].pose.position.z == ell / 2
                assert goal.frame_id == "arm"
                end = goal.lines[0].points[1]
                assert (end.x, end.y, end.z) == (ell * math.sin(target), 0.0,
                                                 ell * math.cos(target))


def test_foxglove_encoders_equal_the_sdk_and_are_measured():
    protobuf._CHECKED = False
    protobuf.check()  # raises if a byte differs from the SDK's encode()
    phi = np.linspace(-3, 3, 7)
    got = protobuf.transforms_about_y(np.array([5, 10**9 + 1], dtype=np.uint64),
                                      np.array([3, 4]), "arm", ["a", "bb"],
                                      np.array([0, 1, 0, 1, 1, 0, 1]), phi)
    want = protobuf.sdk_transforms_about_y(5, "arm", ["a", "bb", "a"], phi[:3])
    assert got[0].as_py() == want


def test_layout_mirrors_the_blueprint_and_names_topics_of_its_file(smoke):
    from mcap.reader import make_reader
    for path in log_files(smoke, "mcap")[:2]:
        layout_path = path.with_name(path.name[:-5] + ".foxglove-layout.json")
        doc = json.loads(layout_path.read_text())
        assert doc["version"] == 1 and doc["rewardlab"]["seeds"] == seed_range(path)
        panels = []

        def walk(node):
            if node.get("type") == "panel":
                panels.append(node)
            for item in node.get("items", []):
                walk(item["content"])

        walk(doc["content"])
        kinds = [p["panelType"] for p in panels]
        assert kinds == ["ThreeDee", "Plot", "Plot", "Plot", "Plot"]
        first = seed_range(path)[0]
        assert [p["title"] for p in panels] == [
            f"experiment {first}: arm", f"experiment {first}: state",
            f"experiment {first}: action", f"experiment {first}: reward",
            f"learning curves: return per trial, experiments {first}-{seed_range(path)[-1]}"]
        with open(path, "rb") as fh:
            topics = {c.topic for c in make_reader(fh).get_summary().channels.values()}
        for p in panels[1:]:
            for series in p["config"]["paths"]:
                assert series["value"].split(".")[0] in topics, series
        shown = {t for t, s in panels[0]["config"]["topics"].items() if s["visible"]}
        assert shown == {"/arm/transforms", f"/exp/{first:03d}/arm"} and shown <= topics


def test_rrd_draws_the_arm_link_and_target(smoke):
    cell = cells(smoke, "smoke")[0]
    ell = store.read_cell(cell)["document"]["plant"]["config"]["l"]
    for path in sorted(cell.glob("logs/*.rrd")):
        from rerun.chunk import RrdReader
        reader = RrdReader(path)
        (rec,) = reader.recordings()
        got: dict[str, dict[str, list]] = {}
        for chunk in reader.stream(store=rec).to_chunks():
            if "/arm" not in chunk.entity_path:
                continue
            batch = chunk.to_record_batch()
            into = got.setdefault(("static " if chunk.is_static else "") + chunk.entity_path, {})
            for i, n in enumerate(batch.schema.names):
                into.setdefault(n, []).extend(batch.column(i).to_pylist())
        for seed in seed_range(path):
            e = f"/exp/{seed:03d}/arm"
            steps, _ = parquet(cell, seed)
            link = got[f"{e}/link"]
            order = np.lexsort((link["step"], link["trial"]))
            ends = np.array([s[0][1] for s in link["LineStrips2D:strips"]])[order]
            assert all(s[0][0] == [0.0, 0.0] for s in link["LineStrips2D:strips"])
            phi = steps["state.phi"]
            assert np.array_equal(ends[:, 0], (ell * np.sin(phi)).astype(np.float32))
            assert np.array_equal(ends[:, 1], (ell * np.cos(phi)).astype(np.float32))
            (target,) = got[f"static {e}/target"]["LineStrips2D:strips"]
            assert np.allclose(target[0][1], [ell, 0.0], atol=1e-9)  # pi/2: horizontal
    assert read_rrd(path)["timelines"] == {"trial", "step", "time"}


# ---------------------------------------------------------------- navigation: Foxglove, ROS 2

def test_navigation_mcap_has_foxglove_poses(nav_run):
    (path,) = [p for p in nav_run.glob("logs/*.mcap") if ".ros2." not in p.name]
    msgs = protobuf_messages(path)
    ((_, name, arena),) = msgs["/arena/scene"]
    assert name == "foxglove.SceneUpdate" and len(arena.entities[0].cylinders) == 4
    for seed in seed_range(path):
        steps, _ = parquet(nav_run, seed)
        robot = msgs[f"/exp/{seed:03d}/robot"]
        assert {n for _, n, _ in robot} == {"foxglove.PoseInFrame"}
        assert len(robot) == NT * (NS + 1)
        p = np.array([[m.pose.position.x, m.pose.position.y] for _, _, m in robot])
        assert np.array_equal(p[:, 0], steps["state.x"])
        assert np.array_equal(p[:, 1], steps["state.y"])
        yaw = np.array([2 * math.atan2(m.pose.orientation.z, m.pose.orientation.w)
                        for _, _, m in robot])
        assert np.allclose(np.angle(np.exp(1j * (yaw - steps["state.theta"]))), 0, atol=1e-12)
        assert {m.frame_id for _, _, m in robot} == {"arena"}
        goals = msgs[f"/exp/{seed:03d}/goal_pose"]
        g_t = np.array([t for t, _, _ in goals])
        t_ns = (steps["trial"].astype(np.int64) * NS + steps["step"]) * NAV_DT
        latest = np.searchsorted(g_t, t_ns, side="right") - 1
        gx = np.array([m.pose.position.x for _, _, m in goals])
        assert np.array_equal(gx[latest], steps["state.goal_x"])


def test_navigation_bag_is_read_by_a_ros2_bag_reader(nav_run):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    (path,) = nav_run.glob("logs/*" + ros2bag.SUFFIX)
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    seeds = seed_range(path)
    types = {"pose": "geometry_msgs/msg/PoseStamped", "goal": "geometry_msgs/msg/PointStamped",
             "cmd_vel": "geometry_msgs/msg/Twist", "reward": "std_msgs/msg/Float64",
             "return": "std_msgs/msg/Float64"}
    with Reader(path) as bag:  # rosbag2 storage reader, single MCAP file
        assert {c.topic: c.msgtype for c in bag.connections} == {
            f"/exp/{s:03d}/{k}": v for s in seeds for k, v in types.items()}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as bag:
        conns = {c.topic: c for c in bag.connections}
        for seed in seeds:
            e = f"/exp/{seed:03d}"
            steps, trials = parquet(nav_run, seed)
            acting = steps["step"] < NS
            assert conns[f"{e}/pose"].msgcount == NT * (NS + 1)
            assert conns[f"{e}/cmd_vel"].msgcount == conns[f"{e}/reward"].msgcount == NT * NS
            assert conns[f"{e}/return"].msgcount == NT

            def read(topic):
                c = conns[topic]
                return [(t, bag.deserialize(raw, c.msgtype)) for _, t, raw in
                        bag.messages(connections=[c])]

            poses = read(f"{e}/pose")
            assert np.array_equal([m.pose.position.x for _, m in poses], steps["state.x"])
            assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in poses] == \
                [t for t, _ in poses]
            cmd = read(f"{e}/cmd_vel")
            assert np.array_equal([m.angular.z for _, m in cmd], steps["action.omega"][acting])
            assert {m.linear.x for _, m in cmd} == {0.15}  # the plant's fixed speed
            rewards = read(f"{e}/reward")
            assert np.array_equal([m.data for _, m in rewards], steps["reward"][acting])
            assert np.array_equal([m.data for _, m in read(f"{e}/return")], trials["return"])
            assert [t for t, _ in rewards] == list(
                (steps["trial"][acting].astype(np.int64) * NS + steps["step"][acting]) * NAV_DT)


def test_companions_follow_their_files(tmp_path):
    out = tmp_path / "res"
    args = ("run", "smoke", "--out", str(out), "--workers", "1", "--experiments", "3",
            "--progress", "none")
    assert rewardlab(*args).returncode == 0
    cell = out / "smoke" / store.read_index(out, "smoke")[0]["key"]
    logs = cell / "logs"
    layout = logs / "seeds-000000-000002.foxglove-layout.json"
    before = layout.read_bytes()
    (logs / "seeds-000007-000009.foxglove-layout.json").write_text("{}")  # no file of its own
    (logs / "seeds-000007-000009.ros2.mcap").write_bytes(b"stale")
    for p in store.seed_paths(cell, 1):
        p.unlink()
    res = rewardlab(*args)
    assert res.returncode == 0 and "computed 1 experiments" in res.stdout, res.stderr
    assert sorted(p.name for p in logs.iterdir()) == [
        "seeds-000000-000002.foxglove-layout.json", "seeds-000000-000002.mcap",
        "seeds-000000-000002.rrd"]
    assert layout.read_bytes() == before
    # the file goes (stale) with --log none: its companion goes with it
    for p in store.seed_paths(cell, 2):
        p.unlink()
    assert rewardlab(*args, "--log", "none").returncode == 0
    assert list(logs.iterdir()) == []


def test_navigation_logs_are_byte_identical_run_to_run(nav_run, tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(NAV)
    assert cli.main(["run", str(grid), "--out", str(tmp_path / "again"), "--progress", "none",
                     "--workers", "1", "--no-rerun"]) == 0
    again = tmp_path / "again" / "navfox" / nav_run.name / "logs"
    names = sorted(p.name for p in again.iterdir())
    assert names == ["seeds-000000-000002.foxglove-layout.json", "seeds-000000-000002.mcap",
                     "seeds-000000-000002.ros2.mcap"]
    for name in names:
        assert (again / name).read_bytes() == (nav_run / "logs" / name).read_bytes(), name
