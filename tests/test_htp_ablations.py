"""HTP's ablation switches (`HTPConfig`, `agents.htp.ablations`) on hand-made observations and one tiny run,
`--set htp.KEY=VALUE`, and the grid runner's cells, resume and report (bench/ablations.py, on fake
metrics.json files)."""

from __future__ import annotations

import importlib.util
import json
import math
import shlex
import sys
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from envkit import tiny_episode
from longhot_mjx.agents.htp.ablations import (
    NAV_ACTIONS,
    RandomExplorationScores,
    RandomFrontier,
    episode_rng,
)
from longhot_mjx.agents.htp.agent import DELEGATE, HTPAgent, HTPConfig, HTPObservation
from longhot_mjx.agents.htp.astar import MOVING, REACHED
from longhot_mjx.agents.htp.controller import NUM_OBJECTS
from longhot_mjx.agents.htp.frontiers import FrontierSet
from longhot_mjx.agents.htp.graph import GraphConfig, TopologicalGraph
from longhot_mjx.agents.htp.weighting import EXPLORATION_SLOT, FrameExplorationScores, slot_table
from longhot_mjx.env.config import DROP, FORWARD, PICKUP, TURN_LEFT, TURN_RIGHT, EnvConfig

COLOURS = [3, 5]
RED = COLOURS[0]
ORACLE_COLOUR = "htp-nearest-frontier-oracle-closeness-colour-nav"


def _obs(pose, closeness=None, hand=None) -> HTPObservation:
    """A free world's view (nothing within range of the depth) at `pose`."""
    score = np.zeros(NUM_OBJECTS, np.float32)
    for obj, v in (closeness or {}).items():
        score[obj] = v
    return HTPObservation(
        depth=np.full((16, 16), 5.0, np.float32),
        odometry=np.asarray(pose, np.float64),
        hand=np.zeros(len(COLOURS) + 1) if hand is None else np.asarray(hand, np.float64),
        goal_state=np.zeros(len(COLOURS)),
        closeness=score,
    )


def _agent(seed=(0, 0), **config) -> HTPAgent:
    agent = HTPAgent(HTPConfig(**config))
    agent.reset(COLOURS, seed)
    return agent


def _walk(agent: HTPAgent, steps: int, closeness=None) -> list:
    """`steps` decisions, the pose moved by each FORWARD / turn (a free world)."""
    pose, out = np.zeros(3), []
    for _ in range(steps):
        d = agent.step(_obs(pose, closeness))
        out.append(d)
        if d.action == FORWARD:
            pose[:2] += 0.25 * np.array([math.cos(pose[2]), math.sin(pose[2])])
        elif d.action in (TURN_LEFT, TURN_RIGHT):
            pose[2] += math.radians(30 if d.action == TURN_LEFT else -30)
    return out


# -- the paper's four ---------------------------------------------------------------------------------


def _seen_then_away(agent: HTPAgent):
    """Red seen in range at the start (a PICKUP that fails), then the agent 3 m away sees nothing."""
    assert agent.step(_obs([0.0, 0.0, 0.0], {RED: 0.72})).action == PICKUP
    return agent.step(_obs([3.0, 0.0, 0.0]))


def test_without_the_graph_pick_drop_hands_over_to_object_nav_where_the_agent_stands():
    with_graph = _agent()
    d = _seen_then_away(with_graph)
    assert d.info["mode"] == "approach" and d.action != DELEGATE  # A* back to the stored node-direction
    assert with_graph.node_closeness()[:, RED].max() == pytest.approx(0.72)

    no_graph = _agent(graph_memory=False)
    d = _seen_then_away(no_graph)
    assert d.info["mode"] == "object_nav" and d.action == DELEGATE and d.nav_target == RED
    # It still knows red was discovered (the controller's Pickup[red]), not where: no node stores it.
    assert d.info["high_level"].target == RED
    assert no_graph.best_closeness()[RED] == pytest.approx(0.72)
    assert no_graph.node_closeness().max() == 0.0


