"""Long-HOT episode sampling (docs/task.md §2.2) on exact geodesic distances.

Host-only (NumPy / scikit-fmm / SciPy); nothing here runs under `jit`. The episode record is
`scenes.records.Episode`, its checks `scenes.validation`, its reference routes `scenes.reference`.

An episode is sampled in a scene of its split as the paper does: first the goal, then the K targets (each
within goal-range of the goal, at least obj-dist-min from every other target and at most obj-dist-max from at
least one other target), then the container and the agent's start within goal-range of the goal. Every
position is the centre of a navigable cell and every constraint holds for the exact geodesic distances
(`scenes.geodesics`). Each choice is uniform over the cells that satisfy the constraints so far: a candidate
is drawn from a superset of them and kept if its exact distances satisfy them, else dropped and another drawn
(the first kept is uniform over the cells that satisfy the exact constraints, as long as the superset holds
them all). The superset for the goal range is the cells whose fast-marching distance from the goal
(`scenes.marching`, on a window around the goal narrow-banded to the distance the check needs, cached per
scene by `field_cache.GeodesicCache`) lies within `FIELD_SLACK` of it; for a target's obj-dist-max, the cells
within that straight distance of an earlier target (a geodesic is never shorter). After `MAX_REJECTIONS`
drops the placement is tried afresh with a new goal. Objects are also kept apart in the plane: targets at
least `TARGET_SEPARATION` from the goal and each other, the container at least `OBJECT_CLEARANCE` from the
goal and the targets, and the start at least `OBJECT_CLEARANCE` from every object, so no two cylinders
overlap and the agent never starts inside one.

Sampling keeps `SAMPLING_MARGIN` (a millimetre) inside every geodesic bound, so an episode still passes
its checks on a machine whose floating point differs in the last bits; `validation.validate_episode`
recomputes every exact distance and checks the bounds themselves, G_ref, its greedy order and G_ref^R.

Determinism: episode ``i`` of ``(split, level, K, seed)`` draws from its own PCG64 stream seeded with
``(EPISODE_GENERATOR_VERSION, split, level, K, seed, i)``: it is the same whichever process makes it and
can be regenerated alone (`sample_episode`). Positions are rounded to a millimetre and yaws to a micro-radian.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Sequence

import numpy as np

from longhot_mjx.errors import ConfigError, EpisodeError
from longhot_mjx.scenes.field_cache import GeodesicCache, scene_cache
from longhot_mjx.scenes.geodesics import Source, VisibilityGraph, scene_graph
from longhot_mjx.scenes.levels import TaskLevel, get_level
from longhot_mjx.scenes.objects import K_MAX, TARGET_NAMES
from longhot_mjx.scenes.records import (
    EPISODE_GENERATOR_VERSION,
    K_MIN,
    OBJECT_CLEARANCE,
    POSITION_DECIMALS,
    TARGET_SEPARATION,
    YAW_DECIMALS,
    Episode,
    episode_id,
)
from longhot_mjx.scenes.reference import compute_reference, distance_table
from longhot_mjx.scenes.splits import SPLITS, scene_id, scene_seeds
from longhot_mjx.scenes.workers import check_count, run_chunks, scene_chunks

#: Sampling stays this far (m) inside every geodesic bound; validation checks the bounds themselves.
SAMPLING_MARGIN = 0.001
#: (relative below, relative above, absolute) slack of the fast-marching superset of candidate cells: a
#: cell is drawn if its field value is within ``[lo (1 - a) - c, hi (1 + b) + c]`` of a bound ``[lo, hi]``
#: (on the held-out check the field runs at most 1.3 % short and 3.6 % long, ``docs/geodesics.md``).
FIELD_SLACK = (0.03, 0.10, 0.10)
#: Candidates dropped (their exact distances fail a bound) before a placement is tried afresh.
MAX_REJECTIONS = 64
#: Goal draws per scene draw, and scene draws per episode, before giving up.
MAX_PLACEMENT_TRIES = 20
MAX_SCENE_DRAWS = 8

_TWO_PI = 2 * math.pi


def _key(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def episode_rng(split: str, level: str, num_objects: int, seed: int, index: int) -> np.random.Generator:
    """The PCG64 stream of episode `index` of ``(split, level, K, seed)``."""
    words = [
        int(EPISODE_GENERATOR_VERSION),
        _key(split),
        _key(level),
        int(num_objects),
        int(seed),
        int(index),
    ]
    return np.random.Generator(np.random.PCG64(words))


def _check_args(split: str, level: str, num_objects: int, seed: int) -> TaskLevel:
    if split not in SPLITS:
        raise ConfigError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")
    lvl = get_level(level)
    if isinstance(num_objects, bool) or not isinstance(num_objects, int | np.integer):
        raise ConfigError(f"num_objects must be an integer, got {num_objects!r}")
    if not K_MIN <= int(num_objects) <= K_MAX:
        raise ConfigError(f"num_objects must be in {K_MIN}..{K_MAX}, got {num_objects}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or int(seed) < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    return lvl


def _far_from(points: np.ndarray, others: Sequence[np.ndarray], min_dist: float) -> np.ndarray:
    """bool ``(M,)``: `points` ``(M, 2)`` at least `min_dist` (planar) from every point of `others`."""
    ok = np.ones(len(points), bool)
    for p in others:
        ok &= (points[:, 0] - p[0]) ** 2 + (points[:, 1] - p[1]) ** 2 >= min_dist**2
    return ok


def _superset(lo: float, hi: float) -> tuple[float, float]:
    """Field bounds of the superset of the cells whose exact distance lies in ``[lo, hi]`` (`FIELD_SLACK`)."""
    below, above, absolute = FIELD_SLACK
    return lo * (1 - below) - absolute, hi * (1 + above) + absolute


def _draw(rng: np.random.Generator, cand: np.ndarray, accept: Callable[[int], bool]) -> int | None:
    """A uniform draw from `cand` kept if `accept` holds, else dropped for another; None when `cand` runs
    out or after `MAX_REJECTIONS` drops."""
    for _ in range(MAX_REJECTIONS + 1):
        if len(cand) == 0:
            return None
        pos = int(rng.integers(len(cand)))
        if accept(int(cand[pos])):
            return int(cand[pos])
        cand = np.delete(cand, pos)
    return None


def _place(
    cache: GeodesicCache, graph: VisibilityGraph, lvl: TaskLevel, k: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[int, Source]] | None:
    """One try at goal, targets, container and start in one scene; None if some step has no candidate.

    Every choice is uniform over the navigable cells that satisfy the constraints so far on exact
    distances (targets one by one: each new target within obj-dist-max of an earlier one, so every target
    has such a neighbour), drawn from a fast-marching superset (module docstring). Also returns the
    targets' `Source`s, keyed by their index in ``[start, container, *targets, goal]``.
    """
    m = SAMPLING_MARGIN
    lo, hi = lvl.goal_range
    field_lo, field_hi = _superset(lo, hi)
    goal = cache.centres[int(rng.integers(len(cache.centres)))]
    dg = cache.at_cells(goal, field_hi)
    ring = np.flatnonzero((dg >= field_lo) & (dg <= field_hi))  # candidate cells for everything else
    pts = cache.centres[ring]
    sources = [graph.source(goal)]  # the goal, then each target placed

    def exact(c: int) -> np.ndarray:
        """Exact distances from the goal and each target placed so far to candidate `c`."""
        return graph.distances(sources, pts[c][None])[:, 0]

    def in_ring(d: float) -> bool:
        return lo + m <= d <= hi - m

    def target_ok(c: int) -> bool:
        d = exact(c)
        if not in_ring(d[0]) or np.any(d[1:] < lvl.obj_dist_min + m):
            return False
        return len(d) == 1 or bool(np.any(d[1:] <= lvl.obj_dist_max - m))

    # A later target must lie within obj-dist-max of an earlier one, so within that straight distance.
    free = _far_from(pts, [goal], TARGET_SEPARATION)
    within = np.ones(len(ring), bool)
    for j in range(k):
        c = _draw(rng, np.flatnonzero(free & within), target_ok)
        if c is None:
            return None
        sources.append(graph.source(pts[c]))
        free &= _far_from(pts, [pts[c]], TARGET_SEPARATION)
        near = ~_far_from(pts, [pts[c]], lvl.obj_dist_max)
        within = within | near if j > 0 else near
    targets = np.array([s.point for s in sources[1:]])
    cand = np.flatnonzero(_far_from(pts, [goal, *targets], OBJECT_CLEARANCE))
    c = _draw(rng, cand, lambda c: in_ring(float(sources[0].to(pts[c][None])[0])))
    if c is None:
        return None
    container = pts[c]
    cand = cand[_far_from(pts[cand], [container], OBJECT_CLEARANCE)]
    c = _draw(rng, cand, lambda c: in_ring(float(sources[0].to(pts[c][None])[0])))
    if c is None:
        return None
    return goal, targets, container, pts[c], {2 + j: s for j, s in enumerate(sources[1:])}


def sample_episode(split: str, level: str, num_objects: int, seed: int, index: int) -> Episode:
    """Episode `index` of ``(split, level, K, seed)``, made alone (the same as in `sample_episodes`).

    Raises:
      EpisodeError: if no scene draw of its stream admits the episode (names split, level, K, seed, index).
    """
    lvl = _check_args(split, level, num_objects, seed)
    family, seeds = scene_seeds(split)
    rng = episode_rng(split, level, num_objects, seed, index)
    for _ in range(MAX_SCENE_DRAWS):
        sseed = int(seeds[int(rng.integers(len(seeds)))])
        cache, graph = scene_cache(family, sseed), scene_graph(family, sseed)
        for _ in range(MAX_PLACEMENT_TRIES):
            placed = _place(cache, graph, lvl, int(num_objects), rng)
            if placed is None:
                continue
            goal, targets, container, start, sources = placed
            yaw = round(float(rng.uniform(0.0, _TWO_PI)), YAW_DECIMALS) % _TWO_PI
            colors = tuple(
                int(c) for c in rng.choice(len(TARGET_NAMES), size=int(num_objects), replace=False)
            )
            pts = np.vstack([start, container, targets, goal])
            ref = compute_reference(
                graph, start, container, targets, goal, table=distance_table(graph, pts, sources)
            )
            return Episode(
                episode_id=episode_id(split, level, num_objects, seed, index),
                scene_id=scene_id(family, sseed),
                scene_family=family,
                scene_seed=sseed,
                split=split,
                level=level,
                num_objects=int(num_objects),
                start_position=start,
                start_yaw=yaw,
                goal=goal,
                targets=targets,
                target_colors=colors,
                container=container,
                g_ref=round(ref.g_ref, POSITION_DECIMALS),
                reference_order=ref.order,
                g_ref_r=round(ref.g_ref_r, POSITION_DECIMALS),
            )
    raise EpisodeError(
        f"cannot place episode {index} of split {split!r}, level {level!r}, K={num_objects}, seed {seed}: "
        f"no placement in {MAX_SCENE_DRAWS} scene draws x {MAX_PLACEMENT_TRIES} tries"
    )


def first_scene(split: str, level: str, num_objects: int, seed: int, index: int) -> int:
    """Scene seed of the first scene draw of an episode's stream (where it almost always lands)."""
    _, seeds = scene_seeds(split)
    return int(seeds[int(episode_rng(split, level, num_objects, seed, index).integers(len(seeds)))])


