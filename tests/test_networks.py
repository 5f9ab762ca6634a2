"""The flat agents' networks: shapes, carry resets, parameter counts, jit."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from longhot_mjx.agents.networks import (
    NetworkConfig,
    check_env_for_kind,
    count_params,
    dummy_obs,
    init_params,
    initial_carry,
    make_network,
    random_params,
)
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.objectnav import NUM_TARGET_SLOTS, ObjectNavConfig
from longhot_mjx.errors import ConfigError

SMALL = NetworkConfig(hidden_size=16, visual_features=24, map_features=20)


def random_obs(kind: str, env: EnvConfig, t: int, b: int, seed: int = 0) -> dict[str, jnp.ndarray]:
    """Random observations (T, B, ...) of the shapes and dtypes the transport env gives agent `kind`."""
    rng = np.random.default_rng(seed)
    r, k, s = env.resolution, env.num_objects, env.map_size
    obs = {
        "rgb": rng.integers(0, 256, (t, b, r, r, 3)).astype(np.uint8),
        "depth": rng.uniform(0.0, 5.0, (t, b, r, r, 1)).astype(np.float32),
        "hand": (rng.random((t, b, k + 1)) < 0.5).astype(np.float32),
        "goal_state": (rng.random((t, b, k)) < 0.5).astype(np.float32),
        "prev_action": rng.integers(-1, 5, (t, b)).astype(np.int32),
    }
    if kind != "nomap":
        maps = [rng.integers(0, 3, (t, b, s, s, 1))]
        if kind == "oraclemap_occ_obj":
            maps.append(rng.integers(0, 11, (t, b, s, s, 1)))
        obs["map"] = np.concatenate(maps, axis=-1).astype(np.uint8)
    return {key: jnp.asarray(v) for key, v in obs.items()}


@pytest.mark.parametrize("kind", ["nomap", "oraclemap_occ", "oraclemap_occ_obj"])
def test_output_shapes_and_jit(kind):
    env = EnvConfig(num_objects=3, resolution=40, map_size=24)
    if kind == "nomap":  # one real init; the others get noise of the same shapes (init is slow to compile)
        net, params = init_params(kind, SMALL, env, jax.random.PRNGKey(0))
    else:
        net, params = make_network(kind, SMALL), random_params(kind, SMALL, env)
    t, b = 5, 3
    obs = random_obs(kind, env, t, b)
    resets = jnp.zeros((t, b), bool)
    carry, logits, value = jax.jit(net.apply)(params, initial_carry(b, SMALL), obs, resets)
    assert carry.shape == (b, 16) and carry.dtype == jnp.float32
    assert logits.shape == (t, b, 5) and value.shape == (t, b)
    assert np.all(np.isfinite(logits)) and np.all(np.isfinite(value))


def test_reset_flag_zeroes_the_carry():
    env = EnvConfig(num_objects=2, resolution=36)
    net, params = make_network("nomap", SMALL), random_params("nomap", SMALL, env, seed=1)
    apply = jax.jit(net.apply)
    obs = random_obs("nomap", env, 4, 2, seed=3)
    busy = jnp.asarray(np.random.default_rng(2).standard_normal((2, 16)), jnp.float32)
    # A reset at t=0 makes the outputs independent of the incoming carry ...
    r0 = jnp.zeros((4, 2), bool).at[0].set(True)
    a = apply(params, busy, obs, r0)
    z = apply(params, jnp.zeros((2, 16)), obs, r0)
    np.testing.assert_allclose(a[1], z[1], atol=1e-6)
    np.testing.assert_allclose(a[0], z[0], atol=1e-6)
    # ... without one the carry matters.
    n = apply(params, busy, obs, jnp.zeros((4, 2), bool))
    assert np.max(np.abs(n[1][0] - z[1][0])) > 1e-6
    # A reset at t=2 of world 1 only: steps 2.. of world 1 equal a fresh run from step 2; world 0 untouched.
    r2 = jnp.zeros((4, 2), bool).at[2, 1].set(True)
    m = apply(params, busy, obs, r2)
    fresh = net.apply(
        params, busy, jax.tree.map(lambda x: x[2:], obs), jnp.zeros((2, 2), bool).at[0].set(True)
    )
    np.testing.assert_allclose(m[1][2:, 1], fresh[1][:, 1], atol=1e-6)
    np.testing.assert_allclose(m[1][:, 0], n[1][:, 0], atol=1e-6)
    assert np.max(np.abs(m[1][2:, 1] - n[1][2:, 1])) > 1e-6


def _gru(inputs: int, hidden: int) -> int:
    # flax GRUCell: input kernels+biases for r, z, n; hidden kernels for r, z (no bias) and n (bias).
    return 3 * (inputs * hidden + hidden) + 3 * hidden * hidden + hidden


def test_parameter_counts_match_the_architecture():
    env = EnvConfig(num_objects=4, resolution=64, map_size=64)
    cfg = NetworkConfig()
    conv = (8 * 8 * 4 * 32 + 32) + (4 * 4 * 32 * 64 + 64) + (3 * 3 * 64 * 32 + 32)
    visual = conv + 4 * 4 * 32 * 512 + 512  # 64 -> 15 -> 6 -> 4
    state = (5 * 32 + 32) + (4 * 32 + 32) + 6 * 32
    heads = (512 * 5 + 5) + (512 + 1)
    nomap = visual + state + _gru(512 + 96, 512) + heads

    def shapes(kind):
        return jax.eval_shape(lambda k: init_params(kind, cfg, env, k)[1], jax.random.PRNGKey(0))

    p = shapes("nomap")
    assert count_params(p) == nomap
    mconv = (4 * 4 * 16 * 32 + 32) + (3 * 3 * 32 * 64 + 64) + (2 * 2 * 64 * 32 + 32)
    occ_map = 3 * 16 + mconv + 18 * 18 * 32 * 256 + 256  # 64 -> 21 -> 19 -> 18
    occ = visual + state + occ_map + _gru(512 + 96 + 256, 512) + heads
    p = shapes("oraclemap_occ")
    assert count_params(p) == occ
    mconv2 = mconv + 4 * 4 * 16 * 32
    obj_map = 3 * 16 + 11 * 16 + mconv2 + 18 * 18 * 32 * 256 + 256
    p = shapes("oraclemap_occ_obj")
    assert count_params(p) == visual + state + obj_map + _gru(512 + 96 + 256, 512) + heads
    assert 1e6 < nomap < 5e6


def test_objectnav_policy_has_three_actions():
    env = ObjectNavConfig(resolution=36)
    net, params = make_network("objectnav", SMALL), random_params("objectnav", SMALL, env)
    rng = np.random.default_rng(0)
    obs = {
        "rgb": jnp.asarray(rng.integers(0, 256, (2, 3, 36, 36, 3)), jnp.uint8),
        "depth": jnp.asarray(rng.uniform(0, 5, (2, 3, 36, 36, 1)), jnp.float32),
        "target": jax.nn.one_hot(jnp.array([[0, 8, 9], [1, 2, 3]]), NUM_TARGET_SLOTS),
        "prev_action": jnp.array([[-1, -1, -1], [0, 1, 2]], jnp.int32),
    }
    _, logits, value = jax.jit(net.apply)(params, initial_carry(3, SMALL), obs, jnp.zeros((2, 3), bool))
    assert logits.shape == (2, 3, 3) and value.shape == (2, 3)
    assert params["params"]["Embed_0"]["embedding"].shape == (4, 32)  # "none" + 3 actions
    check_env_for_kind("objectnav", env)
    with pytest.raises(ConfigError, match="needs a ObjectNavConfig"):
        check_env_for_kind("objectnav", EnvConfig(num_objects=2))
    with pytest.raises(ConfigError, match="needs a EnvConfig"):
        check_env_for_kind("nomap", env)


def test_bad_kind_and_inputs_raise():
    with pytest.raises(ConfigError, match="unknown agent .smt.; known: nomap"):
        make_network("smt")
    env = EnvConfig(num_objects=2, resolution=16)
    with pytest.raises(ConfigError, match="too small"):
        init_params("nomap", NetworkConfig(hidden_size=8), env, jax.random.PRNGKey(0))
    same = NetworkConfig(hidden_size=8, cnn_padding="SAME")
    net, p = make_network("nomap", same), random_params("nomap", same, env)
    assert net.apply(p, initial_carry(1, same), dummy_obs("nomap", env), jnp.ones((1, 1), bool))[1].shape == (
        1,
        1,
        5,
    )
    with pytest.raises(ConfigError, match="oracle_map"):
        check_env_for_kind("oraclemap_occ", EnvConfig(num_objects=2))
    with pytest.raises(ConfigError, match="render"):
        check_env_for_kind("nomap", EnvConfig(num_objects=2, render=False))


def test_embedding_matches_flax_embed_in_values_and_gradients():
    import flax.linen as nn

    from longhot_mjx.agents.networks import Embedding

    idx = jax.random.randint(jax.random.PRNGKey(1), (6, 9, 9), 0, 9)  # rows 9 and 10 never looked up
    ours, ref = Embedding(11, 4), nn.Embed(11, 4)
    params = ref.init(jax.random.PRNGKey(0), idx)
    # Same parameter tree and initialiser as nn.Embed: checkpoints written with either load into the other.
    assert jax.tree.map(np.shape, ours.init(jax.random.PRNGKey(0), idx)) == jax.tree.map(np.shape, params)
    np.testing.assert_array_equal(
        ours.init(jax.random.PRNGKey(0), idx)["params"]["embedding"], params["params"]["embedding"]
    )
    np.testing.assert_array_equal(ours.apply(params, idx), ref.apply(params, idx))
    w = jax.random.normal(jax.random.PRNGKey(2), (6, 9, 9, 4))

    def loss(module):
        return lambda p: jnp.sum(jnp.sin(module.apply(p, idx)) * w)

    g_ours, g_ref = jax.grad(loss(ours))(params), jax.grad(loss(ref))(params)
    np.testing.assert_allclose(
        g_ours["params"]["embedding"], g_ref["params"]["embedding"], rtol=1e-5, atol=1e-5
    )
    # Rows never looked up get no gradient.
    unused = np.setdiff1d(np.arange(11), np.asarray(idx))
    assert unused.size == 2
    assert np.all(np.asarray(g_ours["params"]["embedding"])[unused] == 0)


@pytest.mark.parametrize("kind", ["nomap", "oraclemap_occ_obj"])
def test_network_gradient_has_no_scatter(kind):
    """The embeddings' gradients are reductions: no scatter-add (slow on GPUs when indices collide)."""
    env = EnvConfig(num_objects=3, resolution=40, map_size=24)
    net, params = make_network(kind, SMALL), random_params(kind, SMALL, env)
    obs = random_obs(kind, env, 2, 2)

    def loss(p):
        _, logits, value = net.apply(p, initial_carry(2, SMALL), obs, jnp.zeros((2, 2), bool))
        return jnp.sum(logits) + jnp.sum(value)

    hlo = jax.jit(jax.grad(loss)).lower(params).as_text()
    assert "scatter" not in hlo


