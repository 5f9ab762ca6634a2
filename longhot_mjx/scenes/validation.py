"""Validation of a Long-HOT episode against its scene: every constraint re-checked on exact distances.

Host-only (NumPy / SciPy). `validate_episode` is what loading an episode file runs for every episode
(`scenes.dataset`), and what `longhot show` runs before it draws one: the generator version, the ids and
the split's scenes first (no scene is built for a bogus one), then shapes, colours and yaw, every position
at a navigable cell's centre and free of the obstacles, the level's bounds on exact geodesic distances
(`scenes.geodesics`; the bounds themselves, not sampling's margins), the planar separations, and G_ref, its
greedy order and G_ref^R recomputed (`scenes.reference`). Each failure names the episode and the field.
"""

from __future__ import annotations

import math

import numpy as np

from longhot_mjx.errors import ConfigError, EpisodeError
from longhot_mjx.scenes.field_cache import GeodesicCache
from longhot_mjx.scenes.geodesics import VisibilityGraph, scene_graph
from longhot_mjx.scenes.levels import get_level
from longhot_mjx.scenes.objects import K_MAX, TARGET_NAMES
from longhot_mjx.scenes.occupancy import OccupancyGrid
from longhot_mjx.scenes.records import (
    EPISODE_GENERATOR_VERSION,
    EPISODE_ID_RE,
    K_MIN,
    OBJECT_CLEARANCE,
    POSITION_DECIMALS,
    TARGET_SEPARATION,
    Episode,
)
from longhot_mjx.scenes.reference import compute_reference, distance_table, is_greedy, reach_route_length
from longhot_mjx.scenes.splits import SPLITS, load_grid, parse_scene_id

#: Allowed difference (m) between a stored G_ref or G_ref^R and its recomputation (stored to a millimetre).
G_REF_TOLERANCE = 0.001
_TWO_PI = 2 * math.pi


def version_problem(version: str) -> str:
    """Why episodes of generator `version` cannot be used, and what to do about it."""
    return (
        f"{version!r} is not this code's {EPISODE_GENERATOR_VERSION!r} (version {EPISODE_GENERATOR_VERSION} "
        "measures every distance, G_ref and G_ref^R on exact geodesics): regenerate the episodes with "
        "`longhot generate` and the same split, level, --episodes, --objects and --seed"
    )


def _fail(ep: Episode, field: str, problem: str) -> EpisodeError:
    return EpisodeError(f"episode {ep.episode_id}: field {field!r}: {problem}")


def _fmt(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in np.ravel(p)) + ")"


