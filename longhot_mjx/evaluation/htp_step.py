"""The device side of HTP's evaluation: one jitted step of a batch of transport worlds (jittable).

The host runs one `agents.htp.agent.HTPAgent` per world; `step_batch` takes their actions, steps every world
with the transport rules (`env.transport.TransportEnv`, rendering off: this module renders), renders each
world's next RGB-D once, and returns what the agents read (`HOST_KEYS`):

  depth       float32 (B, R, R)     planar depth (m) for the explored map
  odometry    float32 (B, 3)        x, y, yaw relative to the start pose
  hand        float32 (B, K + 1)    O_h;  goal_state float32 (B, K): O_g
  collided    bool    (B,)          the last FORWARD was blocked
  closeness   float32 (B, 10)       the frame's closeness per object: F_O's prediction, or the oracle's label
  detections  float32 (B, 10, 3)    (with colour detections) pixels of each object's colour and their mean
                                    camera-frame forward / rightward offsets (m)
  exploration float32 (B, 3)        (with an F_E network) the frame's exploration scores, right / middle /
                                    left third of the view (`agents.htp.exploration`)
  latent      float32 (B, 32)       (with the F_A encoder) the frame's latent, HTP-GCN's node-direction
                                    feature (`agents.htp.autoencoder.encode`)
  executed    int32   (B,)          the action each world took this step
  done, step  bool / int32 (B,)     the episode has ended; steps taken
  metrics     {name: float32 (B,)}  the episode metrics of `evaluation.evaluate.RECORD_KEYS` so far

Sources of closeness (`StepSpec.closeness`): a `ClosenessConfig` means the F_O network (its parameters in
``params["closeness"]``, `agents.htp.closeness.predict`); None means the *oracle*, the training labels of
`training.closeness_frames.frame_at` for this very frame: the frame is rendered by `frame_at` itself on a
one-episode view of the pool that holds the world's current object positions (a target dropped away from
its start stands where it was dropped), with held and delivered targets and a held container hidden, so the
agent sees exactly the frame that was labelled.

Exploration scores (`StepSpec.exploration`): an `ExplorationConfig` means HTP-CNN's F_E network (its
parameters in ``params["exploration"]``, `agents.htp.exploration.predict_exploration`) scores each world's
current frame; None computes no scores. Latents (`StepSpec.autoencoder`): an `AutoencoderConfig` means
F_A's encoder (``params["autoencoder"]``) encodes each world's current RGB (HTP-GCN's node-direction
features); None computes none, so only the methods that read them pay for them.

Object-nav (`StepSpec.nav`): with the object-nav network (``params["nav"]``), a world whose host action is
`agent.DELEGATE` executes the network's action for its `nav_target` slot, computed from the world's current
frame before the step (the object-nav env's observation: rgb, depth, the one-hot target, the previous
action, -1 at the start of a hand-over, where ``nav_reset`` also zeroes the GRU state). Sampling uses a key
per world from (seed, the episode's evaluation index, its step), so a record does not depend on which
other episodes share the batch. Without the network, `DELEGATE` is invalid (the host's colour object-nav
acts instead, reading the colour detections).

Colour detections (`colour_classes`): each pixel is matched to the nearest of the scene's 14 base colours
(8 target colours, container, goal, floor, ceiling, wall, furniture) under the renderer's shading, which
scales a base colour by one factor in [ambient, ambient + diffuse]: the residual of the best scaling.
Pixels matching an object's colour within `COLOUR_TOLERANCE`, nearer than the depth clip, count for it.

Episodes end at different times: a world that is done stays frozen (the rules leave it unchanged) until
the host starts a new episode in its slot (``reset`` with the episode's pool index and evaluation index).
A call may step only some worlds (``active``, plus those reset): the others keep their state, so the host
can send each world's action as soon as that world's agent has decided (`step_controls`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State
from flax import struct

from longhot_mjx.agents.htp.agent import DELEGATE
from longhot_mjx.agents.htp.autoencoder import Autoencoder, AutoencoderConfig
from longhot_mjx.agents.htp.closeness import NUM_OUTPUTS, ClosenessConfig, predict
from longhot_mjx.agents.htp.exploration import ExplorationConfig, predict_exploration
from longhot_mjx.agents.networks import ActorCritic
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.objectnav import NUM_NAV_ACTIONS, NUM_TARGET_SLOTS
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.env.render import render_scene
from longhot_mjx.env.rules import IN_SCENE, WorldState
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.evaluation.rollout import RECORD_KEYS
from longhot_mjx.render import raycast
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.camera import LIGHT_AMBIENT, LIGHT_DIFFUSE, CameraConfig
from longhot_mjx.training.closeness_frames import SamplingConfig, frame_at

HOST_KEYS = ("depth", "odometry", "hand", "goal_state", "collided", "closeness", "executed", "done", "step")
#: Largest residual (colour units in [0, 1]) of a pixel counted for an object colour.
COLOUR_TOLERANCE = 0.02
#: Base colours of the colour classifier: the 10 objects (closeness output order), then the scene.
PALETTE = np.concatenate(
    [
        objects.TARGET_RGB,
        np.asarray(
            [
                objects.CONTAINER_RGB,
                objects.GOAL_RGB,
                objects.FLOOR_RGB,
                objects.CEILING_RGB,
                objects.WALL_RGB,
                objects.FURNITURE_RGB,
            ],
            np.float32,
        ),
    ]
).astype(np.float32)


@dataclasses.dataclass(frozen=True)
class StepSpec:
    """The static side of the batch step (hashable: one compiled program per spec and shapes).

    Attributes:
      env: the transport task (its ``render`` flag is ignored: the step renders).
      closeness: the F_O network's config, or None for the oracle closeness.
      oracle_sampling: the label definition of the oracle (``distance``, ``min_visible_pixels``).
      label_range: the oracle's label range (m): labels ``max(1 - d / label_range, 0)``.
      nav: the object-nav network, or None (no checkpoint).
      greedy_nav: take the object-nav policy's most likely action instead of sampling it.
      detections: compute the colour detections.
      exploration: the F_E network's config (HTP-CNN's exploration scores), or None (no scores).
      autoencoder: the F_A network's config (HTP-GCN's latents of each frame), or None (no latents).
    """

    env: EnvConfig
    closeness: ClosenessConfig | None = None
    oracle_sampling: SamplingConfig = SamplingConfig()
    label_range: float = 5.0
    nav: ActorCritic | None = None
    greedy_nav: bool = False
    detections: bool = False
    exploration: ExplorationConfig | None = None
    autoencoder: AutoencoderConfig | None = None

    @property
    def camera(self) -> CameraConfig:
        r = self.env.resolution
        return CameraConfig(height_px=r, width_px=r, max_depth=self.env.max_depth)

    def make_env(self, pool: EpisodePool) -> TransportEnv:
        """The transport env of the step over `pool` (rendering off: the step renders), host-side; the
        jitted functions take it as their `env` argument, so its pool is data (`env.base.PoolEnv`)."""
        return TransportEnv(pool, dataclasses.replace(self.env, render=False))


@struct.dataclass
class HTPBatch:
    """The device state of B worlds between steps.

    Attributes:
      state: the batched transport `State` (rendering off).
      rgb: uint8 (B, R, R, 3), depth: float32 (B, R, R): each world's current frame.
      nav_carry: float32 (B, hidden) the object-nav GRU state ((B, 1) zeros without the network).
      index: int32 (B,) each world's episode's evaluation index (keys its sampling).
    """

    state: State
    rgb: jax.Array
    depth: jax.Array
    nav_carry: jax.Array
    index: jax.Array


# -- perception (one world) ------------------------------------------------------------------------


def colour_classes(rgb: jax.Array, tolerance: float = COLOUR_TOLERANCE) -> jax.Array:
    """int32 (H, W): the `PALETTE` index each pixel of rgb uint8 (H, W, 3) matches, -1 for none."""
    p = rgb.astype(jnp.float32) / 255.0
    c = jnp.asarray(PALETTE)  # (14, 3)
    cc = jnp.sum(c * c, axis=-1)
    pc = p[..., 0:1] * c[:, 0] + p[..., 1:2] * c[:, 1] + p[..., 2:3] * c[:, 2]  # (H, W, 14)
    s = pc / cc  # the best shading factor of each colour
    # Squared residual of the best scaling: |p|^2 - (p.c)^2 / |c|^2.
    resid = jnp.maximum(jnp.sum(p * p, axis=-1, keepdims=True) - pc * s, 0.0)
    lo, hi = LIGHT_AMBIENT - 0.03, LIGHT_AMBIENT + LIGHT_DIFFUSE + 0.03
    resid = jnp.where((s >= lo) & (s <= hi), resid, jnp.inf)
    best = jnp.argmin(resid, axis=-1)
    return jnp.where(jnp.min(resid, axis=-1) <= tolerance**2, best, -1).astype(jnp.int32)


def colour_detections(rgb: jax.Array, depth: jax.Array, camera: CameraConfig) -> jax.Array:
    """float32 (10, 3) per object output: pixels of its colour nearer than the depth clip, their mean
    forward and rightward camera-frame offsets (m; 0 without pixels)."""
    cls = colour_classes(rgb)
    u = jnp.asarray(raycast.pixel_slopes(camera)[0])[None, :]  # (1, W) rightward slope per column
    near = depth < camera.max_depth
    hot = jax.nn.one_hot(jnp.where(near, cls, -1), NUM_OUTPUTS, dtype=jnp.float32)  # (H, W, 10); -1 -> 0
    n = jnp.sum(hot, axis=(0, 1))
    fwd = jnp.sum(hot * depth[..., None], axis=(0, 1))
    right = jnp.sum(hot * (u * depth)[..., None], axis=(0, 1))
    safe = jnp.maximum(n, 1.0)
    return jnp.stack([n, fwd / safe, right / safe], axis=-1)


def oracle_frame(
    pool: EpisodePool, world: WorldState, spec: StepSpec
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(rgb uint8 (R, R, 3), depth float32 (R, R), closeness labels float32 (10,)) of `world`'s view,
    through `training.closeness_frames.frame_at` on a one-episode pool with the world's object positions."""
    ep = world.episode
    one = jax.tree.map(lambda a: a[ep][None], pool)
    one = one.replace(targets=world.target_pos[None], container=world.container_pos[None])
    hidden = jnp.concatenate([world.target_status != IN_SCENE, world.container_held[None]])
    frame = frame_at(one, 0, world.pose, hidden, spec.camera, spec.oracle_sampling, spec.label_range)
    return frame.rgb, frame.depth[..., 0], frame.labels


