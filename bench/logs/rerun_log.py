"""Rerun recordings (``.rrd``) of one job, written column by column.

One explicit ``rr.RecordingStream`` per file (never the global one) and ``send_columns`` with
whole arrays (never per-step ``rr.log``). Entities of experiment 7 (``/exp/007``)::

    /exp/007/state/<name>              x_k, k = 0 … steps             (timelines trial, step, time)
    /exp/007/action/<name>             the applied u_k, k < steps      (trial, step, time)
    /exp/007/reward                    r_{k+1} = ρ(x_k, u_k, x_{k+1})  (trial, step, time)
    /exp/007/reward_components/<name>  the reward's additive parts      (trial, step, time)
    /exp/007/event/<name>              the plant's events, if any       (trial, step, time)
    /exp/007/learning/return           per-trial return: the learning curve   (trial, time)
    /exp/007/learning/discounted_return, /exp/007/learning/diag/<name>        (trial, time)
    /exp/007/arm/link                  a link scene (named arm): the link, from the joint to
                                       (l sin φ_k, l cos φ_k), per stored row (trial, step, time)
    /exp/007/arm/target                the reward's target angle, a line (static)
    /exp/007/nav/..., /arena/...       an arena scene (see bench.logs.nav)

What is drawn is the plant's scene (:mod:`bench.logs.scenes`); a plant without one gets the
series only.

Timelines: ``trial`` (sequence), ``step`` (sequence within the trial) and ``time`` (duration,
the interaction time ``(trial · steps + step) · dt``; a trial's row is at the end of the trial).
Rows carry the same (trial, step) indices as the Parquet step rows, so a reward at step k is
the Parquet ``reward`` of row k. The recording properties ``cell`` and ``job`` hold the
resolved cell (canonical JSON) and the job's seeds. The application id (one per job, so that
each file keeps the blueprint of its own experiments) and the recording id are derived from
the grid, the cell key and the seed range. No value depends on the wall clock, so two runs
give recordings that ``rerun rrd compare`` reports equal; the bytes differ because the SDK
names rows and chunks with time-based ids (TUIDs) and gives the blueprint store a random id.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from bench.logs import nav, scenes
from bench.logs.files import JobContext, pause_point
from bench.logs.scenes import ArenaView, LinkView
from bench.run.runner import Trajectories

# rerun-sdk is imported where a recording or blueprint is made, not here: every CLI command
# imports the log writers, and the SDK's import would slow the start of those that write no
# recording (``--log none``, ``claims``, ``report``).

# uuid5 namespace of the blueprint's view and container ids (fixed, so blueprints are stable)
_NS = uuid.UUID("3f0c6a52-9a43-4f9e-8a39-2c3a3c0e7d11")


def exp_path(seed: int) -> str:
    return f"/exp/{int(seed):03d}"


def application_id(grid: str, key: str, first: int, last: int) -> str:
    """Letters, digits, ``_`` and ``-`` only; one per job, so each file keeps its blueprint."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", f"rewardlab-{grid}-{key}-seeds-{first:06d}-{last:06d}")


def recording_id(key: str, first: int, last: int) -> str:
    return f"{key}-seeds-{first:06d}-{last:06d}"


def _stable_ids(app_id: str, node: Any, path: str = "root") -> None:
    """Replace the random uuid4 ids of views and containers by ids derived from their place."""
    node.id = uuid.uuid5(_NS, f"{app_id}/{path}")
    for i, child in enumerate(getattr(node, "contents", None) or ()):
        if hasattr(child, "id"):
            _stable_ids(app_id, child, f"{path}/{i}")


def arena_view(selected: int, scene: ArenaView) -> Any:
    """The arena from above: walls, obstacles and the selected experiment's robot, heading,
    goal and path (``Spatial2DView``; y points up through the flip of :data:`FLIP`)."""
    import rerun.blueprint as rrb
    e = exp_path(selected)
    kw: dict[str, Any] = {}
    if scene.half is not None:
        r = scene.half + 0.1
        kw["visual_bounds"] = rrb.VisualBounds2D(x_range=[-r, r], y_range=[-r, r])
    return rrb.Spatial2DView(name=f"experiment {selected}: arena", origin="/",
                             contents=["+ /arena/**", f"+ {e}/nav/**"], **kw)


