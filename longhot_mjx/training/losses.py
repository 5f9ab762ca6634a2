"""PPO's pieces: generalised advantage estimation and the clipped surrogate loss (jittable).

Arrays are time-major: (T, B). ``dones[t]`` is 1 where step t ended an episode (its reward is the episode's
last); with auto-reset the value after that step belongs to the next episode and is cut off.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(
    rewards: jnp.ndarray,
    values: jnp.ndarray,
    dones: jnp.ndarray,
    last_value: jnp.ndarray,
    gamma: float,
    lam: float,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Advantages and returns (both float32 (T, B)).

    Args:
      rewards, values, dones: float32 (T, B): reward of step t, value of the observation before step t,
        1 where step t ended its episode.
      last_value: float32 (B,) value of the observation after the last step.
    """
    not_done = 1.0 - dones.astype(jnp.float32)
    next_values = jnp.concatenate([values[1:], last_value[None]], axis=0)
    deltas = rewards + gamma * next_values * not_done - values

    def back(adv, x):
        delta, nd = x
        adv = delta + gamma * lam * nd * adv
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(last_value), (deltas, not_done), reverse=True)
    return adv, adv + values


def categorical_log_prob(logits: jnp.ndarray, actions: jnp.ndarray) -> jnp.ndarray:
    """log pi(action) for logits (..., A) and int actions (...)."""
    logp = jax.nn.log_softmax(logits, axis=-1)
    return jnp.take_along_axis(logp, actions[..., None].astype(jnp.int32), axis=-1)[..., 0]


def categorical_entropy(logits: jnp.ndarray) -> jnp.ndarray:
    """Entropy of the categorical distributions of logits (..., A)."""
    logp = jax.nn.log_softmax(logits, axis=-1)
    return -jnp.sum(jnp.exp(logp) * logp, axis=-1)


def ppo_loss(
    logits: jnp.ndarray,
    values: jnp.ndarray,
    actions: jnp.ndarray,
    old_log_probs: jnp.ndarray,
    old_values: jnp.ndarray,
    advantages: jnp.ndarray,
    returns: jnp.ndarray,
    clip_eps: float,
    vf_coef: float,
    ent_coef: float,
    clip_value: bool = True,
    normalize_advantages: bool = True,
) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
    """Clipped PPO objective to minimise: policy + vf_coef * value - ent_coef * entropy.

    Args:
      logits: float32 (..., A) of the current policy; values: float32 (...) current values.
      actions: int32 (...); old_log_probs, old_values: float32 (...) from the rollout.
      advantages, returns: float32 (...) from `gae`.
    Returns:
      the scalar loss and its parts (policy, value, entropy, approx_kl, clip_frac).
    """
    log_probs = categorical_log_prob(logits, actions)
    if normalize_advantages:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    log_ratio = log_probs - old_log_probs
    ratio = jnp.exp(log_ratio)
    surrogate = jnp.minimum(ratio * advantages, jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * advantages)
    policy_loss = -surrogate.mean()
    if clip_value:
        clipped = old_values + jnp.clip(values - old_values, -clip_eps, clip_eps)
        value_loss = 0.5 * jnp.maximum((values - returns) ** 2, (clipped - returns) ** 2).mean()
    else:
        value_loss = 0.5 * ((values - returns) ** 2).mean()
    entropy = categorical_entropy(logits).mean()
    total = policy_loss + vf_coef * value_loss - ent_coef * entropy
    aux = {
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": entropy,
        "approx_kl": ((ratio - 1.0) - log_ratio).mean(),
        "clip_frac": (jnp.abs(ratio - 1.0) > clip_eps).astype(jnp.float32).mean(),
    }
    return total, aux
