"""The device side of HTP on m-ON: one jitted step of a batch of MultiON worlds (jittable).

The m-ON counterpart of `evaluation.htp_step` (read its docstring for the design): the host runs one
`agents.htp.multion.MultiONHTPAgent` per world; `step_multion_batch` executes their actions (the
object-nav network's for `DELEGATE`, computed in the step by `htp_step`'s own function), steps every world
with the m-ON rules (`env.multion.MultiONEnv`, rendering off: this module renders), renders each world's
next RGB-D once, and returns what the agents read:

  depth       float32 (B, R, R)     planar depth (m)
  odometry    float32 (B, 3)        x, y, yaw relative to the start pose
  current     int32   (B,)          the index of the target to find next (m once all are found)
  collided    bool    (B,)          the last FORWARD was blocked
  closeness   float32 (B, 10)       the frame's closeness per object (F_O, or the oracle's labels)
  detections  float32 (B, 10, 3)    colour detections (`htp_step.colour_detections`)
  exploration float32 (B, 3)        (with an F_E network) HTP-CNN's exploration scores of the frame
  latent      float32 (B, 32)       (with the F_A encoder) HTP-GCN's latent of the frame
  executed    int32   (B,)          the action each world took (-1: reset or not stepped)
  done, step  bool / int32 (B,)     the episode has ended; steps taken
  metrics     {name: float32 (B,)}  the m-ON records so far (`env.multion.RECORD_NAMES`)

The oracle closeness is the training labels' definition (`training.closeness_frames`): for each target,
``max(1 - d / label_range, 0)`` with d its planar distance when at least ``min_visible_pixels`` pixels of
it lie within the depth clip (`seen_pixels`), else 0; container and goal, absent from m-ON scenes, 0.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import State

from longhot_mjx.agents.htp.agent import DELEGATE
from longhot_mjx.agents.htp.autoencoder import Autoencoder, AutoencoderConfig
from longhot_mjx.agents.htp.closeness import NUM_OUTPUTS, ClosenessConfig, closeness_label, predict
from longhot_mjx.agents.htp.exploration import ExplorationConfig, predict_exploration
from longhot_mjx.agents.networks import ActorCritic
from longhot_mjx.env.multion import (
    RECORD_NAMES,
    MultiONConfig,
    MultiONEnv,
    MultiONState,
    multion_render_scene,
)
from longhot_mjx.env.multion_pool import MultiONPool
from longhot_mjx.evaluation.htp_step import HTPBatch, _nav_actions, _where_worlds, colour_detections
from longhot_mjx.render import raycast
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.training.closeness_frames import SamplingConfig, seen_pixels


@dataclasses.dataclass(frozen=True)
class MultiONStepSpec:
    """The static side of the batch step (hashable: one compiled program per spec and shapes).

    Attributes:
      env: the m-ON task (its ``render`` flag is ignored: the step renders).
      closeness: the F_O network's config, or None for the oracle closeness.
      oracle_sampling, label_range: the oracle's label definition.
      nav: the object-nav network, or None; greedy_nav: its most likely action instead of a sample.
      exploration: HTP-CNN's F_E network config, or None; autoencoder: HTP-GCN's F_A config, or None (as
        `evaluation.htp_step.StepSpec`'s).
    """

    env: MultiONConfig
    closeness: ClosenessConfig | None = None
    oracle_sampling: SamplingConfig = SamplingConfig()
    label_range: float = 5.0
    nav: ActorCritic | None = None
    greedy_nav: bool = False
    exploration: ExplorationConfig | None = None
    autoencoder: AutoencoderConfig | None = None

    @property
    def camera(self) -> CameraConfig:
        r = self.env.resolution
        return CameraConfig(height_px=r, width_px=r, max_depth=self.env.max_depth)

    def make_env(self, pool: MultiONPool) -> MultiONEnv:
        return MultiONEnv(pool, dataclasses.replace(self.env, render=False))


def oracle_closeness(
    pool: MultiONPool, s: MultiONState, cls: jax.Array, depth: jax.Array, spec: MultiONStepSpec
) -> jax.Array:
    """float32 (10,): the oracle's labels of the frame (class image `cls`, depth (R, R)) of world `s`."""
    ep, pose = s.world.episode, s.world.pose
    targets = pool.targets[ep]
    m = targets.shape[0]
    pixels = seen_pixels(cls, depth, pose, targets, jnp.ones((m,), bool), spec.camera)[:m]
    seen = pixels >= spec.oracle_sampling.min_visible_pixels
    labels = closeness_label(jnp.linalg.norm(targets - pose[:2], axis=-1), seen, spec.label_range)
    return jnp.zeros(NUM_OUTPUTS, jnp.float32).at[pool.target_color[ep]].set(labels)


def _observe(spec: MultiONStepSpec, pool: MultiONPool, params: dict[str, Any], s: MultiONState):
    """Frames, closeness and colour detections of a batch of worlds."""

    def render(w):
        return raycast.render(multion_render_scene(pool, w), w.pose, spec.camera)

    rgb, depth, cls = jax.vmap(render)(s.world)
    if spec.closeness is None:
        closeness = jax.vmap(lambda one, c, d: oracle_closeness(pool, one, c, d, spec))(s, cls, depth)
    else:
        closeness = predict(params["closeness"], rgb, depth, spec.closeness)
    detections = jax.vmap(lambda r, d: colour_detections(r, d, spec.camera))(rgb, depth)
    extra = {"closeness": closeness.astype(jnp.float32), "detections": detections}
    if spec.exploration is not None:
        extra["exploration"] = predict_exploration(params["exploration"], rgb, depth, spec.exploration)
    if spec.autoencoder is not None:
        net = Autoencoder(spec.autoencoder)
        extra["latent"] = net.apply(params["autoencoder"], rgb, method=Autoencoder.encode).astype(jnp.float32)
    return rgb, depth, extra


def _outputs(state: State, depth: jax.Array, extra: dict[str, jax.Array], executed: jax.Array):
    s: MultiONState = state.pipeline_state
    out = {
        "depth": depth,
        "odometry": state.obs["odometry"],
        "current": s.current,
        "collided": s.world.collided,
        "executed": executed.astype(jnp.int32),
        "done": s.done,
        "step": s.world.step,
        "metrics": {k: state.metrics[k] for k in RECORD_NAMES},
    }
    out.update(extra)
    return out


def _carry_size(spec: MultiONStepSpec) -> int:
    return spec.nav.config.hidden_size if spec.nav is not None else 1


def _init(spec: MultiONStepSpec, pool: MultiONPool, params, episodes: jax.Array, index: jax.Array):
    env = spec.make_env(pool)
    state = jax.vmap(env.reset_to)(episodes)
    rgb, depth, extra = _observe(spec, pool, params, state.pipeline_state)
    b = episodes.shape[0]
    carry = jnp.zeros((b, _carry_size(spec)), jnp.float32)
    batch = HTPBatch(state=state, rgb=rgb, depth=depth, nav_carry=carry, index=index.astype(jnp.int32))
    return batch, _outputs(state, depth, extra, jnp.full((b,), -1, jnp.int32))


def _step(
    spec: MultiONStepSpec,
    pool: MultiONPool,
    params: dict[str, Any],
    batch: HTPBatch,
    actions: jax.Array,
    nav_target: jax.Array,
    nav_reset: jax.Array,
    reset: jax.Array,
    reset_episode: jax.Array,
    reset_index: jax.Array,
    key: jax.Array,
):
    env = spec.make_env(pool)
    actions = jnp.asarray(actions, jnp.int32)
    delegate = actions == DELEGATE
    carry = batch.nav_carry
    if spec.nav is not None:

        def with_nav(actions: jax.Array, carry: jax.Array) -> tuple[jax.Array, jax.Array]:
            nav, new_carry = _nav_actions(spec, params, batch, nav_target, nav_reset, key)
            return jnp.where(delegate, nav, actions), jnp.where(delegate[:, None], new_carry, carry)

        actions, carry = jax.lax.cond(jnp.any(delegate), with_nav, lambda a, c: (a, c), actions, carry)
    stepped = jax.vmap(env.step)(batch.state, actions)

    def restart(stepped: State) -> State:
        return _where_worlds(reset, jax.vmap(env.reset_to)(reset_episode), stepped)

    state = jax.lax.cond(jnp.any(reset), restart, lambda s: s, stepped)
    carry = jnp.where(reset[:, None], 0.0, carry)
    index = jnp.where(reset, reset_index, batch.index).astype(jnp.int32)
    rgb, depth, extra = _observe(spec, pool, params, state.pipeline_state)
    new = HTPBatch(state=state, rgb=rgb, depth=depth, nav_carry=carry, index=index)
    return new, _outputs(state, depth, extra, jnp.where(reset, -1, actions))


#: ``(spec, pool, params, episodes int32 (B,), index int32 (B,)) -> (HTPBatch, outputs)``: start B worlds.
init_multion_batch = jax.jit(_init, static_argnames="spec")
#: ``(spec, pool, params, batch, actions, nav_target, nav_reset, reset, reset_episode, reset_index, key)
#: -> (HTPBatch, outputs)``: one step of B worlds (all int32 / bool (B,)); reset worlds restart.
step_multion_batch = jax.jit(_step, static_argnames="spec")


__all__ = ["MultiONStepSpec", "init_multion_batch", "oracle_closeness", "step_multion_batch"]
