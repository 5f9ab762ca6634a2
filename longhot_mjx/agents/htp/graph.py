"""HTP's topological graph of places and node-directions (host-only, NumPy; paper §3.1.1, docs/task.md §7).

Nodes are places where the agent stood, in the odometry frame of `mapping` (metres; yaw counter-clockwise
from the start heading). Each update (`TopologicalGraph.update`) localises the agent at the nearest node
(Euclidean distance of the planar positions; the lowest index on a tie); when no node lies within
``node_distance`` (``l_th`` = 2 m: a distance of exactly 2 m is within), a new node is added at the agent's
position and becomes the current node. When the current node changes (including to a new node), an
undirected edge joins the previous and the new current node. Each node keeps the last step at which it
was the current node (as VGM does; -1 for never, which cannot happen after its creation).

Node-directions: ``D`` (12) directions of ``360 / D`` degrees per node. Direction ``k`` is centred on the
heading ``k * 360 / D`` degrees (counter-clockwise from the odometry x axis, the start heading): direction 0
is centred on the start heading and spans [-15, 15) degrees, direction 3 faces the start's left. The agent
turns only by 30 degrees, so with ``D = 12`` its heading always lies at a direction's centre. A
node-direction ``(i, k)`` also has the flat index ``i * D + k`` (`node_direction`), the form frontiers store.

Slots: named per-node-direction vectors (float32 ``(N, D, size)`` plus a filled mask ``(N, D)``), e.g.
``"feature"`` (the auto-encoder's 32-d latent F_A, the default slot), an exploration score (size 1) or the
closeness scores of every object. `write` fills the current node-direction (or given ones); unfilled
entries read 0.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

#: The default slot: the auto-encoder latent of docs/task.md §7.
FEATURE_SLOT = "feature"
FEATURE_SIZE = 32


def heading_to_direction(yaw: float | np.ndarray, num_directions: int = 12) -> int | np.ndarray:
    """Direction bin(s) of heading(s) `yaw` (radians): the nearest direction centre ``k * 2 pi / D``.

    Returns an int for a scalar, else int64 of `yaw`'s shape. A heading half-way between two centres goes
    to the counter-clockwise one.
    """
    width = 2 * math.pi / num_directions
    bins = np.floor(np.asarray(yaw, np.float64) / width + 0.5).astype(np.int64) % num_directions
    return int(bins) if bins.ndim == 0 else bins


def direction_to_heading(direction: int | np.ndarray, num_directions: int = 12) -> float | np.ndarray:
    """Centre heading(s) in radians, in [-pi, pi), of direction bin(s)."""
    a = np.asarray(direction, np.float64) * (2 * math.pi / num_directions)
    a = (a + math.pi) % (2 * math.pi) - math.pi
    return float(a) if a.ndim == 0 else a


@dataclasses.dataclass(frozen=True)
class GraphConfig:
    """Attributes: node_distance (m, ``l_th``), num_directions (``D``)."""

    node_distance: float = 2.0
    num_directions: int = 12

    def __post_init__(self) -> None:
        if not self.node_distance > 0:
            raise ValueError(f"node_distance must be positive, got {self.node_distance}")
        if self.num_directions < 1:
            raise ValueError(f"num_directions must be >= 1, got {self.num_directions}")


@dataclasses.dataclass(frozen=True)
class Localization:
    """Where an update put the agent.

    Attributes:
      node: the current node. direction: the current direction bin.
      new_node: the node was created by this update. new_edge: this update added an edge.
      previous_node: the current node before the update (-1 at the first).
    """

    node: int
    direction: int
    new_node: bool
    new_edge: bool
    previous_node: int


class TopologicalGraph:
    """The graph of one episode: node positions, edges, last visits and node-direction slots.

    Args:
      config: `GraphConfig`.
      slots: name -> vector size of the per-node-direction slots (default ``{"feature": 32}``).
    """

    def __init__(self, config: GraphConfig | None = None, slots: Mapping[str, int] | None = None):
        self.config = config or GraphConfig()
        self._slot_sizes: dict[str, int] = {}
        self._capacity = 16
        self._slots: dict[str, np.ndarray] = {}
        self._filled: dict[str, np.ndarray] = {}
        for name, size in (slots if slots is not None else {FEATURE_SLOT: FEATURE_SIZE}).items():
            self.add_slot(name, size)
        self.reset()

    # ------------------------------------------------------------------------------------- structure
    def reset(self) -> None:
        """Remove every node (a new episode); slots stay declared."""
        cap, d = self._capacity, self.config.num_directions
        self._n = 0
        self._pos = np.zeros((cap, 2), np.float64)
        self._last = np.full(cap, -1, np.int64)
        self._adj = np.zeros((cap, cap), bool)
        for name, size in self._slot_sizes.items():
            self._slots[name] = np.zeros((cap, d, size), np.float32)
            self._filled[name] = np.zeros((cap, d), bool)
        self.current_node = -1
        self.current_direction = -1

    def add_slot(self, name: str, size: int) -> None:
        """Declare a per-node-direction slot of float32 vectors of `size`."""
        if name in self._slot_sizes:
            raise ValueError(f"slot {name!r} already exists")
        if int(size) < 1:
            raise ValueError(f"slot {name!r} needs a size >= 1, got {size}")
        self._slot_sizes[name] = int(size)
        self._slots[name] = np.zeros((self._capacity, self.config.num_directions, int(size)), np.float32)
        self._filled[name] = np.zeros((self._capacity, self.config.num_directions), bool)

    def _grow(self) -> None:
        old, cap = self._capacity, 2 * self._capacity

        def pad(a: np.ndarray, fill: float | int | bool = 0) -> np.ndarray:
            out = np.full((cap, *a.shape[1:]), fill, a.dtype)
            out[:old] = a
            return out

        self._pos = pad(self._pos)
        self._last = pad(self._last, -1)
        adj = np.zeros((cap, cap), bool)
        adj[:old, :old] = self._adj
        self._adj = adj
        self._slots = {k: pad(v) for k, v in self._slots.items()}
        self._filled = {k: pad(v, False) for k, v in self._filled.items()}
        self._capacity = cap

    def _add_node(self, xy: np.ndarray) -> int:
        if self._n == self._capacity:
            self._grow()
        i = self._n
        self._pos[i] = xy
        self._n += 1
        return i

    # ------------------------------------------------------------------------------------- updates
    def update(self, xy: np.ndarray, yaw: float, step: int) -> Localization:
        """Localise the agent at map-frame `xy` (2,) with heading `yaw` (rad) at time `step`.

        Adds a node when none lies within ``node_distance``, an edge on a change of node, and records
        the visit. Returns the `Localization`.
        """
        p = np.asarray(xy, np.float64).reshape(-1)
        if p.shape != (2,) or not np.isfinite(p).all() or not math.isfinite(float(yaw)):
            raise ValueError(f"need a finite position (2,) and yaw, got {np.asarray(xy).tolist()} and {yaw}")
        node, dist = self.nearest_node(p)
        new_node = node < 0 or dist > self.config.node_distance
        if new_node:
            node = self._add_node(p)
        prev = self.current_node
        new_edge = prev >= 0 and prev != node and not self._adj[prev, node]
        if prev >= 0 and prev != node:
            self._adj[prev, node] = self._adj[node, prev] = True
        self.current_node = node
        self.current_direction = heading_to_direction(float(yaw), self.config.num_directions)
        self._last[node] = int(step)
        return Localization(node, self.current_direction, bool(new_node), bool(new_edge), prev)

    def write(
        self,
        name: str,
        value: np.ndarray | float,
        node: int | None = None,
        directions: int | Sequence[int] | np.ndarray | None = None,
    ) -> None:
        """Store `value` in slot `name` at `node` (default: current) and `directions` (default: current).

        Args:
          value: float ``(size,)`` (or a scalar for size 1) written to every direction given, or
            ``(len(directions), size)`` one row per direction.
          directions: a bin or bins; taken modulo D (so ``theta - 1`` and ``theta + 1`` wrap around).
        """
        if name not in self._slot_sizes:
            raise KeyError(f"no slot {name!r}; slots: {sorted(self._slot_sizes)}")
        node = self.current_node if node is None else int(node)
        if not 0 <= node < self._n:
            raise IndexError(f"node {node} does not exist ({self._n} nodes)")
        if directions is None:
            directions = self.current_direction
        dirs = np.atleast_1d(np.asarray(directions, np.int64)) % self.config.num_directions
        size = self._slot_sizes[name]
        val = np.asarray(value, np.float32)
        if val.ndim == 0 and size == 1:
            val = val.reshape(1)
        if val.shape == (size,):
            val = np.broadcast_to(val, (len(dirs), size))
        if val.shape != (len(dirs), size):
            raise ValueError(
                f"slot {name!r} takes ({size},) or ({len(dirs)}, {size}) values, got {np.shape(value)}"
            )
        self._slots[name][node, dirs] = val
        self._filled[name][node, dirs] = True

    # ------------------------------------------------------------------------------------- queries
    def nearest_node(self, xy: np.ndarray) -> tuple[int, float]:
        """The nearest node to map-frame `xy` (2,) and its distance; ``(-1, inf)`` for an empty graph."""
        if self._n == 0:
            return -1, math.inf
        d = np.hypot(*(self._pos[: self._n] - np.asarray(xy, np.float64)).T)
        i = int(np.argmin(d))
        return i, float(d[i])

    @property
    def num_nodes(self) -> int:
        return self._n

    @property
    def num_directions(self) -> int:
        return self.config.num_directions

    @property
    def slot_sizes(self) -> dict[str, int]:
        """name -> vector size of every slot."""
        return dict(self._slot_sizes)

    @property
    def positions(self) -> np.ndarray:
        """float64 ``(N, 2)`` map-frame node positions (read-only)."""
        return _readonly(self._pos[: self._n])

    @property
    def last_visit(self) -> np.ndarray:
        """int64 ``(N,)`` last step at which each node was the current node (read-only)."""
        return _readonly(self._last[: self._n])

    @property
    def adjacency(self) -> np.ndarray:
        """bool ``(N, N)`` symmetric adjacency, False on the diagonal (read-only)."""
        return _readonly(self._adj[: self._n, : self._n])

    @property
    def edges(self) -> np.ndarray:
        """int64 ``(E, 2)`` edges ``(i, j)`` with ``i < j``, sorted."""
        i, j = np.nonzero(np.triu(self.adjacency))
        return np.stack([i, j], axis=-1).astype(np.int64)

    def neighbours(self, node: int) -> np.ndarray:
        """int64 ``(k,)`` nodes joined to `node`."""
        return np.nonzero(self.adjacency[int(node)])[0].astype(np.int64)

    def slot(self, name: str) -> np.ndarray:
        """float32 ``(N, D, size)`` values of slot `name` (read-only; 0 where never written)."""
        if name not in self._slots:
            raise KeyError(f"no slot {name!r}; slots: {sorted(self._slot_sizes)}")
        return _readonly(self._slots[name][: self._n])

    def filled(self, name: str) -> np.ndarray:
        """bool ``(N, D)``: which node-directions of slot `name` were written."""
        if name not in self._filled:
            raise KeyError(f"no slot {name!r}; slots: {sorted(self._slot_sizes)}")
        return _readonly(self._filled[name][: self._n])

    def node_direction(self, node: int | np.ndarray, direction: int | np.ndarray) -> int | np.ndarray:
        """Flat index ``node * D + direction % D`` of node-direction(s)."""
        d = self.config.num_directions
        out = np.asarray(node, np.int64) * d + np.asarray(direction, np.int64) % d
        return int(out) if out.ndim == 0 else out

    def split_node_direction(self, index: int | np.ndarray) -> tuple[int | np.ndarray, int | np.ndarray]:
        """``(node, direction)`` of flat node-direction index(es)."""
        node, direction = np.divmod(np.asarray(index, np.int64), self.config.num_directions)
        if node.ndim == 0:
            return int(node), int(direction)
        return node, direction


def _readonly(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


__all__ = [
    "FEATURE_SIZE",
    "FEATURE_SLOT",
    "GraphConfig",
    "Localization",
    "TopologicalGraph",
    "direction_to_heading",
    "heading_to_direction",
]