def test_random_closeness_replaces_each_frame_and_follows_the_episode_seed():
    stream = episode_rng((7, 2)).random((3, NUM_OBJECTS))
    agent = _agent(seed=(7, 2), random_closeness=True)
    pose = np.zeros(3)
    for t in range(3):  # turning on the spot: each frame lands on its own node-direction
        d = agent.step(_obs(pose))
        stored = agent.graph.slot("closeness")[d.info["node"], d.info["direction"]]
        np.testing.assert_allclose(stored, stream[t], rtol=1e-6)
        pose[2] += math.radians(30)
    # Random scores above F_O^th make the agent PICKUP / DROP with nothing near; the real zeros never do.
    assert not {PICKUP, DROP} & {d.action for d in _walk(_agent(), 30)}
    acts = [d.action for d in _walk(_agent(seed=(7, 2), random_closeness=True), 30)]
    assert {PICKUP, DROP} & set(acts)
    assert acts == [d.action for d in _walk(_agent(seed=(7, 2), random_closeness=True), 30)]
    assert acts != [d.action for d in _walk(_agent(seed=(8, 2), random_closeness=True), 30)]


def test_random_exploration_scores_frontiers_uniformly_and_commits_to_the_goal():
    class Frontiers:  # what the scorer reads of a `FrontierSet`
        reachable = np.array([True, False, True])

        def __len__(self):
            return 3

    scores = RandomFrontier(lambda: episode_rng(5))(Frontiers(), np.zeros(2))
    assert scores[1] == -np.inf and np.all((scores[[0, 2]] >= 0) & (scores[[0, 2]] < 1))
    np.testing.assert_array_equal(scores[[0, 2]], episode_rng(5).random(3)[[0, 2]])

    nearest = _walk(_agent(), 5)
    rand = _walk(_agent(random_exploration=True), 5)
    assert all(s < 0 for d in nearest for s in d.info["frontier_scores"])  # minus the path length (m)
    assert all(0 <= s < 1 for d in rand for s in d.info["frontier_scores"])
    assert _agent(random_exploration=True).explorer.commit and not _agent().explorer.commit

    # Score-weighted exploration: the source still observes, its table is noise at every scoring.
    graph = TopologicalGraph(GraphConfig(), {EXPLORATION_SLOT: 1})
    loc = graph.update(np.zeros(2), 0.0, 0)
    src = RandomExplorationScores(FrameExplorationScores(), lambda: episode_rng(1))
    src.observe(graph, SimpleNamespace(exploration=np.array([0.1, 0.2, 0.3])), loc)
    assert np.nanmax(slot_table(graph, EXPLORATION_SLOT)) == pytest.approx(0.3)
    table = src.table(graph, None)
    assert table.shape == (1, 12) and not np.isin(table, [0.1, 0.2, 0.3]).any()


def test_random_object_nav_replaces_that_fraction_of_its_steps_deterministically():
    def nav_steps(fraction, seed=(0, 0)):
        agent = _agent(seed=seed, graph_memory=False, random_nav_fraction=fraction, pick_drop_steps=90)
        _seen_then_away(agent)
        return [agent.step(_obs([3.0, 0.0, 0.0])) for _ in range(80)]

    assert {d.action for d in nav_steps(0.0)} == {DELEGATE}
    assert all(d.action in NAV_ACTIONS and d.info["random_nav"] for d in nav_steps(1.0))
    half = [d.action for d in nav_steps(0.5)]
    assert 25 <= sum(a != DELEGATE for a in half) <= 55
    assert half == [d.action for d in nav_steps(0.5)]
    assert half != [d.action for d in nav_steps(0.5, seed=(0, 1))]


# -- our additions --------------------------------------------------------------------------------------


def test_wander_off_keeps_the_given_up_objects_when_nothing_is_left():
    for wander in (True, False):
        agent = _agent(wander=wander)
        agent.explorer.explore = lambda *a, **k: None  # no frontier, nothing to sweep or revisit
        agent.explorer.sweep = lambda *a, **k: None
        agent.tasks.excluded[RED] = True
        d = agent.step(_obs(np.zeros(3)))
        assert d.action == TURN_LEFT and d.info["mode"] == ("wander" if wander else "idle")
        assert agent.tasks.excluded[RED] == (not wander)


def test_undither_off_keeps_the_controllers_turns():
    for undither, third in ((True, FORWARD), (False, TURN_LEFT)):
        agent = _agent(undither=undither)
        turns = iter([TURN_LEFT, TURN_RIGHT, TURN_LEFT])

        def decide(*args, agent=agent, turns=turns):
            agent.info["waypoint"] = np.array([1.0, 0.3])
            return next(turns)

        agent._decide = decide
        acts = [agent.step(_obs(np.zeros(3))).action for _ in range(3)]
        assert acts == [TURN_LEFT, TURN_RIGHT, third]