def validate_episode(
    ep: Episode, grid: OccupancyGrid | GeodesicCache | None = None, graph: VisibilityGraph | None = None
) -> None:
    """Re-check every constraint of `ep` in its scene (grid and visibility graph loaded when None).

    Checks: generator version; ids (scene id vs family/seed, split's family and seeds, episode id vs split,
    level and K); K and shapes; colours distinct palette indices; yaw in [0, 2π); every position finite,
    at a navigable cell's centre; on exact geodesic distances, goal-range of the targets, container and
    start, obj-dist-min between all targets and obj-dist-max to at least one other; planar clearances;
    G_ref, its greedy order (`reference.is_greedy`) and G_ref^R recomputed.

    Raises:
      EpisodeError: naming the episode id and the field at fault.
    """
    if ep.generator_version != EPISODE_GENERATOR_VERSION:
        raise _fail(ep, "generator_version", version_problem(ep.generator_version))
    if ep.split not in SPLITS:
        raise _fail(ep, "split", f"unknown split {ep.split!r}")
    try:
        lvl = get_level(ep.level)
    except ConfigError:
        raise _fail(ep, "level", f"unknown level {ep.level!r}") from None
    family, seeds = SPLITS[ep.split]
    if ep.scene_family != family:
        raise _fail(ep, "scene_family", f"split {ep.split!r} uses family {family!r}, not {ep.scene_family!r}")
    if ep.scene_seed not in seeds:
        raise _fail(ep, "scene_seed", f"{ep.scene_seed} is not a scene seed of split {ep.split!r}")
    try:
        sid = parse_scene_id(ep.scene_id)
    except ValueError as err:
        raise _fail(ep, "scene_id", str(err)) from None
    if sid != (ep.scene_family, ep.scene_seed):
        raise _fail(
            ep, "scene_id", f"{ep.scene_id!r} does not match family/seed {ep.scene_family}/{ep.scene_seed}"
        )
    k = ep.num_objects
    if not K_MIN <= k <= K_MAX:
        raise _fail(ep, "num_objects", f"must be in {K_MIN}..{K_MAX}, got {k}")
    match = EPISODE_ID_RE.match(ep.episode_id)
    if not match or (match["split"], match["level"], int(match["k"])) != (ep.split, ep.level, k):
        raise _fail(ep, "episode_id", f"expected '{ep.split}-{ep.level}-k{k}-s<seed>-<index>'")
    shapes = {"start_position": (2,), "goal": (2,), "container": (2,), "targets": (k, 2)}
    for name, shape in shapes.items():
        a = getattr(ep, name)
        if a.shape != shape:
            raise _fail(ep, name, f"shape {a.shape}, expected {shape}")
        if not np.all(np.isfinite(a)):
            raise _fail(ep, name, "not finite")
    colors = ep.target_colors
    if len(colors) != k or len(set(colors)) != k or not all(0 <= c < len(TARGET_NAMES) for c in colors):
        raise _fail(
            ep, "target_colors", f"need {k} distinct indices in 0..{len(TARGET_NAMES) - 1}, got {colors}"
        )
    if sorted(ep.reference_order) != list(range(k)):
        raise _fail(ep, "reference_order", f"not a permutation of 0..{k - 1}: {ep.reference_order}")
    if not (math.isfinite(ep.start_yaw) and 0.0 <= ep.start_yaw < _TWO_PI):
        raise _fail(ep, "start_yaw", f"{ep.start_yaw} is not in [0, 2π)")

    g = load_grid(ep.scene_family, ep.scene_seed) if grid is None else grid
    g = g.grid if isinstance(g, GeodesicCache) else g
    for name in shapes:
        pts = getattr(ep, name).reshape(-1, 2)
        nav = g.is_navigable(pts)
        centre = g.to_world(g.to_cell(pts))
        for i, p in enumerate(pts):
            label = name if len(pts) == 1 and name != "targets" else f"{name}[{i}]"
            if not nav[i]:
                raise _fail(ep, label, f"{_fmt(p)} is not on a navigable cell")
            if np.max(np.abs(p - centre[i])) > 1.5 * 10**-POSITION_DECIMALS:
                raise _fail(ep, label, f"{_fmt(p)} is not a cell centre (nearest {_fmt(centre[i])})")

    graph = scene_graph(ep.scene_family, ep.scene_seed) if graph is None else graph
    pts = np.vstack([ep.start_position, ep.container, ep.targets, ep.goal])
    labels = ["start_position", "container", *(f"targets[{i}]" for i in range(k)), "goal"]
    for label, p, ok in zip(labels, pts, graph.free_mask(pts), strict=True):
        if not ok:
            raise _fail(ep, label, f"{_fmt(p)} is closer than the agent radius to an obstacle")
    d = distance_table(graph, pts)
    lo, hi = lvl.goal_range
    for label, di in zip(labels[:-1], d[:-1, -1], strict=True):
        if not lo <= di <= hi:
            raise _fail(
                ep, label, f"geodesic distance to the goal {di:.3f} m is outside [{lo}, {hi}] ({ep.level})"
            )
    pairs = d[2 : 2 + k, 2 : 2 + k]
    for i in range(k):
        for j in range(i + 1, k):
            if pairs[i, j] < lvl.obj_dist_min:
                raise _fail(
                    ep,
                    f"targets[{j}]",
                    f"geodesic distance {pairs[i, j]:.3f} m to targets[{i}] is below "
                    f"obj_dist_min {lvl.obj_dist_min}",
                )
        if k > 1 and not np.any(np.delete(pairs[i], i) <= lvl.obj_dist_max):
            raise _fail(ep, f"targets[{i}]", f"no other target within obj_dist_max {lvl.obj_dist_max} m")

    def planar(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.hypot(*(np.asarray(a) - np.asarray(b))))

    for i, t in enumerate(ep.targets):
        others = [("goal", ep.goal)] + [(f"targets[{j}]", ep.targets[j]) for j in range(i)]
        for other, p in others:
            if planar(t, p) < TARGET_SEPARATION:
                raise _fail(ep, f"targets[{i}]", f"closer than {TARGET_SEPARATION} m (planar) to {other}")
    for other, p in [("goal", ep.goal)] + [(f"targets[{j}]", t) for j, t in enumerate(ep.targets)]:
        if planar(ep.container, p) < OBJECT_CLEARANCE:
            raise _fail(ep, "container", f"closer than {OBJECT_CLEARANCE} m (planar) to {other}")
    objects = [("goal", ep.goal), ("container", ep.container)] + [
        (f"targets[{j}]", t) for j, t in enumerate(ep.targets)
    ]
    for other, p in objects:
        if planar(ep.start_position, p) < OBJECT_CLEARANCE:
            raise _fail(ep, "start_position", f"closer than {OBJECT_CLEARANCE} m (planar) to {other}")

    _check_reference(ep, graph, d)


def _check_reference(ep: Episode, graph: VisibilityGraph, d: np.ndarray) -> None:
    """G_ref and G_ref^R within `G_REF_TOLERANCE` of their recomputation, the order greedy (tie rule)."""
    k = ep.num_objects
    try:
        ref = compute_reference(graph, ep.start_position, ep.container, ep.targets, ep.goal, table=d)
    except EpisodeError as err:
        raise _fail(ep, "g_ref", str(err)) from None
    g_ref, g_ref_r = ref.g_ref, ref.g_ref_r
    if tuple(ref.order) != ep.reference_order:
        # Another order is accepted only if it is greedy too (a tie); its own lengths are then the truth.
        if not is_greedy(ep.reference_order, d[1, 2 : 2 + k], d[2 : 2 + k, 2 : 2 + k]):
            raise _fail(ep, "reference_order", f"{ep.reference_order} is not G_ref's order {ref.order}")
        stops = [0, 1, *(2 + j for j in ep.reference_order), 2 + k]
        g_ref = float(sum(d[a, b] for a, b in zip(stops[:-1], stops[1:], strict=True)))
        centres = np.vstack([ep.container, ep.targets[list(ep.reference_order)], ep.goal])
        g_ref_r = min(g_ref, reach_route_length(graph, ep.start_position, centres))
    if abs(g_ref - ep.g_ref) > G_REF_TOLERANCE:
        raise _fail(ep, "g_ref", f"stored {ep.g_ref:.3f} m, recomputed {g_ref:.3f} m")
    if abs(g_ref_r - ep.g_ref_r) > G_REF_TOLERANCE:
        raise _fail(ep, "g_ref_r", f"stored {ep.g_ref_r:.3f} m, recomputed {g_ref_r:.3f} m")
