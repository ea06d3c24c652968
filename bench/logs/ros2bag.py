"""A ROS 2 bag of each navigation job: ``seeds-AAAAAA-BBBBBB.ros2.mcap`` beside its ``.mcap``.

The job's ``.mcap`` mixes JSON, protobuf (Foxglove) and CDR channels, so its profile is ``""``
and ROS 2 bag readers refuse it ("Profile is not ros2"). This file is a ROS 2 bag: MCAP profile
``ros2``, every channel CDR (message encoding ``cdr``) with its ROS 2 message definitions as
``ros2msg`` schemas, as rosbag2's MCAP storage writes them. One MCAP file, not a rosbag2
folder: ``ros2 bag info`` / ``ros2 bag play`` open a single ``.mcap`` file (the storage is
detected from the file), and so do ``rosbags`` (``rosbags.rosbag2.Reader`` and ``AnyReader``,
0.11 and later) and Foxglove; a folder would need a ``metadata.yaml`` beside it, which
``ros2 bag reindex`` can write.

Topics, per experiment ``NNN`` of the file (``header.frame_id = "arena"``, ``header.stamp`` =
``log_time`` = the interaction time of the row, ``(trial · steps + step) · dt``):

- ``/exp/NNN/pose`` ``geometry_msgs/msg/PoseStamped``: (x, y, 0), yaw θ, at the pose rows;
- ``/exp/NNN/goal`` ``geometry_msgs/msg/PointStamped``: the first row of each logged trial and
  every change;
- ``/exp/NNN/cmd_vel`` ``geometry_msgs/msg/Twist``: the command applied at the row (linear.x =
  v: the scene's speed action, else its fixed speed; angular.z = ω, the scene's turn action),
  at the pose rows before a trial's last;
- ``/exp/NNN/reward`` ``std_msgs/msg/Float64``: r_{k+1} of the step taken at that row;
- ``/exp/NNN/return`` ``std_msgs/msg/Float64``: the trial's return, at the trial's end (every
  trial, as the learning channel of the ``.mcap``).

"Pose rows" are the rows of :mod:`bench.logs.nav`: every row up to ``nav.POSE_ROWS`` rows per
experiment and file, every ``stride``-th beyond, so cmd_vel and reward are then samples of
every ``stride``-th step, not sums. The CDR bytes are packed with
NumPy and compared once per process with mcap-ros2-support's encoder (:func:`check`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic

from bench.logs import nav
from bench.logs.files import JobContext
from bench.logs.mcap_file import write_file
from bench.logs.records import (
    Batch,
    ChannelSpec,
    binary,
    job_metadata,
    library_id,
    logged_trials,
    trial_blocks,
)
from bench.logs.scenes import ArenaView
from bench.run.runner import Trajectories

SUFFIX = ".ros2.mcap"
TWIST_TYPE = "geometry_msgs/msg/Twist"
FLOAT64_TYPE = "std_msgs/msg/Float64"
_SEP = "=" * 80
TWIST_MSGDEF = f"""geometry_msgs/Vector3 linear
geometry_msgs/Vector3 angular
{_SEP}
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""
FLOAT64_MSGDEF = "float64 data\n"


def cdr_doubles(values: np.ndarray) -> np.ndarray:
    """CDR (little endian) of a message of float64 fields only: (N, 4 + 8 m) uint8. The
    doubles start right after the 4-byte encapsulation, which is 8-aligned for CDR."""
    v = np.ascontiguousarray(values, dtype="<f8")
    N, m = v.shape
    out = np.empty((N, 4 + 8 * m), dtype=np.uint8)
    out[:, :4] = (0, 1, 0, 0)  # CDR_LE
    out[:, 4:] = v.view(np.uint8).reshape(N, 8 * m)
    return out


_CHECKED = False


