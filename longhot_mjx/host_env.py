"""Long-HOT as a single-world `gymnasium.Env` on the host (host-only; the rules run in jitted JAX).

It sits above `env` and `viz` (its `render()` draws the top-down map with `viz.topdown`) and below
`evaluation`, which records videos through it.

The task is not written a second time here: every `reset` and `step` calls the jitted
`TransportEnv.reset_to` / `TransportEnv.step` of `env.transport` (rules, rewards, metrics and the
non-visual observations), with the episode pool passed as an argument so it is never baked into the
compiled program. Only the pictures are made here:

- ``renderer="host"``: the step runs with ``render=False`` and the RGB-D comes from `mujoco.Renderer`
  (`render.host.HostRenderer`) on the MJCF template of the pool's slots: the episode's floor plan is
  written into the slots once per scene (`mjcf.apply_layout`), the objects and the agent every step
  (`object_slots`, `mjcf.set_objects`, `mjcf.set_agent_pose`).
- ``renderer="jax"``: the step renders in-jit with the ray caster (`env.render`), as training does.

Observations are NumPy copies of `TransportEnv`'s dict (see its module docstring for shapes and dtypes;
``rgb``/``depth`` only if ``config.render``, ``map`` only if ``config.oracle_map`` is not ``"none"``).
Actions: an integer in 0..4 (`env.config.ACTION_NAMES`); anything else raises `LongHotError`.
``terminated``: all targets delivered, or the early-termination rule fired; ``truncated``: the step
limit T was reached without success (on step T itself an early termination is reported as truncated,
the time limit binding too). ``info``: ``episode`` (pool index), ``episode_id``, ``scene_id``,
``step``, ``collided`` and ``invalid_action``, and as Python floats the episode metrics (``success``,
``progress``, ``spl``, ``ppl``, ``energy``, ``picked``, ``g_pl``, ``steps``; as if the episode ended now)
and the reward terms ``reward/<term>``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import weakref
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import cv2
import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State
from gymnasium import spaces

from longhot_mjx.env.config import ACTION_NAMES, NUM_ACTIONS, EnvConfig
from longhot_mjx.env.observations import MAP_OBJECT_CLASSES, MAP_OBSTACLE
from longhot_mjx.env.pool import EpisodePool, build_pool
from longhot_mjx.env.rules import DELIVERED, IN_SCENE, WorldState
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.errors import LongHotError
from longhot_mjx.scenes import mjcf
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.scenes.floorplan import AGENT_RADIUS, FloorPlan
from longhot_mjx.scenes.objects import K_MAX
from longhot_mjx.scenes.occupancy import OccupancyGrid
from longhot_mjx.scenes.splits import load_grid, load_plan, parse_scene_id
from longhot_mjx.viz import topdown

#: Columns of white between the egocentric view and the map in `HostTransportEnv.render`.
RENDER_GAP = 4
#: Colour (RGB) of the agent's disc and heading on the map.
AGENT_RGB = (230, 60, 30)
#: Metres added to the pool grid's diagonal to bound the odometry's x and y.
_ODOMETRY_SLACK = 1.0


def object_slots(
    target_pos: np.ndarray,
    target_status: np.ndarray,
    target_color: np.ndarray,
    container_pos: np.ndarray,
    container_held: bool,
    goal: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Where the MJCF template's object cylinders stand, and which are shown (NumPy, host).

    The template's target slot ``i`` has palette colour ``i``, so target ``k`` goes to slot
    ``target_color[k]``; the container and the goal to their own slots. Held and delivered targets and a
    held container are hidden, as the in-jit renderer does (`env.render.render_scene`).

    Args:
      target_pos: float (K, 2); target_status: int (K,) `rules.IN_SCENE` / `HELD` / `DELIVERED`;
      target_color: int (K,) distinct palette indices; container_pos: float (2,); goal: float (2,).
    Returns:
      positions float64 (N_OBJECTS, 2) and visible bool (N_OBJECTS,), rows in `mjcf.OBJECT_NAMES` order.
    """
    colors = np.asarray(target_color, np.int64)
    in_palette = (colors.min(initial=0) >= 0) & (colors.max(initial=0) < K_MAX)
    if len(set(colors.tolist())) != len(colors) or not in_palette:
        raise LongHotError(f"target colours must be distinct, in 0..{K_MAX - 1}: got {colors.tolist()}")
    pos = np.zeros((mjcf.N_OBJECTS, 2))
    vis = np.zeros(mjcf.N_OBJECTS, bool)
    pos[colors] = np.asarray(target_pos, np.float64)
    vis[colors] = np.asarray(target_status) == IN_SCENE
    pos[mjcf.CONTAINER_SLOT] = container_pos
    vis[mjcf.CONTAINER_SLOT] = not bool(container_held)
    pos[mjcf.GOAL_SLOT] = goal
    vis[mjcf.GOAL_SLOT] = True
    return pos, vis


