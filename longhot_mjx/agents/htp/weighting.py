"""HTP's weighted frontier exploration (host-only, NumPy; paper §3.2.1): frontiers scored by the exploration
scores F_E of their parent node-directions.

"At each timestep during its execution, the exploration module selects a node-direction (i, theta) from the
topological graph that has the highest exploration score F_E. Its corresponding frontier S^(i, theta) is
then set as the goal location." The pieces:

* an *exploration-score source* (`ExplorationScores`) fills per-node-direction scores: `observe` runs once
  per step after the agent is localised (it may write graph slots it declares in ``slots``), `table` gives
  the float ``(N, D)`` scores when frontiers are chosen (NaN: none yet). HTP-CNN's source is
  `FrameExplorationScores`: the current frame's three CNN scores (``HTPObservation.exploration``, right /
  middle / left third of the view) stored at node-directions theta - 1, theta, theta + 1 of the current
  node, replacing what an earlier view from there stored. A GCN's source would compute Q-values over the
  whole graph in `table`, from the graph's slots and `frontier_mask`;
* `NodeDirectionScorer` gives each node-direction's representative frontier
  (`frontiers.node_direction_representatives`) the score of its node-direction, every other frontier
  ``-inf``; `WeightedFrontier` is the `frontiers.FrontierScorer` of the explore module over a source, with
  ties (node-directions of equal score) going to the frontier nearest the agent.

Parents come from a `frontiers.FrontierTracker` in ``segments`` mode (per-cell parents): with per-frontier
parents the explored area's boundary soon has one parent, and the scores would weight nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Protocol

import numpy as np

from longhot_mjx.agents.htp.exploration import DIRECTION_OFFSETS, NUM_RANGES
from longhot_mjx.agents.htp.frontiers import FrontierSet, node_direction_representatives
from longhot_mjx.agents.htp.graph import Localization, TopologicalGraph
from longhot_mjx.agents.htp.interface import HTPObservation

#: The graph slot of HTP-CNN's exploration scores (one per node-direction).
EXPLORATION_SLOT = "exploration"
#: Score per metre of Euclidean distance subtracted to break ties between equal node-direction scores.
TIE_BREAK = 1e-6


class NodeDirectionScorer:
    """Weighted frontier exploration: each node-direction's representative frontier gets its score.

    Args:
      scores: float ``(N, D)`` node-direction scores, or a callable returning them at scoring time (so
        they follow a graph as it grows). Node-directions beyond the table, or NaN, score `default`.
      default: score of a node-direction that has none yet.
    Other frontiers (not their node-direction's representative, unreachable, or without a parent) get
    ``-inf``.
    """

    def __init__(self, scores: np.ndarray | Callable[[], np.ndarray], default: float = 0.0):
        self._scores = scores
        self.default = float(default)

    @classmethod
    def from_graph(cls, graph: TopologicalGraph, slot: str, default: float = 0.0) -> NodeDirectionScorer:
        """Scores read from component 0 of a graph slot (unfilled node-directions score `default`)."""
        return cls(lambda: slot_table(graph, slot), default)

    def __call__(self, frontiers: FrontierSet, agent_xy: np.ndarray) -> np.ndarray:
        table = self._scores() if callable(self._scores) else self._scores
        flat = np.asarray(table, np.float64).reshape(-1)
        out = np.full(len(frontiers), -np.inf)
        for parent, k in node_direction_representatives(frontiers).items():
            value = flat[parent] if parent < len(flat) else np.nan
            out[k] = self.default if np.isnan(value) else value
        return out


def slot_table(graph: TopologicalGraph, slot: str) -> np.ndarray:
    """float64 ``(N, D)``: component 0 of a graph slot, NaN where it was never written."""
    values = graph.slot(slot)[..., 0].astype(np.float64)
    return np.where(graph.filled(slot), values, np.nan)


def frontier_mask(frontiers: FrontierSet, num_nodes: int, num_directions: int = 12) -> np.ndarray:
    """bool ``(num_nodes, D)``: node-directions with a representative frontier (the GCN's mask M)."""
    mask = np.zeros(num_nodes * num_directions, bool)
    idx = np.fromiter(node_direction_representatives(frontiers), np.int64)
    mask[idx[idx < len(mask)]] = True
    return mask.reshape(num_nodes, num_directions)


class ExplorationScores(Protocol):
    """A source of per-node-direction exploration scores F_E (see the module docstring)."""

    #: Graph slots (name -> vector size) the source writes; the agent declares them.
    slots: Mapping[str, int]

    def reset(self) -> None:
        """A new episode."""

    def observe(self, graph: TopologicalGraph, obs: HTPObservation, loc: Localization) -> None:
        """This step's observation, after the graph localised the agent at `loc`."""

    def table(self, graph: TopologicalGraph, frontiers: FrontierSet) -> np.ndarray:
        """float ``(N, D)`` the node-direction scores now (NaN: none), for choosing among `frontiers`."""
        ...


class FrameExplorationScores:
    """HTP-CNN's scores: each frame's three F_E outputs at node-directions theta - 1, theta, theta + 1.

    ``HTPObservation.exploration`` holds float ``(3,)`` scores for the right (-45..-15 degrees), middle and
    left (15..45) thirds of the view (`exploration.RANGE_NAMES`); the graph's directions count
    counter-clockwise, so the right third is direction theta - 1.
    """

    slots: Mapping[str, int] = {EXPLORATION_SLOT: 1}

    def reset(self) -> None:
        pass

    def observe(self, graph: TopologicalGraph, obs: HTPObservation, loc: Localization) -> None:
        if obs.exploration is None:
            raise ValueError("HTP-CNN needs HTPObservation.exploration (the batch step's F_E scores)")
        values = np.asarray(obs.exploration, np.float32).reshape(-1)
        if values.shape != (NUM_RANGES,) or not np.isfinite(values).all():
            raise ValueError(f"exploration scores must be {NUM_RANGES} finite numbers, got {values.tolist()}")
        dirs = loc.direction + np.asarray(DIRECTION_OFFSETS, np.int64)
        graph.write(EXPLORATION_SLOT, values[:, None], loc.node, dirs)

    def table(self, graph: TopologicalGraph, frontiers: FrontierSet) -> np.ndarray:
        return slot_table(graph, EXPLORATION_SLOT)


class WeightedFrontier:
    """The explore module's `frontiers.FrontierScorer` over an exploration-score source.

    Each node-direction's representative frontier scores its node-direction's score (`default` where none
    is stored), minus `distance_weight` (at least `TIE_BREAK`: equal scores go to the nearest frontier)
    per metre of Euclidean distance from the agent; every other frontier ``-inf``.
    """

    def __init__(
        self,
        source: ExplorationScores,
        graph: TopologicalGraph,
        default: float = 0.0,
        distance_weight: float = 0.0,
    ):
        self.source = source
        self.graph = graph
        self.default = float(default)
        self.distance_weight = max(float(distance_weight), TIE_BREAK)

    def __call__(self, frontiers: FrontierSet, agent_xy: np.ndarray) -> np.ndarray:
        table = self.source.table(self.graph, frontiers)
        scores = NodeDirectionScorer(table, self.default)(frontiers, agent_xy)
        if len(frontiers):
            dist = np.hypot(*(frontiers.points - np.asarray(agent_xy, np.float64)).T)
            scores = np.where(np.isfinite(scores), scores - self.distance_weight * dist, scores)
        return scores


__all__ = [
    "EXPLORATION_SLOT",
    "TIE_BREAK",
    "ExplorationScores",
    "FrameExplorationScores",
    "NodeDirectionScorer",
    "WeightedFrontier",
    "frontier_mask",
    "slot_table",
]
