"""`longhot generate`: sample an episode dataset, write it, validate what was written (host-only).

``--task transport`` (the default) samples Long-HOT episodes of a level; ``--task multion`` samples MultiON
m-ON episodes (docs/task.md §9.2; m = `--objects`, 3 by default; no level).
"""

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
HELP = "Sample Long-HOT (or MultiON) episodes for a split into {out}/{split}/{split}.json.gz."
TASKS = ("transport", "multion")
#: Targets per episode when --objects is not given, by task (Long-HOT's K = 4; MultiON's 3-ON).
DEFAULT_OBJECTS = {"transport": 4, "multion": 3}


# The argument types of every command (kept under these names, which other commands import).
_positive = positive
_non_negative = non_negative
_num_objects = int_in(1, K_MAX)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--task", choices=TASKS, default="transport", help="Long-HOT transport (default) or MultiON m-ON"
    )
    parser.add_argument("--split", required=True, choices=sorted(SPLITS), help="scene split")
    parser.add_argument(
        "--level",
        choices=level_names(),
        default=None,
        help="task level (configs/levels.yaml; transport only)",
    )
    parser.add_argument("--episodes", required=True, type=_positive, help="number of episodes N")
    parser.add_argument(
        "--objects",
        type=_num_objects,
        default=None,
        help=f"targets per episode (1..{K_MAX}; default 4 for transport, 3 for multion)",
    )
    parser.add_argument("--seed", type=seed, default=0, help="dataset seed (0..2^32-1)")
    parser.add_argument("--workers", type=_positive, default=1, help="worker processes")
    parser.add_argument(
        "--out", required=True, help="output folder (the file goes to OUT/SPLIT/SPLIT.json.gz)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from longhot_mjx.errors import ConfigError

    task = getattr(args, "task", "transport")
    if task == "transport" and args.level is None:
        raise ConfigError(
            "--level is required for --task transport (one of " + ", ".join(level_names()) + ")"
        )
    if task == "multion" and args.level is not None:
        raise ConfigError("--level does not apply to --task multion (its placement rules are fixed)")
    if args.objects is None:
        args.objects = DEFAULT_OBJECTS[task]
    check_out(args.out)
    path = dataset_path(args.out, args.split)
    check_out(path.parent)
    check_dataset_file(path)
    if task == "multion":
        return _run_multion(args, path)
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


def _run_multion(args: argparse.Namespace, path) -> int:
    """`--task multion`: sample m-ON episodes, write them, validate the written file."""
    from tqdm import tqdm

    from longhot_mjx.scenes.multion_dataset import (
        load_multion_dataset,
        multion_meta_for,
        save_multion_dataset,
    )
    from longhot_mjx.scenes.multion_episodes import sample_multion_episodes

    t0 = time.perf_counter()
    with tqdm(total=args.episodes, desc="sampling", unit="ep", disable=args.no_progress) as bar:
        episodes = sample_multion_episodes(
            args.split, args.episodes, args.objects, args.seed, args.workers, progress=bar.update
        )
    save_multion_dataset(path, episodes, multion_meta_for(episodes, args.split, args.objects, args.seed))
    t1 = time.perf_counter()
    with tqdm(total=args.episodes, desc="validating", unit="ep", disable=args.no_progress) as bar:
        loaded = load_multion_dataset(path, validate=True, workers=args.workers, progress=bar.update)
    t2 = time.perf_counter()
    print(
        f"wrote {len(loaded)} {args.split} MultiON {args.objects}-ON episodes (seed {args.seed}) to {path}\n"
        f"time: sampling {t1 - t0:.1f} s, validation {t2 - t1:.1f} s, total {t2 - t0:.1f} s"
    )
    return 0
