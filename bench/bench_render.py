"""Throughput of the in-jit ray caster (`longhot_mjx.render.raycast`): renders per second under jit + vmap.

Each world is a different standard training apartment with ten visible cylinders on navigable cells and
its own random pose. Compilation and one warm-up call are excluded; every timed call ends with
`block_until_ready`, and the best of several repeats is reported with the median (the best is the least
disturbed by other load on the machine), plus renders per second of process CPU time (all threads).

    python bench/bench_render.py [--worlds 64 256 1024] [--res 64 128] [--layers 8] [--repeats 5]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.render import raycast
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.scenes.mjcf import slots_for
from longhot_mjx.scenes.splits import SPLITS, load_grid, load_plan

#: Box slots of a world: those of the standard-family MuJoCo template (walls + furniture).
MAX_BOXES = slots_for("standard").boxes


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo where available)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def make_batch(n_worlds: int, n_scenes: int, seed: int) -> tuple[raycast.RenderScene, jax.Array]:
    """`n_worlds` worlds cycling over `n_scenes` training apartments, with random cylinders and poses."""
    rng = np.random.default_rng(seed)
    seeds = SPLITS["train"][1][:n_scenes]
    scenes, poses = [], []
    for i in range(n_worlds):
        s = seeds[i % len(seeds)]
        plan, grid = load_plan("standard", s), load_grid("standard", s)
        cells = grid.navigable_cells()
        xy = grid.to_world(cells[rng.integers(len(cells), size=raycast.NUM_CYLINDERS)])
        scenes.append(raycast.scene_from_plan(plan, MAX_BOXES, xy, np.ones(raycast.NUM_CYLINDERS, bool)))
        p = grid.to_world(cells[rng.integers(len(cells))])
        poses.append([p[0], p[1], rng.uniform(-np.pi, np.pi)])
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *scenes)
    return batch, jnp.asarray(poses, jnp.float32)


def time_renderer(fn, scene, poses, repeats: int, min_seconds: float) -> tuple[list[float], list[float]]:
    """Wall-clock and process CPU seconds per batched call, one figure per repeat.

    Each repeat runs for at least `min_seconds`. CPU time (all threads) is less sensitive than wall time
    to other programs sharing the machine.
    """
    jax.block_until_ready(fn(scene, poses))  # compile + warm-up
    jax.block_until_ready(fn(scene, poses))
    wall, cpu = [], []
    for _ in range(repeats):
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while True:
            jax.block_until_ready(fn(scene, poses))
            n += 1
            dt = time.perf_counter() - t0
            if dt >= min_seconds:
                break
        wall.append(dt / n)
        cpu.append((time.process_time() - c0) / n)
    return wall, cpu


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--worlds", type=int, nargs="+", default=[64, 256, 1024])
    ap.add_argument("--res", type=int, nargs="+", default=[64, 128])
    ap.add_argument("--layers", type=int, default=raycast.DEFAULT_LAYERS)
    ap.add_argument("--scenes", type=int, default=16, help="distinct apartments in the batch")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--min-seconds", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    dev = jax.devices()[0]
    print(f"device: {dev.platform} / {dev.device_kind} ({jax.device_count()} device(s)); cpu: {cpu_model()}")
    slots = f"box slots {MAX_BOXES}, cylinders {raycast.NUM_CYLINDERS}, layers {args.layers}"
    print(f"jax {jax.__version__}; {slots}")
    print(
        f"{'res':>7} {'worlds':>7} {'renders/s best':>15} {'median':>10} {'us/render':>10} {'per CPU-s':>10}"
    )
    for res in args.res:
        fn = raycast.batch_renderer(CameraConfig(res, res), layers=args.layers)
        for n in args.worlds:
            scene, poses = make_batch(n, args.scenes, args.seed)
            wall, cpu = time_renderer(fn, scene, poses, args.repeats, args.min_seconds)
            best, med, per_cpu = n / min(wall), n / statistics.median(wall), n / min(cpu)
            row = (
                f"{res:>3}x{res:<3} {n:>7} {best:>15,.0f} {med:>10,.0f} {1e6 / best:>10.1f} {per_cpu:>10,.0f}"
            )
            print(row, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