def arm_view(selected: int, arm: LinkView) -> Any:
    """The selected experiment's arm: the link and the target angle (``Spatial2DView``, y up
    through :data:`FLIP`, φ = 0 pointing up)."""
    import rerun.blueprint as rrb
    r = 1.15 * arm.length
    return rrb.Spatial2DView(name=f"experiment {selected}: {arm.name}",
                             origin=f"{exp_path(selected)}/{arm.name}",
                             visual_bounds=rrb.VisualBounds2D(x_range=[-r, r], y_range=[-r, r]))


def blueprint(app_id: str, seeds: Sequence[int], selected: int, scene: ArenaView | None = None,
              arm: LinkView | None = None) -> Any:
    """The default layout: the selected experiment's state, action and reward over time, and
    the learning curves (return per trial) of every experiment in the file; with an arena
    scene the arena seen from above comes first, with a link scene the picture of the link."""
    import rerun.blueprint as rrb
    e = exp_path(selected)
    first, last = int(min(seeds)), int(max(seeds))
    left = rrb.Vertical(
        rrb.TimeSeriesView(name=f"experiment {selected}: state", origin=f"{e}/state"),
        rrb.TimeSeriesView(name=f"experiment {selected}: action", origin=f"{e}/action"),
        rrb.TimeSeriesView(name=f"experiment {selected}: reward", origin=e,
                           contents=[f"+ {e}/reward", f"+ {e}/reward_components/**"]),
        name=f"experiment {selected}")
    curves = rrb.TimeSeriesView(
        name=f"learning curves: return per trial, experiments {first}-{last}", origin="/exp",
        contents=[f"+ {exp_path(s)}/learning/return" for s in seeds])
    if scene is not None:
        root = rrb.Horizontal(arena_view(selected, scene), left, curves,
                              column_shares=[3, 2, 2], name="rewardlab")
    elif arm is not None:
        root = rrb.Horizontal(arm_view(selected, arm), left, curves,
                              column_shares=[2, 3, 2], name="rewardlab")
    else:
        root = rrb.Horizontal(left, curves, column_shares=[3, 2], name="rewardlab")
    _stable_ids(app_id, root)
    return rrb.Blueprint(root, rrb.TimePanel(timeline="time", state="expanded"),
                         auto_layout=False, auto_views=False)


# Rerun's 2-D views always draw y downwards (rerun-io/rerun#1387): a static mirror transform on
# /arena and on every /exp/NNN/nav shows the arena with y up; the logged values are the
# plant's own (x, y).
FLIP = (1.0, -1.0, 1.0)
WALL_COLOR, OBSTACLE_COLOR = (160, 160, 160), (200, 120, 60)
ROBOT_COLOR, GOAL_COLOR, PATH_COLOR = (40, 120, 255), (40, 200, 80), (40, 120, 255, 140)


def _circle(x: float, y: float, r: float, n: int = 48) -> np.ndarray:
    a = np.linspace(0.0, 2 * np.pi, n + 1)
    return np.column_stack([x + r * np.cos(a), y + r * np.sin(a)])


def _log_scene(rec: Any, scene: ArenaView) -> None:
    """The arena, static: walls and obstacles as closed line strips (sent once per file)."""
    import rerun as rr
    rec.send_columns("/arena", indexes=[], columns=rr.Transform3D.columns(scale=[FLIP]))
    if scene.half is not None:
        h = scene.half
        square = np.array([[-h, -h], [h, -h], [h, h], [-h, h], [-h, -h]])
        rec.send_columns("/arena/walls", indexes=[], columns=rr.LineStrips2D.columns(
            strips=[square], colors=[WALL_COLOR], radii=[0.02]).partition([1]))
    if scene.obstacles:
        n = len(scene.obstacles)
        rec.send_columns("/arena/obstacles", indexes=[], columns=rr.LineStrips2D.columns(
            strips=[_circle(*o) for o in scene.obstacles], colors=[OBSTACLE_COLOR] * n,
            radii=[0.015] * n).partition([n]))


