"""`longhot show`: pictures of one episode of a dataset file (host-only).

Writes ``DIR/topdown.png`` (the scene with the goal, the targets in their colours, the container, the
start pose and the reference path through the G_ref waypoints) and ``DIR/rgb.png`` + ``DIR/depth.png``
(the egocentric view from the start pose, rendered by `mujoco.Renderer`; depth as 8-bit grey, 0 m black to
the clip distance white).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from longhot_mjx.commands.common import check_out, check_png, number_in
from longhot_mjx.errors import EpisodeError

NAME = "show"
HELP = "Draw one episode of a dataset file: top-down map with the reference path, egocentric RGB and depth."
#: The finest top-down map (at 100 pixels per metre a 60 m x 60 m plan is 6,000 pixels a side, 108 MB of RGB).
MAX_PIXELS_PER_METRE = 100.0
PICTURES = ("topdown.png", "rgb.png", "depth.png")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--episode-file", required=True, help="a dataset file written by `longhot generate`")
    parser.add_argument("--index", type=int, default=0, help="episode index in the file")
    parser.add_argument("--out", required=True, help="output folder for topdown.png, rgb.png, depth.png")
    parser.add_argument("--size", type=int, default=256, help="egocentric image size in pixels (square)")
    parser.add_argument(
        "--pixels-per-metre",
        type=number_in(1.0, MAX_PIXELS_PER_METRE),
        default=20.0,
        help=f"top-down map resolution (1..{MAX_PIXELS_PER_METRE:g})",
    )


def reference_path(grid, ep) -> np.ndarray:
    """float64 ``(M, 2)``: geodesic polylines joining the G_ref waypoints, in order."""
    from longhot_mjx.scenes.picture_paths import geodesic_path, reference_waypoints

    way = reference_waypoints(ep)
    legs = [geodesic_path(grid, a, b) for a, b in zip(way[:-1], way[1:], strict=True)]
    return np.vstack([legs[0]] + [leg[1:] for leg in legs[1:]])


def render_start_view(ep, size: int = 256) -> tuple[np.ndarray, np.ndarray, float]:
    """RGB uint8 ``(size, size, 3)``, depth float32 ``(size, size)`` at the start pose, and the depth clip."""
    from longhot_mjx.render.host import HostRenderer
    from longhot_mjx.scenes import mjcf
    from longhot_mjx.scenes.camera import CameraConfig
    from longhot_mjx.scenes.splits import load_plan

    plan = load_plan(ep.scene_family, ep.scene_seed)
    slots = mjcf.slots_for(ep.scene_family)
    model = mjcf.apply_layout(mjcf.build_model(slots), plan, slots)
    positions = np.zeros((mjcf.N_OBJECTS, 2))
    visible = np.zeros(mjcf.N_OBJECTS, bool)
    for xy, colour in zip(ep.targets, ep.target_colors, strict=True):
        positions[colour], visible[colour] = xy, True  # target slot i has palette colour i
    positions[mjcf.CONTAINER_SLOT], visible[mjcf.CONTAINER_SLOT] = ep.container, True
    positions[mjcf.GOAL_SLOT], visible[mjcf.GOAL_SLOT] = ep.goal, True
    config = CameraConfig(size, size)
    with HostRenderer(model, config) as renderer:
        mjcf.set_objects(renderer.data, positions, visible)
        rgb, depth, _ = renderer.render_pose(*ep.start_position, ep.start_yaw)
    return rgb, depth, config.max_depth


def _write_png(path: Path, rgb_or_grey: np.ndarray) -> None:
    """Write an image atomically (temp file + rename); RGB input."""
    import cv2

    from longhot_mjx.files import write_bytes

    img = rgb_or_grey if rgb_or_grey.ndim == 2 else cv2.cvtColor(rgb_or_grey, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise EpisodeError(f"could not encode {path.name}")
    write_bytes(path, buf.tobytes())


def write_episode_pictures(ep, out: Path, size: int = 256, pixels_per_metre: float = 20.0) -> list[Path]:
    """Validate `ep` in its scene and write ``topdown.png``, ``rgb.png`` and ``depth.png`` into `out`."""
    from longhot_mjx.scenes.objects import TARGET_RGB
    from longhot_mjx.scenes.splits import load_grid, load_plan
    from longhot_mjx.scenes.validation import validate_episode
    from longhot_mjx.viz.topdown import draw_topdown

    if not 16 <= size <= 256:
        raise EpisodeError(f"--size must be in 16..256, got {size}")
    if not (np.isfinite(pixels_per_metre) and 1.0 <= pixels_per_metre <= MAX_PIXELS_PER_METRE):
        raise EpisodeError(
            f"--pixels-per-metre must be in 1..{MAX_PIXELS_PER_METRE:g}, got {pixels_per_metre}"
        )
    validate_episode(ep)  # its split, family and seed first: no scene is built for a bogus one
    plan = load_plan(ep.scene_family, ep.scene_seed)
    grid = load_grid(ep.scene_family, ep.scene_seed)
    top = draw_topdown(
        plan,
        grid,
        goal=ep.goal,
        targets=ep.targets,
        target_rgb=TARGET_RGB[list(ep.target_colors)],
        container=ep.container,
        start=(float(ep.start_position[0]), float(ep.start_position[1]), ep.start_yaw),
        path=reference_path(grid, ep),
        pixels_per_metre=pixels_per_metre,
    )
    rgb, depth, max_depth = render_start_view(ep, size)
    grey = np.round(np.clip(depth / max_depth, 0.0, 1.0) * 255).astype(np.uint8)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / name for name in PICTURES]
    for path, img in zip(paths, (top, rgb, grey), strict=True):
        _write_png(path, img)
    return paths


def run(args: argparse.Namespace) -> int:
    from longhot_mjx.scenes.dataset import load_dataset

    if not 16 <= args.size <= 256:
        raise EpisodeError(f"--size must be in 16..256, got {args.size}")
    out = check_out(args.out)
    for name in PICTURES:
        check_png(out / name)
    data = load_dataset(args.episode_file, validate=False)
    if not 0 <= args.index < len(data):
        raise EpisodeError(f"{args.episode_file}: --index {args.index} is outside 0..{len(data) - 1}")
    ep = data[args.index]
    paths = write_episode_pictures(ep, out, args.size, args.pixels_per_metre)
    print(
        f"episode {ep.episode_id} ({ep.scene_id}, G_ref {ep.g_ref:.2f} m): wrote "
        + ", ".join(map(str, paths))
    )
    return 0
