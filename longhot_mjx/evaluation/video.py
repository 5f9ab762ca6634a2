"""Episode videos of an evaluation (`longhot evaluate --video V`): a jitted recording, then host frames.

The first V episodes of the set are run again in exactly the batches, worlds and keys of the evaluation
(`rollout.batch_schedule`, `rollout.make_rollout`, `rollout.rollout_step`), so the policy acts on the
same observations and takes the same actions, and the recorded episodes end with the evaluation's
metrics. The recording loop (a `lax.while_loop`, like the evaluation's) keeps only the `WorldState` of
each recorded world after every step, in buffers of T + 1 states preallocated on the device (about
100 bytes per world and step), never pictures.

On the host (`write_episode_video`, host-only), each frame is rendered from its stored state with
`mujoco.Renderer` (`render.host.HostRenderer`, square, `VIDEO_SIZE` pixels by default), drawn beside the
top-down map (`viz.video`) and written straight into the file, so one frame at a time is in memory.
The egocentric view is the host renderer's picture of the pose the policy saw (the in-jit ray caster and
the host renderer agree on depth and class on > 99.9 % of pixels), at the video's resolution.

Frame convention: a video of an episode of L steps has L + 1 frames; frame t shows the state after t
steps (frame 0 the start, frame L the end), and its header the action that led to it.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.env.config import ACTION_NAMES, EnvConfig
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.env.rules import DELIVERED, HELD, WorldState
from longhot_mjx.env.wrappers import VmapWrapper
from longhot_mjx.errors import LongHotError
from longhot_mjx.evaluation.methods import Policy
from longhot_mjx.evaluation.rollout import RECORD_KEYS, batch_schedule, make_rollout, rollout_step
from longhot_mjx.scenes.floorplan import FloorPlan
from longhot_mjx.scenes.occupancy import OccupancyGrid

#: Side (pixels) of the egocentric pictures in a video, and its frame rate.
VIDEO_SIZE = 256
VIDEO_FPS = 10.0


def video_name(index: int) -> str:
    """File name of the video of the set's episode `index`."""
    return f"episode_{index:04d}.mp4"


def check_video_count(count: int, num_episodes: int) -> None:
    """Raise `LongHotError` unless `count` is an integer in 0..`num_episodes`."""
    if isinstance(count, bool) or not isinstance(count, int | np.integer):
        raise LongHotError(f"the number of videos must be an integer, got {count!r}")
    if count < 0:
        raise LongHotError(f"the number of videos must be >= 0, got {count}")
    if count > num_episodes:
        raise LongHotError(f"{count} videos asked for, but the set has only {num_episodes} episodes")


def check_video_request(count: int, num_episodes: int, video_dir: str | os.PathLike | None) -> None:
    """`check_video_count`, and a folder must be given when `count` > 0."""
    check_video_count(count, num_episodes)
    if count and video_dir is None:
        raise LongHotError("videos need an output folder (video_dir)")


def record_batch(
    env: VmapWrapper, policy: Policy, episodes: jnp.ndarray, key: jax.Array, record: int, max_steps: int
) -> tuple[WorldState, dict[str, jnp.ndarray]]:
    """Run the worlds of pool episodes `episodes` (B,) to the end, as `rollout.rollout_batch` does.

    Returns the `WorldState` of the first `record` worlds after 0..`max_steps` steps (arrays with leading
    axes ``(max_steps + 1, record)``; states after the last step of the batch are zeros) and the final
    metrics of every world (`rollout.RECORD_KEYS`, each (B,)). Jittable.
    """
    batch = episodes.shape[0]
    if not 1 <= record <= batch:
        raise LongHotError(f"record must be in 1..{batch}, got {record}")
    state = env.reset_to(episodes, key)

    def first(world: WorldState) -> WorldState:
        return jax.tree.map(lambda x: x[:record], world)

    frames = jax.tree.map(
        lambda x: jnp.zeros((max_steps + 1, *x.shape), x.dtype).at[0].set(x), first(state.pipeline_state)
    )
    step = rollout_step(env, policy)

    def cond(carry):
        (state, _, _), t, _ = carry
        return ~jnp.all(state.pipeline_state.done) & (t < max_steps)

    def body(carry):
        inner, t, frames = carry
        inner = step(inner)
        t = t + 1
        frames = jax.tree.map(lambda buf, x: buf.at[t].set(x), frames, first(inner[0].pipeline_state))
        return inner, t, frames

    init = ((state, policy.init(batch), key), jnp.zeros((), jnp.int32), frames)
    (state, _, _), _, frames = jax.lax.while_loop(cond, body, init)
    return frames, {k: state.metrics[k] for k in RECORD_KEYS}


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """One recorded episode (host, NumPy).

    Attributes:
      index: the episode's pool index (= its position in the evaluated set).
      episode_id: its id.
      worlds: `WorldState` whose arrays have a leading axis L + 1: the state after 0..L steps.
      metrics: the recorded rollout's final `rollout.RECORD_KEYS` (floats), as in the evaluation's records.
      env_config: the task it ran under (with the policy's overrides, e.g. a checkpoint's depth clip).
    """

    index: int
    episode_id: str
    worlds: WorldState
    metrics: dict[str, float]
    env_config: EnvConfig

    @property
    def length(self) -> int:
        """Steps L of the episode."""
        return int(self.worlds.step.shape[0]) - 1

    def world(self, t: int) -> WorldState:
        """The state after `t` steps."""
        return jax.tree.map(lambda a: a[t], self.worlds)


