"""HTP's low-level controller: A* optimal against Dijkstra, goal and start snapping, clearance, and the
controller driving the agent through the real rules in the tiny flat (rendered depth -> map -> actions)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from longhot_mjx.agents.htp import astar, planning
from longhot_mjx.agents.htp.astar import REACHED, UNREACHABLE, ControllerConfig, PointNavController
from longhot_mjx.agents.htp.mapping import FREE, OCCUPIED, UNKNOWN, ExploredMap, MapWindow, world_to_map
from longhot_mjx.agents.htp.planning import PlannerConfig, plan_path
from longhot_mjx.env import rules
from longhot_mjx.env.collision import analytic_collides
from longhot_mjx.env.config import FORWARD, TURN_LEFT, TURN_RIGHT, EnvConfig
from longhot_mjx.env.observations import odometry
from longhot_mjx.render import raycast
from longhot_mjx.scenes.apartments import TinyGenerator
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.scenes.occupancy import OccupancyGrid

CELL = 0.1
OFFSETS = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)]


def move_graph(weights: np.ndarray, diagonal: bool) -> sp.csr_matrix:
    """Directed graph of moves between passable cells; entering cell v costs weights[v] (pyastar2d's rule)."""
    h, w = weights.shape
    idx = np.arange(h * w).reshape(h, w)
    ok = np.isfinite(weights)
    rows, cols, vals = [], [], []
    for dy, dx in OFFSETS:
        if not diagonal and dy and dx:
            continue
        ys, yd = slice(max(0, -dy), h - max(0, dy)), slice(max(0, dy), h - max(0, -dy))
        xs, xd = slice(max(0, -dx), w - max(0, dx)), slice(max(0, dx), w - max(0, -dx))
        both = ok[ys, xs] & ok[yd, xd]
        rows.append(idx[ys, xs][both])
        cols.append(idx[yd, xd][both])
        vals.append(weights[yd, xd][both])
    return sp.coo_matrix(
        (np.concatenate(vals).astype(np.float64), (np.concatenate(rows), np.concatenate(cols))),
        shape=(h * w,) * 2,
    ).tocsr()


def assert_valid_path(cells: np.ndarray, weights: np.ndarray, start, goal, diagonal: bool) -> None:
    assert tuple(cells[0]) == tuple(start) and tuple(cells[-1]) == tuple(goal)
    assert np.isfinite(weights[cells[:, 0], cells[:, 1]]).all()
    step = np.abs(np.diff(cells, axis=0))
    assert (step.max(axis=1) == 1).all()
    if not diagonal:
        assert (step.sum(axis=1) == 1).all()


@pytest.mark.parametrize("diagonal", [True, False])
def test_astar_is_optimal_against_dijkstra(diagonal):
    rng = np.random.default_rng(1 if diagonal else 2)
    checked = unreachable = 0
    for _ in range(30):
        h, w = rng.integers(8, 40, size=2)
        weights = rng.uniform(1.0, 6.0, (h, w)).astype(np.float32)
        weights[rng.random((h, w)) < rng.uniform(0.1, 0.6)] = np.inf
        free = np.argwhere(np.isfinite(weights))
        start, goal = free[rng.choice(len(free), 2, replace=False)]
        dist = dijkstra(move_graph(weights, diagonal), indices=int(start[0] * w + start[1]))[
            goal[0] * w + goal[1]
        ]
        cells = planning.astar(weights, tuple(start), tuple(goal), diagonal)
        if not np.isfinite(dist):
            assert cells is None
            unreachable += 1
            continue
        assert_valid_path(cells, weights, start, goal, diagonal)
        assert planning.path_cost(weights, cells) == pytest.approx(dist, rel=1e-5)
        checked += 1
    assert checked >= 12 and unreachable >= 1  # both outcomes exercised


def test_astar_rejects_blocked_or_outside_ends():
    weights = np.ones((4, 4), np.float32)
    weights[0, 0] = np.inf
    with pytest.raises(ValueError, match="blocked"):
        planning.astar(weights, (0, 0), (3, 3))
    with pytest.raises(ValueError, match="outside"):
        planning.astar(weights, (1, 1), (4, 0))


def room(h: int = 40, w: int = 60) -> np.ndarray:
    """A walled room of free cells with a wall across it at ix = 30 and a 1 m door at iy 15..24."""
    state = np.full((h, w), FREE, np.int8)
    state[0, :] = state[-1, :] = state[:, 0] = state[:, -1] = OCCUPIED
    state[:, 30] = OCCUPIED
    state[15:25, 30] = FREE
    return state


def test_plan_path_cost_is_dijkstra_on_the_cost_map():
    win = MapWindow.from_state(room(), CELL)
    weights = planning.cost_map(win)
    plan = plan_path(win, [0.55, 0.55], [5.5, 3.5], PlannerConfig(straightness=0.0))  # ties broken freely
    assert not plan.snapped and not plan.start_snapped
    start, goal = plan.cells[0], plan.cells[-1]
    assert tuple(goal) == tuple(win.to_cell(np.array([5.5, 3.5])))
    dist = dijkstra(move_graph(weights, True), indices=int(start[0] * 60 + start[1]))[goal[0] * 60 + goal[1]]
    assert plan.cost == pytest.approx(dist, rel=1e-5)
    assert_valid_path(plan.cells, weights, start, goal, True)
    np.testing.assert_allclose(plan.goal_xy, [5.5, 3.5])
    assert 5.0 < plan.length < 9.0  # through the door, not through the wall
    assert (np.abs(plan.points[:, 1][np.abs(plan.points[:, 0] - 3.05) < 0.06] - 2.0) < 0.45).all()
    # The default tie-breaking towards straight paths costs next to nothing.
    straight = plan_path(win, [0.55, 0.55], [5.5, 3.5])
    assert plan.cost <= straight.cost <= 1.01 * plan.cost


def test_ties_are_broken_towards_the_straight_path():
    win = MapWindow.from_state(np.full((30, 80), FREE, np.int8), CELL)
    for goal in ([7.55, 1.55], [5.05, 2.55], [2.05, 0.25]):
        plan = plan_path(win, [0.55, 1.55], goal)
        a, b = plan.points[0], plan.points[-1]
        rel = plan.points - a
        off = np.abs((b - a)[0] * rel[:, 1] - (b - a)[1] * rel[:, 0]) / np.hypot(*(b - a))
        assert off.max() <= CELL * 0.75, (goal, off.max())  # within a cell of the straight segment


def test_clearance_cost_keeps_paths_off_walls():
    state = np.full((30, 80), OCCUPIED, np.int8)
    state[5:25, 1:79] = FREE  # a 2 m wide corridor, walls' faces at y = 0.5 and 2.5
    win = MapWindow.from_state(state, CELL)
    start, goal = [1.0, 0.85], [7.0, 0.85]  # 0.35 m from the lower wall
    # 4-connected, so that a detour costs moves and only the clearance cost can pay for it.
    base = plan_path(win, start, goal, PlannerConfig(allow_diagonal=False, clearance_cost=0.0))
    kept = plan_path(
        win, start, goal, PlannerConfig(allow_diagonal=False, clearance_cost=3.0, clearance_range=0.6)
    )
    np.testing.assert_allclose(base.points[:, 1], 0.85)  # the straight row is the only cheapest path
    assert np.median(kept.points[:, 1]) >= 1.25  # >= 0.6 m from the inflated cells (centres <= 0.65 m)
    assert kept.length > base.length


def test_blocked_goal_and_start_are_snapped():
    state = room()
    state[:, 45:] = UNKNOWN
    state[30:, :] = UNKNOWN
    win = MapWindow.from_state(state, CELL)
    # A goal inside the wall -> the nearest reachable cell, beside the wall.
    plan = plan_path(win, [1.0, 1.0], [3.05, 1.0])
    assert plan.snapped and 0.25 <= abs(plan.goal_xy[0] - 3.05) <= 0.35
    assert win.traversable[tuple(plan.cells[-1])]
    # A goal in unknown space: the nearest known reachable cell; with unknown cells passable, the goal.
    plan = plan_path(win, [1.0, 1.0], [5.2, 1.0])
    assert plan.snapped and plan.goal_xy[0] < 4.5
    optimistic = plan_path(win, [1.0, 1.0], [5.2, 1.0], PlannerConfig(unknown_cost=2.0))
    assert not optimistic.snapped and optimistic.goal_xy[0] == pytest.approx(5.2)
    # Outside the window and beyond max_snap.
    assert plan_path(win, [1.0, 1.0], [50.0, 1.0]).snapped
    assert plan_path(win, [1.0, 1.0], [50.0, 1.0], PlannerConfig(max_snap=1.0)) is None
    # A start in an inflated cell (0.1 m from the outer wall).
    plan = plan_path(win, [1.0, 0.15], [2.0, 2.0])
    assert plan.start_snapped and win.traversable[tuple(plan.cells[0])]
    assert plan_path(MapWindow.from_state(np.full((5, 5), UNKNOWN), CELL), [0.2, 0.2], [0.3, 0.3]) is None


def test_segment_clear():
    win = MapWindow.from_state(room(), CELL)
    passable = np.isfinite(planning.cost_map(win))
    assert planning.segment_clear(passable, win, [1.0, 1.0], [2.5, 3.5])
    assert not planning.segment_clear(passable, win, [1.0, 1.0], [4.0, 1.0])  # through the wall
    assert planning.segment_clear(passable, win, [2.5, 2.0], [3.5, 2.0])  # through the door
    # Leaving a blocked cell: allowed within free_start metres of the start, never behind a wall.
    assert not planning.segment_clear(passable, win, [1.0, 0.15], [1.0, 1.0])
    assert planning.segment_clear(passable, win, [1.0, 0.15], [1.0, 1.0], free_start=0.3)
    assert not planning.segment_clear(passable, win, [2.9, 1.0], [3.6, 1.0], free_start=0.3)


def test_face_heading_turns_the_short_way():
    deg = math.radians
    assert astar.face_heading(0.0, deg(15)) is None and astar.face_heading(0.0, deg(-15)) is None
    assert astar.face_heading(0.0, deg(16)) == TURN_LEFT and astar.face_heading(0.0, deg(-16)) == TURN_RIGHT
    assert astar.face_heading(deg(170), deg(-170)) == TURN_LEFT  # across the +-180 seam
    assert astar.face_heading(deg(-170), deg(170)) == TURN_RIGHT
    # Turning by 30 degrees always ends within 15 degrees: at most 6 turns, then None.
    for target in np.linspace(-math.pi, math.pi, 37):
        yaw, turns = 0.0, 0
        while (a := astar.face_heading(yaw, target)) is not None:
            yaw += deg(30) if a == TURN_LEFT else -deg(30)
            turns += 1
            assert turns <= 6


def test_collisions_are_inferred_from_a_forward_that_did_not_move():
    blank = np.full((16, 16), 5.0, np.float32)  # nothing within range: free ahead up to 5 m
    m = ExploredMap()
    m.update(blank, [0.0, 0.0, 0.0])
    ctrl = PointNavController()
    ctrl.set_goal([3.0, 0.0])
    assert ctrl.step(m, [0.0, 0.0, 0.0]).action == FORWARD
    nav = ctrl.step(m, [0.0, 0.0, 0.0])  # the FORWARD did not move the agent
    assert nav.collided and m.state_at(np.array([0.45, 0.0])) == OCCUPIED
    assert nav.action != FORWARD  # the next plan leaves the blocked step
    # Told explicitly that nothing collided, or after a turn, nothing is inferred.
    other = ExploredMap()
    other.update(blank, [0.0, 0.0, 0.0])
    ctrl.reset()
    ctrl.set_goal([3.0, 0.0])
    assert ctrl.step(other, [0.0, 0.0, 0.0]).action == FORWARD
    assert not ctrl.step(other, [0.0, 0.0, 0.0], collided=False).collided
    assert other.state_at(np.array([0.45, 0.0])) == FREE


# ------------------------------------------------------------------------------ driving the real rules
PLAN = TinyGenerator()(0)
GRID = OccupancyGrid.from_plan(PLAN, CELL)
ENV = EnvConfig(render=False)


@pytest.fixture(scope="module")
def sim():
    """(render_depth(pose), step(world, action)) on the tiny flat; step may collide with extra boxes."""
    scene = raycast.scene_from_plan(PLAN, 9)
    cam = CameraConfig(64, 64)
    render = jax.jit(lambda pose: raycast.render(scene, pose, cam)[1])

    def make_step(extra_box=None):
        lo, hi, valid = scene.box_min, scene.box_max, scene.box_valid
        if extra_box is not None:  # a box that collides but is not rendered (depth cannot see it)
            n = len(PLAN.walls) + len(PLAN.furniture)
            lo = lo.at[n].set(jnp.asarray(extra_box[0], jnp.float32))
            hi = hi.at[n].set(jnp.asarray(extra_box[1], jnp.float32))
            valid = valid.at[n].set(True)
        collides = lambda p: analytic_collides(p, lo, hi, valid)  # noqa: E731
        return jax.jit(lambda w, a: rules.apply_action(w, a, jnp.zeros(2), collides, ENV)[0])

    return render, make_step


def drive(sim, start, goal_world, extra_box=None, max_steps=250):
    render, make_step = sim
    step = make_step(extra_box)
    start = jnp.asarray(start, jnp.float32)
    world = rules.initial_world(0, start, jnp.zeros((4, 2)), jnp.zeros(2))
    m, ctrl = ExploredMap(), PointNavController()
    ctrl.set_goal(world_to_map(np.asarray(goal_world), np.asarray(start)))
    collisions, actions = 0, []
    for _ in range(max_steps):
        odo = np.asarray(odometry(world.pose, start))
        m.update(np.asarray(render(world.pose)), odo)
        nav = ctrl.step(m, odo)
        collisions += nav.collided
        if nav.action is None:
            break
        assert nav.action in (FORWARD, TURN_LEFT, TURN_RIGHT)
        actions.append(nav.action)
        world = step(world, jnp.int32(nav.action))
    return nav, np.asarray(world.pose), float(world.path_length), collisions, actions


@pytest.mark.parametrize(
    "start, goal",
    [
        ((1.0, 1.0, math.radians(30)), (6.0, 1.0)),
        ((7.0, 1.0, math.pi), (1.0, 5.0)),
        ((1.0, 5.0, -1.0), (7.0, 5.5)),
    ],
)
def test_controller_reaches_a_goal_in_the_other_room(sim, start, goal):
    nav, pose, moved, collisions, actions = drive(sim, start, goal)
    assert nav.status == REACHED and not nav.snapped
    assert math.hypot(pose[0] - goal[0], pose[1] - goal[1]) <= ControllerConfig().goal_tolerance
    geodesic = float(GRID.geodesic_field(np.array(start[:2]))[tuple(GRID.to_cell(np.array(goal)))])
    assert 0.95 * geodesic < moved <= 1.25 * geodesic + 0.5
    assert collisions == 0 and len(actions) <= 1.6 * moved / 0.25 + 12


def test_a_collision_marks_the_map_and_the_agent_goes_around(sim):
    # A 0.6 m pillar on the straight line from the start to the goal, felt by the rules but not rendered.
    pillar = ((2.2, 2.7, 0.0), (2.8, 3.3, 1.0))
    nav, pose, moved, collisions, _ = drive(sim, (1.0, 3.0, 0.0), (3.6, 3.0), extra_box=pillar)
    assert collisions >= 1
    assert nav.status == REACHED and math.hypot(pose[0] - 3.6, pose[1] - 3.0) <= 0.3


def test_unreachable_and_snapped_goals_are_reported(sim):
    render, _ = sim
    start = np.array([1.0, 3.0, 0.0], np.float32)
    m = ExploredMap()
    m.update(np.asarray(render(jnp.asarray(start))), [0.0, 0.0, 0.0])
    far = PointNavController(PlannerConfig(max_snap=0.5))
    far.set_goal([-3.0, 0.0])  # behind the west wall, 4 m from anything seen
    assert far.step(m, [0.0, 0.0, 0.0]).status == UNREACHABLE
    wall = PointNavController()
    wall.set_goal(world_to_map(np.array([4.0, 1.5]), start))  # inside the partition wall
    odo = world_to_map(np.array([3.65, 1.5]), start)
    nav = wall.step(m, [*odo, 0.0])
    assert nav.status == REACHED and nav.snapped
    with pytest.raises(ValueError, match="before set_goal"):
        PointNavController().step(m, [0.0, 0.0, 0.0])


def test_passable_cells_are_the_finite_cells_of_the_cost_map():
    rng = np.random.default_rng(3)
    for unknown_cost in (None, 3.0):
        config = PlannerConfig(unknown_cost=unknown_cost)
        for _ in range(5):
            state = rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], np.int8), size=(30, 40), p=[0.6, 0.2, 0.2])
            win = MapWindow.from_state(state, CELL)
            passable = planning.passable_cells(win, config)
            np.testing.assert_array_equal(passable, np.isfinite(planning.cost_map(win, config)))
            assert 0 < passable.sum() < passable.size