def _frontiers(points, parents) -> FrontierSet:
    """A hand-made `FrontierSet` (reachable points; the explore module reads no cells of them here)."""
    n = len(points)
    pts = np.asarray(points, np.float64)
    return FrontierSet(
        cells=np.zeros((n, 2), np.int64),
        owner=np.arange(n),
        sizes=np.ones(n, np.int64),
        centroids=pts,
        points=pts,
        point_cells=np.zeros((n, 2), np.int64),
        reachable=np.ones(n, bool),
        parents=np.asarray(parents, np.int64),
        window=None,
    )


def _rigged_explorer(agent: HTPAgent, monkeypatch, fs: FrontierSet, scores, status=MOVING):
    """The agent's explorer seeing the frontiers `fs` scored `scores`, its A* answering `status`."""
    import longhot_mjx.agents.htp.explore as explore

    monkeypatch.setattr(explore, "detect_frontiers", lambda *a: None)
    agent.tracker.update = lambda *a: fs
    agent.explorer.scorer = lambda frontiers, xy: np.asarray(scores, np.float64)[: len(frontiers)]
    agent.controller.step = lambda *a, **k: SimpleNamespace(status=status, action=FORWARD, waypoint=None)
    return agent.explorer


def test_revisit_off_sweeps_instead_of_going_back_to_a_far_sighting():
    for revisit in (True, False):
        agent = _agent(revisit_when_explored=revisit)
        agent.explorer.explore = lambda *a, **k: None  # no frontier left
        agent.explorer.sweep = lambda obs, pose, info, **k: info.update(mode="sweep") or TURN_RIGHT
        d = agent.step(_obs(np.zeros(3), {RED: 0.3}))  # red seen only from afar (below F_O^th)
        if revisit:
            assert agent.tasks.pick.revisit and d.info["target"] == RED and d.info["mode"] != "sweep"
        else:
            assert agent.tasks.pick is None and d.info["mode"] == "sweep" and d.action == TURN_RIGHT


def test_sweep_off_never_drives_to_unvisited_places():
    for radius, expect in ((3.0, "sweep"), (None, None)):
        agent = _agent(sweep_radius=radius)
        _walk(agent, 3)  # a free view 5 m ahead: places farther than 3 m from the one node
        info = {}
        action = agent.explorer.sweep(_obs(np.zeros(3)), np.zeros(3), info)
        assert info.get("mode") == expect and (action is None) == (radius is None)


def test_look_around_off_gives_a_reached_frontier_up_at_once(monkeypatch):
    for steps in (12, 0):
        agent = _agent(look_around_steps=steps)
        ex = _rigged_explorer(agent, monkeypatch, _frontiers([[2.0, 0.0]], [0]), [-2.0], status=REACHED)
        ex.state.frontier_goal = np.array([2.0, 0.0])
        info = {}
        action = ex._drive(_obs(np.zeros(3)), np.zeros(3), 0, info)
        if steps:
            assert action == TURN_LEFT and info["mode"] == "look_around" and not ex.state.blacklist
        else:
            assert action is None and len(ex.state.blacklist) == 1 and ex.state.frontier_goal is None


def test_switch_margin_zero_takes_any_nearer_frontier(monkeypatch):
    for margin, kept in ((1.0, True), (0.0, False)):
        agent = _agent(frontier_switch_margin=margin)
        fs = _frontiers([[2.0, 0.0], [0.0, 2.5]], [0, 3])
        ex = _rigged_explorer(agent, monkeypatch, fs, [-2.0, -2.5])  # the new one 0.5 m nearer
        ex.state.frontier_goal = np.array([0.0, 2.5])
        ex.state.since_select = agent.config.frontier_every  # score again now
        ex.explore(_obs(np.zeros(3)), np.zeros(3), 0, {})
        assert np.allclose(ex.state.frontier_goal, [0.0, 2.5] if kept else [2.0, 0.0])


