"""The transport rules of Long-HOT (docs/task.md §3–4), written once, in JAX.

Motion, pickup, drop and termination are pure functions of a `WorldState`; the training environment, the
host environment used by HTP, the scripted agent and the tests all go through them.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from longhot_mjx.env.config import DROP, FORWARD, PICKUP, TURN_LEFT, TURN_RIGHT, EnvConfig

#: Target status values.
IN_SCENE, HELD, DELIVERED = 0, 1, 2


@struct.dataclass
class WorldState:
    """The task state of one world.

    Attributes:
      episode: int32 () index into the episode pool.
      pose: float32 (3,) x, y (m) and yaw (rad, in [-pi, pi)).
      target_pos: float32 (K, 2) where each target stands while in the scene.
      target_status: int32 (K,) `IN_SCENE`, `HELD` or `DELIVERED`.
      target_moved: bool (K,) the target was dropped away from its initial position.
      container_pos: float32 (2,) where the container stands while in the scene.
      container_held: bool ().
      picked_ever: bool (K,) picked at least once.
      step: int32 () steps taken.
      path_length: float32 () metres actually moved (G_pl).
      prev_action: int32 () the last action (-1 before the first).
      collided: bool () the last FORWARD was blocked.
      done: bool () the episode has ended.
    """

    episode: jnp.ndarray
    pose: jnp.ndarray
    target_pos: jnp.ndarray
    target_status: jnp.ndarray
    target_moved: jnp.ndarray
    container_pos: jnp.ndarray
    container_held: jnp.ndarray
    picked_ever: jnp.ndarray
    step: jnp.ndarray
    path_length: jnp.ndarray
    prev_action: jnp.ndarray
    collided: jnp.ndarray
    done: jnp.ndarray

    @property
    def num_held(self) -> jnp.ndarray:
        """int32 (): targets in hand."""
        return jnp.sum(self.target_status == HELD).astype(jnp.int32)

    @property
    def hand_state(self) -> jnp.ndarray:
        """float32 (K + 1,): O_h, the held targets then the container."""
        return jnp.concatenate([(self.target_status == HELD), self.container_held[None]]).astype(jnp.float32)

    @property
    def goal_state(self) -> jnp.ndarray:
        """float32 (K,): O_g, the delivered targets."""
        return (self.target_status == DELIVERED).astype(jnp.float32)


def initial_world(
    episode: jnp.ndarray, start_pose: jnp.ndarray, targets: jnp.ndarray, container: jnp.ndarray
) -> WorldState:
    """The state at the start of an episode."""
    k = targets.shape[0]
    return WorldState(
        episode=jnp.asarray(episode, jnp.int32),
        pose=jnp.asarray(start_pose, jnp.float32).at[2].set(wrap_angle(start_pose[2])),
        target_pos=jnp.asarray(targets, jnp.float32),
        target_status=jnp.zeros(k, jnp.int32),
        target_moved=jnp.zeros(k, bool),
        container_pos=jnp.asarray(container, jnp.float32),
        container_held=jnp.zeros((), bool),
        picked_ever=jnp.zeros(k, bool),
        step=jnp.zeros((), jnp.int32),
        path_length=jnp.zeros((), jnp.float32),
        prev_action=jnp.full((), -1, jnp.int32),
        collided=jnp.zeros((), bool),
        done=jnp.zeros((), bool),
    )


def wrap_angle(a: jnp.ndarray) -> jnp.ndarray:
    """Angle in [-pi, pi)."""
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


@struct.dataclass
class StepEvents:
    """What one step did (inputs of the rewards and the metrics).

    Attributes:
      moved: float32 () metres moved.
      collided: bool () a FORWARD was blocked.
      picked_target: bool (K,) the target picked by this step, if any.
      picked_container: bool ().
      first_pick: bool (K,) a target picked for the first time.
      delivered: bool (K,) targets delivered by this step.
      nothing_in_range: bool () a PICKUP found nothing pickable within R.
      futile_pick_drop: bool () a PICKUP that picked nothing (nothing within R, or a forbidden candidate)
        or a DROP with empty hands: the action changed nothing (the r_fpd reward term).
    """

    moved: jnp.ndarray
    collided: jnp.ndarray
    picked_target: jnp.ndarray
    picked_container: jnp.ndarray
    first_pick: jnp.ndarray
    delivered: jnp.ndarray
    nothing_in_range: jnp.ndarray
    futile_pick_drop: jnp.ndarray


def apply_action(
    world: WorldState,
    action: jnp.ndarray,
    goal: jnp.ndarray,
    collides: Callable[[jnp.ndarray], jnp.ndarray],
    config: EnvConfig,
) -> tuple[WorldState, StepEvents]:
    """One action's effect on the world (no termination bookkeeping; see `advance`).

    Args:
      world: the state before the action.
      action: int32 () in 0..4.
      goal: float32 (2,) the goal's position.
      collides: maps a candidate position float32 (2,) to bool (): the agent disc would touch an obstacle.
      config: the task constants.
    """
    k = world.target_status.shape[0]
    x, y, yaw = world.pose[0], world.pose[1], world.pose[2]

    # Motion: FORWARD moves unless blocked (no sliding); turns change yaw by +-turn_degrees.
    step_xy = jnp.stack([x, y]) + config.forward_step * jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
    is_fwd = action == FORWARD
    blocked = is_fwd & collides(step_xy)
    moves = is_fwd & ~blocked
    new_xy = jnp.where(moves, step_xy, jnp.stack([x, y]))
    turn = jnp.deg2rad(config.turn_degrees)
    dyaw = jnp.where(action == TURN_LEFT, turn, jnp.where(action == TURN_RIGHT, -turn, 0.0))
    pose = jnp.concatenate([new_xy, wrap_angle(yaw + dyaw)[None]])

    # PICKUP: the closest pickable object within R is the candidate; a forbidden candidate is a no-op.
    agent_xy = new_xy
    tgt_d = jnp.linalg.norm(world.target_pos - agent_xy, axis=-1)
    tgt_d = jnp.where(world.target_status == IN_SCENE, tgt_d, jnp.inf)
    con_d = jnp.where(world.container_held, jnp.inf, jnp.linalg.norm(world.container_pos - agent_xy))
    best_t = jnp.argmin(tgt_d)
    best_t_d = tgt_d[best_t]
    in_range = jnp.minimum(best_t_d, con_d) <= config.pickup_radius
    cand_is_container = con_d < best_t_d
    is_pick = action == PICKUP
    may_take_target = world.container_held | (world.num_held < config.hand_capacity)
    hands_empty = (world.num_held == 0) & ~world.container_held
    take_container = is_pick & in_range & cand_is_container & hands_empty
    take_target = is_pick & in_range & ~cand_is_container & may_take_target
    picked_target = take_target & (jnp.arange(k) == best_t)
    status = jnp.where(picked_target, HELD, world.target_status)
    container_held = world.container_held | take_container
    first_pick = picked_target & ~world.picked_ever

    # DROP: everything in hand; held targets are delivered if the goal is within R, else put back here.
    is_drop = action == DROP
    drop_empty = is_drop & (world.num_held == 0) & ~world.container_held
    at_goal = jnp.linalg.norm(goal - agent_xy) <= config.pickup_radius
    held = status == HELD
    delivered = is_drop & at_goal & held
    put_back = is_drop & ~at_goal & held
    status = jnp.where(delivered, DELIVERED, jnp.where(put_back, IN_SCENE, status))
    target_pos = jnp.where(put_back[:, None], agent_xy[None, :], world.target_pos)
    drop_container = is_drop & container_held
    container_pos = jnp.where(drop_container, agent_xy, world.container_pos)
    container_held = container_held & ~drop_container

    new = world.replace(
        pose=pose,
        target_pos=target_pos,
        target_status=status,
        target_moved=world.target_moved | put_back,
        container_pos=container_pos,
        container_held=container_held,
        picked_ever=world.picked_ever | picked_target,
        path_length=world.path_length + jnp.where(moves, config.forward_step, 0.0),
        prev_action=jnp.asarray(action, jnp.int32),
        collided=blocked,
    )
    events = StepEvents(
        moved=jnp.where(moves, config.forward_step, 0.0).astype(jnp.float32),
        collided=blocked,
        picked_target=picked_target,
        picked_container=take_container,
        first_pick=first_pick,
        delivered=delivered,
        nothing_in_range=is_pick & ~in_range,
        futile_pick_drop=(is_pick & ~take_target & ~take_container) | drop_empty,
    )
    return new, events


def advance(world: WorldState, events: StepEvents, config: EnvConfig) -> WorldState:
    """Count the step and decide termination: all delivered, T steps, or (option) a PICKUP out of range."""
    step = world.step + 1
    all_delivered = jnp.all(world.target_status == DELIVERED)
    early = config.early_termination & events.nothing_in_range
    done = world.done | all_delivered | (step >= config.max_steps) | early
    return world.replace(step=step, done=done)


def step_world(
    world: WorldState,
    action: jnp.ndarray,
    goal: jnp.ndarray,
    collides: Callable[[jnp.ndarray], jnp.ndarray],
    config: EnvConfig,
) -> tuple[WorldState, StepEvents]:
    """`apply_action` then `advance`; a world already done is left unchanged (events all false)."""
    new, events = apply_action(world, action, goal, collides, config)
    new = advance(new, events, config)
    frozen = world.done
    new = jax.tree.map(lambda a, b: jnp.where(frozen, a, b), world, new)
    events = jax.tree.map(lambda e: jnp.where(frozen, jnp.zeros_like(e), e), events)
    return new, events


def is_valid_action(action: jnp.ndarray) -> jnp.ndarray:
    """bool: action in the action set 0..4."""
    return (action >= FORWARD) & (action <= DROP)


__all__ = [
    "DELIVERED",
    "HELD",
    "IN_SCENE",
    "PICKUP",
    "StepEvents",
    "WorldState",
    "advance",
    "apply_action",
    "initial_world",
    "is_valid_action",
    "step_world",
    "wrap_angle",
]
