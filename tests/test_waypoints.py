"""OracleMap-Waypoints: bins decode to the right map points, decisions keep their timing, the planner's field
is the exact grid geodesic, it reaches the subgoals host A* reaches, the per-step controller of the
evaluation acts as the decision env, and a tiny run learns (and does not with lr 1e-9)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pyastar2d
import pytest
import scipy.sparse
import scipy.sparse.csgraph

from envkit import tiny_episode
from longhot_mjx.agents.networks import NetworkConfig, observation_spec
from longhot_mjx.env.config import DROP, PICKUP, EnvConfig
from longhot_mjx.env.observations import map_points
from longhot_mjx.env.pool import build_pool
from longhot_mjx.env.rules import HELD
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.env.waypoint_plan import (
    SWEEPS_PER_TEST,
    UNREACHED,
    decode_decision,
    distance_field,
    local_grid,
    make_plan,
    plan_action,
    relax_sweep,
)
from longhot_mjx.env.waypoints import NUM_BINS, NUM_DECISIONS, WaypointsConfig, WaypointsEnv
from longhot_mjx.env.wrappers import VmapWrapper
from longhot_mjx.errors import ConfigError, LongHotError
from longhot_mjx.evaluation.evaluate import rollout_batch
from longhot_mjx.evaluation.registry import get_method
from longhot_mjx.evaluation.waypoints_policy import idle_controller, waypoints_step
from longhot_mjx.training.checkpoint import save_runner
from longhot_mjx.training.ppo import TrainConfig, load_task_config, load_train_config, make_train, mean_return

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "train"
CFG = WaypointsConfig(num_objects=3, render=False, oracle_map="occ_obj", collision="analytic")


@pytest.fixture(scope="module")
def env():
    return WaypointsEnv(build_pool([tiny_episode()]), CFG)


@pytest.fixture(scope="module")
def step(env):
    return jax.jit(env.step), jax.jit(env.reset_to)


def test_bins_decode_to_the_oracle_map_layout():
    pose = jnp.array([1.0, 1.0, 0.0])
    # Bin 0 is the far-left corner (2.25 m ahead, 2.25 m left), bin 99 the near-right one; < 100 is PICKUP.
    p0, a0 = decode_decision(jnp.int32(0), pose, NUM_BINS, 5.0)
    p99, a99 = decode_decision(jnp.int32(NUM_BINS + 99), pose, NUM_BINS, 5.0)
    np.testing.assert_allclose(p0, [3.25, 3.25], atol=1e-6)
    np.testing.assert_allclose(p99, [-1.25, -1.25], atol=1e-6)
    assert (int(a0), int(a99)) == (PICKUP, DROP)
    # Facing north (+y), "ahead" is +y and "left" is -x; bin 3 * 10 + 7 is 0.75 m ahead, 1.25 m right.
    p, _ = decode_decision(jnp.int32(37), jnp.array([1.0, 1.0, math.pi / 2]), NUM_BINS, 5.0)
    np.testing.assert_allclose(p, [1.0 + 1.25, 1.0 + 0.75], atol=1e-6)
    # Bin (r, c) lies under the oracle map's cells of the same place: the central 5 m of the 10 m map, 3.2
    # map cells per bin; each bin centre is within half a map cell of the cell the layout puts it in.
    pose = jnp.array([2.3, -0.7, 0.4])
    cells = map_points(pose, 64, 10.0)
    for b in range(NUM_BINS):
        r, c = divmod(b, 10)
        row, col = int(16 + 3.2 * r + 1.6), int(16 + 3.2 * c + 1.6)
        point, _ = decode_decision(jnp.int32(b), pose, NUM_BINS, 5.0)
        assert np.linalg.norm(np.asarray(point - cells[row, col])) <= 10.0 / 64 / math.sqrt(2) + 1e-5


def test_decision_timing(env, step):
    step_fn, reset = step
    s0 = reset(0)
    assert s0.obs["map"].shape == (64, 64, 2) and int(s0.obs["prev_action"]) == -1
    assert "rgb" not in s0.obs and env.action_size == NUM_DECISIONS
    # A bin 2.25 m ahead cannot be reached in t_k = 8 steps: the decision runs all 8, and takes no PICKUP.
    s = step_fn(s0, jnp.int32(4))
    w = s.pipeline_state
    assert int(s.info["primitive_steps"]) == 8 and int(w.step) == 8 and int(w.prev_action) != PICKUP
    assert int(s.obs["prev_action"]) == 4
    # The bin under target 0 (1 m ahead of the start, bin row 3, column 4) with Pickup: the agent arrives
    # and picks it up, which ends the decision early.
    s = step_fn(s0, jnp.int32(34))
    w = s.pipeline_state
    n = int(s.info["primitive_steps"])
    assert n < 8 and int(w.step) == n and int(w.prev_action) == PICKUP and int(w.target_status[0]) == HELD
    # A Drop on a central bin (0.35 m away: already there) is one step, the DROP itself.
    s = step_fn(s, jnp.int32(NUM_BINS + 44))
    assert int(s.info["primitive_steps"]) == 1 and int(s.pipeline_state.prev_action) == DROP
    assert int(s.pipeline_state.target_status[0]) != HELD
    # The episode's end stops a decision: with T = 5 the first decision runs 5 steps and ends it.
    short = WaypointsEnv(env.pool, dataclasses.replace(CFG, max_steps=5))
    s = jax.jit(short.step)(short.reset_to(0), jnp.int32(4))
    assert int(s.info["primitive_steps"]) == 5 and bool(s.done)
    with pytest.raises(LongHotError, match="outside the decision set 0..199"):
        env.step(s0, jnp.int32(NUM_DECISIONS))
    with pytest.raises(ValueError, match="half the bin range"):
        dataclasses.replace(CFG, decision_steps=10)
    with pytest.raises(LongHotError, match="field_cells"):
        WaypointsEnv(env.pool, dataclasses.replace(CFG, field_cells=40))


def _crop_graph(free: np.ndarray, cell: float) -> scipy.sparse.csr_matrix:
    """The 8-connected graph of the free cells of a crop (edge lengths 1 and sqrt(2) cells, metres)."""
    n = free.shape[0]
    idx = np.arange(n * n).reshape(n, n)
    rows, cols, vals = [], [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy == dx == 0:
                continue
            r = slice(max(0, -dy), n - max(0, dy))
            c = slice(max(0, -dx), n - max(0, dx))
            r2 = slice(r.start + dy, r.stop + dy)
            c2 = slice(c.start + dx, c.stop + dx)
            ok = free[r, c] & free[r2, c2]
            rows.append(idx[r, c][ok])
            cols.append(idx[r2, c2][ok])
            vals.append(np.full(int(ok.sum()), math.hypot(dy, dx) * cell))
    return scipy.sparse.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n * n, n * n)
    )


def _poses(pool, count: int, seed: int) -> np.ndarray:
    """Random poses on navigable cells of the pool's episode 0."""
    rng = np.random.default_rng(seed)
    nav = np.asarray(pool.navigable[0])
    iy, ix = np.nonzero(nav)
    pick = rng.choice(len(iy), count, replace=False)
    xy = np.asarray(pool.grid_origin[0]) + (np.stack([ix[pick], iy[pick]], -1) + 0.5) * pool.cell_size
    return np.concatenate([xy, rng.uniform(-math.pi, math.pi, (count, 1))], -1).astype(np.float32)