def test_bfloat16_encoders_follow_float32_with_float32_parameters():
    """compute_dtype=bfloat16 changes the encoders' arithmetic only: same parameter tree (float32), the
    encoders' convolutions in bfloat16, outputs and gradients float32 and close to the float32 network's."""
    import dataclasses

    env = EnvConfig(num_objects=3, resolution=40, map_size=24)
    half = dataclasses.replace(SMALL, compute_dtype="bfloat16")
    params = random_params("oraclemap_occ_obj", SMALL, env, seed=3)
    assert jax.tree.map(np.shape, random_params("oraclemap_occ_obj", half, env, seed=3)) == jax.tree.map(
        np.shape, params
    )
    obs = random_obs("oraclemap_occ_obj", env, 3, 2, seed=1)
    resets = jnp.zeros((3, 2), bool)

    def run(cfg):
        net = make_network("oraclemap_occ_obj", cfg)

        def loss(p):
            _, logits, value = net.apply(p, initial_carry(2, cfg), obs, resets)
            return jnp.sum(jax.nn.log_softmax(logits)[..., 0]) + jnp.sum(value), (logits, value)

        (_, (logits, value)), grad = jax.jit(jax.value_and_grad(loss, has_aux=True))(params)
        hlo = jax.jit(loss).lower(params).as_text()
        return logits, value, grad, hlo

    l32, v32, g32, hlo32 = run(SMALL)
    l16, v16, g16, hlo16 = run(half)
    assert "bf16" in hlo16 and "bf16" not in hlo32
    assert l16.dtype == v16.dtype == jnp.float32
    assert all(g.dtype == jnp.float32 for g in jax.tree.leaves(g16))
    scale = float(jnp.max(jnp.abs(l32))) + float(jnp.max(jnp.abs(v32)))
    assert scale > 0
    assert float(jnp.max(jnp.abs(l16 - l32))) < 0.05 * scale
    assert float(jnp.max(jnp.abs(v16 - v32))) < 0.05 * scale
    assert not np.allclose(l16, l32, rtol=0, atol=0)  # the bfloat16 path really ran
    # Each parameter's gradient points the same way (bfloat16 keeps ~3 significant digits).
    for a, b in zip(jax.tree.leaves(g16), jax.tree.leaves(g32), strict=True):
        cosine = float(jnp.vdot(a, b)) / (float(jnp.linalg.norm(a) * jnp.linalg.norm(b)) + 1e-12)
        assert cosine > 0.98, cosine
    with pytest.raises(ValueError, match="compute_dtype"):
        NetworkConfig(compute_dtype="float16")


