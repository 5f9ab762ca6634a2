"""HTP's high-level controller: the supplement's rules, table-driven."""

from __future__ import annotations

import numpy as np
import pytest

from longhot_mjx.agents.htp.controller import (
    CONTAINER,
    EXPLORE,
    GOAL,
    NUM_OBJECTS,
    HighLevelAction,
    TaskKnowledge,
    high_level_action,
)

# Three targets of palette colours 5, 1, 6.
COLOURS = [5, 1, 6]


def knowledge(held=(0, 0, 0), container=False, delivered=(0, 0, 0), seen=(), excluded=()):
    score = np.zeros(NUM_OBJECTS)
    for obj, s in dict(seen).items():
        score[obj] = s
    ex = np.zeros(NUM_OBJECTS, bool)
    ex[list(excluded)] = True
    return TaskKnowledge(
        np.array(COLOURS), np.array(held, bool), container, np.array(delivered, bool), score, ex
    )


PICK = lambda o: HighLevelAction("pickup", o)  # noqa: E731
DROP = HighLevelAction("drop", GOAL)

CASES = [
    # (description, knowledge, expected)
    ("nothing seen: explore", knowledge(), EXPLORE),
    ("a target below the threshold: explore", knowledge(seen={5: 0.69}), EXPLORE),
    ("exactly the threshold is not above it", knowledge(seen={5: 0.7}), EXPLORE),
    ("a target seen: pick it", knowledge(seen={5: 0.8}), PICK(5)),
    ("two seen: the closer one", knowledge(seen={5: 0.75, 6: 0.9}), PICK(6)),
    ("a colour not in the episode is ignored", knowledge(seen={3: 0.95}), EXPLORE),
    ("the goal alone, hands empty: explore", knowledge(seen={GOAL: 0.9}), EXPLORE),
    (
        "empty hands and the container seen: container first",
        knowledge(seen={CONTAINER: 0.8, 5: 0.95}),
        PICK(CONTAINER),
    ),
    (
        "holding one target, container seen: the other target",
        knowledge(held=(1, 0, 0), seen={CONTAINER: 0.9, 1: 0.8}),
        PICK(1),
    ),
    ("holding one, the held one is not picked again", knowledge(held=(1, 0, 0), seen={5: 0.9}), EXPLORE),
    (
        "two held, no container: drop at a discovered goal",
        knowledge(held=(1, 1, 0), seen={GOAL: 0.8, 6: 0.9}),
        DROP,
    ),
    ("two held, goal unknown: explore for it", knowledge(held=(1, 1, 0), seen={6: 0.9}), EXPLORE),
    (
        "container held: no capacity limit",
        knowledge(held=(1, 1, 0), container=True, seen={GOAL: 0.8, 6: 0.9}),
        PICK(6),
    ),
    (
        "every remaining target held: drop",
        knowledge(held=(0, 0, 1), delivered=(1, 1, 0), seen={GOAL: 0.9}),
        DROP,
    ),
    (
        "every remaining target held, goal unknown: explore",
        knowledge(held=(0, 0, 1), delivered=(1, 1, 0)),
        EXPLORE,
    ),
    ("delivered targets are not picked", knowledge(delivered=(1, 0, 0), seen={5: 0.9, 1: 0.8}), PICK(1)),
    ("an excluded object counts as not found", knowledge(seen={5: 0.9, 1: 0.8}, excluded=[5]), PICK(1)),
    ("an excluded goal: no drop", knowledge(held=(1, 1, 0), seen={GOAL: 0.9}, excluded=[GOAL]), EXPLORE),
    (
        "all delivered: nothing to do",
        knowledge(delivered=(1, 1, 1), seen={CONTAINER: 0.9, GOAL: 0.9}),
        EXPLORE,
    ),
    ("holding the container only, target seen", knowledge(container=True, seen={1: 0.71}), PICK(1)),
]


@pytest.mark.parametrize(("what", "know", "expected"), CASES, ids=[c[0] for c in CASES])
def test_high_level_rules(what, know, expected):
    assert high_level_action(know) == expected, what


def test_threshold_and_capacity_are_parameters():
    assert high_level_action(knowledge(seen={5: 0.5}), threshold=0.4) == PICK(5)
    know = knowledge(held=(1, 1, 0), seen={6: 0.9, GOAL: 0.9})
    assert high_level_action(know, hand_capacity=3) == PICK(6)


def test_bad_shapes_raise():
    bad = TaskKnowledge(np.array([1, 2]), np.zeros(3, bool), False, np.zeros(3, bool), np.zeros(NUM_OBJECTS))
    with pytest.raises(ValueError, match="share one shape"):
        high_level_action(bad)
    bad = TaskKnowledge(np.array([1]), np.zeros(1, bool), False, np.zeros(1, bool), np.zeros(3))
    with pytest.raises(ValueError, match="best_closeness"):
        high_level_action(bad)
    with pytest.raises(ValueError, match="takes a target"):
        HighLevelAction("pickup")
