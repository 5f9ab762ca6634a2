"""HTP-GCN's exploration-score source: Q-values of the GCN over the whole graph (host side, NumPy + one jitted
call; paper §3.2).

`graph_state` pads one episode's `graph.TopologicalGraph` into a `gcn.GraphState` (the GCN's node-direction
features: F_A latents from the ``"feature"`` slot, F_O closeness from the ``"closeness"`` slot, the frontier
mask of `weighting.frontier_mask`, the current-node bit). A graph of more than ``max_nodes`` nodes keeps its
``max_nodes`` most recently visited ones (ties: the lower index), in index order; the others get no value.

`GraphExplorationScores` implements `weighting.ExplorationScores`: it writes no slot of its own (the agent
keeps the latents because the source says ``uses_latents``, and the closeness as always); its `table` is the
GCN's Q-values, NaN at node-directions without a frontier, and below every Q-value at frontier-bearing
node-directions of nodes left out of a too-large graph. Weighted frontier exploration then goes to the
frontier of the node-direction with the highest Q-value.

For Q-learning (`training.gcn`) the source can act epsilon-greedily (with probability ``epsilon`` a table of
uniform random values over the frontier-bearing node-directions instead of the Q-values) and report each
decision and each step to a `DecisionLog`: a decision is a call of `table` with at least one frontier, its
state the padded graph, its action the flat node-direction ``m * D + theta`` (row m of the padded graph)
that scores highest in the table returned.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, Protocol

import jax
import numpy as np

from longhot_mjx.agents.htp.frontiers import FrontierSet
from longhot_mjx.agents.htp.gcn import GCNConfig, GraphState, q_values_jit
from longhot_mjx.agents.htp.graph import Localization, TopologicalGraph
from longhot_mjx.agents.htp.interface import CLOSENESS_SLOT, HTPObservation
from longhot_mjx.agents.htp.node_latents import LATENT_SLOT
from longhot_mjx.agents.htp.weighting import frontier_mask


def kept_nodes(graph: TopologicalGraph, max_nodes: int) -> np.ndarray:
    """int64 (n,) the nodes a padded graph holds, ascending: all, or the `max_nodes` most recently visited."""
    n = graph.num_nodes
    if n <= max_nodes:
        return np.arange(n)
    order = np.lexsort((np.arange(n), -np.asarray(graph.last_visit)))
    return np.sort(order[:max_nodes])


def graph_state(
    graph: TopologicalGraph, mask: np.ndarray, config: GCNConfig
) -> tuple[GraphState, np.ndarray]:
    """(the padded `GraphState` of `graph`, int64 (n,) the graph node of each of its first n rows).

    Args:
      mask: bool (N, D) node-directions with a frontier (`weighting.frontier_mask`).
    Features float32 (M, D, F), adjacency float32 (M, M), node_mask bool (M,), action_mask bool (M, D).
    """
    m, d = config.max_nodes, config.num_directions
    if graph.num_directions != d:
        raise ValueError(f"the graph has {graph.num_directions} directions, the GCN {d}")
    for slot, size in ((LATENT_SLOT, config.latent), (CLOSENESS_SLOT, config.closeness)):
        have = graph.slot_sizes.get(slot)
        if have != size:
            raise ValueError(f"the GCN needs a {slot!r} slot of {size} floats, the graph has {have}")
    nodes = kept_nodes(graph, m)
    n = len(nodes)
    mask = np.asarray(mask, bool)
    feats = np.zeros((m, d, config.in_features), np.float32)
    if n:
        lat = graph.slot(LATENT_SLOT)[nodes]
        clo = graph.slot(CLOSENESS_SLOT)[nodes]
        cur = (nodes == graph.current_node).astype(np.float32)[:, None, None] * np.ones((1, d, 1), np.float32)
        feats[:n] = np.concatenate([lat, clo, mask[nodes][..., None].astype(np.float32), cur], axis=-1)
    adj = np.zeros((m, m), np.float32)
    adj[:n, :n] = np.asarray(graph.adjacency, np.float32)[np.ix_(nodes, nodes)]
    node_mask = np.zeros(m, bool)
    node_mask[:n] = True
    action = np.zeros((m, d), bool)
    action[:n] = mask[nodes]
    return GraphState(feats, adj, node_mask, action), nodes


class DecisionLog(Protocol):
    """What Q-learning's collection records (`training.gcn.EpisodeLog` implements it)."""

    def reset(self) -> None:
        """A new episode (the last one's pending decision ends there)."""

    def step(self, obs: HTPObservation) -> None:
        """One agent step's observation (rewards accrue between decisions)."""

    def decision(self, state: GraphState, action: int) -> None:
        """A decision: its padded graph and the flat node-direction chosen."""


