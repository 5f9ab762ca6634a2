"""The flat recurrent agents of docs/task.md §7 as flax linen modules (jittable).

`make_network(kind, config)` builds the network of one of `agents.kinds.AGENT_KINDS` (the module its
kind names: an `ActorCritic` here, or ProjNeuralMap's `agents.projneural.ProjNeuralActorCritic`):

  nomap              RGB-D CNN (kernels 8/4/3, strides 4/2/1, channels 32/64/32 -> Dense 512), O_h and O_g
                     -> Dense 32 each, previous-action embedding 32, GRU core, policy and value heads.
  oraclemap_occ      nomap plus the oracle map encoder on one map channel (occupancy classes).
  oraclemap_occ_obj  nomap plus the oracle map encoder on two map channels (occupancy and object classes).
  oraclemap_waypoints  oraclemap_occ_obj without the RGB-D CNN (it reads the map, O_h, O_g and its previous
                     decision), 200 actions: a waypoint bin x {Pickup, Drop} (`env.waypoints`).
  objectnav          HTP's object-nav policy: the RGB-D CNN, the one-hot target -> Dense 32, previous-action
                     embedding, GRU, three actions (FORWARD, TURN_LEFT, TURN_RIGHT) on `ObjectNavEnv`.

Map encoder: every map channel embedded with its own table (dimension 16), the embeddings concatenated,
a CNN (kernels 4/3/2, strides 3/1/1, channels 32/64/32) -> Dense 256. The embeddings and the first
convolution are linear in a row: they run as one convolution of the maps' one-hot classes with the tables
folded into its kernel (`FoldedConv`), the same function of the same parameters on fewer input channels.

Calling convention (time-major, as the PPO rollout stores it):

  carry   float32 (B, H)          the GRU state (`initial_carry`; a network's own `initial_carry(batch)`
                                  method gives its carry, a pytree for ProjNeuralMap)
  obs     dict of (T, B, ...)     the transport env's observations (see `env.transport`)
  resets  bool    (T, B)          True where obs[t] starts a new episode: the carry is zeroed before step t
  ->      (carry (B, H), logits float32 (T, B, A), value float32 (T, B))
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.agents.kinds import AGENT_KINDS, agent_kind
from longhot_mjx.agents.layers import (
    ConvEncoder,
    Embedding,
    NetworkConfig,
    ScannedGRU,
    _dense,
    rgbd_input,
    visual_encoder,
)
from longhot_mjx.agents.projneural import ProjNeuralActorCritic
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.objectnav import ObjectNavConfig
from longhot_mjx.env.observations import MAP_OBJECT_CLASSES
from longhot_mjx.errors import ConfigError

#: Each registered agent kind's (`agents.kinds.AGENT_KINDS`) action count.
NUM_ACTIONS_OF_KIND = {name: kind.num_actions for name, kind in AGENT_KINDS.items()}
#: Occupancy classes of map channel 0 (outside, free, obstacle), then object classes of channel 1.
MAP_CLASSES = (3, MAP_OBJECT_CLASSES)


class ActorCritic(nn.Module):
    """Encoders, GRU core, categorical policy logits and a scalar value (see the module docstring)."""

    kind: str
    config: NetworkConfig

    @nn.compact
    def __call__(self, carry: jnp.ndarray, obs: Mapping[str, jnp.ndarray], resets: jnp.ndarray):
        cfg = self.config
        t, b = resets.shape
        flat = {k: v.reshape((t * b, *v.shape[2:])) for k, v in obs.items()}
        kind = agent_kind(self.kind)
        feats = []
        if kind.reads_images:
            feats.append(visual_encoder(cfg)(rgbd_input(flat, cfg)))
        num_actions = kind.num_actions
        prev = Embedding(num_actions + 1, cfg.action_embedding, name="Embed_0")(
            flat["prev_action"].astype(jnp.int32) + 1
        )
        # Each state vector through its own Dense layer (Dense_0, Dense_1, ... in the kind's order).
        states = [nn.relu(_dense(cfg.state_features)(flat[k].astype(jnp.float32))) for k in kind.state_inputs]
        feats += [*states, prev]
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

    def initial_carry(self, batch: int) -> jnp.ndarray:
        """float32 (batch, hidden_size) zeros (`initial_carry`)."""
        return initial_carry(batch, self.config)


def make_network(kind: str, config: NetworkConfig | None = None) -> nn.Module:
    """The network of agent `kind` (a registered `agents.kinds` name): the module its kind names."""
    spec = agent_kind(kind)
    config = config or NetworkConfig()
    if spec.network == "projneural":
        return ProjNeuralActorCritic(kind=kind, config=config)
    if spec.network != "flat":
        raise ConfigError(f"agent {kind!r}: unknown network module {spec.network!r}")
    return ActorCritic(kind=kind, config=config)


def initial_carry(batch: int, config: NetworkConfig) -> jnp.ndarray:
    """float32 (batch, hidden_size) zeros: the GRU state at the start of every episode (the flat networks'
    carry; `network_carry` gives any kind's)."""
    return jnp.zeros((batch, config.hidden_size), jnp.float32)


def network_carry(kind: str, batch: int, config: NetworkConfig) -> Any:
    """The carry (a pytree of per-world arrays, leading axis `batch`) of agent `kind`'s network at the start
    of every episode."""
    return make_network(kind, config).initial_carry(batch)


def observation_spec(kind: str, env: EnvConfig | ObjectNavConfig) -> dict[str, jax.ShapeDtypeStruct]:
    """Shapes and dtypes of one world's observation that agent `kind` reads (its task's env config)."""
    spec_of = agent_kind(kind)
    want = spec_of.task.config_class
    if not isinstance(env, want):
        raise ConfigError(f"agent {kind!r} needs a {want.__name__}, got a {type(env).__name__}")
    r = env.resolution
    spec = {"prev_action": jax.ShapeDtypeStruct((), jnp.int32)}
    if spec_of.reads_images:
        spec["rgb"] = jax.ShapeDtypeStruct((r, r, 3), jnp.uint8)
        spec["depth"] = jax.ShapeDtypeStruct((r, r, 1), jnp.float32)
    for key, shape in spec_of.task.state_shapes(env).items():
        spec[key] = jax.ShapeDtypeStruct(shape, jnp.float32)
    if spec_of.reads_odometry:
        spec["odometry"] = jax.ShapeDtypeStruct((3,), jnp.float32)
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
) -> tuple[nn.Module, dict]:
    """The network of `kind` and freshly initialised parameters for observations of `env`."""
    net = make_network(kind, config)
    params = net.init(rng, net.initial_carry(1), dummy_obs(kind, env), jnp.zeros((1, 1), bool))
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