def test_field_is_the_grid_geodesic_and_reaches_what_astar_reaches(env):
    """On the same crops the field equals Dijkstra's 8-connected distances, and host A* (pyastar2d) finds
    a path to the subgoal exactly where the field reaches the agent; the jitted follower then gets there."""
    pool, cs = env.pool, env.pool.cell_size
    transport = env.transport
    reset, tstep = jax.jit(transport.reset_to), jax.jit(transport.step)
    plan_fn = jax.jit(lambda w, d: make_plan(pool, w, d, NUM_BINS, CFG.bin_range, CFG.field_cells, 400))
    act_fn = jax.jit(lambda w, p: plan_action(pool, w, p, CFG, CFG.arrive_distance))
    rng = np.random.default_rng(0)
    reached = unreachable = 0
    for pose in _poses(pool, 8, seed=1):
        world = reset(0).pipeline_state.replace(pose=jnp.asarray(pose))
        decision = jnp.int32(rng.integers(NUM_DECISIONS))
        plan = plan_fn(world, decision)
        free, corner = (np.asarray(x) for x in local_grid(pool, world, CFG.field_cells))
        n = free.shape[0]
        # The subgoal: the free cell nearest the bin's point (numpy), as the plan chose.
        point = np.asarray(decode_decision(decision, world.pose, NUM_BINS, CFG.bin_range)[0])
        centres = corner + (np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1) + 0.5) * cs
        d2 = np.where(free, ((centres - point) ** 2).sum(-1), np.inf)
        goal = np.unravel_index(np.argmin(d2), d2.shape)
        np.testing.assert_allclose(np.asarray(plan.target), centres[goal], atol=1e-5)
        # The field is Dijkstra's distance from the subgoal over the free cells.
        exact = scipy.sparse.csgraph.dijkstra(_crop_graph(free, cs), indices=goal[0] * n + goal[1])
        exact = exact.reshape(n, n)
        field = np.asarray(plan.field)
        finite = np.isfinite(exact)
        np.testing.assert_allclose(field[finite], exact[finite], rtol=1e-5, atol=1e-4)
        assert np.all(field[~finite] == UNREACHED)
        # Host A* from the agent's cell to the subgoal agrees on reachability.
        me = (n // 2, n // 2)
        weights = np.where(free, 1.0, np.inf).astype(np.float32)
        path = pyastar2d.astar_path(weights, me, goal, allow_diagonal=True)
        assert (path is not None) == (field[me] < UNREACHED)
        if path is None:
            unreachable += 1
            continue
        octile = np.sum(np.hypot(*np.diff(path, axis=0).T)) * cs
        assert octile >= field[me] - 1e-4  # the field is the shortest such path
        # The follower walks there (a generous budget of steps; arrival then takes the bin's action).
        state = reset(0).replace(pipeline_state=world)
        for _ in range(80):
            action, arrived = act_fn(state.pipeline_state, plan)
            if bool(arrived):
                break
            state = tstep(state, action)
        assert bool(arrived), (pose, int(decision))
        reached += 1
    assert reached >= 4


def _field_tested_every_sweep(free, source, cs, iterations):
    """The reference loop: a sweep, then the stop test, until nothing changes or `iterations` sweeps."""
    f = np.where(source & free, 0.0, UNREACHED).astype(np.float32)
    for _ in range(iterations):
        g = np.asarray(relax_sweep(jnp.asarray(f), jnp.asarray(free), cs))
        if not np.any(g < f):
            return g
        f = g
    return f


def test_field_tested_in_blocks_of_sweeps_is_the_field_tested_after_each():
    """`distance_field` tests for a change once per SWEEPS_PER_TEST sweeps (fewer host round trips on a GPU);
    bit for bit it is the field of a test after every sweep, whether the sweep cap stops it (caps that are
    and are not multiples of the block) or the field settles first, one world at a time or vmapped."""
    rng = np.random.default_rng(4)
    free = rng.random((6, 40, 40)) < 0.75
    source = np.zeros_like(free)
    source[np.arange(6), rng.integers(0, 40, 6), rng.integers(0, 40, 6)] = True
    free |= source
    assert SWEEPS_PER_TEST > 1
    for iterations in (1, 5, SWEEPS_PER_TEST, 13, 400):
        want = np.stack([_field_tested_every_sweep(free[i], source[i], 0.1, iterations) for i in range(6)])
        one = np.asarray(distance_field(jnp.asarray(free[2]), jnp.asarray(source[2]), 0.1, iterations))
        np.testing.assert_array_equal(one, want[2])
        batched = jax.jit(jax.vmap(lambda fr, so, n=iterations: distance_field(fr, so, 0.1, n)))
        np.testing.assert_array_equal(np.asarray(batched(jnp.asarray(free), jnp.asarray(source))), want)
        if iterations == 5:
            capped = want
    # At 400 the fields settled (a sweep changes nothing); at 5 the cap bound (cells reached later).
    settled = np.stack(
        [
            np.asarray(relax_sweep(jnp.asarray(w), jnp.asarray(fr), 0.1))
            for w, fr in zip(want, free, strict=True)
        ]
    )
    np.testing.assert_array_equal(settled, want)
    assert np.sum(want < UNREACHED) > np.sum(capped < UNREACHED)


def test_per_step_controller_acts_as_the_decision_env(env, step):
    """The evaluation's per-step controller (`waypoints_step`) and the decision env, given the same
    decisions, go through the same worlds and rewards."""
    step_fn, reset = step
    decisions = np.random.default_rng(3).integers(0, NUM_DECISIONS, 12)
    s = reset(0)
    boundaries, total = [], 0.0
    for d in decisions:
        s = step_fn(s, jnp.int32(d))
        boundaries.append(s.pipeline_state)
        total += float(s.reward)
    venv = VmapWrapper(TransportEnv(env.pool, CFG))
    vstate = jax.jit(venv.reset_to)(jnp.zeros(1, jnp.int32))
    vstep = jax.jit(venv.step)
    ctrl_fn = jax.jit(lambda st, c, d: waypoints_step(env.pool, CFG, CFG, st, c, d))
    ctrl, k, seen, total_steps = idle_controller(1, CFG.field_cells), 0, [], 0.0
    while len(seen) < len(decisions):
        actions, ctrl, due = ctrl_fn(vstate, ctrl, jnp.full((1,), decisions[min(k, len(decisions) - 1)]))
        k += int(due[0])
        vstate = vstep(vstate, actions)
        total_steps += float(vstate.reward[0])
        if bool(ctrl.due[0]) or bool(vstate.pipeline_state.done[0]):
            seen.append(jax.tree.map(lambda x: x[0], vstate.pipeline_state))
    for a, b in zip(boundaries, seen, strict=True):
        assert jax.tree.all(jax.tree.map(lambda x, y: bool(np.allclose(x, y, atol=1e-5)), a, b))
    assert abs(total - total_steps) < 1e-4
    assert int(boundaries[-1].step) > len(decisions)  # decisions of several steps were compared


def test_train_config_loads():
    cfg = load_train_config(CONFIGS / "oraclemap_waypoints.yaml")
    env = load_task_config(cfg)
    assert cfg.agent == "oraclemap_waypoints" and isinstance(env, WaypointsConfig)
    assert (env.render, env.oracle_map, env.decision_steps, env.bin_range) == (False, "occ_obj", 8, 5.0)
    assert (cfg.lr, cfg.clip_eps, cfg.update_epochs, cfg.num_steps, cfg.gamma) == (2.5e-4, 0.2, 2, 64, 0.99)
    assert cfg.total_env_steps * env.decision_steps == 40_000_000
    # 152 updates of 512 worlds x 64 decisions in 32-world minibatches; the Occ+Obj recipe's 32-cell map.
    assert (cfg.num_envs, cfg.num_minibatches, cfg.num_updates, env.map_size) == (512, 16, 152, 32)
    with pytest.raises(ConfigError, match="oracle_map='occ_obj'"):
        load_task_config(load_train_config(CONFIGS / "oraclemap_waypoints.yaml", ["env_overrides=[]"]))


def test_observation_spec_has_no_images():
    spec = observation_spec("oraclemap_waypoints", CFG)
    assert set(spec) == {"prev_action", "hand", "goal_state", "map"} and spec["map"].shape == (64, 64, 2)


UPDATES = 30


def _tiny_run(lr: float):
    """The tiny flat's single target 2.2 m ahead (T = 24 steps, a few decisions per episode)."""
    ep = tiny_episode(targets=[[3.2, 1.0]], target_colors=[0], reference_order=[0])
    cfg = dataclasses.replace(CFG, num_objects=1, max_steps=24, map_size=24)
    env = WaypointsEnv(build_pool([ep]), cfg)
    net = NetworkConfig(
        hidden_size=32, map_features=32, map_embedding=8, state_features=16, action_embedding=16
    )
    train = TrainConfig(
        agent="oraclemap_waypoints",
        network=net,
        num_envs=16,
        num_steps=8,
        total_env_steps=16 * 8 * UPDATES,
        lr=lr,
        update_epochs=4,
        num_minibatches=2,
        ent_coef=0.003,
    )
    trainer = make_train(train, env)
    runner, hist = trainer.train(jax.random.PRNGKey(0))
    return trainer, runner, hist


@pytest.mark.parametrize("lr", [3e-3, pytest.param(1e-9, marks=pytest.mark.slow)])
def test_tiny_run_learns_and_not_without_a_learning_rate(lr, tmp_path):
    # Untrained (near-uniform over 200 decisions) it picks the target in ~10% of episodes, return ~-0.25;
    # learning to choose Pickup on a bin near the target and then bins towards the goal adds ~1.1-1.4 and
    # picks it in ~50-60% of the last updates' episodes (CI's CPU: +1.18, 0.49; the numbers differ between
    # CPUs), against < +0.5 and < 30% without a learning rate.
    trainer, runner, hist = _tiny_run(lr)
    untrained, final = mean_return(hist[:5]), mean_return(hist[-5:])
    picked = np.mean([h["picked"] for h in hist[-5:]])
    print(f"waypoints tiny run lr={lr:g}: untrained {untrained:.3f}, final {final:.3f}, picked {picked:.2f}")
    assert all(h["primitive_steps"] > 16 * 8 for h in hist)  # decisions run several transport steps
    if lr < 1e-6:
        assert final < untrained + 0.5 and picked < 0.3, (untrained, final, picked)
        return
    assert final > untrained + 0.8 and picked > 0.4, (untrained, final, picked)
    # `longhot evaluate`'s method, from a checkpoint, one transport step at a time: it picks the target too.
    trained_env = trainer.env.unwrapped
    path = save_runner(tmp_path / "ck", runner, trainer.config, trained_env.config)
    pool = trained_env.pool
    base = EnvConfig(num_objects=1, max_steps=24, collision="analytic")
    policy = get_method("oraclemap-waypoints").build()(pool, base, str(path))
    venv = VmapWrapper(TransportEnv(pool, dataclasses.replace(base, **policy.env_overrides)))
    out = jax.jit(lambda e, k: rollout_batch(venv, policy, e, k))(
        jnp.zeros(8, jnp.int32), jax.random.PRNGKey(1)
    )
    print(f"evaluated: picked {float(out['picked'].mean()):.2f} of 32")
    assert float(out["picked"].mean()) >= 0.6 and bool(jnp.all(out["steps"] == 24))


def test_scripted_decisions_transport_everything_through_the_decision_env(env, step):
    # The privileged scripted decision policy (agents.scripted.scripted_decision): bins only, no primitive
    # action of its own, and the tiny episode ends in success through the decision env's planner and
    # follower; the same policy through the evaluation's per-step controller succeeds too.
    from longhot_mjx.agents.scripted import scripted_decision

    step_fn, reset = step
    decide = jax.jit(lambda w: scripted_decision(env.pool, w, NUM_BINS, CFG.bin_range))
    s = reset(0)
    decisions = []
    for _ in range(120):
        d = int(decide(s.pipeline_state))
        decisions.append(d)
        s = step_fn(s, jnp.int32(d))
        if bool(s.done):
            break
    assert bool(s.done) and float(s.metrics["success"]) == 1.0, decisions
    assert any(d >= NUM_BINS for d in decisions)  # the DROP at the goal is a bin's
    pool = build_pool([tiny_episode()])
    policy = get_method("scripted-waypoints").build()(pool, EnvConfig(num_objects=3, collision="analytic"))
    with pytest.raises(LongHotError, match="takes no checkpoint"):
        get_method("scripted-waypoints").build()(pool, EnvConfig(num_objects=3), "somewhere")
    tenv = VmapWrapper(TransportEnv(pool, EnvConfig(num_objects=3, collision="analytic", render=False)))
    out = jax.jit(lambda e, k: rollout_batch(tenv, policy, e, k))(
        jnp.zeros(1, jnp.int32), jax.random.PRNGKey(0)
    )
    assert float(out["success"][0]) == 1.0, out
