"""`longhot generate`: sample a Long-HOT episode dataset, write it, validate what was written (host-only)."""

from __future__ import annotations

import argparse
import time

from longhot_mjx.scenes.dataset import dataset_path, load_dataset, meta_for, save_dataset
from longhot_mjx.scenes.episodes import sample_episodes
from longhot_mjx.scenes.levels import level_names
from longhot_mjx.scenes.objects import K_MAX
from longhot_mjx.scenes.splits import SPLITS

NAME = "generate"
HELP = "Sample Long-HOT episodes for a split and task level into {out}/{split}/{split}.json.gz."


def _positive(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return v


def _non_negative(text: str) -> int:
    v = int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text}")
    return v


def _num_objects(text: str) -> int:
    v = int(text)
    if not 1 <= v <= K_MAX:
        raise argparse.ArgumentTypeError(f"must be in 1..{K_MAX}, got {text}")
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--split", required=True, choices=sorted(SPLITS), help="scene split")
    parser.add_argument(
        "--level", required=True, choices=level_names(), help="task level (configs/levels.yaml)"
    )
    parser.add_argument("--episodes", required=True, type=_positive, help="number of episodes N")
    parser.add_argument("--objects", type=_num_objects, default=4, help=f"targets per episode K (1..{K_MAX})")
    parser.add_argument("--seed", type=_non_negative, default=0, help="dataset seed")
    parser.add_argument("--workers", type=_positive, default=1, help="worker processes")
    parser.add_argument(
        "--out", required=True, help="output folder (the file goes to OUT/SPLIT/SPLIT.json.gz)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    t0 = time.perf_counter()
    path = dataset_path(args.out, args.split)
    with tqdm(total=args.episodes, desc="sampling", unit="ep", disable=args.no_progress) as bar:
        episodes = sample_episodes(
            args.split, args.level, args.episodes, args.objects, args.seed, args.workers, progress=bar.update
        )
    meta = meta_for(episodes, args.split, args.level, args.objects, args.seed)
    save_dataset(path, episodes, meta)
    t1 = time.perf_counter()
    with tqdm(total=args.episodes, desc="validating", unit="ep", disable=args.no_progress) as bar:
        loaded = load_dataset(path, validate=True, workers=args.workers, progress=bar.update)
    t2 = time.perf_counter()
    print(
        f"wrote {len(loaded)} {args.split}/{args.level} episodes (K={args.objects}, seed {args.seed}) "
        f"to {path}\n"
        f"time: sampling {t1 - t0:.1f} s, validation {t2 - t1:.1f} s, total {t2 - t0:.1f} s"
    )
    return 0
