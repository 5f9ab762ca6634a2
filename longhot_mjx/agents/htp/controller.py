"""HTP's high-level controller pi^H (paper §3.2.1 and supplement "High-level Controller"; host-only).

A pure function of what the agent knows: which targets it holds and has delivered (from the hand and goal
states O_h, O_g, mapped to palette colours by the episode's target colours), whether it holds the container,
and the best closeness score seen so far for every object over the graph's node-directions. An object is
*discovered* when that score exceeds F_O^th (0.7 by default, docs/task.md §7).

Objects are the closeness predictor's outputs: palette colour 0 .. K_MAX-1 for targets, `CONTAINER`
(= K_MAX) and `GOAL` (= K_MAX + 1).

Rules, in order (the supplement's, plus the two cases it leaves open, marked *):
  1. Holding as many targets as the hands take (2, no container) - or *every target still to deliver* -
     -> Drop if the goal is discovered, else Explore.
  2. Hands empty and the container discovered (and not held) -> Pickup[container].
  3. A discovered target neither held nor delivered -> Pickup[the one with the highest closeness].
  4. *Holding something with nothing left to pick up that is discovered*: Explore (the goal may be found
     on the way; rule 1 applies once every remaining target is held).
  5. Otherwise Explore.
Objects the pick-drop module gave up on are passed as `excluded` and count as undiscovered until seen
again (the agent clears the exclusion when a new view scores them above F_O^th).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from longhot_mjx.scenes.objects import K_MAX

CONTAINER = K_MAX
GOAL = K_MAX + 1
NUM_OBJECTS = K_MAX + 2

Kind = Literal["explore", "pickup", "drop"]


@dataclasses.dataclass(frozen=True)
class HighLevelAction:
    """``kind`` and, for pickup and drop, ``target`` (an object id: colour, `CONTAINER` or `GOAL`)."""

    kind: Kind
    target: int | None = None

    def __post_init__(self) -> None:
        if (self.kind == "explore") != (self.target is None):
            raise ValueError(f"{self.kind} takes {'no' if self.kind == 'explore' else 'a'} target")


EXPLORE = HighLevelAction("explore")


@dataclasses.dataclass(frozen=True)
class TaskKnowledge:
    """What the controller decides from (host NumPy).

    Attributes:
      target_colours: int (K,) palette colour of each episode target (the task names its targets).
      held: bool (K,) O_h's target part; holds_container: O_h's container entry.
      delivered: bool (K,) O_g.
      best_closeness: float (NUM_OBJECTS,) the highest closeness stored for each object in the graph.
      excluded: bool (NUM_OBJECTS,) objects the pick-drop module last gave up on.
    """

    target_colours: np.ndarray
    held: np.ndarray
    holds_container: bool
    delivered: np.ndarray
    best_closeness: np.ndarray
    excluded: np.ndarray | None = None


def high_level_action(
    knowledge: TaskKnowledge, threshold: float = 0.7, hand_capacity: int = 2
) -> HighLevelAction:
    """The next sub-task (see the module docstring for the rules)."""
    k = knowledge
    colours = np.asarray(k.target_colours, np.int64)
    held = np.asarray(k.held, bool)
    delivered = np.asarray(k.delivered, bool)
    if not (colours.shape == held.shape == delivered.shape):
        raise ValueError(
            "target_colours, held, delivered must share one shape, got "
            f"{colours.shape}, {held.shape}, {delivered.shape}"
        )
    score = np.asarray(k.best_closeness, np.float64)
    if score.shape != (NUM_OBJECTS,):
        raise ValueError(f"best_closeness must be ({NUM_OBJECTS},), got {score.shape}")
    excluded = np.zeros(NUM_OBJECTS, bool) if k.excluded is None else np.asarray(k.excluded, bool)
    found = (score > threshold) & ~excluded

    n_held = int(held.sum())
    remaining = ~delivered
    hands_full = (n_held >= hand_capacity and not k.holds_container) or (
        n_held > 0 and not (remaining & ~held).any()
    )
    if hands_full:
        return HighLevelAction("drop", GOAL) if found[GOAL] else EXPLORE
    if n_held == 0 and not k.holds_container and found[CONTAINER] and remaining.any():
        return HighLevelAction("pickup", CONTAINER)
    todo = remaining & ~held & found[colours]
    if todo.any():
        best = colours[todo][np.argmax(score[colours[todo]])]
        return HighLevelAction("pickup", int(best))
    return EXPLORE
