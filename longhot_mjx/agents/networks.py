"""The flat recurrent agents of docs/task.md §7 as flax linen modules (jittable).

`make_network(kind, config)` builds an `ActorCritic` for one of `agents.kinds.AGENT_KINDS`:

  nomap              RGB-D CNN (kernels 8/4/3, strides 4/2/1, channels 32/64/32 -> Dense 512), O_h and O_g
                     -> Dense 32 each, previous-action embedding 32, GRU core, policy and value heads.
  oraclemap_occ      nomap plus the oracle map encoder on one map channel (occupancy classes).
  oraclemap_occ_obj  nomap plus the oracle map encoder on two map channels (occupancy and object classes).
  objectnav          HTP's object-nav policy: the RGB-D CNN, the one-hot target -> Dense 32, previous-action
                     embedding, GRU, three actions (FORWARD, TURN_LEFT, TURN_RIGHT) on `ObjectNavEnv`.

Map encoder: every map channel embedded with its own table (dimension 16), the embeddings concatenated,
a CNN (kernels 4/3/2, strides 3/1/1, channels 32/64/32) -> Dense 256. The embeddings and the first
convolution are linear in a row: they run as one convolution of the maps' one-hot classes with the tables
folded into its kernel (`FoldedConv`), the same function of the same parameters on fewer input channels.

Calling convention (time-major, as the PPO rollout stores it):

  carry   float32 (B, H)          the GRU state (`initial_carry`)
  obs     dict of (T, B, ...)     the transport env's observations (see `env.transport`)
  resets  bool    (T, B)          True where obs[t] starts a new episode: the carry is zeroed before step t
  ->      (carry (B, H), logits float32 (T, B, A), value float32 (T, B))
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from typing import Literal

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.agents.conv import conv_for_backend
from longhot_mjx.agents.kinds import AGENT_KINDS, agent_kind
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.objectnav import ObjectNavConfig
from longhot_mjx.env.observations import MAP_OBJECT_CLASSES
from longhot_mjx.errors import ConfigError

#: Each registered agent kind's (`agents.kinds.AGENT_KINDS`) action count.
NUM_ACTIONS_OF_KIND = {name: kind.num_actions for name, kind in AGENT_KINDS.items()}
#: Occupancy classes of map channel 0 (outside, free, obstacle), then object classes of channel 1.
MAP_CLASSES = (3, MAP_OBJECT_CLASSES)


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """Sizes of the flat agents (docs/task.md §7 defaults); `hidden_size` is the GRU state size."""

    hidden_size: int = 512
    visual_features: int = 512
    state_features: int = 32
    action_embedding: int = 32
    map_embedding: int = 16
    map_features: int = 256
    #: Convolution padding: "VALID" (as MultiON's CNN) needs images of at least 36 px; "SAME" takes any size.
    cnn_padding: Literal["VALID", "SAME"] = "VALID"
    #: Depth is divided by this before entering the CNN (the env's clip, metres).
    max_depth: float = 5.0
    #: Arithmetic of the RGB-D and map encoders: "bfloat16" runs their convolutions and Dense layers in
    #: bfloat16 (parameters, GRU, heads and losses stay float32), for GPUs with bfloat16 tensor cores.
    compute_dtype: Literal["float32", "bfloat16"] = "float32"

    def __post_init__(self) -> None:
        for name in ("hidden_size", "visual_features", "state_features", "action_embedding", "map_embedding"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.cnn_padding not in ("VALID", "SAME"):
            raise ValueError(f"cnn_padding must be VALID or SAME, got {self.cnn_padding!r}")
        if self.max_depth <= 0:
            raise ValueError(f"max_depth must be positive, got {self.max_depth}")
        if self.compute_dtype not in ("float32", "bfloat16"):
            raise ValueError(f"compute_dtype must be float32 or bfloat16, got {self.compute_dtype!r}")


#: The convolutions' kernel initialiser (their biases start at zero, `nn.Conv`'s default).
CONV_KERNEL_INIT = nn.initializers.orthogonal(2**0.5)


def _dense(features: int, scale: float = np.sqrt(2), dtype: str = "float32") -> nn.Dense:
    return nn.Dense(
        features, kernel_init=nn.initializers.orthogonal(scale), bias_init=nn.initializers.zeros, dtype=dtype
    )


class ConvEncoder(nn.Module):
    """A ReLU CNN then a Dense layer: (N, H, W, C) float -> float32 (N, features); the layers compute in
    `dtype` (their parameters are float32). On the CPU the convolutions take `agents.conv`'s
    `conv_general_dilated` (the same values, a kernel gradient that XLA:CPU runs fast)."""

    kernels: tuple[int, ...]
    strides: tuple[int, ...]
    channels: tuple[int, ...]
    features: int
    padding: str = "VALID"
    dtype: str = "float32"

    @nn.compact
    def __call__(self, x: jnp.ndarray, tables: Sequence[jnp.ndarray] | None = None) -> jnp.ndarray:
        """With `tables`, `x` holds int classes (N, H, W, C), channel c embedded by ``tables[c]`` before the
        first convolution (computed as `FoldedConv`); else `x` is the float input (N, H, W, C)."""
        if tables is None:
            x = x.astype(self.dtype)
        for i, (k, s, c) in enumerate(zip(self.kernels, self.strides, self.channels, strict=True)):
            if self.padding == "VALID" and min(x.shape[1:3]) < k:
                raise ConfigError(
                    f"input of {x.shape[1]}x{x.shape[2]} cells is too small for a {k}x{k} VALID convolution; "
                    "use a larger resolution or network.cnn_padding=SAME"
                )
            # Named as flax names them unnamed (Conv_0, Conv_1, ...), so checkpoints hold the same tree.
            if i == 0 and tables is not None:
                x = FoldedConv(c, k, s, self.padding, self.dtype, name="Conv_0")(x, tables)
            else:
                x = nn.Conv(
                    c,
                    (k, k),
                    (s, s),
                    padding=self.padding,
                    kernel_init=CONV_KERNEL_INIT,
                    dtype=self.dtype,
                    conv_general_dilated=conv_for_backend(),
                    name=f"Conv_{i}",
                )(x)
            x = nn.relu(x)
        x = x.reshape(x.shape[0], -1)
        return nn.relu(_dense(self.features, dtype=self.dtype)(x)).astype(jnp.float32)


class FoldedConv(nn.Module):
    """Embedding lookups then a convolution, as one convolution of one-hot classes (jittable).

    ``conv(concat_c(tables[c][classes[..., c]]), kernel)`` equals ``conv(concat_c(one_hot(classes[..., c])),
    K)`` with ``K[h, w, class of c, o] = sum_e tables[c][class, e] * kernel[h, w, e of c, o]``: zero padding
    of either input adds nothing. The parameters are `nn.Conv`'s (``kernel`` (k, k, sum of the tables'
    widths, features), ``bias``, initialised alike), so the layer replaces an embedded input's `nn.Conv` in
    a checkpoint. The input has as many channels as classes (3 + 11 for the two oracle maps) instead of the
    embeddings' 32, and the tables' gradient is a small contraction of the kernel's instead of a reduction
    over every cell of every map.

    classes int (N, H, W, C), tables C float32 (classes_c, width_c) -> (N, H', W', features) in `dtype`.
    """

    features: int
    kernel_size: int
    stride: int
    padding: str = "VALID"
    dtype: str = "float32"

    @nn.compact
    def __call__(self, classes: jnp.ndarray, tables: Sequence[jnp.ndarray]) -> jnp.ndarray:
        if classes.shape[-1] != len(tables):
            raise ConfigError(f"{classes.shape[-1]} map channel(s) for {len(tables)} embedding table(s)")
        k, widths = self.kernel_size, [int(t.shape[1]) for t in tables]
        # Declared in nn.Conv's order (kernel, then bias), so the same seed gives the same initial values.
        kernel = self.param("kernel", CONV_KERNEL_INIT, (k, k, sum(widths), self.features), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,), jnp.float32)
        starts = np.cumsum([0, *widths])
        folded = jnp.concatenate(
            [
                jnp.einsum("ce,hweo->hwco", t, kernel[:, :, a:b], precision=jax.lax.Precision.HIGHEST)
                for t, a, b in zip(tables, starts[:-1], starts[1:], strict=True)
            ],
            axis=2,
        )
        onehot = jnp.concatenate(
            [
                jax.nn.one_hot(classes[..., c].astype(jnp.int32), t.shape[0], dtype=self.dtype)
                for c, t in enumerate(tables)
            ],
            axis=-1,
        )
        conv = conv_for_backend() or jax.lax.conv_general_dilated
        y = conv(
            onehot,
            folded.astype(self.dtype),
            (self.stride, self.stride),
            self.padding,
            dimension_numbers=("NHWC", "HWIO", "NHWC"),
        )
        return y + bias.astype(self.dtype)


@jax.custom_vjp
def embedding_lookup(table: jnp.ndarray, idx: jnp.ndarray) -> jnp.ndarray:
    """float32 (..., F) rows of `table` (N, F) at int `idx` (...), with a scatter-free gradient.

    The forward pass is the gather `table[idx]`; the table's gradient is ``one_hot(idx)^T @ g``, a
    reduction, where autodiff of the gather would give a scatter-add. XLA:GPU runs a scatter-add whose many
    indices hit few rows as a retry loop of atomics: a 64 x 64 oracle map per sample sends about a billion
    indices of a PPO minibatch to three to eleven rows, and OracleMap trained at 11-19K env steps/s on an
    H200 with `nn.Embed`. The sum is exact up to float summation order.
    """
    return jnp.take(table, idx, axis=0)


def _lookup_fwd(table, idx):
    return jnp.take(table, idx, axis=0), (idx, table.shape[0])


def _lookup_bwd(res, g):
    idx, n = res
    onehot = jax.nn.one_hot(idx.reshape(-1), n, dtype=g.dtype)
    grad = jnp.einsum("bn,bf->nf", onehot, g.reshape(-1, g.shape[-1]), precision=jax.lax.Precision.HIGHEST)
    return grad, None


embedding_lookup.defvjp(_lookup_fwd, _lookup_bwd)


class Embedding(nn.Embed):
    """`nn.Embed` (its parameter ``embedding``, initialiser and forward values) whose table gradient is
    `embedding_lookup`'s reduction: int (...) -> float32 (..., features)."""

    def __call__(self, inputs: jnp.ndarray) -> jnp.ndarray:
        return embedding_lookup(self.embedding, inputs.astype(jnp.int32))

    def table(self) -> jnp.ndarray:
        """float32 (num_embeddings, features): the table itself (for `FoldedConv`)."""
        return self.embedding


