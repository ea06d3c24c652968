"""Plants draw themselves: the writers draw what a plant's ``scene()`` describes, and a plant
without one gets the series (states, actions, rewards, learning curves) and no picture."""

from __future__ import annotations

import json

import pytest
from logs_helpers import log_files, read_rrd, seed_range
from mcap.reader import make_reader

from bench.config import canonical_json
from bench.logs import JobContext, layout, mcap_log, rerun_log, scenes
from bench.plan import registry
from bench.store import results as store
from bench.types import LinkScene
from plants.arm import Arm


class ArmWithoutScene(Arm):
    scene = None


class ArmWithBadScene(Arm):
    def scene(self) -> LinkScene:
        return LinkScene(name="arm", angle="theta", length=1.0)


def _job(smoke, plant: str) -> tuple:
    path = log_files(smoke, "mcap")[0]
    folder = path.parent.parent
    seeds = seed_range(path)[:2]
    traj = store.load_trajectories(folder, seeds)
    record = store.read_cell(folder)
    record["document"]["plant"]["name"] = plant
    ctx = JobContext(grid="scenes", key=record["key"], label="x", cell_json=canonical_json(record),
                     first=seeds[0], last=seeds[-1], mode="final",
                     versions={"rewardlab": "test"})
    return traj, ctx, record


def _topics(path) -> set[str]:
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    return {c.topic for c in summary.channels.values()}


def test_the_arm_describes_its_link(smoke):
    traj, ctx, record = _job(smoke, "arm")
    view = scenes.view(traj.info, ctx.cell_json)
    assert isinstance(view, scenes.LinkView)
    assert view.phi == traj.info["state_names"].index("phi")
    assert view.length == record["document"]["plant"]["config"]["l"]


def test_a_plant_without_a_scene_gets_the_series_only(smoke, tmp_path, monkeypatch):
    monkeypatch.setitem(registry._cache, ("plant", "noscene_test"), ArmWithoutScene)
    scenes.plant_scene.cache_clear()
    traj, ctx, _ = _job(smoke, "noscene_test")
    assert scenes.view(traj.info, ctx.cell_json) is None
    mcap_log.write(tmp_path / "a.mcap", traj, ctx)
    topics = _topics(tmp_path / "a.mcap")
    seeds = [int(s) for s in traj.seeds]
    assert topics == {f"/exp/{s:03d}/{c}" for s in seeds for c in ("step", "learning")}
    doc = json.loads(layout.layout(traj, ctx, None, None))
    assert "3D" not in json.dumps(doc) and "ThreeDee" not in json.dumps(doc)
    rerun_log.write(tmp_path / "a.rrd", traj, ctx)
    rec = read_rrd(tmp_path / "a.rrd")
    entities = set(rec["data"]) | set(rec["static"])
    assert entities and not any("/arm" in e or "/nav" in e for e in entities)
    assert any(e.endswith("/state/phi") for e in entities)


def test_a_scene_that_names_a_missing_column_is_refused(smoke, monkeypatch):
    monkeypatch.setitem(registry._cache, ("plant", "badscene_test"), ArmWithBadScene)
    scenes.plant_scene.cache_clear()
    traj, ctx, _ = _job(smoke, "badscene_test")
    with pytest.raises(ValueError, match="'theta'.*fix the plant's scene"):
        scenes.view(traj.info, ctx.cell_json)
