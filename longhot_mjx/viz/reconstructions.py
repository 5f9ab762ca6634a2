"""A picture of F_A's reconstructions: held-out frames beside what the auto-encoder makes of them (host).

`draw_reconstructions(rgb, recon, mask, lines)` lays out N examples as columns of three panels, each
enlarged `scale` times: the input frame, its reconstruction, and the input with the pixels that the weighted
MSE weighs (target objects) outlined in white; a header of text lines above.

Entry point:

  python -m longhot_mjx.viz.reconstructions --checkpoint DIR --out FILE.png [--examples N] [--split val]

renders frames of `--split` episodes (the checkpoint's training config gives the level, the sampling and the
weighted classes), keeps the first N that show at least `--min-target-pixels` target pixels, and writes the
picture, its header naming the checkpoint, this command, the commit and the machine.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from longhot_mjx.viz.video import HeaderLine, draw_header, header_height

GAP = 4
BACKGROUND = (255, 255, 255)
OUTLINE = (255, 255, 255)


def _outlined(rgb: np.ndarray, mask: np.ndarray, scale: int) -> np.ndarray:
    """rgb (R, R, 3) enlarged, darkened outside `mask`, with the mask's boundary drawn in white."""
    big = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    m = cv2.resize(mask.astype(np.uint8), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    out = np.where(m[..., None] > 0, big, (big * 0.45).astype(np.uint8))
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, OUTLINE, 1)
    return out


