"""One HTP episode on the host, optionally recorded as a video and PNG stills (host-only).

`run_htp_episode` steps one world through the evaluator's own pieces: the jitted batch step of
`evaluation.htp_step` (`init_batch` / `step_batch`, a batch of one), the agent and observations that
`evaluation.htp.evaluate_htp_pool` builds (`evaluation.htp_hosts`), the same method setup and HTP config
(`evaluation.htp_setup`: `make_setup`, `htp_config_for`) and keys (the seed, and the episode's evaluation
index). So the episode is the one the evaluation runs (records do not depend on the batch), and its record
has the same keys and values.

Recording (`out_dir` given) writes ``out_dir/htp_episode_XXXX.mp4`` (XXXX: the evaluation index) and
PNG stills ``htp_episode_XXXX_tTTTT_<event>.png``. A frame (`viz.video.compose_frame`) holds a header
(episode, method, step, the action that led here, held / delivered / picked objects), the egocentric RGB
above the depth that the agent received (the batch step's frames, enlarged to `view_size` by repeating pixels)
and the picture of the agent's state (`viz.htp.draw_htp_state`, world frame, the apartment and objects
drawn faintly as ground truth). Frame t shows the observation after t steps and the agent's decision on
it; an episode of L steps has L + 1 frames (the last one: the final observation, no decision). Stills are
taken at the start, every `still_every` steps, whenever the hand or goal state changed (events
``pickup``, ``drop``, ``deliver``) and at the end (``success`` or ``end``).

`evaluate_htp_with_videos` is `evaluation.htp.evaluate_htp_episodes` plus such videos of the first V
episodes (`longhot evaluate --method htp-* --video V`), each checked against its evaluation record.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.agents.htp.agent import DELEGATE, HTPAgent, HTPConfig
from longhot_mjx.env.config import ACTION_NAMES, EnvConfig
from longhot_mjx.env.pool import EpisodePool, build_pool
from longhot_mjx.env.rules import DELIVERED, HELD, IN_SCENE
from longhot_mjx.errors import ConfigError, LongHotError
from longhot_mjx.evaluation.htp import evaluate_htp_episodes
from longhot_mjx.evaluation.htp_hosts import host_observation, make_agent
from longhot_mjx.evaluation.htp_setup import HTPSetup, htp_config_for, make_setup
from longhot_mjx.evaluation.htp_step import init_batch, step_batch
from longhot_mjx.evaluation.rollout import POOL_EPISODES, RECORD_KEYS
from longhot_mjx.evaluation.video import VIDEO_FPS, VIDEO_SIZE, check_video_request
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.floorplan import FloorPlan
from longhot_mjx.viz.htp import GroundTruth, draw_htp_state
from longhot_mjx.viz.htp_view import HTPView
from longhot_mjx.viz.topdown import _u8
from longhot_mjx.viz.video import HeaderLine, Mp4Writer, compose_frame, depth_picture

#: Rows and columns the map part of the state picture may take in a video.
MAP_BOX = (440, 720)
#: Default steps between periodic stills.
STILL_EVERY = 250


def video_name(index: int) -> str:
    """File name of the HTP video of the set's episode `index`."""
    return f"htp_episode_{index:04d}.mp4"


def still_name(index: int, step: int, event: str) -> str:
    """File name of the still of episode `index` at `step` (`event`: start, every, pickup, ...)."""
    return f"htp_episode_{index:04d}_t{step:04d}_{event}.png"


@dataclasses.dataclass
class HTPEpisode:
    """One HTP episode run by `run_htp_episode`.

    Attributes:
      record: the evaluation record (``episode_id``, ``scene_id``, `RECORD_KEYS`, ``g_ref``).
      actions: int ``(L,)`` the env action executed at each step (object-nav actions resolved).
      decisions: int ``(L,)`` the agent's decision at each step (`DELEGATE` for the object-nav policy).
      modes: the agent's module phase at each step (``explore``, ``approach``, ...).
      odometry: float ``(L + 1, 3)`` the odometry ``(x, y, yaw)`` after 0..L steps.
      hand, goal_state: float ``(L + 1, K + 1)`` and ``(L + 1, K)``: O_h and O_g after 0..L steps.
      agent: the agent, in its state after the last decision.
      video: the video file (None without recording); frames: frames written.
      stills: the PNG files written, in step order.
    """

    record: dict[str, Any]
    actions: np.ndarray
    decisions: np.ndarray
    modes: list[str]
    odometry: np.ndarray
    hand: np.ndarray
    goal_state: np.ndarray
    agent: HTPAgent
    video: Path | None = None
    frames: int = 0
    stills: list[Path] = dataclasses.field(default_factory=list)


