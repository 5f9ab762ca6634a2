"""`longhot generate`: sample a Long-HOT episode dataset, write it, validate what was written (host-only)."""

from __future__ import annotations

import argparse
import time

from longhot_mjx.commands.common import check_dataset_file, check_out, int_in, non_negative, positive, seed
from longhot_mjx.scenes.dataset import dataset_path, load_dataset, meta_for, save_dataset
from longhot_mjx.scenes.episodes import sample_episodes
from longhot_mjx.scenes.levels import level_names
from longhot_mjx.scenes.objects import K_MAX
from longhot_mjx.scenes.splits import SPLITS

NAME = "generate"
HELP = "Sample Long-HOT episodes for a split and task level into {out}/{split}/{split}.json.gz."


# The argument types of every command (kept under these names, which other commands import).
_positive = positive
_non_negative = non_negative
_num_objects = int_in(1, K_MAX)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--split", required=True, choices=sorted(SPLITS), help="scene split")
    parser.add_argument(
        "--level", required=True, choices=level_names(), help="task level (configs/levels.yaml)"
    )
    parser.add_argument("--episodes", required=True, type=_positive, help="number of episodes N")
    parser.add_argument("--objects", type=_num_objects, default=4, help=f"targets per episode K (1..{K_MAX})")
    parser.add_argument("--seed", type=seed, default=0, help="dataset seed (0..2^32-1)")
    parser.add_argument("--workers", type=_positive, default=1, help="worker processes")
    parser.add_argument(
        "--out", required=True, help="output folder (the file goes to OUT/SPLIT/SPLIT.json.gz)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    check_out(args.out)
    path = dataset_path(args.out, args.split)
    check_out(path.parent)
    check_dataset_file(path)
    t0 = time.perf_counter()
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
