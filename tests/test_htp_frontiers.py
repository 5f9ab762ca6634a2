"""HTP's frontiers on hand-made maps: cells, clusters, representative points, reachability, parent
node-directions across updates, representatives per node-direction and the two scorers."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from longhot_mjx.agents.htp import frontiers as fr
from longhot_mjx.agents.htp.astar import PointNavController
from longhot_mjx.agents.htp.frontiers import (
    FrontierConfig,
    FrontierTracker,
    NearestFrontier,
    detect_frontiers,
    select_frontier,
)
from longhot_mjx.agents.htp.graph import TopologicalGraph
from longhot_mjx.agents.htp.mapping import FREE, OCCUPIED, UNKNOWN, ExploredMap, MapWindow, world_to_map
from longhot_mjx.agents.htp.weighting import NodeDirectionScorer, frontier_mask
from longhot_mjx.env import rules
from longhot_mjx.env.collision import analytic_collides
from longhot_mjx.env.config import TURN_LEFT, EnvConfig
from longhot_mjx.env.observations import odometry
from longhot_mjx.render import raycast
from longhot_mjx.scenes.apartments import TinyGenerator
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.scenes.occupancy import OccupancyGrid

CELL = 0.1


def two_rooms() -> np.ndarray:
    """Room A (walled, cells 5..24 square) with a 1 m opening east onto unknown space and a one-cell
    unknown hole; room B, free cells in unknown space, not connected to A."""
    s = np.full((40, 60), UNKNOWN, np.int8)
    s[4:26, 4:26] = OCCUPIED
    s[5:25, 5:25] = FREE
    s[10:20, 25] = FREE  # the opening: frontier cells at ix = 25
    s[20, 10] = UNKNOWN  # a hole: four frontier cells, too small a frontier
    s[30:38, 40:56] = FREE  # room B
    return s


def test_frontier_cells_are_free_cells_next_to_unknown():
    s = np.full((7, 7), UNKNOWN, np.int8)
    s[1:6, 1:6] = FREE
    s[3, 3] = OCCUPIED
    s[1, 1] = OCCUPIED
    want = np.zeros((7, 7), bool)
    want[1, 2:6] = want[5, 1:6] = want[2:6, 1] = want[1:6, 5] = True
    np.testing.assert_array_equal(fr.frontier_cells(s), want)
    assert not fr.frontier_cells(np.full((3, 3), FREE)).any()  # the array's edge is not unknown


def test_clusters_sizes_and_points():
    win = MapWindow.from_state(two_rooms(), CELL)
    fs = detect_frontiers(win)
    assert len(fs) == 2  # the 4-cell hole is below the 0.5 m minimum
    k_a = int(np.argmin(fs.centroids[:, 0]))
    k_b = 1 - k_a
    assert fs.sizes[k_a] == 10 and fs.sizes[k_b] == 2 * (8 + 16) - 4
    np.testing.assert_allclose(fs.centroids[k_a], [2.55, 1.5])
    np.testing.assert_array_equal(np.sort(fs.members(k_a)[:, 0]), np.arange(10, 20))
    assert fs.reachable.all()
    assert win.traversable[fs.point_cells[:, 0], fs.point_cells[:, 1]].all()
    # The opening's traversable cells (iy 12..17, clear of the wall ends) nearest its centre.
    assert fs.points[k_a][0] == pytest.approx(2.55)
    assert fs.points[k_a][1] == pytest.approx(1.45) or fs.points[k_a][1] == pytest.approx(1.55)
    assert (fs.parents == -1).all()
    assert len(detect_frontiers(win, config=FrontierConfig(min_size=0.3))) == 3


def test_reachability_from_the_agent():
    win = MapWindow.from_state(two_rooms(), CELL)
    fs = detect_frontiers(win, agent_xy=np.array([1.0, 1.0]))
    k_a = int(np.argmin(fs.centroids[:, 0]))
    assert fs.reachable[k_a] and not fs.reachable[1 - k_a]
    # From a blocked cell (next to room A's wall) the nearest traversable cell decides.
    assert detect_frontiers(win, agent_xy=np.array([0.55, 1.0])).reachable.tolist() == fs.reachable.tolist()


def test_inflated_frontiers_snap_to_the_nearest_reachable_cell():
    s = np.full((40, 40), UNKNOWN, np.int8)
    s[4:26, 4:26] = OCCUPIED
    s[5:25, 5:25] = FREE
    s[25, 10:16] = FREE  # a 0.6 m gap in the north wall, onto unknown space
    s[23, 8:18] = OCCUPIED  # a table 0.2 m in front of it: every frontier cell is inflated
    win = MapWindow.from_state(s, CELL)
    agent = np.array([1.0, 1.0])
    assert len(detect_frontiers(win, agent_xy=agent)) == 0  # no traversable cell: dropped by default
    fs = detect_frontiers(win, agent_xy=agent, config=FrontierConfig(require_traversable=False))
    assert len(fs) == 1 and fs.reachable[0]
    # Snapped 0.5 m down, past the table.
    assert fs.point_cells[0][0] == 20 and abs(fs.point_cells[0][1] - 12.5) <= 1.5
    near = detect_frontiers(
        win, agent_xy=agent, config=FrontierConfig(max_snap=0.3, require_traversable=False)
    )
    assert not near.reachable[0]
    np.testing.assert_array_equal(near.point_cells[0], [25, 12])  # its central cell


def test_free_cells_along_a_wall_are_no_frontier():
    s = np.full((30, 40), FREE, np.int8)
    s[0, :] = s[:, 0] = s[:, -1] = OCCUPIED
    s[24, :] = OCCUPIED  # a wall's face
    s[26:, :] = UNKNOWN  # unknown space behind it
    # Row 25, a sliver beyond the face seen free (cells the face only clips): next to the unknown, 1 m
    # long, but every cell within the agent's reach of the wall, so no view from the room can resolve it.
    win = MapWindow.from_state(s, CELL)
    assert len(detect_frontiers(win)) == 0
    assert len(detect_frontiers(win, config=FrontierConfig(require_traversable=False))) == 1
    s[24, 10:20] = FREE  # a 1 m gap in the wall: a way on, and a frontier
    assert len(detect_frontiers(MapWindow.from_state(s, CELL))) == 1


def test_tracker_assigns_and_keeps_parent_node_directions():
    d = 12
    tracker = FrontierTracker(d)
    win = MapWindow.from_state(two_rooms(), CELL)
    fs = tracker.update(detect_frontiers(win), node=0, agent_xy=np.array([1.0, 1.5]), agent_yaw=0.0)
    k_a = int(np.argmin(fs.centroids[:, 0]))
    # Opening straight ahead -> direction 0; room B at 26 degrees to the left -> direction 1.
    assert fs.parents[k_a] == 0 and fs.parents[1 - k_a] == 1

    s = two_rooms()
    s[8:22, 25] = FREE  # the opening widens: the frontier shares cells with the old one
    s[8:10, 24] = s[20:22, 24] = FREE
    s[20, 10] = FREE
    s[18:21, 10:13] = UNKNOWN  # a new 3 x 3 hole, 72 degrees to the left of the agent
    s[30:38, 40:56] = UNKNOWN  # room B is gone
    fs2 = tracker.update(
        detect_frontiers(MapWindow.from_state(s, CELL)),
        node=1,
        agent_xy=np.array([1.0, 1.5]),
        agent_yaw=math.pi / 2,
    )
    by_x = np.argsort(fs2.centroids[:, 0])
    hole, opening = by_x[0], by_x[-1]
    assert len(fs2) == 2
    assert fs2.parents[opening] == 0  # kept from the first update
    # Bearing 72 degrees -> bin 2 (within one of the heading's bin 3): node 1, direction 2.
    assert fs2.parents[hole] == 1 * d + 2

    # A new frontier behind the agent is clamped to the bins next to its heading.
    behind = FrontierTracker(d)
    fs3 = behind.update(detect_frontiers(win), node=2, agent_xy=np.array([1.0, 1.5]), agent_yaw=math.pi)
    assert fs3.parents[k_a] == 2 * d + 5  # bearing 0 from heading bin 6: clamped to 6 - 1
    free = FrontierTracker(d, clamp_to_view=False)
    assert free.update(detect_frontiers(win), 2, np.array([1.0, 1.5]), math.pi).parents[k_a] == 2 * d + 0


def fake_set(points: np.ndarray, parents: list[int], reachable: list[bool] | None = None) -> fr.FrontierSet:
    win = MapWindow.from_state(np.full((60, 60), FREE), CELL)
    points = np.asarray(points, np.float64)
    f = len(points)
    return fr.FrontierSet(
        cells=win.to_cell(points),
        owner=np.arange(f),
        sizes=np.ones(f, np.int64),
        centroids=points,
        points=points,
        point_cells=win.to_cell(points),
        reachable=np.ones(f, bool) if reachable is None else np.asarray(reachable),
        parents=np.asarray(parents, np.int64),
        window=win,
    )


def test_representative_frontier_per_node_direction():
    fs = fake_set(
        [[0.55, 0.55], [1.55, 0.55], [5.05, 0.55], [3.05, 3.05], [4.05, 4.05]],
        [7, 7, 7, 9, 7],
        reachable=[True, True, True, True, False],
    )
    # Parent 7: points at x 0.55, 1.55, 5.05 (the unreachable one left out) -> mean x 2.38 -> the second.
    assert fr.node_direction_representatives(fs) == {7: 1, 9: 3}
    mask = frontier_mask(fs, num_nodes=1)
    assert mask.shape == (1, 12) and mask[0].tolist() == [i in (7, 9) for i in range(12)]


def test_node_direction_scorer_weights_the_representatives():
    fs = fake_set([[0.55, 0.55], [1.55, 0.55], [3.05, 3.05], [4.05, 4.05], [1.95, 0.55]], [7, 7, 9, -1, 7])
    table = np.zeros((1, 12))
    table[0, 7], table[0, 9] = 0.2, 0.8
    scores = NodeDirectionScorer(table)(fs, np.zeros(2))
    assert scores.tolist() == [-np.inf, 0.2, 0.8, -np.inf, -np.inf]  # representatives only; no parent: never
    assert select_frontier(scores) == 2

    g = TopologicalGraph(slots={"explore": 1})
    g.update([0.0, 0.0], 0.0, step=0)
    g.write("explore", 0.5, directions=9)
    scorer = NodeDirectionScorer.from_graph(g, "explore", default=0.1)
    assert scorer(fs, np.zeros(2)).tolist() == [-np.inf, 0.1, 0.5, -np.inf, -np.inf]  # 7 unfilled: default
    g.write("explore", 0.9, directions=7)  # the scorer reads the graph when called
    assert select_frontier(scorer(fs, np.zeros(2))) == 1
    far = fake_set([[0.55, 0.55]], [12 * 5 + 1])  # node 5 is not in the table yet
    assert NodeDirectionScorer(table, default=0.3)(far, np.zeros(2)).tolist() == [0.3]


def test_select_frontier():
    assert select_frontier(np.array([0.1, 0.5, 0.5, -np.inf])) == 1
    assert select_frontier(np.array([-np.inf, -np.inf])) is None
    assert select_frontier(np.zeros(0)) is None


def test_nearest_frontier_goes_by_path_length_not_straight_lines():
    s = np.full((30, 60), FREE, np.int8)
    s[0, :] = s[-1, :] = s[:, 0] = s[:, -1] = OCCUPIED
    s[1:20, 20] = OCCUPIED  # an inner wall with a 0.9 m passage at the top (iy 20..28)
    s[3:8, 25:29] = UNKNOWN  # A: 0.9 m away in a straight line, behind the inner wall
    s[18:22, 5:9] = UNKNOWN  # B: 1.3 m away, in the agent's part
    win = MapWindow.from_state(s, CELL)
    agent = np.array([1.55, 0.55])
    fs = detect_frontiers(win, agent_xy=agent)
    assert len(fs) == 2 and fs.reachable.all()
    a, b = (0, 1) if fs.centroids[0, 0] > 2.0 else (1, 0)
    scores = NearestFrontier(search_radius=None)(fs, agent)
    euclid = np.hypot(*(fs.points - agent).T)
    assert euclid[a] < euclid[b] and select_frontier(scores) == b
    assert -scores[b] == pytest.approx(euclid[b], rel=0.1)  # a straight path
    assert -scores[a] > euclid[a] + 2.0  # up to the passage and back down
    dist = fr.geodesic_distances(win, agent)
    assert dist[win.to_cell(agent)[0], win.to_cell(agent)[1]] == pytest.approx(0.0, abs=1e-6)
    assert np.isinf(dist[s == OCCUPIED]).all()
    # A bounded march: the same distances up to the bound, inf beyond.
    near = fr.geodesic_distances(win, agent, max_distance=2.0)
    within = dist <= 2.0
    np.testing.assert_allclose(near[within], dist[within], atol=1e-4)
    assert np.isinf(near[~within]).all() and within.sum() > 100
    # NearestFrontier's growing search radius gives the exact distance of the frontiers it reaches.
    small = NearestFrontier(search_radius=0.5)(fs, agent)
    assert small[b] == pytest.approx(scores[b], abs=1e-4) and small[a] == -np.inf
    np.testing.assert_allclose(
        NearestFrontier(search_radius=None)(fs, agent), NearestFrontier(10.0)(fs, agent)
    )


def test_every_reachable_frontier_has_a_finite_distance():
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(20):
        s = np.full((50, 50), FREE, np.int8)
        s[rng.random((50, 50)) < 0.04] = OCCUPIED  # scattered obstacles: many pinches between inflations
        for _ in range(4):
            y, x = rng.integers(0, 45, 2)
            s[y : y + rng.integers(2, 8), x : x + rng.integers(2, 8)] = UNKNOWN
        win = MapWindow.from_state(s, CELL)
        trav = np.argwhere(win.traversable)
        if len(trav) == 0:
            continue
        agent = win.to_world(trav[rng.integers(len(trav))])
        fs = detect_frontiers(win, agent_xy=agent, config=FrontierConfig(min_size=0.1))
        scores = NearestFrontier(search_radius=None)(fs, agent)
        np.testing.assert_array_equal(np.isfinite(scores), fs.reachable)
        checked += len(fs)
    assert checked > 20


def test_geodesic_distances_in_tiny_pockets():
    one = np.full((7, 7), OCCUPIED, np.int8)
    one[1:6, 1:6] = FREE  # a 0.5 m pocket: only its centre cell is traversable
    d = fr.geodesic_distances(MapWindow.from_state(one, CELL), [0.35, 0.35])
    assert d[3, 3] == 0.0 and np.isinf(np.delete(d.ravel(), 3 * 7 + 3)).all()
    two = np.full((7, 8), OCCUPIED, np.int8)
    two[1:6, 1:7] = FREE  # two traversable cells, too few for the marching front
    d = fr.geodesic_distances(MapWindow.from_state(two, CELL), [0.35, 0.35])
    assert d[3, 3] == pytest.approx(0.0) and d[3, 4] == pytest.approx(0.1) and np.isfinite(d).sum() == 2
    assert np.isinf(
        fr.geodesic_distances(MapWindow.from_state(np.full((4, 4), UNKNOWN), CELL), [0.2, 0.2])
    ).all()
    big = np.full((12, 12), FREE, np.int8)
    big[0, :] = big[-1, :] = big[:, 0] = big[:, -1] = OCCUPIED
    d = fr.geodesic_distances(MapWindow.from_state(big, CELL), [0.65, 0.65])
    assert d[6, 6] == pytest.approx(0.0) and d[6, 8] == pytest.approx(0.2, abs=0.02)


def test_nearest_frontier_exploration_sees_the_whole_tiny_flat():
    """Map, graph, frontiers, NearestFrontier and the controller together, stepping the real rules."""
    plan = TinyGenerator()(0)
    scene = raycast.scene_from_plan(plan, 8)
    cam = CameraConfig(64, 64)
    render = jax.jit(lambda pose: raycast.render(scene, pose, cam)[1])
    collides = lambda p: analytic_collides(p, scene.box_min, scene.box_max, scene.box_valid)  # noqa: E731
    step = jax.jit(lambda w, a: rules.apply_action(w, a, jnp.zeros(2), collides, EnvConfig(render=False))[0])
    start = jnp.asarray((1.0, 1.0, 0.3), jnp.float32)
    world = rules.initial_world(0, start, jnp.zeros((4, 2)), jnp.zeros(2))
    m, ctrl, graph, tracker = ExploredMap(), PointNavController(), TopologicalGraph(), FrontierTracker()
    collisions = 0
    for t in range(300):
        odo = np.asarray(odometry(world.pose, start))
        m.update(np.asarray(render(world.pose)), odo)
        loc = graph.update(odo[:2], odo[2], t)
        fs = tracker.update(detect_frontiers(m.window(), odo[:2]), loc.node, odo[:2], odo[2])
        k = select_frontier(NearestFrontier()(fs, odo[:2]))
        if k is None:
            break
        assert (fs.parents >= 0).all() and (fs.parents < graph.num_nodes * 12).all()
        ctrl.set_goal(fs.points[k])
        nav = ctrl.step(m, odo)
        collisions += nav.collided
        world = step(world, jnp.int32(TURN_LEFT if nav.action is None else nav.action))  # reached: look round
    assert k is None, "frontiers left after 300 steps"
    grid = OccupancyGrid.from_plan(plan, CELL)
    seen = m.state_at(world_to_map(grid.to_world(np.argwhere(grid.navigable)), np.asarray(start))) == FREE
    assert seen.mean() >= 0.98 and collisions == 0
    assert graph.num_nodes >= 3 and len(graph.edges) >= graph.num_nodes - 1  # connected by transitions
