"""HTP on m-ON: the transport agent driven by the object goal (docs/task.md §9.7; host-only, NumPy).

The paper adapts its transport policy to MultiON by giving the high-level controller the object goal
vector. This adapter does so without changing `HTPAgent`: each step it shows the agent an m-ON world as a
transport world in which the current target is the only target left and nothing is held (O_h all zeros,
O_g set for every other target). The controller then explores until the current target's best stored
closeness passes F_O^th and sends the pick-drop module to it (A* to its best node-direction, face it, the
object-nav policy); the module's PICKUP, emitted once the current frame's closeness for the target reaches
F_O^th, is the m-ON action FOUND (both are action 3). There is no container and no goal in an m-ON scene,
so their closeness is read as 0 and the controller never asks for them (nor for a DROP). Closeness the
agent stored for the other targets while it looked for the current one stays in its graph: a target seen
earlier is approached at once when it becomes current, which is what MultiON's map memory is for.

F_O^th is `MULTION_THRESHOLD` = 0.75 here (planar 1.25 m under the closeness labels' 1 - d / 5) instead of
the transport's 0.7 (1.5 m): a FOUND farther than the success distance ends the episode, and the rule
measures the geodesic distance, which exceeds the planar one around low furniture and by the fields'
interpolation near 1.5 m.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from longhot_mjx.agents.htp.agent import HTPAgent, HTPConfig, HTPDecision, HTPObservation, ObjectNav
from longhot_mjx.agents.htp.controller import CONTAINER, GOAL
from longhot_mjx.agents.htp.weighting import ExplorationScores
from longhot_mjx.env.config import DROP, PICKUP

#: F_O^th of HTP on m-ON (see the module docstring).
MULTION_THRESHOLD = 0.75
#: The m-ON action the pick-drop module's PICKUP stands for.
FOUND_ACTION = PICKUP


def multion_htp_config(base: HTPConfig, threshold: float = MULTION_THRESHOLD) -> HTPConfig:
    """`base` with F_O^th for m-ON."""
    return dataclasses.replace(base, closeness_threshold=threshold)


class MultiONHTPAgent:
    """One world's HTP on m-ON (see the module docstring).

    Args:
      config: the `HTPConfig` (use `multion_htp_config`); object_nav, exploration: as `HTPAgent`'s
        (an exploration-score source makes it HTP-CNN or HTP-GCN on m-ON).
    """

    def __init__(
        self,
        config: HTPConfig | None = None,
        object_nav: ObjectNav | None = None,
        exploration: ExplorationScores | None = None,
    ):
        self.agent = HTPAgent(config or multion_htp_config(HTPConfig()), object_nav, exploration)
        self.num_targets = 0

    @property
    def config(self) -> HTPConfig:
        return self.agent.config

    def reset(self, target_colours: Sequence[int]) -> None:
        """Start an episode whose targets, in the order they must be found, have these palette colours."""
        self.agent.reset(target_colours)
        self.num_targets = len(self.agent.target_colours)

    def step(self, obs: HTPObservation, current: int) -> HTPDecision:
        """The decision for this step; `obs.hand` and `obs.goal_state` are ignored (built from `current`,
        the index of the target to find next)."""
        m = self.num_targets
        if m == 0:
            raise ValueError("MultiONHTPAgent.step before reset")
        if not 0 <= int(current) < m:
            raise ValueError(f"current target {current} is outside 0..{m - 1} (the episode has ended)")
        closeness = np.array(obs.closeness, np.float64).reshape(-1)
        closeness[[CONTAINER, GOAL]] = 0.0
        others = np.arange(m) != int(current)
        view = dataclasses.replace(
            obs, hand=np.zeros(m + 1), goal_state=others.astype(np.float64), closeness=closeness
        )
        decision = self.agent.step(view)
        if decision.action == DROP:  # the controller cannot ask for it: no goal closeness
            raise AssertionError("HTP on m-ON chose DROP")
        return decision


__all__ = ["FOUND_ACTION", "MULTION_THRESHOLD", "MultiONHTPAgent", "multion_htp_config"]
