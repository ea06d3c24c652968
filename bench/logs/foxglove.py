"""Foxglove-native channels of a job's ``.mcap``, drawn from the plant's scene
(:mod:`bench.logs.scenes`; message encoding ``protobuf``, well-known Foxglove schemas):

- a link scene (:class:`bench.types.LinkScene`, named ``arm`` here, the arm plant's name):

  ``/arm/transforms`` ``foxglove.FrameTransforms``, one message per stored step row (as the
  ``/exp/NNN/step`` messages, same ``log_time``): for every experiment of the file that has a
  finite φ there, the transform ``arm`` -> ``exp_NNN/link``: the link frame rotated by φ about
  the y axis, so the link (its +z axis) points up at φ = 0 and down at φ = π;
  ``/exp/NNN/arm`` ``foxglove.SceneUpdate``, once, at the file's first row (its entities live
  for ever; a viewer seeking later shows the latest message of a topic): the link as a cube of
  the scene's length ``l`` in its frame (frame-locked, so it follows the transforms), the
  payload as a sphere at its end, and the reward's target angle as a line in the ``arm`` frame;

- an arena scene (:class:`bench.types.ArenaScene`, rows as in :mod:`bench.logs.nav`):
  ``/exp/NNN/robot`` ``foxglove.PoseInFrame`` at the same rows as the ROS 2 pose (frame
  ``arena``), ``/exp/NNN/goal_pose`` ``foxglove.PoseInFrame`` at the goal rows, and
  ``/arena/scene`` ``foxglove.SceneUpdate`` (walls and obstacles), once, at the file's first row.

The per-row messages are encoded column-wise (:mod:`bench.logs.protobuf`); the few
``SceneUpdate`` messages (one per experiment and file) by the SDK itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from bench.logs import nav
from bench.logs.files import JobContext
from bench.logs.protobuf import check, pose_in_frame, schema, transforms_about_y, z_rotation
from bench.logs.records import Batch, ChannelSpec, logged_trials
from bench.logs.scenes import ArenaView, LinkView
from bench.run.runner import Trajectories
from bench.store import arrow

# The SDK's message classes are imported where a SceneUpdate is made (see bench.logs.protobuf).

ARENA_FRAME = "arena"
LINK_WIDTH = 0.004          # [m], the drawn thickness of the link
LINK_COLOR = (0.16, 0.47, 1.0, 1.0)
PAYLOAD_COLOR = (1.0, 0.55, 0.15, 1.0)
TARGET_COLOR = (0.16, 0.78, 0.31, 1.0)
WALL_COLOR = (0.63, 0.63, 0.63, 1.0)
OBSTACLE_COLOR = (0.78, 0.47, 0.24, 1.0)


def _color(rgba: tuple[float, ...]) -> Any:
    from foxglove.messages import Color
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0,
          q: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> Any:
    from foxglove.messages import Pose, Quaternion, Vector3
    return Pose(position=Vector3(x=x, y=y, z=z),
                orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))


def _timestamp(t_ns: int) -> Any:
    from foxglove.messages import Timestamp
    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def transforms_topic(scene: LinkView) -> str:
    return f"/{scene.name}/transforms"


def link_frame(seed: int) -> str:
    return f"exp_{int(seed):03d}/link"


def link_scene_message(t_ns: int, seed: int, scene: LinkView) -> bytes:
    """The SceneUpdate of one experiment: link, payload, target line (SDK-encoded)."""
    from foxglove.messages import (
        CubePrimitive,
        Duration,
        LinePrimitive,
        LinePrimitiveLineType,
        Point3,
        SceneEntity,
        SceneUpdate,
        SpherePrimitive,
        Vector3,
    )
    ts, forever = _timestamp(t_ns), Duration(sec=0, nsec=0)
    ell = scene.length
    link = SceneEntity(
        timestamp=ts, frame_id=link_frame(seed), id="link", lifetime=forever, frame_locked=True,
        cubes=[CubePrimitive(pose=_pose(z=ell / 2), size=Vector3(x=LINK_WIDTH, y=LINK_WIDTH,
                                                                  z=ell),
                             color=_color(LINK_COLOR))],
        spheres=[SpherePrimitive(pose=_pose(z=ell), size=Vector3(x=3 * LINK_WIDTH,
                                                                 y=3 * LINK_WIDTH,
                                                                 z=3 * LINK_WIDTH),
                                 color=_color(PAYLOAD_COLOR))])
    entities = [link]
    if scene.target is not None:
        end = Point3(x=ell * math.sin(scene.target), y=0.0, z=ell * math.cos(scene.target))
        entities.append(SceneEntity(
            timestamp=ts, frame_id=scene.name, id=f"target_{int(seed):03d}", lifetime=forever,
            frame_locked=True,
            lines=[LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=_pose(),
                                 thickness=2.0, scale_invariant=True,
                                 points=[Point3(x=0.0, y=0.0, z=0.0), end],
                                 color=_color(TARGET_COLOR))]))
    return bytes(SceneUpdate(entities=entities).encode())


def arena_scene_message(t_ns: int, scene: ArenaView) -> bytes:
    """Walls (a line loop at ±half) and obstacles (cylinders), SDK-encoded."""
    from foxglove.messages import (
        CylinderPrimitive,
        Duration,
        LinePrimitive,
        LinePrimitiveLineType,
        Point3,
        SceneEntity,
        SceneUpdate,
        Vector3,
    )
    ts, forever = _timestamp(t_ns), Duration(sec=0, nsec=0)
    lines, cylinders = [], []
    if scene.half is not None:
        h = scene.half
        lines.append(LinePrimitive(type=LinePrimitiveLineType.LineLoop, pose=_pose(),
                                   thickness=0.02, scale_invariant=False,
                                   points=[Point3(x=a, y=b, z=0.0) for a, b in
                                           ((-h, -h), (h, -h), (h, h), (-h, h))],
                                   color=_color(WALL_COLOR)))
    for x, y, r in scene.obstacles:
        cylinders.append(CylinderPrimitive(pose=_pose(x, y, 0.1), size=Vector3(x=2 * r, y=2 * r,
                                                                                z=0.2),
                                           bottom_scale=1.0, top_scale=1.0,
                                           color=_color(OBSTACLE_COLOR)))
    return bytes(SceneUpdate(entities=[SceneEntity(
        timestamp=ts, frame_id=ARENA_FRAME, id="arena", lifetime=forever, frame_locked=True,
        lines=lines, cylinders=cylinders)]).encode())


# ------------------------------------------------------------------ MCAP sources

def link_sources(traj: Trajectories, ctx: JobContext, scene: LinkView, offset: int
                ) -> tuple[list[ChannelSpec], Callable[[list[int]], list[Batch]]]:
    """``/<name>/transforms`` and ``/exp/NNN/<name>`` (module docstring), channel indices from
    ``offset``, and the batches of a list of logged trials."""
    check()
    info = traj.info
    B, T, S1, _ = traj.states.shape
    S = S1 - 1
    dt_ns = int(round(float(info["dt"]) * 1e9))
    seeds = [int(s) for s in traj.seeds]
    logged = logged_trials(ctx, T)
    where = {t: i for i, t in enumerate(logged)}
    name, enc, data = schema("FrameTransforms")
    channels = [ChannelSpec(transforms_topic(scene), name, enc, data, "protobuf",
                            {"frames": f"{scene.name} -> exp_NNN/link"})]
    sname, senc, sdata = schema("SceneUpdate")
    for seed in seeds:
        channels.append(ChannelSpec(f"/exp/{seed:03d}/{scene.name}", sname, senc, sdata, "protobuf",
                                    {"experiment": str(seed), "seed": str(seed)}))
    children = [link_frame(s) for s in seeds]

    def batches(trials: list[int]) -> list[Batch]:
        tr = np.asarray(trials)
        nt = len(tr)
        phi = traj.states[:, tr][..., scene.phi]                   # (B, nt, S1)
        # rows in (trial, step, experiment) order; a diverged (NaN) row is left out
        flat = np.ascontiguousarray(phi.transpose(1, 2, 0)).reshape(-1)
        ok = np.isfinite(flat)
        b = np.tile(np.arange(B), nt * S1)[ok]
        trial = np.repeat(tr, S1)
        step = np.tile(np.arange(S1), nt)
        t_ns = ((trial * S + step) * dt_ns).astype(np.uint64)
        counts = ok.reshape(nt * S1, B).sum(axis=1)
        seq = np.asarray([where[t] for t in trials]).repeat(S1) * S1 + step
        out = [Batch(channel=np.full(nt * S1, offset), log_time=t_ns,
                     sequence=seq.astype(np.uint32), group=2 * trial,
                     parts=[transforms_about_y(t_ns, counts, scene.name, children, b,
                                                       flat[ok])])]
        if logged[0] in trials:  # the scene: once, at the file's first row (module docstring)
            t0 = np.array([logged[0] * S * dt_ns], dtype=np.uint64)
            for i, seed in enumerate(seeds):
                out.append(Batch(channel=np.full(1, offset + 1 + i), log_time=t0,
                                 sequence=np.zeros(1, dtype=np.uint32),
                                 group=np.array([2 * logged[0]]), parts=[arrow.binary(
                                     [link_scene_message(int(t0[0]), seed, scene)],
                                     large=True)]))
        return out

    return channels, batches


def arena_sources(traj: Trajectories, ctx: JobContext, scene: ArenaView, offset: int
                ) -> tuple[list[ChannelSpec], Callable[[list[int]], list[Batch]]]:
    """``/exp/NNN/robot``, ``/exp/NNN/goal_pose`` (``foxglove.PoseInFrame``) and
    ``/arena/scene`` (``foxglove.SceneUpdate``), channel indices from ``offset``."""
    check()
    info = traj.info
    B, T, S1, _ = traj.states.shape
    S = S1 - 1
    dt_ns = int(round(float(info["dt"]) * 1e9))
    logged = logged_trials(ctx, T)
    where = {t: i for i, t in enumerate(logged)}
    every = nav.stride(len(logged), S)
    ks = nav.pose_steps(S, every)
    st = traj.states
    gmask = np.stack([nav.goal_rows(st[b][logged][..., scene.goal_x],
                                    st[b][logged][..., scene.goal_y]) for b in range(B)])
    gseq = np.cumsum(gmask.reshape(B, -1), axis=1).reshape(gmask.shape) - 1
    name, enc, data = schema("PoseInFrame")
    sname, senc, sdata = schema("SceneUpdate")
    channels = [ChannelSpec("/arena/scene", sname, senc, sdata, "protobuf",
                            {"frame_id": ARENA_FRAME})]
    for seed in (int(s) for s in traj.seeds):
        meta = {"experiment": str(seed), "seed": str(seed), "frame_id": ARENA_FRAME}
        channels.append(ChannelSpec(f"/exp/{seed:03d}/robot", name, enc, data, "protobuf",
                                    {**meta, "every_steps": str(every)}))
        channels.append(ChannelSpec(f"/exp/{seed:03d}/goal_pose", name, enc, data, "protobuf",
                                    meta))

    def batches(trials: list[int]) -> list[Batch]:
        tr = np.asarray(trials)
        li = np.asarray([where[t] for t in trials])
        out = []
        if logged[0] in trials:  # the arena: once, at the file's first row
            t0 = np.array([logged[0] * S * dt_ns], dtype=np.uint64)
            out.append(Batch(channel=np.full(1, offset), log_time=t0,
                             sequence=np.zeros(1, dtype=np.uint32),
                             group=np.array([2 * logged[0]]),
                             parts=[arrow.binary([arena_scene_message(int(t0[0]), scene)],
                                                  large=True)]))
        for b in range(B):
            rows = st[b][tr][:, ks].reshape(-1, st.shape[-1])
            trial = np.repeat(tr, len(ks))
            k = np.tile(ks, len(tr))
            t_ns = ((trial * S + k) * dt_ns).astype(np.uint64)
            xy0 = np.column_stack([rows[:, scene.x], rows[:, scene.y], np.zeros(len(rows))])
            seq = np.repeat(li, len(ks)) * len(ks) + np.tile(np.arange(len(ks)), len(tr))
            out.append(Batch(channel=np.full(len(k), offset + 1 + 2 * b), log_time=t_ns,
                             sequence=seq.astype(np.uint32), group=2 * trial,
                             parts=[pose_in_frame(t_ns, ARENA_FRAME, xy0,
                                                  z_rotation(rows[:, scene.theta]))]))
            m = gmask[b][li]
            ti, kk = np.nonzero(m)
            trial = tr[ti]
            t_ns = ((trial * S + kk) * dt_ns).astype(np.uint64)
            g = st[b][trial, kk]
            gxy = np.column_stack([g[:, scene.goal_x], g[:, scene.goal_y], np.zeros(len(g))])
            out.append(Batch(channel=np.full(len(kk), offset + 2 + 2 * b), log_time=t_ns,
                             sequence=gseq[b][li][ti, kk].astype(np.uint32), group=2 * trial,
                             parts=[pose_in_frame(t_ns, ARENA_FRAME, gxy,
                                                  z_rotation(np.zeros(len(g))))]))
        return out

    return channels, batches