def _log_nav(rec: Any, e: str, states: np.ndarray, trials: np.ndarray, S: int, dt_ns: int,
             scene: ArenaView) -> None:
    """One experiment's robot (points + heading arrows at the pose rows), goal (at its first
    row per trial and its changes) and path (one strip per trial, at the trial's first row)."""
    import rerun as rr
    every = nav.stride(len(trials), S)
    ks = nav.pose_steps(S, every)
    rec.send_columns(f"{e}/nav", indexes=[], columns=rr.Transform3D.columns(scale=[FLIP]))

    def at(trial: np.ndarray, step: np.ndarray) -> list[Any]:
        time = ((trial * S + step) * dt_ns).astype("timedelta64[ns]")
        return [rr.TimeColumn("trial", sequence=trial), rr.TimeColumn("step", sequence=step),
                rr.TimeColumn("time", duration=time)]

    # (step, trial) order, as the scalar series (see write)
    trial, step = np.tile(trials, len(ks)), np.repeat(ks, len(trials))
    rows = states[trial, step]
    xy = np.ascontiguousarray(rows[:, [scene.x, scene.y]])
    th = rows[:, scene.theta]
    rec.send_columns(f"{e}/nav/robot", indexes=[],
                     columns=rr.Points2D.columns(radii=[scene.robot_radius], colors=[ROBOT_COLOR]))
    rec.send_columns(f"{e}/nav/robot", indexes=at(trial, step),
                     columns=rr.Points2D.columns(positions=xy))
    rec.send_columns(f"{e}/nav/heading", indexes=[],
                     columns=rr.Arrows2D.columns(colors=[ROBOT_COLOR]))
    rec.send_columns(f"{e}/nav/heading", indexes=at(trial, step), columns=rr.Arrows2D.columns(
        origins=xy, vectors=2 * scene.robot_radius * np.column_stack([np.cos(th), np.sin(th)])))

    mask = nav.goal_rows(states[trials][..., scene.goal_x], states[trials][..., scene.goal_y])
    ks_g, ti = np.nonzero(mask.T)  # (step, trial) order
    gt = trials[ti]
    g = states[gt, ks_g]
    radius = scene.goal_radius if scene.goal_radius is not None else 0.05
    rec.send_columns(f"{e}/nav/goal", indexes=[],
                     columns=rr.Points2D.columns(radii=[radius], colors=[GOAL_COLOR]))
    rec.send_columns(f"{e}/nav/goal", indexes=at(gt, ks_g), columns=rr.Points2D.columns(
        positions=np.ascontiguousarray(g[:, [scene.goal_x, scene.goal_y]])))

    kp = nav.path_steps(S, every)
    strips = [np.ascontiguousarray(states[t][kp][:, [scene.x, scene.y]]) for t in trials]
    rec.send_columns(f"{e}/nav/path", indexes=[],
                     columns=rr.LineStrips2D.columns(colors=[PATH_COLOR], radii=[0.01]))
    rec.send_columns(f"{e}/nav/path", indexes=at(trials, np.zeros_like(trials)),
                     columns=rr.LineStrips2D.columns(strips=strips))


LINK_COLOR, TARGET_COLOR = (40, 120, 255), (40, 200, 80)


class _ArrowBatch:
    """A component batch given as its Arrow array (``ComponentBatchLike``)."""

    def __init__(self, array: Any) -> None:
        self._array = array

    def as_arrow_array(self) -> Any:
        return self._array


@functools.cache
def _descriptor(archetype: str, field: str) -> Any:
    """The SDK's own descriptor of one archetype field's column (from a one-row probe)."""
    import rerun as rr
    probe = {"Scalars": {"scalars": [0.0]}, "SeriesLines": {"names": ["probe"]},
             "LineStrips2D": {"strips": [np.zeros((2, 2))]}}
    (column,) = getattr(rr, archetype).columns(**{field: probe[archetype][field]})
    return column.component_descriptor()