def record_episodes(
    method: str,
    pool: EpisodePool,
    config: EnvConfig,
    count: int,
    *,
    checkpoint: str | None = None,
    batch_size: int = 256,
    seed: int = 0,
) -> list[Trajectory]:
    """Trajectories of the first `count` pool episodes, as `evaluate.evaluate_pool` runs them."""
    check_video_count(count, pool.size)
    if count == 0:
        return []
    policy, env = make_rollout(method, pool, config, checkpoint)
    env_config = env.unwrapped.config
    max_steps = env_config.max_steps
    batch = min(batch_size, pool.size)
    record = min(count, batch)
    run = jax.jit(lambda env, eps, key: record_batch(env, policy, eps, key, record, max_steps))
    out: list[Trajectory] = []
    for idx, real, key in batch_schedule(pool.size, batch_size, seed):
        start = int(idx[0])
        if start >= count:
            break
        frames, metrics = jax.device_get(run(env, jnp.asarray(idx, jnp.int32), key))
        for j in range(min(record, real, count - start)):
            length = int(metrics["steps"][j])
            worlds = jax.tree.map(lambda a, j=j, n=length: np.asarray(a[: n + 1, j]), frames)
            if not np.array_equal(worlds.step, np.arange(length + 1)):
                raise LongHotError(f"episode {start + j}: the recording lost steps (internal error)")
            out.append(
                Trajectory(
                    index=start + j,
                    episode_id=pool.episode_ids[start + j] if pool.episode_ids else str(start + j),
                    worlds=worlds,
                    metrics={k: float(metrics[k][j]) for k in RECORD_KEYS},
                    env_config=env_config,
                )
            )
    return out


class ViewRenderer:
    """Egocentric RGB-D of recorded states with `mujoco.Renderer` (host-only; one scene loaded at a time).

    Use as a context manager or call `close()`.
    """

    def __init__(self, pool: EpisodePool, size: int = VIDEO_SIZE, max_depth: float = 5.0):
        from longhot_mjx.render.host import HostRenderer
        from longhot_mjx.scenes import mjcf
        from longhot_mjx.scenes.camera import CameraConfig

        if not 16 <= size <= mjcf.MAX_RENDER_SIZE:
            raise LongHotError(f"video size must be in 16..{mjcf.MAX_RENDER_SIZE} pixels, got {size}")
        if len(pool.scene_ids) != pool.size:
            raise LongHotError("videos need the pool's scene ids (make the pool with build_pool)")
        self.pool = pool
        self.size = size
        self.max_depth = float(max_depth)
        self._host = HostRenderer(mjcf.build_model(pool.slots), CameraConfig(size, size, max_depth=max_depth))
        self._scene: str | None = None

    def scene(self, ep: int) -> tuple[FloorPlan, OccupancyGrid]:
        """The floor plan and occupancy grid of pool episode `ep`; its boxes go into the renderer's model."""
        from longhot_mjx.scenes import mjcf
        from longhot_mjx.scenes.splits import load_grid, load_plan, parse_scene_id

        scene = self.pool.scene_ids[ep]
        family, seed = parse_scene_id(scene)
        plan = load_plan(family, seed)
        if scene != self._scene:
            mjcf.apply_layout(self._host.model, plan, self.pool.slots)
            self._scene = scene
        return plan, load_grid(family, seed, self.pool.cell_size)

    def views(self, world: WorldState) -> tuple[np.ndarray, np.ndarray]:
        """rgb uint8 (S, S, 3) and planar depth float32 (S, S) metres of `world` (a NumPy `WorldState`)."""
        from longhot_mjx.host_env import object_slots
        from longhot_mjx.scenes import mjcf

        ep = int(world.episode)
        if self.pool.scene_ids[ep] != self._scene:
            self.scene(ep)
        pos, vis = object_slots(
            world.target_pos,
            world.target_status,
            np.asarray(self.pool.target_color[ep]),
            world.container_pos,
            bool(world.container_held),
            np.asarray(self.pool.goal[ep]),
        )
        mjcf.set_objects(self._host.data, pos, vis)
        x, y, yaw = (float(v) for v in np.asarray(world.pose))
        rgb, depth, _ = self._host.render_pose(x, y, yaw)
        return rgb, depth

    def close(self) -> None:
        """Release the OpenGL context (idempotent)."""
        self._host.close()

    def __enter__(self) -> ViewRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _header(
    episode_id: str, length: int, colours: Sequence[tuple[int, int, int]], t: int, world: WorldState
) -> list[list[Any]]:
    """The two header lines of frame `t`: id, step and action; held, delivered and picked objects.

    `colours`: uint8 RGB of each target; `world`: the state after `t` of `length` steps.
    """
    from longhot_mjx.scenes import objects

    k = len(colours)
    a = int(world.prev_action)
    action = ACTION_NAMES[a] if 0 <= a < len(ACTION_NAMES) else "-"
    first = f"{episode_id}   step {t}/{length}   action {action}"
    if bool(world.collided):
        first += " (blocked)"
    if t == length:
        first += "   SUCCESS" if bool(np.all(world.target_status == DELIVERED)) else "   END"
    held = [colours[i] for i in np.flatnonzero(world.target_status == HELD)]
    if bool(world.container_held):
        held.append(tuple(int(round(v * 255)) for v in objects.CONTAINER_RGB))
    delivered = np.flatnonzero(world.target_status == DELIVERED)
    second: list[Any] = ["held:", *(held or ["-"])]
    second += [f"  delivered {len(delivered)}/{k}:", *[colours[i] for i in delivered]]
    second.append(f"  picked {int(np.sum(world.picked_ever))}/{k}")
    return [[first], second]


