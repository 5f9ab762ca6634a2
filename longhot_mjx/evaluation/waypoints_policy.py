"""OracleMap-Waypoints as a batched policy of `longhot evaluate`: decisions and the path follower, one
transport step at a time (jittable).

The evaluation steps the transport env one action at a time, while the agent was trained on the decision
env (`env.waypoints.WaypointsEnv`), whose one step is a whole decision. The policy's carry therefore holds
the network's GRU state, the previous decision and each world's `env.waypoint_plan.Controller`; at a step
where a decision is due (the episode's first step, the previous decision's PICKUP / DROP taken, or its t_k
steps done) the network picks a decision from the current observation (the oracle map, O_h, O_g and the
previous decision) and the controller plans it; every step the controller gives the transport action.
`controller_step` and the decision env share `plan_action`, so the two take the same actions (tested).

The decision settings (t_k, bin range, arrival distance, the planner's crop) are the checkpoint's, the
motion those of the evaluated env.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import State

from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.env.waypoint_plan import Controller, Plan, controller_step, make_plan
from longhot_mjx.env.waypoints import NUM_BINS, WaypointsConfig
from longhot_mjx.errors import CheckpointError
from longhot_mjx.evaluation.methods import Policy, checkpoint_env_settings

KIND = "oraclemap_waypoints"
#: The trained agent's config, whose decision settings the scripted decision policy uses.
WAYPOINTS_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "train" / "oraclemap_waypoints.yaml"


def idle_controller(batch: int, cells: int) -> Controller:
    """Controllers of `batch` worlds with a decision due (their plans are placeholders until then)."""
    plan = Plan(
        target=jnp.zeros((batch, 2), jnp.float32),
        act=jnp.zeros((batch,), jnp.int32),
        field=jnp.zeros((batch, cells, cells), jnp.float32),
        corner=jnp.zeros((batch, 2), jnp.float32),
    )
    return Controller(plan=plan, steps=jnp.zeros((batch,), jnp.int32), due=jnp.ones((batch,), bool))


def waypoints_step(
    pool: EpisodePool,
    config: EnvConfig,
    settings: WaypointsConfig,
    state: State,
    ctrl: Controller,
    decisions: jnp.ndarray,
) -> tuple[jnp.ndarray, Controller, jnp.ndarray]:
    """(transport actions int32 (B,), controllers, due bool (B,)) of one step of B worlds: where a decision
    is due, `decisions` (B,) is planned first; then every controller steps (`controller_step`)."""
    world = state.pipeline_state
    due = ctrl.due | (world.step == 0)
    plans = jax.vmap(
        lambda w, d: make_plan(
            pool, w, d, NUM_BINS, settings.bin_range, settings.field_cells, settings.field_iterations
        )
    )(world, decisions)
    fresh = Controller(plan=plans, steps=jnp.zeros_like(ctrl.steps), due=jnp.zeros_like(ctrl.due))
    ctrl = jax.tree.map(lambda a, b: jnp.where(_rows(due, a), a, b), fresh, ctrl)
    actions, ctrl = jax.vmap(
        lambda w, c: controller_step(pool, w, c, config, settings.arrive_distance, settings.decision_steps)
    )(world, ctrl)
    return actions, ctrl, due


def waypoints_policy(pool: EpisodePool, config: EnvConfig, checkpoint: str | None = None) -> Policy:
    """The trained OracleMap-Waypoints agent of a checkpoint folder, as a per-step `Policy`."""
    from longhot_mjx.training.checkpoint import load_policy
    from longhot_mjx.training.run import latest_checkpoint

    if checkpoint is None:
        raise CheckpointError("method 'oraclemap-waypoints' needs a checkpoint folder (--checkpoint PATH)")
    checkpoint = str(latest_checkpoint(checkpoint))
    loaded = load_policy(checkpoint, KIND)
    trained = loaded.info.env_config
    if trained.num_objects != pool.num_objects:
        raise CheckpointError(
            f"{checkpoint}: the agent was trained with K={trained.num_objects} targets, "
            f"the episodes have K={pool.num_objects}"
        )
    run_config = dataclasses.replace(config, **checkpoint_env_settings(trained))

    def init(batch: int) -> dict[str, Any]:
        return {
            "net": loaded.initial_carry(batch),
            "prev": jnp.full((batch,), -1, jnp.int32),
            "ctrl": idle_controller(batch, trained.field_cells),
        }

    def act(
        pool: EpisodePool, state: State, carry: dict[str, Any], key: jax.Array
    ) -> tuple[jnp.ndarray, dict[str, Any]]:
        world = state.pipeline_state
        starts = world.step == 0
        prev = jnp.where(starts, -1, carry["prev"])
        decisions, net = loaded.act(carry["net"], dict(state.obs, prev_action=prev), starts, key)
        actions, ctrl, due = waypoints_step(pool, run_config, trained, state, carry["ctrl"], decisions)

        net = jax.tree.map(lambda a, b: jnp.where(_rows(due, a), a, b), net, carry["net"])
        return actions, {"net": net, "prev": jnp.where(due, decisions, prev), "ctrl": ctrl}

    return Policy(
        name="oraclemap-waypoints",
        init=init,
        act=act,
        env_overrides=checkpoint_env_settings(trained),
        checkpoint=checkpoint,
    )


def scripted_waypoints_policy(pool: EpisodePool, config: EnvConfig, checkpoint: str | None = None) -> Policy:
    """The privileged scripted decision policy (`agents.scripted.scripted_decision`) through the same
    decisions, planner and follower as the trained agent, with the decision settings of
    ``configs/train/oraclemap_waypoints.yaml``: what the decision interface allows."""
    from longhot_mjx.agents.scripted import scripted_decision
    from longhot_mjx.training.ppo import load_task_config, load_train_config

    if checkpoint is not None:
        raise CheckpointError("method 'scripted-waypoints' takes no checkpoint")
    settings = load_task_config(load_train_config(WAYPOINTS_CONFIG))

    def init(batch: int) -> dict[str, Any]:
        return {"ctrl": idle_controller(batch, settings.field_cells)}

    def act(
        pool: EpisodePool, state: State, carry: dict[str, Any], key: jax.Array
    ) -> tuple[jnp.ndarray, dict[str, Any]]:
        decisions = jax.vmap(lambda w: scripted_decision(pool, w, NUM_BINS, settings.bin_range))(
            state.pipeline_state
        )
        actions, ctrl, _ = waypoints_step(pool, config, settings, state, carry["ctrl"], decisions)
        return actions, {"ctrl": ctrl}

    return Policy(name="scripted-waypoints", init=init, act=act)


def _rows(mask: jnp.ndarray, like: jnp.ndarray) -> jnp.ndarray:
    """bool (B,) `mask` shaped to broadcast over `like` (B, ...)."""
    return jnp.reshape(mask, mask.shape + (1,) * (like.ndim - 1))


__all__ = ["idle_controller", "scripted_waypoints_policy", "waypoints_policy", "waypoints_step"]
