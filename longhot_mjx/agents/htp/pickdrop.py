"""HTP's pick-drop bookkeeping (host-only, NumPy): one attempt's state, and what the agent knows of its
sub-tasks' outcomes.

The pick-drop module (driven by `agent.HTPAgent`): A* to the node of the node-direction with the highest
stored closeness for ``o`` (the goal for Drop), turn to face that direction, then hand over to the
object-nav policy targeting ``o``. PICKUP (DROP for the goal) is emitted as soon as the *current* frame's
closeness for ``o`` is at least F_O^th (in every phase). After ``pick_drop_steps`` (T_p) object-nav steps,
or ``max_failed_pickups`` PICKUPs that left the hand unchanged, the module gives up and ``o`` counts as
undiscovered until a new frame scores it above F_O^th (`TaskState.give_up`).

Outcomes (the paper's "sub-task is successful when the hand state or goal state is changed";
`TaskState.check_outcome`): a PICKUP is checked at the next step against O_h; after a failed one the agent
takes ``retry_gap`` object-nav steps before trying again (e.g. the container stood nearer than the wanted
target, so the rules offered the container). A DROP empties the hands, the container included
(docs/task.md §4): at the goal the held targets are delivered and, with targets left (a drop while
revisiting), the container - now at the agent's feet - is picked straight back up; a DROP that delivered
nothing puts the items down here, so the agent picks them up again and counts the goal as undiscovered
until a new frame scores it above F_O^th. Such a drop also tells the agent that the goal is not within
reach of that spot: within ``failed_drop_radius`` of it the goal's closeness is read as 0 for the rest of
the episode (in the graph too, `TaskState.forget_goal_near`), so a closeness predictor that keeps scoring a
view of no goal above F_O^th cannot hold the agent in a drop / pick-up loop there.

Revisits (a case the paper leaves open; `TaskState.revisit_target`): an object seen only from farther than
1.5 m is never "discovered" (closeness > F_O^th), so with no frontier left the agent runs the pick-drop
module for the still-needed object with the highest stored closeness, however low.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from longhot_mjx.agents.htp.controller import CONTAINER, GOAL, NUM_OBJECTS, HighLevelAction
from longhot_mjx.agents.htp.graph import TopologicalGraph
from longhot_mjx.agents.htp.interface import CLOSENESS_SLOT, HTPConfig
from longhot_mjx.env.config import PICKUP


@dataclasses.dataclass
class PickDropAttempt:
    """State of one pick-drop attempt (for object `target`)."""

    target: int
    revisit: bool = False
    phase: str = "approach"  # approach -> orient -> object_nav
    node: int = -1
    direction: int = -1
    steps: int = 0  # steps spent approaching
    nav_steps: int = 0
    failed: int = 0
    wait: int = 0  # object-nav steps before the next PICKUP may be tried
    nav_fresh: bool = True


@dataclasses.dataclass
class TaskState:
    """The agent's sub-tasks in one episode: the running one, the attempt, and what failed where.

    Attributes:
      task: the running high-level sub-task (None before the first and after a give-up).
      pick: the running pick-drop attempt, or None.
      pending: ``(action, hand, goal, xy)`` before the last PICKUP / DROP, judged at the next step.
      recollect: PICKUPs still to emit after a DROP (items to take back).
      excluded: bool ``(10,)`` objects counted as undiscovered until a frame scores them above F_O^th.
      revisit_excluded: bool ``(10,)`` objects whose revisit failed (not revisited again).
      failed_drops: where DROPs delivered nothing (odometry frame).
    """

    task: HighLevelAction | None = None
    pick: PickDropAttempt | None = None
    pending: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None
    recollect: int = 0
    excluded: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(NUM_OBJECTS, bool))
    revisit_excluded: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(NUM_OBJECTS, bool))
    failed_drops: list[np.ndarray] = dataclasses.field(default_factory=list)

    def check_outcome(
        self, hand: np.ndarray, goal: np.ndarray, k: int, config: HTPConfig, graph: TopologicalGraph
    ) -> int | None:
        """Judge last step's PICKUP / DROP (K = `k` targets); an action when items must be picked up again."""
        assert self.pending is not None
        action, hand0, goal0, xy0 = self.pending
        self.pending = None
        changed = not np.array_equal(hand, hand0)
        if action == PICKUP:
            if self.recollect > 0:
                self.recollect = self.recollect - 1 if changed else 0
                return PICKUP if self.recollect > 0 else None
            if not changed and self.pick is not None:
                self.pick.failed += 1
                self.pick.wait = config.retry_gap
                if self.pick.failed >= config.max_failed_pickups:
                    self.give_up()
            return None
        # DROP: everything in hand went down; delivered where the goal was within reach.
        delivered = int(goal.sum() - goal0.sum())
        held_targets = int(hand0[:k].sum())
        dropped = held_targets + int(hand0[k])
        self.pick = None
        if held_targets > 0 and delivered == 0:  # not at the goal: pick it all up again
            self.excluded[GOAL] = True
            self.recollect = dropped
            self.forget_goal_near(xy0, config.failed_drop_radius, graph)
        elif hand0[k] and not goal.all():  # delivered (a revisit) with targets left: take the container back
            self.recollect = 1
        # `recollect` counts the PICKUPs still to emit, this one included.
        return PICKUP if self.recollect > 0 else None

    def forget_goal_near(self, xy: np.ndarray, radius: float, graph: TopologicalGraph) -> None:
        """Remember a failed drop at `xy`; zero the goal closeness stored at graph nodes within `radius`."""
        r = radius
        if r <= 0:
            return
        self.failed_drops.append(np.asarray(xy, np.float64).copy())
        table = graph.slot(CLOSENESS_SLOT)
        near = np.nonzero(np.hypot(*(graph.positions - xy).T) < r)[0] if len(table) else []
        d = graph.num_directions
        for node in near:
            rows = np.array(table[node], np.float32)
            rows[:, GOAL] = 0.0
            graph.write(CLOSENESS_SLOT, rows, int(node), np.arange(d))

    def without_failed_drops(self, score: np.ndarray, xy: np.ndarray, radius: float) -> np.ndarray:
        """`score` with the goal's closeness set to 0 within `radius` of a failed drop."""
        if radius > 0 and any(float(np.hypot(*(xy - p))) < radius for p in self.failed_drops):
            score = score.copy()
            score[GOAL] = 0.0
        return score

    def give_up(self) -> None:
        """End the running attempt; its object counts as undiscovered (or is not revisited again)."""
        assert self.pick is not None
        obj = self.pick.target
        if self.pick.revisit:
            self.revisit_excluded[obj] = True
        else:
            self.excluded[obj] = True
        self.pick = None

    def revisit_target(
        self,
        hand: np.ndarray,
        goal: np.ndarray,
        target_colours: np.ndarray,
        hand_capacity: int,
        best_closeness: np.ndarray,
    ) -> int | None:
        """The still-needed object with the highest stored closeness above 0 (None if there is none).

        `hand` bool (K + 1,), `goal` bool (K,), `target_colours` int (K,), `best_closeness` (10,).
        """
        k = len(target_colours)
        held = hand[:k]
        n_held = int(held.sum())
        remaining = ~goal & ~held
        wanted = np.zeros(NUM_OBJECTS, bool)
        if hand[k] or n_held < hand_capacity:
            wanted[target_colours[remaining]] = True
        if n_held > 0:
            wanted[GOAL] = True
        if n_held == 0 and not hand[k] and remaining.any():
            wanted[CONTAINER] = True
        best = np.where(wanted & ~self.revisit_excluded, best_closeness, 0.0)
        return int(np.argmax(best)) if best.max() > 0 else None


__all__ = ["PickDropAttempt", "TaskState"]