def write_episode_video(
    pool: EpisodePool,
    traj: Trajectory,
    path: str | os.PathLike,
    renderer: ViewRenderer,
    fps: float = VIDEO_FPS,
) -> int:
    """Write `traj` as an MPEG-4 video at `path` (atomically); returns the number of frames, L + 1."""
    from longhot_mjx.viz.video import EpisodeMap, Mp4Writer, compose_frame, depth_picture

    ep = traj.index
    plan, grid = renderer.scene(ep)
    start = np.asarray(pool.start_pose[ep], np.float64)
    goal = np.asarray(pool.goal[ep], np.float64)
    target_rgb = np.asarray(pool.target_rgb[ep], np.float64)
    panel = EpisodeMap(plan, grid, start, target_rgb)
    colours = [tuple(int(v) for v in np.round(np.clip(c, 0, 1) * 255)) for c in target_rgb]
    path_xy = np.asarray(traj.worlds.pose[:, :2], np.float64)
    with Mp4Writer(path, fps) as out:
        for t in range(traj.length + 1):
            world = traj.world(t)
            rgb, depth = renderer.views(world)
            status = np.asarray(world.target_status)
            picture = panel.draw(
                path_xy[: t + 1],
                np.asarray(world.pose, np.float64),
                np.asarray(world.target_pos),
                status == HELD,
                status == DELIVERED,
                np.asarray(world.container_pos),
                bool(world.container_held),
                goal,
            )
            lines = _header(traj.episode_id, traj.length, colours, t, world)
            out.write(compose_frame(lines, rgb, depth_picture(depth, renderer.max_depth), picture))
    return out.frames


def write_episode_videos(
    method: str,
    pool: EpisodePool,
    config: EnvConfig,
    count: int,
    out_dir: str | os.PathLike,
    *,
    checkpoint: str | None = None,
    batch_size: int = 256,
    seed: int = 0,
    records: Sequence[dict[str, Any]] | None = None,
    size: int = VIDEO_SIZE,
    fps: float = VIDEO_FPS,
) -> list[dict[str, Any]]:
    """Record the first `count` pool episodes and write ``out_dir/episode_XXXX.mp4`` for each.

    `method`, `config`, `checkpoint`, `batch_size` and `seed` must be those of the evaluation; given its
    per-episode `records`, each video's metrics are compared with its episode's record (a mismatch warns).
    Returns one entry per video: ``episode_id``, ``index``, ``file``, ``frames`` (L + 1), ``metrics``
    and, with `records`, ``matches_evaluation``.
    """
    trajectories = record_episodes(
        method, pool, config, count, checkpoint=checkpoint, batch_size=batch_size, seed=seed
    )
    out_dir = Path(out_dir)
    entries: list[dict[str, Any]] = []
    if not trajectories:
        return []
    with ViewRenderer(pool, size, trajectories[0].env_config.max_depth) as renderer:
        for traj in trajectories:
            path = out_dir / video_name(traj.index)
            frames = write_episode_video(pool, traj, path, renderer, fps)
            entry: dict[str, Any] = {
                "episode_id": traj.episode_id,
                "index": traj.index,
                "file": str(path),
                "frames": frames,
                "metrics": traj.metrics,
            }
            if records is not None:
                rec = records[traj.index]
                same = rec["episode_id"] == traj.episode_id
                same = same and all(rec[k] == traj.metrics[k] for k in RECORD_KEYS)
                entry["matches_evaluation"] = same
                if not same:
                    warnings.warn(
                        f"video of episode {traj.episode_id}: the recorded rollout ended with "
                        f"{traj.metrics}, the evaluation with { {k: rec[k] for k in RECORD_KEYS} }",
                        RuntimeWarning,
                        stacklevel=2,
                    )
            entries.append(entry)
    return entries


__all__ = [
    "VIDEO_FPS",
    "VIDEO_SIZE",
    "Trajectory",
    "ViewRenderer",
    "check_video_count",
    "check_video_request",
    "record_batch",
    "record_episodes",
    "video_name",
    "write_episode_video",
    "write_episode_videos",
]