def _sample_chunk(args: tuple[str, str, int, int, list[int]]) -> list[Episode]:
    split, level, k, seed, indices = args
    return [sample_episode(split, level, k, seed, i) for i in indices]


def sample_episodes(
    split: str,
    level: str,
    num_episodes: int,
    num_objects: int = 4,
    seed: int = 0,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    start: int = 0,
) -> list[Episode]:
    """Episodes ``start..start+num_episodes-1`` of ``(split, level, K, seed)``; identical for any
    `workers` (episode i is the same whichever range holds it: each has its own random stream).

    Work is grouped by each episode's first scene draw so a process builds a scene's grid once.
    `progress(n)` is called as batches of n episodes finish.

    Raises:
      ConfigError: unknown split or level, K outside 1..K_MAX, negative seed, count or start.
      EpisodeError: an episode that cannot be placed.
    """
    _check_args(split, level, num_objects, seed)
    check_count(num_episodes, workers, start)
    k, seed, start = int(num_objects), int(seed), int(start)
    indices = range(start, start + int(num_episodes))
    chunks = scene_chunks([first_scene(split, level, k, seed, i) for i in indices], workers)
    tasks = [(split, level, k, seed, [start + j for j in c]) for c in chunks]
    done = run_chunks(_sample_chunk, tasks, [len(c) for c in chunks], workers, progress)
    out: list[Episode | None] = [None] * int(num_episodes)
    for chunk, eps in zip(chunks, done, strict=True):
        for j, ep in zip(chunk, eps, strict=True):
            out[j] = ep
    return out  # type: ignore[return-value]