def _column(archetype: str, field: str, values: Any) -> Any:
    """One value per row of ``archetype``'s ``field``, from an Arrow-convertible array.

    ``rr.Scalars.columns(scalars=...)`` runs attrs converters and validation on every call
    before the same Arrow array results, for each of the hundreds of series of a job; the
    column is built here from the component's descriptor and its Arrow values
    (``list<double>`` / ``list<string>``, as the test reads back)."""
    from rerun._baseclasses import DescribedComponentBatch
    return DescribedComponentBatch(_ArrowBatch(pa.array(values)),
                                   _descriptor(archetype, field)).partition()


def _strips_column(strips: np.ndarray) -> Any:
    """The ``LineStrips2D:strips`` column of N two-point strips (N, 2, 2), one strip per row.

    ``rr.LineStrips2D.columns(strips=...)`` converts strip by strip in Python; the Arrow array
    is built here in one step, with the component's own descriptor and Arrow type (the test
    reads it back)."""
    import rerun as rr
    from rerun._baseclasses import DescribedComponentBatch
    desc = _descriptor("LineStrips2D", "strips")
    typ = rr.components.LineStrip2DBatch([np.zeros((2, 2))]).as_arrow_array().type
    n = len(strips)
    points = pa.FixedSizeListArray.from_arrays(
        pa.array(np.ascontiguousarray(strips, dtype=np.float32).reshape(-1)), type=typ.value_type)
    array = pa.ListArray.from_arrays(pa.array(np.arange(n + 1, dtype=np.int32) * 2), points,
                                     type=typ)
    return DescribedComponentBatch(_ArrowBatch(array), desc).partition()


def _log_arm(rec: Any, e: str, phi: np.ndarray, at: list[Any], arm: LinkView) -> None:
    """One experiment's arm: the link per row (``phi`` in the rows' order of ``at``) and the
    target angle (static), both under a static y-up flip."""
    import rerun as rr
    rec.send_columns(f"{e}/{arm.name}", indexes=[],
                     columns=rr.Transform3D.columns(scale=[FLIP]))
    ell = arm.length
    strips = np.zeros((len(phi), 2, 2), dtype=np.float32)
    strips[:, 1, 0] = ell * np.sin(phi)
    strips[:, 1, 1] = ell * np.cos(phi)
    rec.send_columns(f"{e}/{arm.name}/link", indexes=[], columns=rr.LineStrips2D.columns(
        colors=[LINK_COLOR], radii=[0.04 * ell]))
    rec.send_columns(f"{e}/{arm.name}/link", indexes=at, columns=[_strips_column(strips)])
    if arm.target is not None:
        end = [ell * np.sin(arm.target), ell * np.cos(arm.target)]
        rec.send_columns(f"{e}/{arm.name}/target", indexes=[], columns=rr.LineStrips2D.columns(
            strips=[np.array([[0.0, 0.0], end])], colors=[TARGET_COLOR],
            radii=[0.015 * ell]).partition([1]))


@contextlib.contextmanager
def _no_log_time() -> Iterator[None]:
    """``save(default_blueprint=...)`` logs the blueprint on a stream of its own, which stamps
    every row with the wall clock (``log_time``); ``RERUN_LOG_TIME=false`` while that stream
    is made keeps wall-clock times out of the file. (The data itself is sent with
    ``send_columns``, which adds no ``log_time``.)"""
    old = os.environ.get("RERUN_LOG_TIME")
    os.environ["RERUN_LOG_TIME"] = "false"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("RERUN_LOG_TIME", None)
        else:
            os.environ["RERUN_LOG_TIME"] = old