class ScannedGRU(nn.Module):
    """A GRU over time (axis 0) whose carry is zeroed where ``resets`` is set (before the step)."""

    @functools.partial(
        nn.scan, variable_broadcast="params", in_axes=0, out_axes=0, split_rngs={"params": False}
    )
    @nn.compact
    def __call__(self, carry: jnp.ndarray, xs: tuple[jnp.ndarray, jnp.ndarray]):
        x, resets = xs
        carry = jnp.where(resets[:, None], jnp.zeros_like(carry), carry)
        carry, y = nn.GRUCell(features=carry.shape[-1])(carry, x)
        return carry, y


class ActorCritic(nn.Module):
    """Encoders, GRU core, categorical policy logits and a scalar value (see the module docstring)."""

    kind: str
    config: NetworkConfig

    @nn.compact
    def __call__(self, carry: jnp.ndarray, obs: Mapping[str, jnp.ndarray], resets: jnp.ndarray):
        cfg = self.config
        t, b = resets.shape
        flat = {k: v.reshape((t * b, *v.shape[2:])) for k, v in obs.items()}
        rgb = flat["rgb"].astype(jnp.float32) / 255.0
        depth = flat["depth"].astype(jnp.float32) / cfg.max_depth
        visual = ConvEncoder(
            (8, 4, 3), (4, 2, 1), (32, 64, 32), cfg.visual_features, cfg.cnn_padding, cfg.compute_dtype
        )(jnp.concatenate([rgb, depth], axis=-1))
        kind = agent_kind(self.kind)
        num_actions = kind.num_actions
        prev = Embedding(num_actions + 1, cfg.action_embedding, name="Embed_0")(
            flat["prev_action"].astype(jnp.int32) + 1
        )
        # Each state vector through its own Dense layer (Dense_0, Dense_1, ... in the kind's order).
        states = [nn.relu(_dense(cfg.state_features)(flat[k].astype(jnp.float32))) for k in kind.state_inputs]
        feats = [visual, *states, prev]
        if kind.map_channels:
            m = flat["map"]
            channels = kind.map_channels
            if m.shape[-1] != channels:
                raise ConfigError(f"{self.kind} expects a map with {channels} channel(s), got {m.shape[-1]}")
            tables = [
                Embedding(MAP_CLASSES[c], cfg.map_embedding, name=f"map_embed_{c}").table()
                for c in range(channels)
            ]
            feats.append(
                ConvEncoder(
                    (4, 3, 2), (3, 1, 1), (32, 64, 32), cfg.map_features, cfg.cnn_padding, cfg.compute_dtype
                )(m, tables)
            )
        x = jnp.concatenate(feats, axis=-1).reshape(t, b, -1)
        carry, y = ScannedGRU()(carry, (x, resets))
        logits = _dense(num_actions, 0.01)(y)
        value = _dense(1, 1.0)(y)[..., 0]
        return carry, logits, value