# Jitted reset and step of any `TransportEnv`, which they take as an argument (its pool is data, its config
# static): every host env with the same config shares their compiled programs for pools of one shape.
_reset_program = jax.jit(lambda env, episode, key: env.reset_to(episode, key))
_step_program = jax.jit(lambda env, state, action: env.step(state, action))


@functools.lru_cache(maxsize=4)
def _jax_view(config: EnvConfig) -> Callable[[EpisodePool, WorldState], tuple[jax.Array, jax.Array]]:
    """Jitted in-jit renderer (pool, world) -> (rgb, depth), for `render()` when obs carry no pictures."""
    from longhot_mjx.env.render import make_pool_renderer

    return jax.jit(make_pool_renderer(config))


class HostTransportEnv(gym.Env):
    """One Long-HOT world behind the gymnasium API, for HTP, videos and driving by hand.

    Args:
      episodes: an `EpisodePool` (from `env.pool.build_pool`, with its scene ids) or a sequence of
        episodes (`scenes.records.Episode` or objects with its fields), which are pooled here.
      config: the task; by default `EnvConfig` with the pool's K. ``config.render`` decides whether
        observations carry ``rgb``/``depth``.
      renderer: ``"host"`` (`mujoco.Renderer`) or ``"jax"`` (the in-jit ray caster) for the RGB-D.
      render_mode: ``None`` or ``"rgb_array"`` (`render` returns the egocentric view beside the map).
      pixels_per_metre: resolution of the top-down map of `render` / `topdown`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        episodes: EpisodePool | Sequence[Any],
        config: EnvConfig | None = None,
        renderer: Literal["host", "jax"] = "host",
        render_mode: str | None = None,
        pixels_per_metre: float = 20.0,
    ):
        pool = episodes if isinstance(episodes, EpisodePool) else build_pool(list(episodes))
        if renderer not in ("host", "jax"):
            raise LongHotError(f"renderer must be 'host' or 'jax', got {renderer!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise LongHotError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if pixels_per_metre <= 0:
            raise LongHotError(f"pixels_per_metre must be positive, got {pixels_per_metre}")
        config = EnvConfig(num_objects=pool.num_objects) if config is None else config
        if not isinstance(config, EnvConfig):
            raise LongHotError(f"config must be an EnvConfig, got {type(config).__name__}")
        if len(pool.scene_ids) != pool.size:
            raise LongHotError(
                f"the pool has {len(pool.scene_ids)} scene ids for {pool.size} episodes: the host env needs "
                "them to build each scene (make the pool with build_pool or load_pool)"
            )
        if renderer == "host" and config.resolution > mjcf.MAX_RENDER_SIZE:
            raise LongHotError(
                f"resolution {config.resolution} exceeds the host renderer's {mjcf.MAX_RENDER_SIZE} pixels"
            )
        self.pool = pool
        self.config = config
        self.renderer = renderer
        self.render_mode = render_mode
        self.pixels_per_metre = float(pixels_per_metre)
        #: The config the jitted step runs with (no in-jit pictures when the host renders them).
        self.step_config = dataclasses.replace(config, render=False) if renderer == "host" else config
        #: The JAX environment whose rules every step runs (eager; the host env uses a jitted copy).
        self.core = TransportEnv(pool, self.step_config)
        # The device copy passed to the jitted programs: without the per-episode strings, whose tuples
        # would be hashed as part of the static tree on every call.
        self._device_pool = pool.replace(episode_ids=(), scene_ids=())
        self._device_env = self.core.with_pool(self._device_pool)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = self._observation_space()
        self._host: Any = None  # HostRenderer, made on first use
        self._model_scene: str | None = None
        self._state: State | None = None
        self._world: WorldState | None = None  # host (NumPy) copy of the state's world
        self._views: tuple[np.ndarray, np.ndarray] | None = None
        self._path: list[tuple[float, float]] = []
        self._ended = False

    # -- spaces ---------------------------------------------------------------------------------

    def _observation_space(self) -> spaces.Dict:
        cfg, k, r = self.config, self.pool.num_objects, self.config.resolution
        h, w = self.pool.navigable.shape[1:]
        reach = float(math.hypot(h, w) * self.pool.cell_size + _ODOMETRY_SLACK)
        space: dict[str, spaces.Space] = {}
        if cfg.render:
            space["rgb"] = spaces.Box(0, 255, (r, r, 3), np.uint8)
            space["depth"] = spaces.Box(0.0, cfg.max_depth, (r, r, 1), np.float32)
        space["odometry"] = spaces.Box(
            np.array([-reach, -reach, -math.pi], np.float32),
            np.array([reach, reach, math.pi], np.float32),
            dtype=np.float32,
        )
        space["hand"] = spaces.Box(0.0, 1.0, (k + 1,), np.float32)
        space["goal_state"] = spaces.Box(0.0, 1.0, (k,), np.float32)
        space["prev_action"] = spaces.Box(-1, NUM_ACTIONS - 1, (), np.int32)
        if cfg.oracle_map != "none":
            high = [MAP_OBSTACLE] + ([MAP_OBJECT_CLASSES - 1] if cfg.oracle_map == "occ_obj" else [])
            s = cfg.map_size
            space["map"] = spaces.Box(
                np.zeros((s, s, len(high)), np.uint8),
                np.broadcast_to(np.asarray(high, np.uint8), (s, s, len(high))).copy(),
                dtype=np.uint8,
            )
        return spaces.Dict(space)

    # -- gymnasium API --------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode: ``options={"episode": i}`` (pool index or episode id), else a seeded draw."""
        super().reset(seed=seed)
        options = {} if options is None else options
        if not isinstance(options, Mapping):
            raise LongHotError(f"reset options must be a mapping, got {type(options).__name__}")
        unknown = sorted(set(options) - {"episode"})
        if unknown:
            raise LongHotError(f"unknown reset options {unknown}; the only option is 'episode'")
        if options.get("episode") is None:
            ep = int(self.np_random.integers(self.pool.size))
        else:
            ep = self._episode_index(options["episode"])
        key = jax.random.PRNGKey(int(self.np_random.integers(2**31)))
        self._state = _reset_program(self._device_env, jnp.int32(ep), key)
        host = jax.device_get(self._state)
        self._world = host.pipeline_state
        self._path = [self._xy()]
        self._ended = False
        obs = self._observation(host)
        return obs, self._info(host)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One action (0..4): (obs, reward, terminated, truncated, info)."""
        a = self._check_action(action)
        if self._state is None:
            raise LongHotError("call reset() before step()")
        if self._ended:
            raise LongHotError("the episode has ended (terminated or truncated): call reset() first")
        self._state = _step_program(self._device_env, self._state, jnp.int32(a))
        host = jax.device_get(self._state)
        world = host.pipeline_state
        self._world = world
        self._path.append(self._xy())
        obs = self._observation(host)
        done = bool(world.done)
        success = bool(np.all(world.target_status == DELIVERED))
        time_up = int(world.step) >= self.config.max_steps
        terminated = done and (success or not time_up)
        truncated = done and not terminated
        self._ended = done
        return obs, float(host.reward), terminated, truncated, self._info(host)

    def render(self) -> np.ndarray:
        """uint8 (H, S + RENDER_GAP + w, 3): the egocentric RGB (scaled by an integer) beside the map.

        ``(h, w)`` is the shape of `topdown()`; the RGB (R x R) is scaled by ``s = max(1, h // R)`` to
        ``S = R * s`` and placed top-left; ``H = max(h, S)``; the rest is white.
        """
        if self.render_mode != "rgb_array":
            raise LongHotError("render() needs render_mode='rgb_array' (this env was made without it)")
        rgb, _ = self.views()
        return compose_picture(rgb, self.topdown())

    def close(self) -> None:
        """Release the MuJoCo renderer (idempotent)."""
        if self._host is not None:
            self._release()
            self._host = None
            self._model_scene = None

    # -- pictures and state -----------------------------------------------------------------------

    @property
    def world(self) -> WorldState:
        """The current `WorldState` (NumPy arrays)."""
        if self._world is None:
            raise LongHotError("call reset() first")
        return self._world

    @property
    def state(self) -> State:
        """The current brax `State` of the JAX environment (device arrays)."""
        if self._state is None:
            raise LongHotError("call reset() first")
        return self._state

    @property
    def episode(self) -> int:
        """Pool index of the current episode."""
        return int(self.world.episode)

    @property
    def path(self) -> np.ndarray:
        """float64 (steps + 1, 2): the agent's positions since the reset."""
        return np.asarray(self._path, np.float64).reshape(-1, 2)

    def views(self) -> tuple[np.ndarray, np.ndarray]:
        """The current egocentric rgb uint8 (R, R, 3) and depth float32 (R, R, 1) from this env's renderer."""
        if self._views is None:
            self._views = self._render_views(self.world)
        return self._views[0].copy(), self._views[1].copy()

    def topdown(self) -> np.ndarray:
        """uint8 (h, w, 3) map of the current state: objects in the scene, the start, the path, the agent."""
        world = self.world
        ep = int(world.episode)
        plan, grid = self._scene(ep)
        p = self.pool
        shown = np.asarray(world.target_status) == IN_SCENE
        img = topdown.draw_topdown(
            plan,
            grid,
            goal=np.asarray(p.goal[ep]),
            targets=np.asarray(world.target_pos)[shown],
            target_rgb=np.asarray(p.target_rgb[ep])[shown],
            container=None if bool(world.container_held) else np.asarray(world.container_pos),
            start=tuple(np.asarray(p.start_pose[ep]).tolist()),
            agent_path=self.path,
            pixels_per_metre=self.pixels_per_metre,
        )
        self._draw_agent(img, plan, np.asarray(world.pose, np.float64))
        return img

    # -- pieces ---------------------------------------------------------------------------------

    def _check_action(self, action: Any) -> int:
        a = np.asarray(action)
        if a.shape != () or a.dtype == bool or not np.issubdtype(a.dtype, np.integer):
            raise LongHotError(
                f"an action is one integer in 0..{NUM_ACTIONS - 1} {ACTION_NAMES}, got {action!r}"
            )
        if not 0 <= int(a) < NUM_ACTIONS:
            raise LongHotError(
                f"action {int(a)} is outside the action set 0..{NUM_ACTIONS - 1}: {ACTION_NAMES}"
            )
        return int(a)

    def _episode_index(self, episode: Any) -> int:
        if isinstance(episode, str):
            if episode not in self.pool.episode_ids:
                raise LongHotError(f"no episode with id {episode!r} in the pool")
            return self.pool.episode_ids.index(episode)
        e = np.asarray(episode)
        if e.shape != () or e.dtype == bool or not np.issubdtype(e.dtype, np.integer):
            raise LongHotError(f"options['episode'] must be a pool index or an episode id, got {episode!r}")
        if not 0 <= int(e) < self.pool.size:
            raise LongHotError(f"episode {int(e)} is outside the pool's 0..{self.pool.size - 1}")
        return int(e)

    def _xy(self) -> tuple[float, float]:
        pose = np.asarray(self.world.pose, np.float64)
        return float(pose[0]), float(pose[1])

    def _observation(self, host: State) -> dict[str, np.ndarray]:
        self._views = None
        obs = {k: np.array(v) for k, v in host.obs.items()}
        if self.config.render and self.renderer == "host":
            obs["rgb"], obs["depth"] = self._render_views(host.pipeline_state)
            self._views = (obs["rgb"], obs["depth"])
        elif self.config.render:
            self._views = (obs["rgb"], obs["depth"])
        obs["prev_action"] = np.asarray(obs["prev_action"], np.int32)
        # The user keeps the observation: the cache of `views` must not alias it.
        if self._views is not None:
            self._views = (self._views[0].copy(), self._views[1].copy())
        return {k: obs[k] for k in self.observation_space.spaces}

    def _info(self, host: State) -> dict[str, Any]:
        world = host.pipeline_state
        ep = int(world.episode)
        info: dict[str, Any] = {
            "episode": ep,
            "episode_id": self.pool.episode_ids[ep] if self.pool.episode_ids else str(ep),
            "scene_id": self.pool.scene_ids[ep],
            "step": int(world.step),
            "collided": bool(world.collided),
            "invalid_action": bool(host.info["invalid_action"]),
        }
        info.update({k: float(v) for k, v in host.metrics.items()})
        return info

    def _scene(self, ep: int) -> tuple[FloorPlan, OccupancyGrid]:
        family, seed = parse_scene_id(self.pool.scene_ids[ep])
        return load_plan(family, seed), load_grid(family, seed, self.pool.cell_size)

    def _render_views(self, world: WorldState) -> tuple[np.ndarray, np.ndarray]:
        """(rgb uint8 (R, R, 3), depth float32 (R, R, 1)) of `world` from this env's renderer."""
        if self.renderer == "jax":
            rgb, depth = _jax_view(self.config)(self._device_pool, jax.device_put(world))
            return np.array(rgb), np.array(depth)[..., None]
        host = self._host_renderer(int(world.episode))
        ep = int(world.episode)
        p = self.pool
        pos, vis = object_slots(
            world.target_pos,
            world.target_status,
            np.asarray(p.target_color[ep]),
            world.container_pos,
            bool(world.container_held),
            np.asarray(p.goal[ep]),
        )
        mjcf.set_objects(host.data, pos, vis)
        x, y, yaw = (float(v) for v in np.asarray(world.pose))
        rgb, depth, _ = host.render_pose(x, y, yaw)
        return rgb, depth[..., None]

    def _host_renderer(self, ep: int) -> Any:
        """The `HostRenderer`, with the floor plan of episode `ep` written into the template's slots."""
        from longhot_mjx.render.host import HostRenderer

        if self._host is None:
            model = mjcf.build_model(self.pool.slots)
            res = self.config.resolution
            cam = CameraConfig(res, res, max_depth=self.config.max_depth)
            self._host = HostRenderer(model, cam)
            # Released when the env is closed or collected, and at interpreter exit before OpenGL goes.
            self._release = weakref.finalize(self, self._host.close)
            self._model_scene = None
        scene = self.pool.scene_ids[ep]
        if scene != self._model_scene:
            plan, _ = self._scene(ep)
            arrays = mjcf.layout_arrays(plan, self.pool.slots)
            lo = arrays["geom_pos"] - arrays["geom_size"]
            if not np.allclose(lo, np.asarray(self.pool.box_min[ep]), atol=1e-4):
                raise LongHotError(
                    f"episode {ep}: the boxes of scene {scene} differ from the pool's (made by another "
                    "generator version?)"
                )
            mjcf.apply_layout(self._host.model, plan, self.pool.slots)
            self._model_scene = scene
        return self._host

    def _draw_agent(self, img: np.ndarray, plan: FloorPlan, pose: np.ndarray) -> None:
        ppm = self.pixels_per_metre
        x, y, yaw = pose
        tip = np.array([x + 2 * AGENT_RADIUS * math.cos(yaw), y + 2 * AGENT_RADIUS * math.sin(yaw)])
        (c, r), (tc, tr) = topdown.world_to_pixel(np.array([[x, y], tip]), plan, ppm)
        radius = max(2, int(round(AGENT_RADIUS * ppm)))
        cv2.circle(img, (int(c), int(r)), radius, AGENT_RGB, thickness=-1, lineType=cv2.LINE_AA)
        cv2.line(img, (int(c), int(r)), (int(tc), int(tr)), (0, 0, 0), max(1, int(round(ppm / 10))))


def compose_picture(rgb: np.ndarray, map_img: np.ndarray) -> np.ndarray:
    """uint8 (H, S + RENDER_GAP + w, 3): `rgb` (R, R, 3) scaled by s = max(1, h // R) beside `map_img`."""
    r = rgb.shape[0]
    h, w = map_img.shape[:2]
    s = max(1, h // r)
    big = np.repeat(np.repeat(rgb, s, axis=0), s, axis=1)
    side = big.shape[0]
    out = np.full((max(h, side), side + RENDER_GAP + w, 3), 255, np.uint8)
    out[:side, :side] = big
    out[:h, side + RENDER_GAP :] = map_img
    return out


__all__ = ["RENDER_GAP", "HostTransportEnv", "compose_picture", "object_slots"]