@pytest.mark.parametrize("padding", ["VALID", "SAME"])
def test_folded_map_convolution_equals_embedding_then_convolution(padding):
    """The map encoder's first layer (`FoldedConv`: one-hot classes, tables folded into the kernel) is the
    same function of the same parameters as `nn.Conv` on the concatenated embeddings: same parameter tree and
    initial values, outputs and every gradient equal up to float rounding."""
    import flax.linen as nn

    from longhot_mjx.agents.networks import MAP_CLASSES, ConvEncoder, Embedding

    class Reference(nn.Module):  # the map branch before the fold: embed each channel, concatenate, CNN
        @nn.compact
        def __call__(self, m):
            emb = [Embedding(n, 5, name=f"map_embed_{c}")(m[..., c]) for c, n in enumerate(MAP_CLASSES)]
            return ConvEncoder((4, 3), (3, 1), (6, 7), 9, padding)(jnp.concatenate(emb, axis=-1))

    class Folded(nn.Module):
        @nn.compact
        def __call__(self, m):
            tables = [Embedding(n, 5, name=f"map_embed_{c}").table() for c, n in enumerate(MAP_CLASSES)]
            return ConvEncoder((4, 3), (3, 1), (6, 7), 9, padding)(m, tables)

    rng = np.random.default_rng(0)
    m = jnp.asarray(np.stack([rng.integers(0, n, (3, 17, 17)) for n in MAP_CLASSES], -1), jnp.uint8)
    ref, ours = Reference(), Folded()
    params = ref.init(jax.random.PRNGKey(0), m)
    mine = ours.init(jax.random.PRNGKey(0), m)
    assert jax.tree.map(np.shape, mine) == jax.tree.map(np.shape, params)
    for a, b in zip(jax.tree.leaves(mine), jax.tree.leaves(params), strict=True):
        np.testing.assert_array_equal(a, b)
    # Non-zero biases and embeddings of every scale, so that a wrong fold or padding cannot hide.
    params = jax.tree.map(lambda p: p + 0.3 * jax.random.normal(jax.random.PRNGKey(p.size), p.shape), params)
    y_ref, y_ours = ref.apply(params, m), ours.apply(params, m)
    assert float(jnp.std(y_ref)) > 0.1
    np.testing.assert_allclose(y_ours, y_ref, rtol=1e-4, atol=1e-5)
    w = jax.random.normal(jax.random.PRNGKey(5), y_ref.shape)
    g_ref = jax.grad(lambda p: jnp.sum(jnp.tanh(ref.apply(p, m)) * w))(params)
    g_ours = jax.grad(lambda p: jnp.sum(jnp.tanh(ours.apply(p, m)) * w))(params)
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(g_ours), jax.tree.leaves(g_ref), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5, err_msg=jax.tree_util.keystr(path))
    with pytest.raises(ConfigError, match="channel"):
        ours.apply(params, m[..., :1])