def draw_reconstructions(
    rgb: np.ndarray,
    recon: np.ndarray,
    mask: np.ndarray,
    lines: Sequence[HeaderLine] = (),
    scale: int = 3,
    row_labels: Sequence[str] = ("input", "reconstruction", "weighted pixels"),
) -> np.ndarray:
    """uint8 (H, W, 3) picture of N examples: rgb uint8 (N, R, R, 3), recon float (N, R, R, 3) in [0, 1],
    mask bool (N, R, R); columns of (input, reconstruction, input with the mask outlined)."""
    rgb = np.asarray(rgb, np.uint8)
    n, r = rgb.shape[0], rgb.shape[1]
    if rgb.shape != (n, r, r, 3) or np.shape(recon) != rgb.shape or np.shape(mask) != rgb.shape[:3]:
        raise ValueError(
            f"need rgb (N, R, R, 3), recon of its shape and mask (N, R, R), got {rgb.shape}, "
            f"{np.shape(recon)}, {np.shape(mask)}"
        )
    out8 = np.clip(np.rint(np.asarray(recon, np.float64) * 255.0), 0, 255).astype(np.uint8)
    side, label_w = r * scale, 130
    top = header_height(len(lines)) if lines else GAP
    h = top + 3 * side + 4 * GAP
    w = label_w + n * (side + GAP) + GAP
    img = np.full((h, w, 3), BACKGROUND, np.uint8)
    if lines:
        draw_header(img, lines)
    for row, label in enumerate(row_labels):
        y = top + GAP + row * (side + GAP)
        cv2.putText(
            img, label, (6, y + side // 2 + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA
        )
    for i in range(n):
        x = label_w + i * (side + GAP)
        panels = (
            cv2.resize(rgb[i], None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST),
            cv2.resize(out8[i], None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST),
            _outlined(rgb[i], np.asarray(mask[i], bool), scale),
        )
        for row, panel in enumerate(panels):
            y = top + GAP + row * (side + GAP)
            img[y : y + side, x : x + side] = panel
    return img


def example_frames(loaded, split: str, examples: int, min_target_pixels: int, seed: int, episodes: int):
    """(rgb (N, R, R, 3), recon (N, R, R, 3), mask (N, R, R), frames looked at) of the first `examples` frames
    of `split` showing at least `min_target_pixels` weighted pixels, drawn as F_A's evaluation draws them."""
    import jax

    from longhot_mjx.checkpoint import read_checkpoint_json
    from longhot_mjx.config import config_from_dict
    from longhot_mjx.env.pool import build_pool
    from longhot_mjx.errors import CheckpointError
    from longhot_mjx.scenes.episodes import sample_episodes
    from longhot_mjx.training.autoencoder import AutoencoderTrainConfig
    from longhot_mjx.training.autoencoder_eval import pixel_mask
    from longhot_mjx.training.closeness_frames import navigable_boxes, sample_frames

    file = loaded.path / "train_config.json"
    if not file.is_file():
        raise CheckpointError(
            f"{loaded.path}: no train_config.json, so the frames it was trained on are unknown"
        )
    config = config_from_dict(AutoencoderTrainConfig, read_checkpoint_json(file), str(file))
    eps = sample_episodes(split, config.level, episodes, config.num_objects, config.episode_seed)
    pool = build_pool(eps)
    nav_box = navigable_boxes(pool)
    sample = jax.jit(
        sample_frames, static_argnames=("batch_size", "camera", "sampling", "label_range", "layers")
    )
    keep: list[tuple[np.ndarray, np.ndarray]] = []
    looked = 0
    key = jax.random.PRNGKey(seed)
    for i in range(64):
        batch = sample(pool, jax.random.fold_in(key, i), 64, config.camera, config.sampling, nav_box)
        rgb = np.asarray(batch.rgb)
        mask = np.asarray(pixel_mask(batch.classes, config.class_ids))
        for j in range(len(rgb)):
            looked += 1
            if mask[j].sum() >= min_target_pixels:
                keep.append((rgb[j], mask[j]))
            if len(keep) == examples:
                break
        if len(keep) == examples:
            break
    if not keep:
        raise ValueError(f"no frame of {looked} showed {min_target_pixels} weighted pixels")
    rgb = np.stack([k[0] for k in keep])
    mask = np.stack([k[1] for k in keep])
    recon = np.asarray(loaded.reconstruct(rgb))
    return rgb, recon, mask, looked


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; user errors print one line and return 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(
        prog="python -m longhot_mjx.viz.reconstructions",
        description="Draw F_A's reconstructions of held-out frames into a PNG.",
    )
    p.add_argument("--checkpoint", required=True, help="an F_A checkpoint folder")
    p.add_argument("--out", required=True, help="the PNG to write")
    p.add_argument("--split", default="val", help="episodes of this split (default val: held-out scenes)")
    p.add_argument("--episodes", type=int, default=20, help="episodes the frames are drawn from")
    p.add_argument("--examples", type=int, default=8, help="frames shown")
    p.add_argument("--min-target-pixels", type=int, default=30, help="weighted pixels a frame must show")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    from longhot_mjx import provenance
    from longhot_mjx.agents.htp.autoencoder import load_autoencoder
    from longhot_mjx.errors import LongHotError
    from longhot_mjx.files import check_output_folder, check_replaceable, starts_with, write_bytes

    try:
        if min(args.episodes, args.examples, args.min_target_pixels) < 1:
            raise ValueError("--episodes, --examples and --min-target-pixels must be positive")
        out = Path(args.out)
        check_output_folder(out.parent, "--out")
        check_replaceable(out, "PNG picture", starts_with(b"\x89PNG\r\n\x1a\n"))
        loaded = load_autoencoder(args.checkpoint)
        rgb, recon, mask, looked = example_frames(
            loaded, args.split, args.examples, args.min_target_pixels, args.seed, args.episodes
        )
    except (LongHotError, ValueError) as err:
        print(f"reconstructions: error: {err}", file=sys.stderr)
        return 2
    mse = float(np.mean((recon - rgb / 255.0) ** 2))
    widths = "/".join(str(w) for w in loaded.config.widths)
    lines = [
        [
            f"F_A reconstructions of {len(rgb)} {args.split} frames (of {looked} drawn, those with >= "
            f"{args.min_target_pixels} target pixels); MSE of these {mse:.4f}"
        ],
        [
            f"checkpoint {Path(args.checkpoint).name}: step {loaded.step}, widths {widths}, latent "
            f"{loaded.config.latent}, stored {loaded.param_dtype}"
        ],
        ["python -m longhot_mjx.viz.reconstructions " + " ".join(argv)],
        [f"commit {provenance.commit()[:12]}, {provenance.device()}"],
    ]
    img = draw_reconstructions(rgb, recon, mask, lines)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    if not ok:
        print(f"reconstructions: error: could not encode {out.name}", file=sys.stderr)
        return 2
    write_bytes(out, buf.tobytes())
    print(f"wrote {out} ({len(rgb)} examples, MSE {mse:.4f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
