"""PPO's minibatches and their gradients (jittable): which worlds go to which minibatch, and the loss's
value and gradient on one minibatch, optionally summed over slices of its worlds.

Minibatches are of whole worlds (every step of the rollout of each chosen world) so that a recurrent
network's carry at the rollout's start is all a minibatch needs. The B = G x M worlds form G groups of
M = num_minibatches consecutive indices (`world_groups`), and each group sends one member to each
minibatch (`select_minibatch`): with the worlds laid out over devices in whole groups, no world's data
leaves its device.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from longhot_mjx.training.losses import ppo_loss


def world_groups(key: jax.Array, num_envs: int, num_minibatches: int) -> jnp.ndarray:
    """int32 (num_envs // num_minibatches, num_minibatches): entry [g, j] is the member of world group g
    (worlds g*M .. g*M+M-1, M = num_minibatches) that goes to minibatch j; each row a random permutation."""
    u = jax.random.uniform(key, (num_envs // num_minibatches, num_minibatches))
    return jnp.argsort(u, axis=1).astype(jnp.int32)


def select_minibatch(x: jnp.ndarray, members: jnp.ndarray, axis: int) -> jnp.ndarray:
    """Worlds `g*M + members[g]` of `x` along `axis` (B = G*M there): shape with B replaced by G."""
    g = members.shape[0]
    xr = x.reshape(x.shape[:axis] + (g, x.shape[axis] // g) + x.shape[axis + 1 :])
    return jax.vmap(lambda xg, i: jnp.take(xg, i, axis=axis), in_axes=(axis, 0), out_axes=axis)(xr, members)


def minibatch_grad_fn(
    apply: Callable[..., Any],
    *,
    vf_coef: float,
    ent_coef: float,
    clip_value: bool,
    normalize_advantages: bool,
    grad_microbatches: int = 1,
) -> Callable[..., Any]:
    """``grad_fn(params, carry0, batch, adv, ret, clip_eps) -> ((loss, aux), grads)`` of PPO's loss.

    `apply(params, carry0, obs, resets) -> (carry, logits, values)` is the network; `batch` a rollout
    `Transition` of the minibatch's G worlds (time on axis 0, worlds on axis 1; carry0 has the worlds on
    axis 0), `adv` and `ret` float32 (T, G). With `grad_microbatches` k > 1 the value and gradient are the
    mean over k slices of worlds c, c + k, c + 2k, ... (`lax.scan`: 1/k of the activation memory), the
    advantages normalised over the whole minibatch first, so the update is the same.
    """
    k_micro = grad_microbatches

    def loss_fn(params, carry0, batch, adv, ret, clip_eps):
        _, logits, values = apply(params, carry0, batch.obs, batch.resets)
        return ppo_loss(
            logits,
            values,
            batch.action,
            batch.log_prob,
            batch.value,
            adv,
            ret,
            clip_eps,
            vf_coef,
            ent_coef,
            clip_value,
            normalize_advantages and k_micro == 1,
        )

    value_and_grad = jax.value_and_grad(loss_fn, has_aux=True)

    def grad_fn(params, carry0, batch, adv, ret, clip_eps):
        if k_micro == 1:
            return value_and_grad(params, carry0, batch, adv, ret, clip_eps)
        if normalize_advantages:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)

        def part(x: jnp.ndarray, c: jnp.ndarray, axis: int) -> jnp.ndarray:
            g = x.shape[axis]
            x = x.reshape(x.shape[:axis] + (g // k_micro, k_micro) + x.shape[axis + 1 :])
            return jnp.take(x, c, axis=axis + 1)

        def micro(total, c):
            out = value_and_grad(
                params,
                jax.tree.map(lambda x: part(x, c, 0), carry0),
                jax.tree.map(lambda x: part(x, c, 1), batch),
                part(adv, c, 1),
                part(ret, c, 1),
                clip_eps,
            )
            return jax.tree.map(jnp.add, total, out), None

        zero = jax.tree.map(
            lambda x: jnp.zeros(x.shape, x.dtype),
            jax.eval_shape(
                value_and_grad,
                params,
                jax.tree.map(lambda x: part(x, 0, 0), carry0),
                jax.tree.map(lambda x: part(x, 0, 1), batch),
                part(adv, 0, 1),
                part(ret, 0, 1),
                clip_eps,
            ),
        )
        total, _ = jax.lax.scan(micro, zero, jnp.arange(k_micro))
        return jax.tree.map(lambda x: x / k_micro, total)

    return grad_fn


__all__ = ["minibatch_grad_fn", "select_minibatch", "world_groups"]