def make_network(kind: str, config: NetworkConfig | None = None) -> ActorCritic:
    """The `ActorCritic` of agent `kind` (a registered `agents.kinds` name)."""
    agent_kind(kind)
    return ActorCritic(kind=kind, config=config or NetworkConfig())


def initial_carry(batch: int, config: NetworkConfig) -> jnp.ndarray:
    """float32 (batch, hidden_size) zeros: the GRU state at the start of every episode."""
    return jnp.zeros((batch, config.hidden_size), jnp.float32)


def observation_spec(kind: str, env: EnvConfig | ObjectNavConfig) -> dict[str, jax.ShapeDtypeStruct]:
    """Shapes and dtypes of one world's observation that agent `kind` reads (its task's env config)."""
    spec_of = agent_kind(kind)
    want = spec_of.task.config_class
    if not isinstance(env, want):
        raise ConfigError(f"agent {kind!r} needs a {want.__name__}, got a {type(env).__name__}")
    r = env.resolution
    spec = {
        "rgb": jax.ShapeDtypeStruct((r, r, 3), jnp.uint8),
        "depth": jax.ShapeDtypeStruct((r, r, 1), jnp.float32),
        "prev_action": jax.ShapeDtypeStruct((), jnp.int32),
    }
    for key, shape in spec_of.task.state_shapes(env).items():
        spec[key] = jax.ShapeDtypeStruct(shape, jnp.float32)
    if spec_of.map_channels:
        spec["map"] = jax.ShapeDtypeStruct((env.map_size, env.map_size, spec_of.map_channels), jnp.uint8)
    return spec