def write(path: Path, traj: Trajectories, ctx: JobContext) -> None:
    """Write the recording of ``traj`` (the job's seeds) to ``path``."""
    import rerun as rr

    info = traj.info
    B, T, S1, n = traj.states.shape
    S = S1 - 1
    dt_ns = int(round(float(info["dt"]) * 1e9))
    trials = np.arange(T) if ctx.mode == "all" else np.array([T - 1])
    seeds = [int(s) for s in traj.seeds]
    app = application_id(ctx.grid, ctx.key, ctx.first, ctx.last)
    view = scenes.view(info, ctx.cell_json)
    scene = view if isinstance(view, ArenaView) else None
    arm = view if isinstance(view, LinkView) else None

    # Rows go in (step, trial) order: the SDK sorts a chunk by its first timeline by name
    # ("step") unless it is sorted already, which would triple the cost of send_columns.
    def index(count: int) -> list[Any]:
        trial = np.tile(trials, count)
        step = np.repeat(np.arange(count), len(trials))
        time = ((trial * S + step) * dt_ns).astype("timedelta64[ns]")
        return [rr.TimeColumn("trial", sequence=trial), rr.TimeColumn("step", sequence=step),
                rr.TimeColumn("time", duration=time)]

    at_states, at_steps = index(S1), index(S)
    t_all = np.arange(T)
    t_end = ((t_all + 1) * S * dt_ns).astype("timedelta64[ns]")  # a trial's row: at its end
    at_trials = [rr.TimeColumn("trial", sequence=t_all), rr.TimeColumn("time", duration=t_end)]

    with _no_log_time():
        rec = rr.RecordingStream(app, recording_id=recording_id(ctx.key, ctx.first, ctx.last),
                                 send_properties=False)
    try:
        with _no_log_time():
            rec.save(path, default_blueprint=blueprint(app, seeds, seeds[0], scene, arm))
        # Properties go through the batcher: a flush after each keeps a fixed order.
        rec.send_recording_name(f"{ctx.grid} {ctx.label} seeds {ctx.first}-{ctx.last}")
        rec.flush()
        rec.send_property("cell", rr.AnyValues(grid=ctx.grid, key=ctx.key, label=ctx.label,
                                               config=ctx.cell_json))
        rec.flush()
        rec.send_property("job", rr.AnyValues(seeds=np.asarray(seeds, dtype=np.int64),
                                              log=ctx.mode, trials=T, steps=S,
                                              dt=float(info["dt"]),
                                              trajectory_info=json.dumps(info, sort_keys=True)))
        rec.flush()
        if scene is not None:
            _log_scene(rec, scene)

        def series(entity: str, values: np.ndarray, indexes: list[Any], label: str) -> None:
            """``values``: (trials, steps) per step, (trials,) per trial."""
            # the legend name: a static column (no index), sent directly like the data
            rec.send_columns(entity, indexes=[], columns=[_column("SeriesLines", "names",
                                                                  [label])])
            flat = np.ascontiguousarray(values.T, dtype=np.float64).reshape(-1)
            rec.send_columns(entity, indexes=indexes,
                             columns=[_column("Scalars", "scalars", flat)])

        for b, seed in enumerate(seeds):
            e = exp_path(seed)
            for j, (name, unit) in enumerate(zip(info["state_names"], info["state_units"])):
                series(f"{e}/state/{name}", traj.states[b][trials][..., j], at_states,
                       f"{name} [{unit}]")
            for j, (name, unit) in enumerate(zip(info["action_names"], info["action_units"])):
                series(f"{e}/action/{name}", traj.actions[b][trials][..., j], at_steps,
                       f"{name} [{unit}]")
            series(f"{e}/reward", traj.rewards[b][trials], at_steps, "reward")
            for name, value in traj.components.items():
                series(f"{e}/reward_components/{name}", value[b][trials], at_steps,
                       f"reward part {name}")
            for name, value in traj.events.items():
                series(f"{e}/event/{name}", value[b][trials], at_steps, name)
            series(f"{e}/learning/return", traj.returns[b], at_trials, f"experiment {seed}")
            series(f"{e}/learning/discounted_return", traj.discounted[b], at_trials,
                   f"experiment {seed} (discounted)")
            for name, value in traj.diagnostics.items():
                series(f"{e}/learning/diag/{name}", value[b], at_trials, name)
            if scene is not None:
                _log_nav(rec, e, traj.states[b], trials, S, dt_ns, scene)
            if arm is not None:
                phi = np.ascontiguousarray(traj.states[b][trials][..., arm.phi].T).reshape(-1)
                _log_arm(rec, e, phi, at_states, arm)
            if b == B // 2:
                rec.flush()
                pause_point("rrd")
    finally:
        rec.flush()
        rec.disconnect()
