"""Benchmark: time to generate, write, load and validate Long-HOT episode datasets (host-only).

    python bench/bench_episodes.py --out results/bench_episodes.jsonl

Runs `sample_episodes` + `save_dataset` + `load_dataset(validate=True)` for each case (default: 1,000
default test episodes with K = 4, the goal being under 60 s with 2 workers on a 2-core machine, then 1,000
large `harder` episodes) and prints wall and CPU seconds, the machine (CPU model, cores, load average),
and the commit. Each case appends one JSON line to `--out`. The files go to a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import tempfile
import time

from longhot_mjx import provenance
from longhot_mjx.scenes.dataset import dataset_path, load_dataset, meta_for, save_dataset
from longhot_mjx.scenes.episodes import sample_episodes
from longhot_mjx.scenes.workers import shutdown_workers

GOAL_S = 60.0


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and its reaped children."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def run_case(split: str, level: str, episodes: int, objects: int, seed: int, workers: int) -> dict:
    """Generate, save, load and validate one dataset; returns the timings."""
    with tempfile.TemporaryDirectory() as tmp:
        load0 = os.getloadavg()[0]
        c0, t0 = cpu_seconds(), time.perf_counter()
        eps = sample_episodes(split, level, episodes, objects, seed, workers)
        path = save_dataset(dataset_path(tmp, split), eps, meta_for(eps, split, level, objects, seed))
        t1 = time.perf_counter()
        loaded = load_dataset(path, validate=True, workers=workers)
        t2 = time.perf_counter()
        shutdown_workers()  # the worker processes' CPU time counts once they are reaped
        c2 = cpu_seconds()
        size = path.stat().st_size
    assert len(loaded) == episodes
    g_ref = sorted(ep.g_ref for ep in eps)
    return {
        "case": f"{split}/{level}/k{objects}",
        "episodes": episodes,
        "workers": workers,
        "seed": seed,
        "generate_s": round(t1 - t0, 2),
        "validate_s": round(t2 - t1, 2),
        "total_s": round(t2 - t0, 2),
        "cpu_s": round(c2 - c0, 1),
        "file_bytes": size,
        "g_ref_median_m": round(g_ref[len(g_ref) // 2], 2),
        "scenes_used": len({ep.scene_id for ep in eps}),
        "load_avg_1min_before": round(load0, 2),
        "load_avg_1min_after": round(os.getloadavg()[0], 2),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="JSON-lines file to append the results to")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-large", action="store_true", help="only the default test case")
    args = parser.parse_args(argv)

    machine = {
        "cpu": provenance.cpu_model(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "commit": provenance.commit(),
    }
    cases = [("test", "default", 4)] + ([] if args.skip_large else [("large", "harder", 4)])
    print(f"machine: {machine['cpu']}, {machine['cores']} cores; commit {machine['commit']}")
    status = 0
    for split, level, k in cases:
        r = run_case(split, level, args.episodes, k, args.seed, args.workers)
        r.update(machine)
        goal = GOAL_S if (split, level) == ("test", "default") else None
        r["goal_s"] = goal
        verdict = (
            ""
            if goal is None
            else ("  (meets the 60 s goal)" if r["total_s"] < goal else "  (MISSES the 60 s goal)")
        )
        print(
            f"{r['case']}: {args.episodes} episodes, {args.workers} workers: "
            f"generate {r['generate_s']:.1f} s + "
            f"validate {r['validate_s']:.1f} s = {r['total_s']:.1f} s wall, {r['cpu_s']:.0f} s CPU; "
            f"load average {r['load_avg_1min_before']} -> {r['load_avg_1min_after']}{verdict}"
        )
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "a", encoding="utf-8") as f:
            f.write(json.dumps(r, sort_keys=True) + "\n")
        if goal is not None and r["total_s"] >= goal:
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
