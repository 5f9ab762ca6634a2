"""HTP's ablations (host-only, NumPy): the randomised parts that replace a learned or planned one, and the
per-episode random stream they draw from.

The switches themselves are `interface.HTPConfig` fields (``graph_memory``, ``random_closeness``,
``random_exploration``, ``random_nav_fraction`` for the paper's four ablations; ``revisit_when_explored``,
``sweep_radius``, ``wander``, ``look_around_steps``, ``failed_drop_radius``, ``undither``,
``frontier_switch_margin`` and ``frontier_candidates`` for the additions to NearestFrontier the paper does
not have); `agent.HTPAgent` reads them. This module holds what they plug in:

* `episode_rng`: the agent's random stream of one episode, from the evaluation's seed and the episode's
  index in the evaluated set (the key of the object-nav policy's sampling too), so an ablated run gives
  the same records for the same seed whatever the batch, groups or processes. Nothing draws from it while
  every random switch is off, so the default agent's decisions are those it took before the switches
  existed.
* `RandomFrontier`: the frontier scorer of NearestFrontier's "random exploration scores": each candidate
  frontier scores a uniform number in [0, 1) at each scoring (NearestFrontier has no F_E to replace, so
  the nearest-path rule is what becomes random). The agent then keeps its goal frontier until it is
  reached and looked around, found unreachable or no longer borders unknown space (as score-weighted
  exploration does, ``weighted_commit``), since a goal redrawn at every scoring would only turn the
  agent back and forth.
* `RandomExplorationScores`: the same ablation for score-weighted exploration (HTP-CNN, or any
  `weighting.ExplorationScores` source): the source's per-node-direction table is replaced by uniform
  numbers in [0, 1) at each scoring; the source still observes every frame, so its graph slots stay what
  pictures show.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from longhot_mjx.agents.htp.frontiers import FrontierSet
from longhot_mjx.agents.htp.graph import Localization, TopologicalGraph
from longhot_mjx.agents.htp.interface import HTPObservation
from longhot_mjx.agents.htp.weighting import ExplorationScores
from longhot_mjx.env.config import FORWARD, TURN_LEFT, TURN_RIGHT

#: The actions a random object-nav step takes (the object-nav policy's own action set).
NAV_ACTIONS = (FORWARD, TURN_LEFT, TURN_RIGHT)


def episode_rng(seed: int | Sequence[int] | None) -> np.random.Generator:
    """The agent's random stream of one episode: ``(evaluation seed, episode index)`` (or any int or
    sequence of non-negative ints; None: seed 0)."""
    entropy = 0 if seed is None else seed
    if isinstance(entropy, int | np.integer):
        entropy = [int(entropy)]
    values = [int(v) for v in entropy]
    if any(v < 0 for v in values):
        raise ValueError(f"an episode seed needs non-negative integers, got {values}")
    return np.random.default_rng(np.random.SeedSequence(values))


class RandomFrontier:
    """Frontier scorer: a uniform number in [0, 1) for each reachable frontier (unreachable ``-inf``).

    Args:
      rng: a callable returning the running episode's `np.random.Generator` (the agent's, re-made at
        every reset).
    """

    def __init__(self, rng):
        self._rng = rng

    def __call__(self, frontiers: FrontierSet, agent_xy: np.ndarray) -> np.ndarray:
        draws = self._rng().random(len(frontiers))
        return np.where(frontiers.reachable, draws, -np.inf)


class RandomExplorationScores:
    """An exploration-score source whose table is uniform noise in [0, 1) (see the module docstring).

    Args:
      source: the source it stands in for (its slots are declared and observed as before).
      rng: a callable returning the running episode's `np.random.Generator`.
    """

    def __init__(self, source: ExplorationScores, rng):
        self.source = source
        self._rng = rng
        self.slots: Mapping[str, int] = source.slots

    def reset(self) -> None:
        self.source.reset()

    def observe(self, graph: TopologicalGraph, obs: HTPObservation, loc: Localization) -> None:
        self.source.observe(graph, obs, loc)

    def table(self, graph: TopologicalGraph, frontiers: FrontierSet) -> np.ndarray:
        return self._rng().random((graph.num_nodes, graph.num_directions))


__all__ = ["NAV_ACTIONS", "RandomExplorationScores", "RandomFrontier", "episode_rng"]
