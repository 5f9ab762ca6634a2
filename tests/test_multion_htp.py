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
from longhot_mjx.errors import CheckpointError, ConfigError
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


@pytest.mark.slow
def test_htp_cnn_and_gcn_on_multion(tmp_path):
    # HTP-CNN and HTP-GCN on 3-ON: the transport variants' F_E sources through the m-ON adapter, the step
    # computing the F_E scores (CNN) or the F_A latents (GCN) of every frame. Untrained networks still find
    # both targets of the tiny episode (weighted exploration goes to some frontier; the oracle closeness
    # and colour object-nav do the rest); --set htp.* reaches the agents' config.
    import jax

    from longhot_mjx.agents.htp.autoencoder import AutoencoderConfig, LoadedAutoencoder, init_autoencoder
    from longhot_mjx.agents.htp.exploration import ExplorationConfig, init_exploration, save_exploration
    from longhot_mjx.agents.htp.gcn import GCNConfig, init_gcn
    from longhot_mjx.agents.htp.gcn_checkpoint import save_gcn

    fe_config = ExplorationConfig(features=8)
    fe = save_exploration(tmp_path / "fe", init_exploration(fe_config, jax.random.PRNGKey(3)), fe_config, 1)
    fa_config = AutoencoderConfig(widths=(4, 4, 4, 4), blocks=(1, 1, 1, 1), latent=32)
    fa = LoadedAutoencoder(
        tmp_path / "fa", fa_config, 0, init_autoencoder(fa_config, jax.random.PRNGKey(0)), "float32"
    )
    net = GCNConfig(max_nodes=8, hidden=8, layers=1)
    gcn = save_gcn(tmp_path / "gcn", init_gcn(net, jax.random.PRNGKey(1)), net, fa, step=1)
    a = tiny_multion_episode(targets=[[3.0, 2.0], [6.5, 1.5]], target_colors=[0, 3])
    config = MultiONConfig(num_objects=2, max_steps=600)
    for variant, path in (("cnn", fe), ("gcn", gcn)):
        name = f"htp-{variant}-oracle-closeness-colour-nav-multion"
        doc = evaluate_htp_multion_episodes(
            name, [a], config, exploration=str(path), htp_sets=["score_distance_weight=0.3"], batch_size=1
        )
        (rec,) = doc["records"]
        assert rec["success"] == 1.0 and rec["found"] == 2.0, (variant, rec)
        assert doc["htp"]["exploration"]["checkpoint"] == str(path), doc["htp"]
        assert doc["htp"]["htp_config"]["score_distance_weight"] == 0.3
        assert doc["htp"]["closeness_threshold"] == MULTION_THRESHOLD
    with pytest.raises(CheckpointError, match="needs an F_E checkpoint"):
        evaluate_htp_multion_episodes("htp-cnn-oracle-closeness-colour-nav-multion", [a], config)
    doc = evaluate_htp_multion_episodes(ORACLE_COLOUR, [a], config, htp_sets=["closeness_threshold=0.8"])
    assert doc["htp"]["closeness_threshold"] == 0.8


def test_multion_setup_of_htp_cnn_and_gcn(tmp_path):
    # The m-ON setup carries the variant's device side (F_E network, or F_A encoder for the GCN's latents),
    # its score source and the --set htp.* overrides (F_O^th stays m-ON's unless set).
    import jax

    from longhot_mjx.agents.htp.autoencoder import AutoencoderConfig, LoadedAutoencoder, init_autoencoder
    from longhot_mjx.agents.htp.exploration import ExplorationConfig, init_exploration, save_exploration
    from longhot_mjx.agents.htp.gcn import GCNConfig, init_gcn
    from longhot_mjx.agents.htp.gcn_checkpoint import save_gcn
    from longhot_mjx.agents.htp.gcn_scores import GraphExplorationScores
    from longhot_mjx.agents.htp.weighting import FrameExplorationScores
    from longhot_mjx.evaluation.htp_multion import _agent, make_multion_setup

    fe_config = ExplorationConfig(features=8)
    fe = save_exploration(tmp_path / "fe", init_exploration(fe_config, jax.random.PRNGKey(3)), fe_config, 1)
    fa_config = AutoencoderConfig(widths=(4, 4, 4, 4), blocks=(1, 1, 1, 1), latent=32)
    shapes = jax.eval_shape(lambda k: init_autoencoder(fa_config, k), jax.random.PRNGKey(0))
    fa_params = jax.tree.map(lambda x: np.zeros(x.shape, x.dtype), shapes)
    fa = LoadedAutoencoder(tmp_path / "fa", fa_config, 0, fa_params, "float32")
    net = GCNConfig(max_nodes=8, hidden=8, layers=1)
    gcn = save_gcn(tmp_path / "gcn", init_gcn(net, jax.random.PRNGKey(1)), net, fa, step=1)
    config = MultiONConfig(num_objects=2)
    cnn = make_multion_setup(
        "htp-cnn-oracle-closeness-colour-nav-multion",
        config,
        exploration=str(fe),
        htp_sets=["score_distance_weight=0.3"],
    )
    assert cnn.spec.exploration == fe_config and cnn.spec.autoencoder is None and "exploration" in cnn.params
    assert (
        cnn.htp_config.score_distance_weight == 0.3
        and cnn.htp_config.closeness_threshold == MULTION_THRESHOLD
    )
    assert isinstance(_agent(cnn).agent.exploration, FrameExplorationScores)
    g = make_multion_setup("htp-gcn-oracle-closeness-colour-nav-multion", config, exploration=str(gcn))
    assert g.spec.autoencoder == fa_config and g.spec.exploration is None and "autoencoder" in g.params
    assert isinstance(_agent(g).agent.exploration, GraphExplorationScores)
    nf = make_multion_setup(ORACLE_COLOUR, config, htp_sets=["closeness_threshold=0.8"])
    assert nf.htp_config.closeness_threshold == 0.8 and _agent(nf).agent.exploration is None
    with pytest.raises(ConfigError, match="takes no --exploration"):
        make_multion_setup(ORACLE_COLOUR, config, exploration=str(fe))
