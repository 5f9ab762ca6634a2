"""HTP-GCN: the padded graph, the network's masking and equivariance, the score source, r^e and the Q-learning
update, the checkpoint and the method's refusals (tiny graphs; seconds)."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from longhot_mjx.agents.htp.agent import HTPAgent, HTPObservation
from longhot_mjx.agents.htp.frontiers import FrontierSet
from longhot_mjx.agents.htp.gcn import GCNConfig, GraphState, init_gcn, q_values
from longhot_mjx.agents.htp.gcn_scores import GraphExplorationScores, graph_state, kept_nodes
from longhot_mjx.agents.htp.graph import TopologicalGraph
from longhot_mjx.agents.htp.interface import CLOSENESS_SLOT
from longhot_mjx.agents.htp.mapping import FREE, MapWindow
from longhot_mjx.agents.htp.node_latents import LATENT_SLOT
from longhot_mjx.agents.htp.weighting import WeightedFrontier, frontier_mask
from longhot_mjx.errors import CheckpointError

SMALL = GCNConfig(max_nodes=5, num_directions=12, latent=4, closeness=3, hidden=8)


def small_graph() -> TopologicalGraph:
    """Nodes 0 (0, 0), 1 (3, 0), 2 (3, 3): edges 0-1 and 1-2; the agent ends at node 2 facing direction 3."""
    g = TopologicalGraph(slots={LATENT_SLOT: 4, CLOSENESS_SLOT: 3})
    for t, (xy, yaw) in enumerate((([0, 0], 0.0), ([3, 0], 0.0), ([3, 3], np.pi / 2))):
        g.update(np.array(xy, float), yaw, t)
        g.write(LATENT_SLOT, np.full(4, t + 1.0))
        g.write(CLOSENESS_SLOT, np.array([0.1 * (t + 1), 0.0, 0.5]))
    return g


def fake_set(points, parents) -> FrontierSet:
    win = MapWindow.from_state(np.full((80, 80), FREE), 0.1)
    points = np.asarray(points, np.float64)
    f = len(points)
    return FrontierSet(
        cells=win.to_cell(points),
        owner=np.arange(f),
        sizes=np.ones(f, np.int64),
        centroids=points,
        points=points,
        point_cells=win.to_cell(points),
        reachable=np.ones(f, bool),
        parents=np.asarray(parents, np.int64),
        window=win,
    )


def test_padded_graph_by_hand():
    g = small_graph()
    mask = np.zeros((3, 12), bool)
    mask[0, 6] = mask[2, 3] = True
    state, nodes = graph_state(g, mask, SMALL)
    assert nodes.tolist() == [0, 1, 2]
    assert state.features.shape == (5, 12, SMALL.in_features) == (5, 12, 9)
    # node 1, direction 0: latent 2, closeness (0.2, 0, 0.5), no frontier, not the current node
    np.testing.assert_allclose(state.features[1, 0], [2, 2, 2, 2, 0.2, 0, 0.5, 0, 0], rtol=1e-6)
    assert (
        state.features[2, 3, 7] == 1 and state.features[2, :, 8].all() and not state.features[:2, :, 8].any()
    )
    assert state.features[0, 6, 7] == 1 and state.features[:, :, 7].sum() == 2
    want = np.zeros((5, 5))
    want[0, 1] = want[1, 0] = want[1, 2] = want[2, 1] = 1
    np.testing.assert_array_equal(state.adjacency, want)
    assert state.node_mask.tolist() == [True, True, True, False, False]
    assert not state.features[3:].any() and state.action_mask.sum() == 2
    # Too many nodes: the most recently visited are kept (node 0, visited first, is dropped).
    state2, nodes2 = graph_state(g, mask, dataclasses.replace(SMALL, max_nodes=2))
    assert kept_nodes(g, 2).tolist() == nodes2.tolist() == [1, 2]
    assert state2.adjacency.tolist() == [[0, 1], [1, 0]] and state2.action_mask.sum() == 1
    with pytest.raises(ValueError, match="'closeness' slot of 10 floats, the graph has 3"):
        graph_state(g, mask, dataclasses.replace(SMALL, closeness=10))


def random_state(rng, config: GCNConfig, n: int) -> GraphState:
    m, d = config.max_nodes, config.num_directions
    feats = np.zeros((m, d, config.in_features), np.float32)
    feats[:n] = rng.normal(size=(n, d, config.in_features))
    adj = np.zeros((m, m), np.float32)
    a = (rng.random((n, n)) < 0.5).astype(np.float32)
    a = np.triu(a, 1)
    adj[:n, :n] = a + a.T
    node = np.arange(m) < n
    act = np.zeros((m, d), bool)
    act[:n] = rng.random((n, d)) < 0.3
    act[0, 0] = True
    return GraphState(feats, adj, node, act)


def test_network_shapes_masking_and_node_permutation():
    rng = np.random.default_rng(0)
    params = init_gcn(SMALL, jax.random.PRNGKey(0))
    s = random_state(rng, SMALL, 3)
    batch = jax.tree.map(lambda x: np.stack([x, x]), s)
    q = np.asarray(q_values(params, batch, SMALL))
    assert q.shape == (2, 5, 12)
    assert np.isinf(q[:, ~s.action_mask]).all() and np.isfinite(q[:, s.action_mask]).all()
    # Valid nodes moved to other rows among the padding: the same Q-values, moved with them.
    perm = np.array([4, 1, 3, 0, 2])  # new row r holds old row perm[r]
    moved = GraphState(
        s.features[perm], s.adjacency[np.ix_(perm, perm)], s.node_mask[perm], s.action_mask[perm]
    )
    q2 = np.asarray(q_values(params, moved, SMALL))
    np.testing.assert_allclose(q2, q[0][perm], rtol=1e-5, atol=1e-6)
    # Padding features do not reach valid nodes (padding rows have no edges).
    noisy = dataclasses.replace(s, features=s.features + (~s.node_mask)[:, None, None] * 5.0)
    np.testing.assert_allclose(np.asarray(q_values(params, noisy, SMALL)), q[0], rtol=1e-5, atol=1e-6)
    # ...but an edge does change them: the adjacency is used.
    cut = dataclasses.replace(s, adjacency=np.zeros_like(s.adjacency))
    assert not np.allclose(np.asarray(q_values(params, cut, SMALL))[s.action_mask], q[0][s.action_mask])


class FixedQ(GraphExplorationScores):
    """The source with the network replaced by a table of Q-values per padded row and direction."""

    def __init__(self, q: np.ndarray, **kw):
        super().__init__(SMALL, None, **kw)
        self.q = q

    def q_table(self, state):
        return np.where(state.action_mask, self.q, -np.inf).astype(np.float32)


def test_source_argmax_picks_the_expected_frontier():
    g = small_graph()
    q = np.zeros((5, 12))
    q[0, 6], q[2, 3], q[1, 9] = 2.0, 1.0, 5.0  # node 1 direction 9 has no frontier: ignored
    frontiers = fake_set([[-1.0, 0.5], [3.0, 3.5], [3.5, 3.0]], [0 * 12 + 6, 2 * 12 + 3, 2 * 12 + 0])
    source = FixedQ(q)
    table = source.table(g, frontiers)
    assert table.shape == (3, 12) and np.isnan(table[1]).all()
    assert table[0, 6] == 2.0 and table[2, 3] == 1.0 and table[2, 0] == 0.0
    scores = WeightedFrontier(source, g)(frontiers, np.array([3.0, 3.0]))
    assert int(np.argmax(scores)) == 0  # the far frontier of the best node-direction, not the near ones
    assert frontier_mask(frontiers, 3).sum() == 3

    class Log:
        def __init__(self):
            self.decisions = []

        def decision(self, state, action):
            self.decisions.append(action)

    log = Log()
    FixedQ(q, log=log).table(g, frontiers)
    FixedQ(q, epsilon=1.0, seed=1, log=log).table(g, frontiers)
    assert log.decisions[0] == 6 and log.decisions[1] in (6, 2 * 12 + 3, 2 * 12 + 0)


def test_agent_stores_latents_only_for_a_source_that_uses_them():
    obs = HTPObservation(
        depth=np.full((8, 8), 2.0),
        odometry=np.zeros(3),
        hand=np.zeros(5),
        goal_state=np.zeros(4),
        closeness=np.zeros(10),
        detections=np.zeros((10, 3)),
        latent=np.arange(32, dtype=np.float32),
    )
    net = GCNConfig(max_nodes=8)
    agent = HTPAgent(exploration=GraphExplorationScores(net, init_gcn(net, jax.random.PRNGKey(0))))
    agent.reset([0, 1, 2, 3])
    agent.step(obs)
    np.testing.assert_array_equal(agent.graph.slot(LATENT_SLOT)[0, 0], np.arange(32))
    with pytest.raises(ValueError, match="HTPObservation.latent is needed"):
        agent.step(dataclasses.replace(obs, latent=None))
    plain = HTPAgent()
    plain.reset([0, 1, 2, 3])
    plain.step(obs)
    assert LATENT_SLOT not in plain.graph.slot_sizes


def test_rewards_transitions_and_one_update_lowers_the_td_loss():
    from longhot_mjx.training.gcn import (
        EpisodeLog,
        GCNTrainConfig,
        ReplayBuffer,
        init_qstate,
        make_update,
        td_loss,
    )

    cfg = GCNTrainConfig(network=SMALL, gamma=0.5, r_found=1.0, r_slack=-0.1, r_success=2.0, lr=1e-2)
    log = EpisodeLog(cfg)
    rng = np.random.default_rng(0)
    s0, s1 = random_state(rng, SMALL, 2), random_state(rng, SMALL, 3)

    def obs(close):
        c = np.zeros(10)
        c[list(close)] = 0.5
        return HTPObservation(np.zeros((2, 2)), np.zeros(3), np.zeros(2), np.zeros(1), c)

    log.step(obs([]))  # before any decision: no transition gets it
    log.decision(s0, 3)
    log.step(obs([0]))  # found 1: -0.1 + 1
    log.step(obs([0, 8]))  # found 1 more: gamma * (0.9)
    log.decision(s1, 7)
    log.step(obs([0, 8, 9]))  # all K + 2 = 3 found: -0.1 + 1 + 2, terminal
    log.decision(s0, 1)  # after success: ignored
    log.reset()
    t0, t1 = log.transitions
    assert (t0.action, t1.action) == (3, 7) and t0.next_state is s1 and t1.next_state is None
    assert t0.reward == pytest.approx(0.9 + 0.5 * 0.9) and t0.discount == pytest.approx(0.25)
    assert t1.reward == pytest.approx(2.9) and (log.found, log.successes, log.decisions) == (3, 1, 2)
    buf = ReplayBuffer(SMALL, 4)
    for t in (t0, t1):
        buf.add(t)
    batch = buf.take(np.array([0, 1]))
    assert batch["discount"].tolist() == pytest.approx([0.25, 0.0])
    q = init_qstate(init_gcn(SMALL, jax.random.PRNGKey(1)), cfg)
    before = float(td_loss(q.params, q.target, batch, SMALL, cfg.huber_delta)[0])
    q2, m = make_update(cfg)(q, batch)
    after = float(td_loss(q2.params, q.target, batch, SMALL, cfg.huber_delta)[0])
    assert float(m["loss"]) == pytest.approx(before, rel=1e-5) and after < before


def test_checkpoint_round_trip_and_refusals(tmp_path, capsys):
    from longhot_mjx.agents.htp.autoencoder import AutoencoderConfig, LoadedAutoencoder, init_autoencoder
    from longhot_mjx.agents.htp.exploration import ExplorationConfig, init_exploration, save_exploration
    from longhot_mjx.agents.htp.gcn_checkpoint import load_gcn, save_gcn
    from longhot_mjx.env.config import EnvConfig
    from longhot_mjx.evaluation.htp_setup import make_setup
    from longhot_mjx.evaluation.registry import get_method

    fa_config = AutoencoderConfig(widths=(4, 4, 4, 4), latent=32)
    # Zeros of the F_A's shapes (no compilation of its initialiser): the checkpoint only stores them.
    shapes = jax.eval_shape(lambda k: init_autoencoder(fa_config, k), jax.random.PRNGKey(0))
    fa_params = jax.tree.map(lambda x: np.zeros(x.shape, x.dtype), shapes)
    fa = LoadedAutoencoder(tmp_path / "fa", fa_config, 7, fa_params, "float32")
    net = GCNConfig(max_nodes=8)
    params = init_gcn(net, jax.random.PRNGKey(2))
    path = save_gcn(tmp_path / "gcn", params, net, fa, step=3)
    loaded = load_gcn(path)
    assert loaded.step == 3 and loaded.config == net and loaded.autoencoder.step == 7
    a, b = jax.tree.leaves(params)[0], jax.tree.leaves(loaded.params)[0]
    np.testing.assert_allclose(np.asarray(b), np.asarray(a).astype(np.float16), rtol=1e-3)
    gcn = "htp-gcn-oracle-closeness-colour-nav"
    setup = make_setup(gcn, EnvConfig(num_objects=3), exploration=str(path))
    assert setup.spec.autoencoder == fa_config and setup.scores().uses_latents
    method = get_method("htp-gcn")
    assert "--exploration" in method.flags and method.default_exploration == "gcn_cpu"
    fe_config = ExplorationConfig(features=8)
    fe = save_exploration(tmp_path / "fe", init_exploration(fe_config, jax.random.PRNGKey(3)), fe_config, 1)
    with pytest.raises(CheckpointError, match="holds a 'exploration' model, not 'gcn'"):
        make_setup(gcn, EnvConfig(num_objects=3), exploration=str(fe))
    with pytest.raises(CheckpointError, match="holds a 'gcn' model, not 'exploration'"):
        make_setup("htp-cnn-oracle-closeness-colour-nav", EnvConfig(num_objects=3), exploration=str(path))
    from longhot_mjx import cli

    argv = ["evaluate", "--method", gcn, "--split", "test", "--episodes", "1", "--workers", "1"]
    assert cli.main([*argv, "--exploration", str(fe), "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds a 'exploration' model, not 'gcn'" in err
    import shutil

    shutil.rmtree(path / "autoencoder")
    with pytest.raises(CheckpointError, match=r"its F_A \(autoencoder/\) is missing"):
        load_gcn(path)
    with pytest.raises(CheckpointError, match="needs an HTP-GCN checkpoint"):
        make_setup(gcn, EnvConfig(num_objects=3))


@pytest.mark.slow
def test_collection_in_agent_processes_gives_the_same_transitions(tmp_path):
    """Q-learning's collection (`evaluation.gcn_train.collect`, epsilon-greedy, each slot seeded by itself)
    records the same transitions and episodes with its agents in this process or in two worker processes,
    whose logs come back through `evaluate_htp_pool`'s harvest."""
    from envkit import tiny_episode
    from longhot_mjx.agents.htp.autoencoder import AutoencoderConfig, LoadedAutoencoder, init_autoencoder
    from longhot_mjx.env.config import EnvConfig
    from longhot_mjx.env.pool import build_pool
    from longhot_mjx.evaluation.gcn_train import collect
    from longhot_mjx.training.gcn import GCNTrainConfig

    fa_config = AutoencoderConfig(widths=(4, 4, 4, 4), blocks=(1, 1, 1, 1), latent=32)
    fa_params = init_autoencoder(fa_config, jax.random.PRNGKey(0))
    fa = LoadedAutoencoder(tmp_path / "fa", fa_config, 0, fa_params, "float32")
    net = GCNConfig(max_nodes=8, latent=32, closeness=10, hidden=8, layers=1)
    params = init_gcn(net, jax.random.PRNGKey(1))
    pool = build_pool([tiny_episode(episode_id=f"tiny-{i}", start_yaw=0.7 * i) for i in range(3)])
    env = EnvConfig(num_objects=3, collision="analytic", max_steps=120)
    runs = []
    for processes in (0, 2):
        cfg = GCNTrainConfig(network=net, batch_size=3, epsilon_start=0.5, processes=processes, groups=1)
        runs.append(collect(cfg, pool, env, fa, params, round_index=1))
    (logs_a, rec_a), (logs_b, rec_b) = runs
    assert rec_a == rec_b and len(logs_a) == len(logs_b) == 3
    assert sum(log.decisions for log in logs_a) > 3  # several decisions per episode, some random
    for la, lb in zip(logs_a, logs_b, strict=True):
        assert (la.steps, la.decisions, la.found, la.episodes) == (
            lb.steps,
            lb.decisions,
            lb.found,
            lb.episodes,
        )
        assert [(t.action, t.reward, t.discount) for t in la.transitions] == [
            (t.action, t.reward, t.discount) for t in lb.transitions
        ]
        for ta, tb in zip(la.transitions, lb.transitions, strict=True):
            for field in ("features", "adjacency", "node_mask", "action_mask"):
                np.testing.assert_array_equal(getattr(ta.state, field), getattr(tb.state, field))
