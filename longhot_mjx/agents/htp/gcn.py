"""HTP-GCN's exploration-score network F_E: a graph convolutional Q-network over node-directions (paper §3.2).

The paper's GCN "operates on the current topological map G = (V, E) with associated features" and "a binary
mask M indicating the availability of a frontier at every node-direction", with "three layers of graph
convolution layers and a fully connected layer", producing a Q-value per node-direction (the future
object-finding reward of exploring a frontier of that node-direction; training: `training.gcn`).

Graph nodes are **node-directions** ``(i, theta)`` (N nodes x D = 12 directions). Their input features
(float ``F = latent + closeness + 2``, `GCNConfig.in_features`):

  F_A latent    (32)  the auto-encoder's latent of the latest frame at ``(i, theta)`` (``"feature"`` slot)
  F_O closeness (10)  the closeness scores stored there (the agent's ``"closeness"`` slot)
  frontier      (1)   the mask M: ``(i, theta)`` has a representative frontier (`weighting.frontier_mask`)
  current       (1)   node i is the agent's current node (an addition: without it the values could not
                      depend on where the agent stands, and a frontier's worth does)

Adjacency over node-directions (``A_nd``, self-loops included): ``(i, theta)`` is joined to the same node's
neighbouring directions ``(i, theta +- 1 mod D)`` and, for every graph edge ``i - j``, to the same direction
at the other node ``(j, theta)``. So ``A_nd = I + kron(I_N, C_D) + kron(A, I_D)`` with ``C_D`` the D-cycle;
it is never built: a layer rolls along the direction axis and multiplies by the node adjacency ``A``
(``N^2 D`` work, not ``(N D)^2``). Each layer is Kipf and Welling's ``H' = relu(D^-1/2 A_nd D^-1/2 H W)``
with the degree of ``(i, theta)`` = 3 + deg(i).

Padding: graphs come padded to `GCNConfig.max_nodes` nodes (`GraphState`); padding nodes have no edges, zero
features and a False ``node_mask``, their rows are zeroed after every layer, so valid Q-values do not depend
on padding or on the order of the nodes (the network is permutation-equivariant over nodes). Fixed shapes
let a batch of graphs ``(B, M, D, F)`` run under jit without recompiling as graphs grow. `q_values` gives
float32 ``(..., M, D)``, ``-inf`` where no action is possible (padding, or no frontier).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

#: meta.json's ``model`` of an HTP-GCN checkpoint (`agents.htp.gcn_checkpoint`).
MODEL = "gcn"


@dataclasses.dataclass(frozen=True)
class GCNConfig:
    """The GCN (what a checkpoint needs to rebuild it); see the module docstring.

    Attributes:
      max_nodes: M, nodes of the padded graphs (a larger graph keeps its M most recently visited nodes,
        `gcn_state.graph_state`).
      num_directions: D. latent: F_A's latent size. closeness: F_O's outputs per node-direction.
      hidden: channels of the three graph convolutions. layers: graph convolutions (paper: 3).
    """

    max_nodes: int = 64
    num_directions: int = 12
    latent: int = 32
    closeness: int = 10
    hidden: int = 64
    layers: int = 3

    def __post_init__(self) -> None:
        for name in ("max_nodes", "latent", "closeness", "hidden", "layers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.num_directions < 3:
            raise ValueError(f"num_directions must be >= 3, got {self.num_directions}")

    @property
    def in_features(self) -> int:
        """F: latent, closeness, frontier bit, current-node bit."""
        return self.latent + self.closeness + 2


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class GraphState:
    """Padded graphs (leading batch axes ``...`` optional; numpy or jax arrays).

    Attributes:
      features: float (..., M, D, F) node-direction features (module docstring), zero for padding.
      adjacency: float (..., M, M) symmetric 0/1 node adjacency, zero diagonal and padding.
      node_mask: bool (..., M) real nodes. action_mask: bool (..., M, D) node-directions with a frontier.
    """

    features: Any
    adjacency: Any
    node_mask: Any
    action_mask: Any


class GraphConv(nn.Module):
    """One graph convolution over node-directions (see the module docstring)."""

    features: int

    @nn.compact
    def __call__(self, h: jax.Array, adjacency: jax.Array, node_mask: jax.Array) -> jax.Array:
        x = nn.Dense(self.features, use_bias=False)(h)  # (..., M, D, C)
        norm = jax.lax.rsqrt(3.0 + jnp.sum(adjacency, axis=-1))[..., None, None]  # (..., M, 1, 1)
        y = x * norm
        agg = y + jnp.roll(y, 1, axis=-2) + jnp.roll(y, -1, axis=-2)
        agg = agg + jnp.einsum("...ij,...jdc->...idc", adjacency, y)
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        return (agg * norm + bias) * node_mask[..., None, None]


class GCN(nn.Module):
    """`layers` graph convolutions (ReLU) and a fully connected head: one Q-value per node-direction."""

    config: GCNConfig

    @nn.compact
    def __call__(self, state: GraphState) -> jax.Array:
        mask = state.node_mask.astype(jnp.float32)
        adj = state.adjacency.astype(jnp.float32)
        h = state.features.astype(jnp.float32)
        for _ in range(self.config.layers):
            h = nn.relu(GraphConv(self.config.hidden)(h, adj, mask))
        return nn.Dense(1)(h)[..., 0]  # (..., M, D)


def init_gcn(config: GCNConfig, rng: jax.Array) -> Any:
    """Freshly initialised float32 parameters of `GCN(config)`."""
    m, d, f = config.max_nodes, config.num_directions, config.in_features
    dummy = GraphState(
        jnp.zeros((1, m, d, f)), jnp.zeros((1, m, m)), jnp.zeros((1, m), bool), jnp.zeros((1, m, d), bool)
    )
    return GCN(config).init(rng, dummy)


def raw_q_values(params: Any, state: GraphState, config: GCNConfig) -> jax.Array:
    """float32 (..., M, D) the network's outputs, unmasked (jittable; `config` static)."""
    return GCN(config).apply(params, state)


def q_values(params: Any, state: GraphState, config: GCNConfig) -> jax.Array:
    """float32 (..., M, D) Q-values, ``-inf`` where ``action_mask`` is False (jittable)."""
    return jnp.where(state.action_mask, raw_q_values(params, state, config), -jnp.inf)


@functools.partial(jax.jit, static_argnames="config")
def q_values_jit(params: Any, state: GraphState, config: GCNConfig) -> jax.Array:
    """`q_values`, jitted (one compiled program per config and batch shape)."""
    return q_values(params, state, config)


def check_state(state: GraphState, config: GCNConfig) -> None:
    """`ValueError` unless `state`'s trailing shapes are those of `config`."""
    m, d, f = config.max_nodes, config.num_directions, config.in_features
    want = {"features": (m, d, f), "adjacency": (m, m), "node_mask": (m,), "action_mask": (m, d)}
    for name, shape in want.items():
        got = tuple(np.shape(getattr(state, name)))
        if got[len(got) - len(shape) :] != shape:
            raise ValueError(f"GraphState.{name} has shape {got}, the GCN needs (..., {shape})")


__all__ = [
    "GCN",
    "MODEL",
    "GCNConfig",
    "GraphConv",
    "GraphState",
    "check_state",
    "init_gcn",
    "q_values",
    "q_values_jit",
    "raw_q_values",
]