def _scene_plan(pool: EpisodePool, index: int) -> FloorPlan:
    from longhot_mjx.scenes.splits import load_plan, parse_scene_id

    if len(pool.scene_ids) != pool.size:
        raise LongHotError("HTP videos need the pool's scene ids (make the pool with build_pool)")
    return load_plan(*parse_scene_id(pool.scene_ids[index]))


def _header(
    episode_id: str, method: str, t: int, out: dict[str, Any], world: Any, colours: Sequence[tuple]
) -> list[HeaderLine]:
    """Two header lines of frame `t`: episode, method, step, action; held, delivered, picked."""
    executed = int(out["executed"][0])
    first = f"{episode_id}   {method}   step {t}"
    if executed >= 0:
        first += f"   action {ACTION_NAMES[executed]}"
        if bool(out["collided"][0]):
            first += " (blocked)"
    if bool(out["done"][0]):
        first += "   SUCCESS" if float(out["metrics"]["success"][0]) > 0 else "   END"
    status = np.asarray(world.target_status)
    held: list[Any] = [colours[i] for i in np.flatnonzero(status == HELD)]
    if bool(world.container_held):
        held.append(_u8(np.asarray(objects.CONTAINER_RGB)))
    delivered = np.flatnonzero(status == DELIVERED)
    k = len(colours)
    second: list[Any] = ["held:", *(held or ["-"])]
    second += [f"  delivered {len(delivered)}/{k}:", *[colours[i] for i in delivered]]
    second.append(f"  picked {int(np.sum(world.picked_ever))}/{k}")
    return [[first], second]


def _event(prev: dict[str, Any] | None, out: dict[str, Any]) -> str | None:
    """``deliver`` / ``pickup`` / ``drop`` when this step changed O_g or O_h, else None."""
    if prev is None:
        return None
    if float(np.sum(out["goal_state"][0])) > float(np.sum(prev["goal_state"][0])):
        return "deliver"
    held, held0 = float(np.sum(out["hand"][0])), float(np.sum(prev["hand"][0]))
    if held > held0:
        return "pickup"
    if held < held0:
        return "drop"
    return None


class _Recorder:
    """Frames of one episode into its video and stills."""

    def __init__(
        self,
        out_dir: Path,
        index: int,
        pool: EpisodePool,
        ep: int,
        method: str,
        config: EnvConfig,
        still_every: int,
        view_size: int,
        fps: float,
        ground_truth: bool,
    ):
        self.out_dir, self.index, self.method = out_dir, index, method
        self.pool, self.ep = pool, ep
        self.still_every, self.max_depth = still_every, float(config.max_depth)
        self.scale = max(1, int(math.ceil(view_size / config.resolution)))
        self.plan = _scene_plan(pool, ep)
        self.view = HTPView.for_plan(self.plan, np.asarray(pool.start_pose[ep], np.float64), MAP_BOX)
        self.truth = ground_truth
        self.target_rgb = np.asarray(pool.target_rgb[ep], np.float64)
        self.colours = [_u8(c) for c in self.target_rgb]
        self.episode_id = pool.episode_ids[ep] if pool.episode_ids else str(ep)
        self.writer = Mp4Writer(out_dir / video_name(index), fps)
        self.stills: list[Path] = []

    def _enlarge(self, img: np.ndarray) -> np.ndarray:
        return np.repeat(np.repeat(img, self.scale, axis=0), self.scale, axis=1)

    def frame(self, t, out, batch, agent, trail, caption=None, event: str | None = None) -> None:
        world = jax.tree.map(lambda a: np.asarray(a[0]), jax.device_get(batch.state.pipeline_state))
        rgb = np.asarray(jax.device_get(batch.rgb[0]))
        depth = np.asarray(jax.device_get(batch.depth[0]))
        truth = None
        if self.truth:
            status = np.asarray(world.target_status)
            truth = GroundTruth(
                targets=np.asarray(world.target_pos, np.float64),
                target_rgb=self.target_rgb,
                goal=np.asarray(self.pool.goal[self.ep], np.float64),
                container=np.asarray(world.container_pos, np.float64),
                plan=self.plan,
                in_scene=status == IN_SCENE,
                container_in_scene=not bool(world.container_held),
            )
        pose = np.asarray(out["odometry"][0], np.float64)
        panel = draw_htp_state(
            agent,
            pose,
            self.view,
            trail=trail,
            ground_truth=truth,
            hand=out["hand"][0],
            goal_state=out["goal_state"][0],
            caption=caption,
        )
        lines = _header(self.episode_id, self.method, t, out, world, self.colours)
        img = compose_frame(
            lines, self._enlarge(rgb), self._enlarge(depth_picture(depth, self.max_depth)), panel
        )
        self.writer.write(img)
        if event is None and self.still_every and t % self.still_every == 0:
            event = "every"
        if event is not None:
            path = self.out_dir / still_name(self.index, t, event)
            if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
                raise LongHotError(f"{path}: could not write the still")
            self.stills.append(path)

    def close(self) -> Path:
        return self.writer.close()

    def abort(self) -> None:
        self.writer.abort()