class GraphExplorationScores:
    """HTP-GCN's `weighting.ExplorationScores` source (see the module docstring).

    Args:
      config, params: the GCN (`gcn.GCNConfig` and its float32 parameters).
      epsilon: probability of a random table (Q-learning's behaviour; 0 in evaluation).
      seed: seeds the epsilon draws. log: a `DecisionLog` (None: nothing recorded).
    """

    slots: Mapping[str, int] = {}
    uses_latents = True

    def __init__(
        self,
        config: GCNConfig,
        params: Any,
        epsilon: float = 0.0,
        seed: int = 0,
        log: DecisionLog | None = None,
    ):
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        self.config = config
        self.params = params
        self.epsilon = float(epsilon)
        self.rng = np.random.default_rng(seed)
        self.log = log

    def reset(self) -> None:
        if self.log is not None:
            self.log.reset()

    def observe(self, graph: TopologicalGraph, obs: HTPObservation, loc: Localization) -> None:
        if self.log is not None:
            self.log.step(obs)

    def q_table(self, state: GraphState) -> np.ndarray:
        """float32 (M, D) the GCN's Q-values of one padded graph, -inf where no frontier."""
        batch = GraphState(
            *(
                np.asarray(x)[None]
                for x in (state.features, state.adjacency, state.node_mask, state.action_mask)
            )
        )
        return np.asarray(q_values_jit(self.params, batch, self.config))[0]

    def table(self, graph: TopologicalGraph, frontiers: FrontierSet) -> np.ndarray:
        n, d = graph.num_nodes, graph.num_directions
        mask = frontier_mask(frontiers, n, d)
        out = np.full((n, d), np.nan)
        if n == 0 or not mask.any():
            return out
        state, nodes = graph_state(graph, mask, self.config)
        if not state.action_mask.any():  # every frontier at a node left out of the padded graph
            out[mask] = 0.0
            return out
        greedy = self.epsilon == 0.0 or self.rng.random() >= self.epsilon
        rows = self.q_table(state) if greedy else self._random(state.action_mask)
        k = len(nodes)
        values = np.where(state.action_mask[:k], rows[:k], np.nan).astype(np.float64)
        finite = values[np.isfinite(values)]
        out[mask] = finite.min() - 1.0  # frontier node-directions of nodes outside the padded graph
        out[nodes] = np.where(mask[nodes], values, np.nan)
        if self.log is not None:
            flat = np.where(state.action_mask, rows, -np.inf).reshape(-1)
            self.log.decision(state, int(np.argmax(flat)))
        return out

    def _random(self, action_mask: np.ndarray) -> np.ndarray:
        return np.where(action_mask, self.rng.random(action_mask.shape), -np.inf).astype(np.float32)


@dataclasses.dataclass(frozen=True)
class GCNScoresFactory:
    """Makes a greedy `GraphExplorationScores` of one trained GCN per agent (picklable: the agent hosts'
    worker processes get it; the parameters travel as NumPy arrays)."""

    config: GCNConfig
    params: Any

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", jax.tree.map(np.asarray, self.params))

    def __call__(self) -> GraphExplorationScores:
        return GraphExplorationScores(self.config, self.params)


__all__ = ["DecisionLog", "GCNScoresFactory", "GraphExplorationScores", "graph_state", "kept_nodes"]