def test_shipped_oraclemap_checkpoint_gives_the_same_map_features():
    """The shipped OracleMap (Occ) policy loads into the network (same parameter tree), and its trained map
    parameters give the same map features through the folded layer as through embedding then convolution
    (at the map size it was trained with)."""
    from pathlib import Path

    import flax.linen as nn

    from longhot_mjx.agents.networks import ConvEncoder, Embedding
    from longhot_mjx.training.checkpoint import load_policy

    policy = load_policy(Path(__file__).resolve().parents[1] / "checkpoints" / "oraclemap_occ")
    params = policy.params["params"]
    sub = {"params": {"map_embed_0": params["map_embed_0"], "ConvEncoder_0": params["ConvEncoder_1"]}}

    class Branch(nn.Module):
        folded: bool

        @nn.compact
        def __call__(self, m):
            enc = ConvEncoder((4, 3, 2), (3, 1, 1), (32, 64, 32), 256, "VALID")
            embed = Embedding(3, 16, name="map_embed_0")
            return enc(m, [embed.table()]) if self.folded else enc(embed(m[..., 0]))

    size = policy.info.env_config.map_size
    m = jnp.asarray(np.random.default_rng(1).integers(0, 3, (4, size, size, 1)), jnp.uint8)
    ref, ours = Branch(False).apply(sub, m), Branch(True).apply(sub, m)
    assert float(jnp.mean(ref > 0)) > 0.05
    np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-4)
