"""The Foxglove layout of a job's ``.mcap``: ``seeds-AAAAAA-BBBBBB.foxglove-layout.json``.

Built with the SDK's ``foxglove.layouts``, it mirrors the Rerun blueprint of the same file
(:func:`bench.logs.rerun_log.blueprint`): the 3-D view of the first experiment's scene (if the
plant has one, :mod:`bench.logs.foxglove`), its state, action and reward plots, and the
learning curves of every experiment in the file (Foxglove: Layouts -> Import from file).
"""

from __future__ import annotations

import json
from typing import Any

from bench.logs.files import JobContext
from bench.logs.foxglove import ARENA_FRAME, transforms_topic
from bench.logs.scenes import ArenaView, LinkView
from bench.run.runner import Trajectories

SUFFIX = ".foxglove-layout.json"


def layout(traj: Trajectories, ctx: JobContext, arm: LinkView | None,
           nav_scene: ArenaView | None) -> str:
    """The Foxglove layout of one file, mirroring its Rerun blueprint (module docstring)."""
    import foxglove.layouts as fl  # the SDK on use only, as in bench.logs.protobuf
    info = traj.info
    seeds = [int(s) for s in traj.seeds]
    first = seeds[0]
    e = f"/exp/{first:03d}"

    def plot(title: str, series: list[tuple[str, str]]) -> Any:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=v, label=label) for v, label in series]))

    state = plot(f"experiment {first}: state", [
        (f"{e}/step.state.{n}", f"{n} [{u}]")
        for n, u in zip(info["state_names"], info["state_units"])])
    action = plot(f"experiment {first}: action", [
        (f"{e}/step.action.{n}", f"{n} [{u}]")
        for n, u in zip(info["action_names"], info["action_units"])])
    reward = plot(f"experiment {first}: reward", [(f"{e}/step.reward", "reward")] + [
        (f"{e}/step.reward_components.{n}", f"reward part {n}")
        for n in info.get("component_names", [])])
    curves = plot(f"learning curves: return per trial, experiments {seeds[0]}-{seeds[-1]}",
                  [(f"/exp/{s:03d}/learning.return", f"experiment {s}") for s in seeds])
    columns = [fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=state), fl.SplitItem(content=action),
        fl.SplitItem(content=reward)])), fl.SplitItem(proportion=2, content=curves)]
    view = None
    if arm is not None:
        topics = {transforms_topic(arm): fl.BaseRendererBaseSettings(visible=True)}
        topics.update({f"/exp/{s:03d}/{arm.name}": fl.BaseRendererSceneUpdateTopicSettings(
            visible=s == first) for s in seeds})
        view = fl.ThreeDeePanel(title=f"experiment {first}: {arm.name}", config=fl.ThreeDeeConfig(
            follow_tf=arm.name, topics=topics, camera_state=fl.ThreeDeeCameraState(
                distance=6 * arm.length, perspective=True, phi=90.0, theta_offset=0.0,
                target=(0.0, 0.0, 0.0))))
    elif nav_scene is not None:
        topics = {"/arena/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}
        for s in seeds:
            for what in ("robot", "goal_pose"):
                topics[f"/exp/{s:03d}/{what}"] = fl.BaseRendererPoseTopicSettings(
                    visible=s == first)
        half = nav_scene.half if nav_scene.half is not None else 2.0
        view = fl.ThreeDeePanel(title=f"experiment {first}: arena", config=fl.ThreeDeeConfig(
            follow_tf=ARENA_FRAME, topics=topics, camera_state=fl.ThreeDeeCameraState(
                distance=3.2 * half, perspective=False, phi=0.0, target=(0.0, 0.0, 0.0))))
    if view is not None:
        columns.insert(0, fl.SplitItem(proportion=3, content=view))
    doc = json.loads(fl.Layout(content=fl.SplitContainer(direction="row", items=columns))
                     .to_json())
    doc["rewardlab"] = {"grid": ctx.grid, "cell_key": ctx.key, "seeds": seeds,
                        "mirrors": "the default Rerun blueprint of the .rrd of the same seeds"}
    return json.dumps(doc, indent=1, sort_keys=True) + "\n"