def run_htp_episode(
    method: str,
    pool: EpisodePool,
    index: int,
    config: EnvConfig,
    *,
    checkpoint: str | None = None,
    closeness: str | None = None,
    exploration: str | None = None,
    setup: HTPSetup | None = None,
    htp_config: HTPConfig | None = None,
    seed: int = 0,
    evaluation_index: int | None = None,
    out_dir: str | os.PathLike | None = None,
    still_every: int = STILL_EVERY,
    view_size: int = VIDEO_SIZE,
    fps: float = VIDEO_FPS,
    ground_truth: bool = True,
) -> HTPEpisode:
    """Run pool episode `index` with HTP method `method` to its end, as the evaluation does.

    Args:
      setup: an already loaded `make_setup` result (else loaded from `checkpoint` / `closeness`).
      htp_config: the agent's config (default `htp_config_for(config)`, the evaluation's).
      seed, evaluation_index: the evaluation's seed and the episode's index in the evaluated set
        (default `index`); they key the object-nav policy's sampling.
      out_dir: record the video and stills there (see the module docstring); None: no recording.
      still_every: steps between periodic stills (0: none). view_size: least side (pixels) of the
        enlarged egocentric views. ground_truth: draw the apartment and objects faintly.
    Raises:
      ConfigError: a bad index or method, a pool of another K, or an object-nav delegation without the
        network. CheckpointError: as `make_setup`.
    """
    if not 0 <= index < pool.size:
        raise ConfigError(f"episode index {index} is outside the pool of {pool.size} episodes")
    if pool.num_objects != config.num_objects:
        raise ConfigError(
            f"episode pool has K={pool.num_objects} targets but num_objects={config.num_objects}"
        )
    if still_every < 0:
        raise ConfigError(f"still_every must be >= 0, got {still_every}")
    setup = setup or make_setup(method, config, checkpoint, closeness, exploration=exploration)
    htp_config = htp_config or htp_config_for(config)
    spec, params = setup.spec, setup.params
    e = index if evaluation_index is None else int(evaluation_index)
    agent = make_agent(htp_config, setup.method.colour_nav, setup.scores)
    agent.reset(np.asarray(pool.target_color)[index], (seed, e))
    recorder = None
    if out_dir is not None:
        folder = Path(out_dir)
        folder.mkdir(parents=True, exist_ok=True)
        recorder = _Recorder(
            folder, e, pool, index, method, config, still_every, view_size, fps, ground_truth
        )
    key = jax.random.PRNGKey(seed)
    zero, no = jnp.zeros(1, jnp.int32), jnp.zeros(1, bool)
    env = spec.make_env(pool)
    batch, pending = init_batch(spec, env, params, jnp.array([index], jnp.int32), jnp.array([e], jnp.int32))
    actions: list[int] = []
    decisions: list[int] = []
    modes: list[str] = []
    odometry: list[np.ndarray] = []
    hands: list[np.ndarray] = []
    goals: list[np.ndarray] = []
    prev: dict[str, Any] | None = None
    t = 0
    try:
        while True:
            out = jax.device_get(pending)
            odometry.append(np.asarray(out["odometry"][0], np.float64))
            hands.append(np.asarray(out["hand"][0], np.float64))
            goals.append(np.asarray(out["goal_state"][0], np.float64))
            if t > 0:
                actions.append(int(out["executed"][0]))
            if bool(out["done"][0]):
                break
            d = agent.step(host_observation(out, 0))
            if d.action == DELEGATE and spec.nav is None:
                raise ConfigError("an agent delegated to object-nav but the method has no object-nav network")
            decisions.append(int(d.action))
            modes.append(str(d.info.get("mode", "")))
            if recorder is not None:
                event = "start" if t == 0 else _event(prev, out)
                recorder.frame(t, out, batch, agent, np.asarray(odometry)[:, :2], event=event)
            prev = out
            batch, pending = step_batch(
                spec,
                env,
                params,
                batch,
                jnp.array([d.action], jnp.int32),
                jnp.array([max(d.nav_target, 0)], jnp.int32),
                jnp.array([d.nav_reset]),
                no,
                zero,
                zero,
                key,
            )
            t += 1
        if recorder is not None:
            success = float(out["metrics"]["success"][0]) > 0
            end = "success" if success else "end"
            caption: list[HeaderLine] = [[f"step {t}   episode over: {end.upper()}"]]
            event = _event(prev, out)
            recorder.frame(
                t,
                out,
                batch,
                agent,
                np.asarray(odometry)[:, :2],
                caption,
                end if event is None else f"{event}_{end}",
            )
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    record: dict[str, Any] = {"episode_id": pool.episode_ids[index], "scene_id": pool.scene_ids[index]}
    record.update({k: float(out["metrics"][k][0]) for k in RECORD_KEYS})
    record["g_ref"] = float(np.asarray(pool.g_ref)[index])
    run = HTPEpisode(
        record=record,
        actions=np.asarray(actions, np.int64),
        decisions=np.asarray(decisions, np.int64),
        modes=modes,
        odometry=np.asarray(odometry),
        hand=np.asarray(hands),
        goal_state=np.asarray(goals),
        agent=agent,
    )
    if recorder is not None:
        run.video = recorder.close()
        run.frames = recorder.writer.frames
        run.stills = recorder.stills
    return run