def dummy_obs(kind: str, env: EnvConfig | ObjectNavConfig, batch: int = 1) -> dict[str, jnp.ndarray]:
    """Zero observations (1, batch, ...) of `observation_spec`, for `init` (prev_action -1)."""
    out = {k: jnp.zeros((1, batch, *s.shape), s.dtype) for k, s in observation_spec(kind, env).items()}
    out["prev_action"] = out["prev_action"] - 1
    return out


def init_params(
    kind: str, config: NetworkConfig, env: EnvConfig | ObjectNavConfig, rng: jax.Array
) -> tuple[ActorCritic, dict]:
    """The network of `kind` and freshly initialised parameters for observations of `env`."""
    net = make_network(kind, config)
    params = net.init(rng, initial_carry(1, config), dummy_obs(kind, env), jnp.zeros((1, 1), bool))
    return net, params


def random_params(
    kind: str, config: NetworkConfig, env: EnvConfig | ObjectNavConfig, seed: int = 0, scale: float = 0.1
) -> dict:
    """Parameters of the right shapes filled with seeded normal noise, without running `init` (tests)."""
    shapes = jax.eval_shape(lambda k: init_params(kind, config, env, k)[1], jax.random.PRNGKey(0))
    rng = np.random.default_rng(seed)
    return jax.tree.map(lambda s: jnp.asarray(scale * rng.standard_normal(s.shape), s.dtype), shapes)


def check_env_for_kind(kind: str, env: EnvConfig | ObjectNavConfig) -> None:
    """Raise `ConfigError` unless `env` renders RGB-D and provides the oracle map that `kind` reads."""
    agent_kind(kind).check_env(env)


def count_params(params) -> int:
    """Number of scalars in a parameter pytree."""
    return int(sum(np.prod(np.shape(x)) for x in jax.tree.leaves(params)))