def check() -> None:
    """Once per process: the packed CDR equals mcap-ros2-support's encoder on samples."""
    global _CHECKED
    if _CHECKED:
        return
    twist = serialize_dynamic(TWIST_TYPE, TWIST_MSGDEF)[TWIST_TYPE]
    f64 = serialize_dynamic(FLOAT64_TYPE, FLOAT64_MSGDEF)[FLOAT64_TYPE]
    want = bytes(twist({"linear": {"x": 0.15, "y": 0.0, "z": 0.0},
                        "angular": {"x": 0.0, "y": 0.0, "z": -1.25}}))
    if cdr_doubles(np.array([[0.15, 0, 0, 0, 0, -1.25]]))[0].tobytes() != want:
        raise AssertionError("packed CDR of geometry_msgs/msg/Twist differs")
    if cdr_doubles(np.array([[-0.5]]))[0].tobytes() != bytes(f64({"data": -0.5})):
        raise AssertionError("packed CDR of std_msgs/msg/Float64 differs")
    _CHECKED = True


def pose_sources(traj: Trajectories, ctx: JobContext, scene: ArenaView, offset: int
                ) -> tuple[list[ChannelSpec], Callable[[list[int]], list[Batch]]]:
    """The ROS 2 pose and goal channels of every experiment (see :mod:`bench.logs.nav`), their
    channel indices from ``offset``, and the batches of a list of logged trials (in the bag and
    in the job's ``.mcap``)."""
    nav.check()
    info = traj.info
    B, T, S1, _ = traj.states.shape
    S = S1 - 1
    dt_ns = int(round(float(info["dt"]) * 1e9))
    logged = logged_trials(ctx, T)
    every = nav.stride(len(logged), S)
    ks = nav.pose_steps(S, every)
    st = traj.states
    # goal rows of every logged trial, and each one's sequence number on its channel
    gmask = np.stack([nav.goal_rows(st[b][logged][..., scene.goal_x],
                                    st[b][logged][..., scene.goal_y]) for b in range(B)])
    gseq = np.cumsum(gmask.reshape(B, -1), axis=1).reshape(gmask.shape) - 1
    where = {t: i for i, t in enumerate(logged)}
    channels: list[ChannelSpec] = []
    for seed in (int(s) for s in traj.seeds):
        meta = {"experiment": str(seed), "seed": str(seed), "frame_id": nav.FRAME_ID}
        channels.append(ChannelSpec(f"/exp/{seed:03d}/pose", nav.POSE_TYPE, "ros2msg",
                                    nav.POSE_MSGDEF.encode(), "cdr",
                                    {**meta, "every_steps": str(every)}))
        channels.append(ChannelSpec(f"/exp/{seed:03d}/goal", nav.POINT_TYPE, "ros2msg",
                                    nav.POINT_MSGDEF.encode(), "cdr", meta))

    def batches(trials: list[int]) -> list[Batch]:
        out = []
        tr = np.asarray(trials)
        li = np.asarray([where[t] for t in trials])
        for b in range(B):
            # poses: the rows k in ks of each trial, in (trial, k) order
            rows = st[b][tr][:, ks]                                     # (nt, nk, n)
            trial = np.repeat(tr, len(ks))
            k = np.tile(ks, len(tr))
            t_ns = ((trial * S + k) * dt_ns).astype(np.uint64)
            flat = rows.reshape(-1, rows.shape[-1])
            data = nav.cdr_stamped(t_ns, nav.pose_doubles(flat[:, scene.x], flat[:, scene.y],
                                                          flat[:, scene.theta]))
            seq = np.repeat(li, len(ks)) * len(ks) + np.tile(np.arange(len(ks)), len(tr))
            out.append(Batch(channel=np.full(len(k), offset + 2 * b), log_time=t_ns,
                             sequence=seq.astype(np.uint32), group=2 * trial,
                             parts=[binary(data)]))
            # goals: the first row of each trial and every change
            m = gmask[b][li]                                            # (nt, S1)
            ti, kk = np.nonzero(m)
            trial = tr[ti]
            t_ns = ((trial * S + kk) * dt_ns).astype(np.uint64)
            g = st[b][trial, kk]
            data = nav.cdr_stamped(t_ns, nav.point_doubles(g[:, scene.goal_x],
                                                           g[:, scene.goal_y]))
            out.append(Batch(channel=np.full(len(kk), offset + 2 * b + 1), log_time=t_ns,
                             sequence=gseq[b][li][ti, kk].astype(np.uint32), group=2 * trial,
                             parts=[binary(data)]))
        return out

    return channels, batches