def test_representatives_let_one_frontier_per_node_direction_compete(monkeypatch):
    fs = _frontiers([[2.0, 0.0], [2.2, 0.2], [2.4, 0.4], [0.0, 3.0]], [5, 5, 5, 8])
    for candidates, finite in (("all", [0, 1, 2, 3]), ("representatives", [1, 3])):
        agent = _agent(frontier_candidates=candidates)
        ex = _rigged_explorer(agent, monkeypatch, fs, [-1.0, -2.0, -3.0, -4.0])
        scores = ex._frontier_scores(fs, np.zeros(2))
        assert np.flatnonzero(np.isfinite(scores)).tolist() == finite


# -- --set htp.KEY=VALUE and a run ----------------------------------------------------------------------


def test_htp_settings_reach_the_config_and_bad_ones_name_their_key(tmp_path, capsys):
    from longhot_mjx.cli import main
    from longhot_mjx.commands.settings import split_htp_settings
    from longhot_mjx.evaluation.htp_setup import htp_config_for

    env, htp = split_htp_settings(["max_steps=9", "htp.sweep_radius=null", " htp.graph.node_distance=3"])
    assert env == ["max_steps=9"] and htp == ["sweep_radius=null", "graph.node_distance=3"]
    cfg = htp_config_for(EnvConfig(hand_capacity=3), [*htp, "frontier_candidates=representatives"])
    assert cfg.sweep_radius is None and cfg.graph.node_distance == 3.0 and cfg.hand_capacity == 3
    assert cfg.frontier_candidates == "representatives" and cfg.controller.mark_collisions is False
    assert htp_config_for(EnvConfig()) == htp_config_for(EnvConfig(), [])
    base = ["evaluate", "--split", "test", "--episodes", "1"]
    cases = [
        (["--method", ORACLE_COLOUR, "--set", "htp.grph_memory=false"], "unknown key 'htp.grph_memory'"),
        (["--method", ORACLE_COLOUR, "--set", "htp.random_nav_fraction=2"], "'htp.random_nav_fraction'"),
        (["--method", ORACLE_COLOUR, "--set", "htp.wander=maybe"], "'htp.wander': expected bool"),
        (["--method", "scripted", "--set", "htp.wander=false"], "is not an HTP variant"),
    ]
    for extra, message in cases:
        assert main([*base, *extra, "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and not (tmp_path / "out").exists()


def test_an_ablated_run_depends_only_on_the_seed_and_episode(tiny):
    from longhot_mjx.env.pool import build_pool
    from longhot_mjx.evaluation.htp import evaluate_htp_pool
    from longhot_mjx.evaluation.htp_setup import htp_config_for

    # The pool and shapes of test_htp_agent's batch test (the compiled programs are shared).
    pool = build_pool([tiny_episode(episode_id=f"tiny-{i}", start_yaw=0.5 * i) for i in range(3)])
    config = EnvConfig(num_objects=3, collision="analytic", max_steps=60)
    htp = htp_config_for(config, ["random_closeness=true", "random_nav_fraction=0.5"])
    a = evaluate_htp_pool(ORACLE_COLOUR, pool, config, htp_config=htp, batch_size=2, groups=2)
    # One slot runs the three episodes in turn: the draws follow the episode, not the slot.
    b = evaluate_htp_pool(ORACLE_COLOUR, pool, config, htp_config=htp, batch_size=1)
    other = evaluate_htp_pool(ORACLE_COLOUR, pool, config, htp_config=htp, batch_size=2, groups=2, seed=1)
    assert a == b and a != other


# -- the grid runner -----------------------------------------------------------------------------------


def _bench():
    path = Path(__file__).resolve().parent.parent / "bench" / "ablations.py"
    spec = importlib.util.spec_from_file_location("bench_ablations", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _fake_cell(folder: Path, argv: list[str], success: float) -> None:
    """The metrics.json a `longhot evaluate` of `argv` would write (made-up metrics)."""
    get = {argv[i]: argv[i + 1] for i in range(len(argv) - 1) if argv[i].startswith("--")}
    folder.mkdir(parents=True)
    doc = {
        "method": get["--method"],
        "episodes": int(get["--episodes"]),
        "commit": "abc123",
        "device": "CPU: test (2 cores)",
        "seconds": 12.0,
        "source": {
            "split": get["--split"],
            "level": get["--level"],
            "episodes": int(get["--episodes"]),
            "objects": int(get["--objects"]),
            "seed": int(get["--seed"]),
        },
        "success": {"mean": success, "ci95": [max(success - 0.1, 0.0), min(success + 0.1, 1.0)]},
        "spl": {"mean": success / 2, "ci95": [success / 4, success / 2 + 0.05]},
        "command": shlex.join(["longhot", *argv]),
    }
    (folder / "metrics.json").write_text(json.dumps(doc))


def test_the_grid_runs_unfinished_cells_resumes_and_refuses_foreign_ones(tmp_path, capsys):
    ab = _bench()
    ran = []

    def runner(cmd, check):
        argv = cmd[3:]  # python -m longhot_mjx.cli ...
        assert argv[0] == "evaluate"
        ran.append(argv)
        k = int(argv[argv.index("--objects") + 1])
        _fake_cell(Path(argv[argv.index("--out") + 1]), argv, 0.9 - 0.1 * (k - 4))
        return SimpleNamespace(returncode=0)

    args = SimpleNamespace(
        method=ORACLE_COLOUR, split="test", level="default", episodes=3, seed=0, batch=4,
        processes=2, checkpoint=None, closeness=None, exploration=None, dry_run=False,
    )  # fmt: skip
    cells = ab.grid(["htp", "no_graph", "no_wander"], [4, 5])
    assert [c.folder for c in cells] == ["htp_k4", "htp_k5", "no_graph_k4", "no_graph_k5", "no_wander_k4",
                                         "no_wander_k5"]  # fmt: skip
    ab.run_grid(args, cells[:3], tmp_path, runner)
    assert len(ran) == 3 and "--processes" in ran[0] and "--set" not in ran[0]
    assert ran[2][-2:] == ["--set", "htp.graph_memory=false"]
    done = ab.run_grid(args, cells, tmp_path, runner)  # resumes: only the three missing cells run
    assert [c.folder for c in done] == ["no_graph_k5", "no_wander_k4", "no_wander_k5"] and len(ran) == 6
    sets = [ran[-1][i + 1] for i, w in enumerate(ran[-1]) if w == "--set"]
    assert sets == ["htp.wander=false", "htp.look_around_steps=0"]
    assert ab.run_grid(args, cells, tmp_path, runner) == [] and len(ran) == 6
    with pytest.raises(ab.GridError, match="episodes=3, not 5"):
        ab.run_grid(SimpleNamespace(**{**vars(args), "episodes": 5}), cells, tmp_path, runner)
    with pytest.raises(ab.GridError, match="unknown ablation 'no_such'"):
        ab.grid(["no_such"], [4])
    # A cell folder holding another ablation's run is refused, not counted.
    (tmp_path / "random_closeness_k4").mkdir()
    (tmp_path / "random_closeness_k4" / "metrics.json").write_text(
        (tmp_path / "htp_k4" / "metrics.json").read_text()
    )
    with pytest.raises(ab.GridError, match="other --set switches"):
        ab.run_grid(args, ab.grid(["random_closeness"], [4]), tmp_path, runner)


def test_the_report_shows_missing_cells_and_writes_the_figure(tmp_path):
    ab = _bench()
    args = SimpleNamespace(method=ORACLE_COLOUR, split="test", level="default", episodes=3, seed=0, batch=4,
                           processes=None, checkpoint=None, closeness=None, exploration=None)  # fmt: skip
    for cell in ab.grid(["htp", "random_closeness", "no_sweep"], [4, 5, 6]):
        if cell.folder != "no_sweep_k6":
            _fake_cell(tmp_path / cell.folder, ab.evaluate_args(cell, args, tmp_path), 0.8)
    names = ["htp", "no_graph", "random_closeness", "no_sweep"]
    args.objects = [4, 5, 6]
    md, png = ab.report(args, names, tmp_path, ["--report", "--out", str(tmp_path)])
    text = md.read_text()
    assert "8 of 12 cells finished" in text
    assert "| w/o graph (`no_graph`) | `graph_memory=false` | — | — | — |" in text
    row = next(line for line in text.splitlines() if "(`no_sweep`)" in line)
    assert row.count("80.0 [70.0, 90.0]") == 2 and row.endswith("| — |")
    assert "- `no_sweep_k6`: not run" in text and "at abc123, CPU: test (2 cores), 12 s" in text
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] == 1200 and img.shape[0] > 840
    assert ab.main(["--report", "--out", str(tmp_path), "--objects", "4", "--ablations", "nope"]) == 2