def render_frame(pool: EpisodePool, world: WorldState, spec: StepSpec) -> tuple[jax.Array, jax.Array]:
    """(rgb uint8 (R, R, 3), depth float32 (R, R)) of `world`, as the transport env renders it."""
    rgb, depth, _ = raycast.render(render_scene(pool, world), world.pose, spec.camera)
    return rgb, depth


def _observe(spec: StepSpec, pool: EpisodePool, params: dict[str, Any], worlds: WorldState):
    """Frames, closeness and (optionally) colour detections of a batch of worlds."""
    if spec.closeness is None:
        rgb, depth, closeness = jax.vmap(lambda w: oracle_frame(pool, w, spec))(worlds)
    else:
        rgb, depth = jax.vmap(lambda w: render_frame(pool, w, spec))(worlds)
        closeness = predict(params["closeness"], rgb, depth, spec.closeness)
    out = {"closeness": closeness.astype(jnp.float32)}
    if spec.exploration is not None:
        out["exploration"] = predict_exploration(params["exploration"], rgb, depth, spec.exploration)
    if spec.autoencoder is not None:
        net = Autoencoder(spec.autoencoder)
        out["latent"] = net.apply(params["autoencoder"], rgb, method=Autoencoder.encode).astype(jnp.float32)
    if spec.detections:
        out["detections"] = jax.vmap(lambda r, d: colour_detections(r, d, spec.camera))(rgb, depth)
    return rgb, depth, out