def write(path: Path, traj: Trajectories, ctx: JobContext, scene: ArenaView) -> dict[str, int]:
    """Write the ROS 2 bag of ``traj`` (the job's seeds) to ``path``."""
    check()
    info = traj.info
    B, T, S1, _ = traj.states.shape
    S = S1 - 1
    dt_ns = int(round(float(info["dt"]) * 1e9))
    logged = logged_trials(ctx, T)
    where = {t: i for i, t in enumerate(logged)}
    every = nav.stride(len(logged), S)
    ks = nav.pose_steps(S, every)
    kc = ks[ks < S]  # rows with a step after them
    pose_channels, pose_batches = pose_sources(traj, ctx, scene, offset=0)
    seeds = [int(s) for s in traj.seeds]
    base = 2 * B
    channels = list(pose_channels)
    for seed in seeds:
        meta = {"experiment": str(seed), "seed": str(seed)}
        channels.append(ChannelSpec(f"/exp/{seed:03d}/cmd_vel", TWIST_TYPE, "ros2msg",
                                    TWIST_MSGDEF.encode(), "cdr",
                                    {**meta, "every_steps": str(every)}))
        channels.append(ChannelSpec(f"/exp/{seed:03d}/reward", FLOAT64_TYPE, "ros2msg",
                                    FLOAT64_MSGDEF.encode(), "cdr",
                                    {**meta, "every_steps": str(every)}))
        channels.append(ChannelSpec(f"/exp/{seed:03d}/return", FLOAT64_TYPE, "ros2msg",
                                    FLOAT64_MSGDEF.encode(), "cdr", meta))

    def steps(trials: list[int]) -> list[Batch]:
        out = pose_batches(trials)
        tr = np.asarray(trials)
        li = np.asarray([where[t] for t in trials])
        trial = np.repeat(tr, len(kc))
        k = np.tile(kc, len(tr))
        t_ns = ((trial * S + k) * dt_ns).astype(np.uint64)
        seq = (np.repeat(li, len(kc)) * len(kc) + np.tile(np.arange(len(kc)), len(tr)))
        for b in range(B):
            u = traj.actions[b][trial, k]                                # (N, m)
            v = u[:, scene.speed] if scene.speed is not None else \
                np.full(len(k), scene.fixed_speed)
            zeros = np.zeros(len(k))
            w = u[:, scene.turn] if scene.turn is not None else zeros
            twist = cdr_doubles(np.column_stack([v, zeros, zeros, zeros, zeros, w]))
            out.append(Batch(channel=np.full(len(k), base + 3 * b), log_time=t_ns,
                             sequence=seq.astype(np.uint32), group=2 * trial,
                             parts=[binary(twist)]))
            r = cdr_doubles(traj.rewards[b][trial, k][:, None])
            out.append(Batch(channel=np.full(len(k), base + 3 * b + 1), log_time=t_ns,
                             sequence=seq.astype(np.uint32), group=2 * trial,
                             parts=[binary(r)]))
        return out

    def returns(trials: list[int]) -> list[Batch]:
        tr = np.asarray(trials)
        t_ns = ((tr + 1) * S * dt_ns).astype(np.uint64)
        return [Batch(channel=np.full(len(tr), base + 3 * b + 2), log_time=t_ns,
                      sequence=tr.astype(np.uint32), group=2 * tr + 1,
                      parts=[binary(cdr_doubles(traj.returns[b][tr][:, None]))])
                for b in range(B)]

    def blocks() -> Iterator[list[Batch]]:
        per_trial = B * (2 * len(ks) + 2 * len(kc))
        wanted = set(logged)
        for trials in trial_blocks(T, wanted, per_trial, B):
            here = [t for t in trials if t in wanted]
            yield (steps(here) if here else []) + returns(trials)

    metadata = job_metadata(traj, ctx, scene)
    metadata[0][1]["channels"] = ("/exp/NNN/pose (geometry_msgs/msg/PoseStamped), /exp/NNN/goal "
                                  "(geometry_msgs/msg/PointStamped), /exp/NNN/cmd_vel "
                                  "(geometry_msgs/msg/Twist), /exp/NNN/reward and "
                                  "/exp/NNN/return (std_msgs/msg/Float64)")
    with open(path, "wb") as fh:
        return write_file(fh, channels, blocks(), metadata, profile="ros2",
                          library=library_id(ctx.versions, ros2=True))
