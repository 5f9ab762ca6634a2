"""Held-out check of the geodesics: fields and G_ref against the exact distances (host-only).

    python bench/bench_geodesics.py --out results/bench_geodesics.jsonl

On episodes of dataset seeds the tests do not use (by default 50 each of test/default seeds 31337 and
5551, test/hard seed 987654 and large/harder seed 424242), for every pair of an episode's points (start,
container, targets, goal) it compares:

- field / exact: the value at the second point of the first point's fast-marching field, as the episode
  pool holds it (`scenes.marching.marching_field`), and of the navigable-mask field
  (`OccupancyGrid.geodesic_field`, what the pools held before), over the exact distance
  (`scenes.geodesics`);
- exact / feasible: the exact distance over an independent feasible path: the 8-connected grid path
  (scipy Dijkstra on the cells) shortened by string pulling, each of its segments checked by sampling
  the clearance every centimetre; it can only be longer;
- G_ref from fields / exact G_ref: the greedy route and its length with every distance read from the
  field of the leg's first point instead (the order may differ), and how often the order does;
- G_ref^R (stored, `reference.CIRCLE_POINTS` points per circle) minus G_ref^R with 512 points per circle.

Prints the distributions (min, p1, p5, median, p95, p99, max) and appends one JSON line with them, the
machine and the commit to `--out`. With `--pool-memory` it measures instead the episode pool's bytes per
episode (16 default test episodes of seed 0, K = 4, padded to their largest grid).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
from scipy.sparse.csgraph import dijkstra

from longhot_mjx import provenance
from longhot_mjx.scenes.episodes import sample_episodes
from longhot_mjx.scenes.floorplan import AGENT_RADIUS
from longhot_mjx.scenes.geodesics import clearance, scene_graph, segments_blocked
from longhot_mjx.scenes.marching import marching_field
from longhot_mjx.scenes.reference import CIRCLE_POINTS, distance_table, greedy_order, reach_route_length
from longhot_mjx.scenes.splits import load_grid

SETS = (
    ("test", "default", 31337),
    ("test", "default", 5551),
    ("test", "hard", 987654),
    ("large", "harder", 424242),
)
PERCENTILES = (0, 1, 5, 50, 95, 99, 100)


_CELL_GRAPHS: dict = {}


def feasible_length(grid, graph, a: np.ndarray, b: np.ndarray) -> float:
    """Length of a feasible path from `a` to `b`: the 8-connected cell path, string-pulled, every segment's
    clearance sampled every centimetre (never below the agent radius)."""
    if id(grid) not in _CELL_GRAPHS:
        _CELL_GRAPHS[id(grid)] = grid.cell_graph()
    idx, cells, g = _CELL_GRAPHS[id(grid)]
    ia, ib = idx[tuple(grid.to_cell(a))], idx[tuple(grid.to_cell(b))]
    _, pred = dijkstra(g, directed=False, indices=int(ib), return_predecessors=True)
    path, node = [], int(ia)
    while node >= 0:
        path.append(node)
        node = int(pred[node])
    pts = np.vstack([a, grid.to_world(cells[path[1:-1]]), b]) if len(path) > 1 else np.vstack([a, b])
    out, i = [pts[0]], 0
    while i < len(pts) - 1:
        free = ~segments_blocked(np.broadcast_to(pts[i], pts[i + 1 :].shape), pts[i + 1 :], graph.boxes)
        j = i + 1 + int(np.flatnonzero(free)[-1]) if free.any() else i + 1
        out.append(pts[j])
        i = j
    out = np.asarray(out)
    for p, q in zip(out[:-1], out[1:], strict=True):
        n = max(2, int(np.ceil(np.hypot(*(q - p)) / 0.01)) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        if clearance(p + t * (q - p), graph.boxes).min() < AGENT_RADIUS - 1e-6:
            raise AssertionError(f"string-pulled segment {p} -> {q} enters an obstacle")
    return float(np.hypot(*np.diff(out, axis=0).T).sum())


def g_ref_of(d: np.ndarray, k: int) -> tuple[float, tuple[int, ...]]:
    """G_ref and its order from a table of distances among ``[start, container, *targets, goal]``."""
    order = greedy_order(d[1, 2 : 2 + k], d[2 : 2 + k, 2 : 2 + k])
    stops = [0, 1, *(2 + j for j in order), 2 + k]
    return float(sum(d[a, b] for a, b in zip(stops[:-1], stops[1:], strict=True))), order


def pool_memory(out: str) -> int:
    """Bytes per episode of a pool of 16 default test episodes (fields, grids, boxes: every array)."""
    import jax

    from longhot_mjx.env.pool import build_pool

    pool = build_pool(sample_episodes("test", "default", 16, 4, 0))
    size = sum(np.asarray(x).nbytes for x in jax.tree.leaves(pool))
    result = {
        "pool_bytes_per_episode": size // pool.size,
        "grid": list(pool.goal_field.shape[1:]),
        "episodes": pool.size,
        "cpu": provenance.cpu_model(),
        "commit": provenance.commit(),
    }
    print(result)
    with open(out, "a", encoding="utf-8") as f:
        f.write(json.dumps(result, sort_keys=True) + "\n")
    return 0


def summary(values) -> dict:
    v = np.asarray(values, np.float64)
    return {"n": int(len(v)), **{f"p{p}": round(float(np.percentile(v, p)), 5) for p in PERCENTILES}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="JSON-lines file to append the results to")
    parser.add_argument("--per-set", type=int, default=50, help="episodes of each of the four sets")
    parser.add_argument("--pool-memory", action="store_true", help="only the pool's bytes per episode")
    args = parser.parse_args(argv)
    if args.pool_memory:
        return pool_memory(args.out)
    t0 = time.perf_counter()
    rows = {"field_new": [], "field_old": [], "exact_feasible": [], "g_ref_new": [], "g_ref_old": []}
    fine_key = f"g_ref_r_{CIRCLE_POINTS}_minus_512"
    rows[fine_key] = []
    flips = {"new": 0, "old": 0}
    episodes = [
        ep for split, level, seed in SETS for ep in sample_episodes(split, level, args.per_set, 4, seed)
    ]
    for ep in episodes:
        graph, grid = scene_graph(ep.scene_family, ep.scene_seed), load_grid(ep.scene_family, ep.scene_seed)
        k = ep.num_objects
        pts = np.vstack([ep.start_position, ep.container, ep.targets, ep.goal])
        exact = distance_table(graph, pts)
        off = ~np.eye(len(pts), dtype=bool)
        for name, field_of in (("new", marching_field), ("old", lambda g, p: g.geodesic_field(p))):
            t = np.zeros_like(exact)
            for i, p in enumerate(pts):  # row i: point i's field at every point
                t[i] = grid.lookup(field_of(grid, p), pts)
            rows[f"field_{name}"] += list(t[off] / exact[off])
            g_ref, order = g_ref_of(t, k)
            rows[f"g_ref_{name}"].append(g_ref / ep.g_ref)
            flips[name] += order != ep.reference_order
        for a, b in ((0, 1), (1, 2), (2 + k, 2)):  # start-container, container-target 0, goal-target 0
            rows["exact_feasible"].append(exact[a, b] / feasible_length(grid, graph, pts[a], pts[b]))
        centres = np.vstack([ep.container, ep.targets[list(ep.reference_order)], ep.goal])
        fine = reach_route_length(graph, ep.start_position, centres, circle_points=512)
        rows[fine_key].append(ep.g_ref_r - fine)
    result = {
        "episodes": len(episodes),
        "sets": [f"{s}/{lv}/seed {sd}" for s, lv, sd in SETS],
        "order_differs": flips,
        **{k: summary(v) for k, v in rows.items()},
        "seconds": round(time.perf_counter() - t0, 1),
        "cpu": provenance.cpu_model(),
        "commit": provenance.commit(),
    }
    for k, v in result.items():
        print(f"{k}: {v}")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "a", encoding="utf-8") as f:
        f.write(json.dumps(result, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