def _outputs(state: State, depth: jax.Array, extra: dict[str, jax.Array], executed: jax.Array):
    w: WorldState = state.pipeline_state
    out = {
        "depth": depth,
        "odometry": state.obs["odometry"],
        "hand": state.obs["hand"],
        "goal_state": state.obs["goal_state"],
        "collided": w.collided,
        "executed": executed.astype(jnp.int32),
        "done": w.done,
        "step": w.step,
        "metrics": {k: state.metrics[k] for k in RECORD_KEYS},
    }
    out.update(extra)
    return out


# -- the batch step ------------------------------------------------------------------------------------


def _carry_size(spec: StepSpec) -> int:
    return spec.nav.config.hidden_size if spec.nav is not None else 1


def _init(spec: StepSpec, env: TransportEnv, params: dict[str, Any], episodes: jax.Array, index: jax.Array):
    pool = env.pool
    state = jax.vmap(env.reset_to)(episodes)
    rgb, depth, extra = _observe(spec, pool, params, state.pipeline_state)
    b = episodes.shape[0]
    carry = jnp.zeros((b, _carry_size(spec)), jnp.float32)
    batch = HTPBatch(state=state, rgb=rgb, depth=depth, nav_carry=carry, index=index.astype(jnp.int32))
    return batch, _outputs(state, depth, extra, jnp.full((b,), -1, jnp.int32))


def _nav_actions(spec: StepSpec, params, batch: HTPBatch, target, fresh, key) -> tuple[jax.Array, jax.Array]:
    """The object-nav network's actions int32 (B,) for one-hot `target` slots (B,), and its next carry."""
    assert spec.nav is not None
    prev = batch.state.obs["prev_action"]
    prev = jnp.where(fresh | (prev < 0) | (prev >= NUM_NAV_ACTIONS), -1, prev)
    obs = {
        "rgb": batch.rgb,
        "depth": batch.depth[..., None],
        "target": jax.nn.one_hot(jnp.clip(target, 0, NUM_TARGET_SLOTS - 1), NUM_TARGET_SLOTS),
        "prev_action": prev.astype(jnp.int32),
    }
    carry, logits, _ = spec.nav.apply(
        params["nav"], batch.nav_carry, jax.tree.map(lambda x: x[None], obs), fresh[None]
    )
    logits = logits[0]
    if spec.greedy_nav:
        return jnp.argmax(logits, axis=-1).astype(jnp.int32), carry
    steps = batch.state.pipeline_state.step
    keys = jax.vmap(lambda i, t: jax.random.fold_in(jax.random.fold_in(key, i), t))(batch.index, steps)
    return jax.vmap(jax.random.categorical)(keys, logits).astype(jnp.int32), carry


