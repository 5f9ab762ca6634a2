"""F_A's latents at the node-directions of HTP's topological graph (host-only, NumPy; paper §3.1.1).

The paper's node feature V_i is the concatenation of its D = 12 node-direction features V_{i, theta}, each
"updated to the image feature vector" F_A(rgb) of the latest frame taken at node i facing theta. The graph
(`graph.TopologicalGraph`) holds per-node-direction vectors in named slots; this module declares F_A's slot
(``"feature"``, 32 floats: `graph.FEATURE_SLOT`, `graph.FEATURE_SIZE`) and fills and reads it, so the agent
needs two calls:

  add_latent_slot(graph)             once, after making the graph (a no-op if the slot is there)
  store_latent(graph, latent)        every step, after ``graph.update(xy, yaw, t)``: the frame's latent
                                     (F_A's `encode` of the frame, float (32,)) replaces the current
                                     node-direction's

and the GCN reads the features back per graph (`latent_table`, `node_features`) or as a fixed-size padded
batch (`pad_graph`, `stack_graphs`: arrays of fixed shapes that a jitted network takes without recompiling
as graphs grow).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from longhot_mjx.agents.htp.graph import FEATURE_SIZE, FEATURE_SLOT, TopologicalGraph

LATENT_SLOT = FEATURE_SLOT


def add_latent_slot(graph: TopologicalGraph, size: int = FEATURE_SIZE) -> None:
    """Declare the latent slot (``"feature"``, `size` floats per node-direction) on `graph` if absent.

    A slot already there must have this size (`ValueError` otherwise).
    """
    have = graph.slot_sizes.get(LATENT_SLOT)
    if have is None:
        graph.add_slot(LATENT_SLOT, size)
    elif have != int(size):
        raise ValueError(f"the graph's {LATENT_SLOT!r} slot holds {have} floats, not {size}")


def store_latent(graph: TopologicalGraph, latent: np.ndarray) -> None:
    """Write a frame's latent float (size,) at the graph's current node-direction (replacing what was there).

    Call after ``graph.update`` of the pose the frame was taken from. Non-finite values are refused.
    """
    z = np.asarray(latent, np.float32).reshape(-1)
    if not np.isfinite(z).all():
        raise ValueError("latent has non-finite values")
    if graph.current_node < 0:
        raise ValueError("store_latent before the graph's first update")
    graph.write(LATENT_SLOT, z)


def latent_table(graph: TopologicalGraph) -> tuple[np.ndarray, np.ndarray]:
    """(float32 (N, D, size) latents, bool (N, D) filled) of every node-direction (0 where never seen)."""
    return np.array(graph.slot(LATENT_SLOT)), np.array(graph.filled(LATENT_SLOT))


def node_features(graph: TopologicalGraph, slots: Sequence[str] = (LATENT_SLOT,)) -> np.ndarray:
    """float32 (N, D * F): each node's node-direction vectors of `slots` concatenated, direction-major
    (direction 0's slots, then direction 1's, ...), F the slots' total size: the paper's V_i."""
    parts = [np.asarray(graph.slot(s), np.float32) for s in slots]
    per_dir = (
        np.concatenate(parts, axis=-1) if parts else np.zeros((graph.num_nodes, graph.num_directions, 0))
    )
    return per_dir.reshape(graph.num_nodes, -1).astype(np.float32)


@dataclasses.dataclass(frozen=True)
class PaddedGraph:
    """One graph in arrays of fixed size M (nodes beyond N are padding, all zero / False).

    Attributes:
      features: float32 (M, D, F) the node-direction vectors of the chosen slots, concatenated.
      filled: bool (M, D) node-directions whose first chosen slot was written.
      node_mask: bool (M,) real nodes. adjacency: float32 (M, M) symmetric 0/1, zero diagonal.
      last_visit: int32 (M,) last step each node was current (-1 for padding). current: int32 () node.
    """

    features: np.ndarray
    filled: np.ndarray
    node_mask: np.ndarray
    adjacency: np.ndarray
    last_visit: np.ndarray
    current: np.ndarray


def pad_graph(graph: TopologicalGraph, max_nodes: int, slots: Sequence[str] = (LATENT_SLOT,)) -> PaddedGraph:
    """The graph padded to `max_nodes` nodes (`ValueError` if it has more)."""
    n, d = graph.num_nodes, graph.num_directions
    if n > max_nodes:
        raise ValueError(f"the graph has {n} nodes, more than max_nodes={max_nodes}")
    if not slots:
        raise ValueError("pad_graph needs at least one slot")
    size = sum(graph.slot_sizes[s] for s in slots)
    feats = np.zeros((max_nodes, d, size), np.float32)
    feats[:n] = np.concatenate([graph.slot(s) for s in slots], axis=-1)
    filled = np.zeros((max_nodes, d), bool)
    filled[:n] = graph.filled(slots[0])
    mask = np.zeros(max_nodes, bool)
    mask[:n] = True
    adj = np.zeros((max_nodes, max_nodes), np.float32)
    adj[:n, :n] = graph.adjacency
    last = np.full(max_nodes, -1, np.int32)
    last[:n] = graph.last_visit
    return PaddedGraph(feats, filled, mask, adj, last, np.int32(graph.current_node))


def stack_graphs(graphs: Sequence[PaddedGraph]) -> PaddedGraph:
    """A batch of padded graphs of one size: every field with a leading axis B."""
    if not graphs:
        raise ValueError("stack_graphs needs at least one graph")
    fields = [f.name for f in dataclasses.fields(PaddedGraph)]
    return PaddedGraph(**{k: np.stack([getattr(g, k) for g in graphs]) for k in fields})


__all__ = [
    "LATENT_SLOT",
    "PaddedGraph",
    "add_latent_slot",
    "latent_table",
    "node_features",
    "pad_graph",
    "stack_graphs",
    "store_latent",
]