def evaluate_htp_with_videos(
    method: str,
    episodes: Sequence[Any],
    config: EnvConfig,
    *,
    checkpoint: str | None = None,
    closeness: str | None = None,
    exploration: str | None = None,
    batch_size: int = 16,
    seed: int = 0,
    workers: int = 1,
    groups: int = 2,
    processes: int = 0,
    htp_config: HTPConfig | None = None,
    source: dict[str, Any] | None = None,
    videos: int = 0,
    video_dir: str | os.PathLike | None = None,
    still_every: int = STILL_EVERY,
    pool_episodes: int = POOL_EPISODES,
    episode_range: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """`evaluate_htp_episodes`'s metrics document, plus videos of the first `videos` episodes in
    `video_dir` (``doc["videos"]``: per video ``episode_id``, ``index``, ``file``, ``frames``, ``stills``,
    ``metrics`` and ``matches_evaluation``; a mismatch with the evaluation's record warns)."""
    check_video_request(videos, len(episodes), video_dir)
    if videos and episode_range is not None and episode_range[0] > 0:
        raise ConfigError("episode videos are recorded from the first episodes: not with a range from > 0")
    doc = evaluate_htp_episodes(
        method,
        episodes,
        config,
        checkpoint=checkpoint,
        closeness=closeness,
        exploration=exploration,
        batch_size=batch_size,
        seed=seed,
        workers=workers,
        groups=groups,
        processes=processes,
        htp_config=htp_config,
        source=source,
        pool_episodes=pool_episodes,
        episode_range=episode_range,
    )
    if not videos:
        return doc
    assert video_dir is not None
    setup = make_setup(method, config, checkpoint, closeness, exploration=exploration)
    pool = build_pool(list(episodes[:videos]), workers=workers)
    entries = []
    for i in range(videos):
        run = run_htp_episode(
            method,
            pool,
            i,
            config,
            setup=setup,
            htp_config=htp_config,
            seed=seed,
            evaluation_index=i,
            out_dir=video_dir,
            still_every=still_every,
        )
        rec = doc["records"][i]
        same = rec["episode_id"] == run.record["episode_id"]
        same = same and all(rec[k] == run.record[k] for k in RECORD_KEYS)
        if not same:
            warnings.warn(
                f"HTP video of episode {rec['episode_id']}: the recorded run ended with "
                f"{ {k: run.record[k] for k in RECORD_KEYS} }, the evaluation with "
                f"{ {k: rec[k] for k in RECORD_KEYS} }",
                RuntimeWarning,
                stacklevel=2,
            )
        entries.append(
            {
                "episode_id": run.record["episode_id"],
                "index": i,
                "file": str(run.video),
                "frames": run.frames,
                "stills": [str(p) for p in run.stills],
                "metrics": {k: run.record[k] for k in RECORD_KEYS},
                "matches_evaluation": bool(same),
            }
        )
    doc["videos"] = entries
    return doc


__all__ = [
    "MAP_BOX",
    "STILL_EVERY",
    "HTPEpisode",
    "evaluate_htp_with_videos",
    "run_htp_episode",
    "still_name",
    "video_name",
]
