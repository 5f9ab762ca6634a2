"""GAE and the clipped PPO loss on hand-computed inputs and against a plain-NumPy reference."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.training.losses import categorical_entropy, categorical_log_prob, gae, ppo_loss


def test_gae_by_hand():
    # gamma 0.9, lambda 0.8; step 1 ends an episode: step 0 does not see past it, step 1 gets no bootstrap.
    r = jnp.array([[1.0], [0.0], [2.0]])
    v = jnp.array([[0.5], [0.2], [0.1]])
    d = jnp.array([[0.0], [1.0], [0.0]])
    adv, ret = gae(r, v, d, jnp.array([0.4]), 0.9, 0.8)
    # A2 = 2 + 0.9*0.4 - 0.1 = 2.26; A1 = 0 - 0.2; A0 = (1 + 0.9*0.2 - 0.5) + 0.72*(-0.2) = 0.536
    np.testing.assert_allclose(adv[:, 0], [0.536, -0.2, 2.26], atol=1e-6)
    np.testing.assert_allclose(ret[:, 0], [1.036, 0.0, 2.36], atol=1e-6)


def numpy_gae(r, v, d, last, gamma, lam):
    t_len = r.shape[0]
    adv = np.zeros_like(r)
    nxt_adv = np.zeros_like(last)
    for t in reversed(range(t_len)):
        nxt_v = last if t == t_len - 1 else v[t + 1]
        delta = r[t] + gamma * nxt_v * (1 - d[t]) - v[t]
        nxt_adv = delta + gamma * lam * (1 - d[t]) * nxt_adv
        adv[t] = nxt_adv
    return adv, adv + v


def test_gae_matches_numpy_reference():
    rng = np.random.default_rng(0)
    r, v = rng.normal(size=(2, 9, 4)).astype(np.float32)
    d = (rng.random((9, 4)) < 0.25).astype(np.float32)
    last = rng.normal(size=4).astype(np.float32)
    adv, ret = jax.jit(gae, static_argnums=(4, 5))(r, v, d, last, 0.99, 0.95)
    ea, er = numpy_gae(r, v, d, last, 0.99, 0.95)
    np.testing.assert_allclose(adv, ea, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, er, rtol=1e-5, atol=1e-5)


def test_ppo_loss_by_hand():
    logits = jnp.zeros((2, 2))  # pi = (0.5, 0.5)
    actions = jnp.array([0, 1])
    old_lp = jnp.log(jnp.array([0.25, 1.0]))  # ratios 2.0 and 0.5
    adv = jnp.array([1.0, -1.0])
    values, old_values, returns = jnp.array([1.0, 0.0]), jnp.array([0.5, 0.0]), jnp.array([2.0, 0.3])
    total, aux = ppo_loss(
        logits, values, actions, old_lp, old_values, adv, returns, 0.2, 0.5, 0.01, True, False
    )
    # policy: -(min(2, 1.2) * 1 + min(-0.5, -0.8)) / 2 = -0.2
    np.testing.assert_allclose(aux["policy_loss"], -0.2, atol=1e-6)
    # value: clipped prediction 0.7 -> max(1, 1.69) = 1.69; second sample 0.09; 0.5 * mean = 0.445
    np.testing.assert_allclose(aux["value_loss"], 0.445, atol=1e-6)
    np.testing.assert_allclose(aux["entropy"], np.log(2), atol=1e-6)
    np.testing.assert_allclose(total, -0.2 + 0.5 * 0.445 - 0.01 * np.log(2), atol=1e-6)
    np.testing.assert_allclose(aux["clip_frac"], 1.0)
    np.testing.assert_allclose(aux["approx_kl"], ((1 - np.log(2)) + (-0.5 + np.log(2))) / 2, atol=1e-6)
    _, unclipped = ppo_loss(
        logits, values, actions, old_lp, old_values, adv, returns, 0.2, 0.5, 0.01, False, False
    )
    np.testing.assert_allclose(unclipped["value_loss"], 0.5 * (1.0 + 0.09) / 2, atol=1e-6)
    # The clipped samples carry no policy gradient.
    g = jax.grad(
        lambda lg: ppo_loss(
            lg, values, actions, old_lp, old_values, adv, returns, 0.2, 0.5, 0.0, True, False
        )[1]["policy_loss"]
    )(logits)
    np.testing.assert_allclose(g, 0.0, atol=1e-7)


def test_ppo_loss_matches_numpy_reference_with_normalised_advantages():
    rng = np.random.default_rng(1)
    n, a = 32, 5
    logits = rng.normal(size=(n, a)).astype(np.float32)
    actions = rng.integers(0, a, n)
    old_lp = np.log(rng.dirichlet(np.ones(a), n)[np.arange(n), actions]).astype(np.float32)
    adv, values, old_values, returns = rng.normal(size=(4, n)).astype(np.float32)
    total, aux = ppo_loss(logits, values, actions, old_lp, old_values, adv, returns, 0.2, 0.5, 0.01)
    lp = logits - np.log(np.exp(logits).sum(-1, keepdims=True))
    ratio = np.exp(lp[np.arange(n), actions] - old_lp)
    nadv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pol = -np.mean(np.minimum(ratio * nadv, np.clip(ratio, 0.8, 1.2) * nadv))
    vc = old_values + np.clip(values - old_values, -0.2, 0.2)
    val = 0.5 * np.mean(np.maximum((values - returns) ** 2, (vc - returns) ** 2))
    ent = np.mean(-(np.exp(lp) * lp).sum(-1))
    np.testing.assert_allclose(aux["policy_loss"], pol, rtol=1e-5)
    np.testing.assert_allclose(aux["value_loss"], val, rtol=1e-5)
    np.testing.assert_allclose(total, pol + 0.5 * val - 0.01 * ent, rtol=1e-5)
    np.testing.assert_allclose(categorical_entropy(logits).mean(), ent, rtol=1e-5)
    np.testing.assert_allclose(categorical_log_prob(logits, actions), lp[np.arange(n), actions], rtol=1e-5)