def _where_worlds(mask: jax.Array, new: Any, old: Any) -> Any:
    """Per world (leading axis), `new`'s leaves where bool (B,) `mask`, else `old`'s."""
    return jax.tree.map(
        lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - 1)), a, b), new, old
    )


def _step(
    spec: StepSpec,
    env: TransportEnv,
    params: dict[str, Any],
    batch: HTPBatch,
    actions: jax.Array,
    nav_target: jax.Array,
    nav_reset: jax.Array,
    reset: jax.Array,
    reset_episode: jax.Array,
    reset_index: jax.Array,
    key: jax.Array,
    active: jax.Array | None = None,
):
    pool = env.pool
    actions = jnp.asarray(actions, jnp.int32)
    active = jnp.ones(actions.shape, bool) if active is None else jnp.asarray(active, bool) | reset
    delegate = (actions == DELEGATE) & active
    carry = batch.nav_carry
    if spec.nav is not None:

        def with_nav(actions: jax.Array, carry: jax.Array) -> tuple[jax.Array, jax.Array]:
            nav, new_carry = _nav_actions(spec, params, batch, nav_target, nav_reset, key)
            return jnp.where(delegate, nav, actions), jnp.where(delegate[:, None], new_carry, carry)

        actions, carry = jax.lax.cond(jnp.any(delegate), with_nav, lambda a, c: (a, c), actions, carry)
    # A world left out of this call keeps its state (it waits for its agent's decision).
    stepped = _where_worlds(active, jax.vmap(env.step)(batch.state, actions), batch.state)

    def restart(stepped: State) -> State:
        return _where_worlds(reset, jax.vmap(env.reset_to)(reset_episode), stepped)

    state = jax.lax.cond(jnp.any(reset), restart, lambda s: s, stepped)
    carry = jnp.where(reset[:, None], 0.0, carry)
    index = jnp.where(reset, reset_index, batch.index).astype(jnp.int32)
    rgb, depth, extra = _observe(spec, pool, params, state.pipeline_state)
    executed = jnp.where(reset | ~active, -1, actions)
    new = HTPBatch(state=state, rgb=rgb, depth=depth, nav_carry=carry, index=index)
    return new, _outputs(state, depth, extra, executed)


#: Rows of the int32 (7, B) ``controls`` of `step_controls`, in order.
CONTROL_ROWS = ("actions", "nav_target", "nav_reset", "reset", "reset_episode", "reset_index", "active")


_FLAG_ROWS = ("nav_reset", "reset", "active")


def _step_controls(spec, env, params, batch, controls: jax.Array, key: jax.Array):
    c = {
        name: (row != 0 if name in _FLAG_ROWS else row)
        for name, row in zip(CONTROL_ROWS, controls, strict=True)
    }
    return _step(spec, env, params, batch, key=key, **c)


#: ``(spec, env, params, episodes int32 (B,), index int32 (B,)) -> (HTPBatch, outputs)``: start B worlds
#: (``env = spec.make_env(pool)``).
init_batch = jax.jit(_init, static_argnames="spec")
#: ``(spec, env, params, batch, actions (B,), nav_target (B,), nav_reset (B,), reset (B,),
#: reset_episode (B,), reset_index (B,), key[, active (B,)]) -> (HTPBatch, outputs)``: one step of B worlds;
#: with ``active``, only those worlds (and the ones reset) step, the others keep their state and report
#: ``executed`` -1.
step_batch = jax.jit(_step, static_argnames="spec")
#: ``(spec, env, params, batch, controls int32 (7, B), key) -> (HTPBatch, outputs)``: `step_batch` with its
#: seven per-world inputs packed as the rows `CONTROL_ROWS` (one host-to-device copy per call).
step_controls = jax.jit(_step_controls, static_argnames="spec")


__all__ = [
    "COLOUR_TOLERANCE",
    "CONTROL_ROWS",
    "HOST_KEYS",
    "PALETTE",
    "HTPBatch",
    "StepSpec",
    "colour_classes",
    "colour_detections",
    "init_batch",
    "oracle_frame",
    "render_frame",
    "step_batch",
    "step_controls",
]
