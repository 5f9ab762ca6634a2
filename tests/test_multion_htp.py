"""HTP on m-ON (docs/task.md §9.7): the adapter drives the transport agent by the current target, and the
host loop finds the targets of tiny-flat episodes in order (oracle closeness, colour object-nav)."""

from __future__ import annotations

import numpy as np
import pytest

from longhot_mjx.agents.htp.agent import HTPObservation
from longhot_mjx.agents.htp.controller import CONTAINER, GOAL
from longhot_mjx.agents.htp.multion import FOUND_ACTION, MULTION_THRESHOLD, MultiONHTPAgent
from longhot_mjx.env.config import DROP, PICKUP
from longhot_mjx.env.multion import FOUND, MultiONConfig
from longhot_mjx.errors import ConfigError
from longhot_mjx.evaluation.htp_multion import evaluate_htp_multion_episodes
from multion_kit import tiny_multion_episode

ORACLE_COLOUR = "htp-nearest-frontier-oracle-closeness-colour-nav-multion"


def _obs(closeness: np.ndarray) -> HTPObservation:
    return HTPObservation(
        depth=np.full((64, 64), 5.0, np.float32),
        odometry=np.zeros(3),
        hand=np.zeros(0),
        goal_state=np.zeros(0),
        closeness=closeness,
    )


def test_the_adapter_finds_only_the_current_target():
    assert FOUND_ACTION == PICKUP == FOUND
    colours = [4, 1, 6]
    score = np.zeros(10)
    score[[1, CONTAINER, GOAL]] = 0.95  # target 1 (colour 1), a container and a goal: none is current
    agent = MultiONHTPAgent()
    agent.reset(colours)
    for _ in range(5):
        d = agent.step(_obs(score), current=0)
        assert d.action not in (FOUND, DROP), d.info.get("mode")
    # Target 0 (colour 4) scored above F_O^th by the current frame: discovered, and FOUND at once.
    score[4] = MULTION_THRESHOLD + 0.01
    assert agent.step(_obs(score), current=0).action == FOUND
    # Below the threshold (planar 1.25 m under the labels' 1 - d / 5) it does not call FOUND.
    fresh = MultiONHTPAgent()
    fresh.reset(colours)
    score[4] = MULTION_THRESHOLD - 0.02
    assert fresh.step(_obs(score), current=0).action != FOUND
    # Once target 0 is found the current target is 1, already seen: FOUND there.
    assert agent.step(_obs(score), current=1).action == FOUND
    with pytest.raises(ValueError, match="outside 0..2"):
        agent.step(_obs(score), current=3)


def test_htp_finds_the_targets_in_order():
    # Two episodes through one slot (the second starts when the first ends): target 0 ahead in the left
    # room and target 1 behind the partition; then the same two in the other order.
    a = tiny_multion_episode(targets=[[3.0, 2.0], [6.5, 1.5]], target_colors=[0, 3])
    b = tiny_multion_episode(
        episode_id="multion-tiny-1", targets=[[6.5, 1.5], [3.0, 2.0]], target_colors=[3, 0]
    )
    config = MultiONConfig(num_objects=2, max_steps=600)
    doc = evaluate_htp_multion_episodes(ORACLE_COLOUR, [a, b], config, batch_size=1, seed=0)
    for rec in doc["records"]:
        assert rec["success"] == 1.0 and rec["found"] == 2.0 and rec["false_found"] == 0.0, rec
        assert 0.0 < rec["spl"] <= 1.0 and rec["steps"] < 600
    assert [r["episode_id"] for r in doc["records"]] == ["multion-tiny-0", "multion-tiny-1"]
    assert doc["htp"]["closeness_threshold"] == MULTION_THRESHOLD and doc["htp"]["agent_steps"] > 0
    assert doc["htp"]["closeness"].startswith("oracle") and doc["task"] == "multion"
    with pytest.raises(ConfigError, match="takes no --checkpoint"):
        evaluate_htp_multion_episodes(ORACLE_COLOUR, [a], config, checkpoint="somewhere")
