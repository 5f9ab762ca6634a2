"""`longhot demo`: the bundled default job — a small default test set, pictures of one episode, and the
scripted ground-truth agent's metrics table (host-only)."""

from __future__ import annotations

import argparse
from pathlib import Path

from longhot_mjx.commands.generate import _positive

NAME = "demo"
HELP = "Generate a small default test set, draw its first episode and print the scripted agent's metrics."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="demo_out", help="output folder")
    parser.add_argument("--episodes", type=_positive, default=16, help="number of default test episodes")
    parser.add_argument("--workers", type=_positive, default=2, help="host processes")


def run(args: argparse.Namespace) -> int:
    from longhot_mjx.commands import show
    from longhot_mjx.env.config import load_env_config
    from longhot_mjx.evaluation.evaluate import evaluate_episodes, format_table, write_json
    from longhot_mjx.scenes.dataset import dataset_path, meta_for, save_dataset
    from longhot_mjx.scenes.episodes import sample_episodes

    out = Path(args.out)
    episodes = sample_episodes("test", "default", args.episodes, 4, 0, args.workers)
    path = save_dataset(
        dataset_path(out / "episodes", "test"), episodes, meta_for(episodes, "test", "default", 4, 0)
    )
    print(f"wrote {len(episodes)} default test episodes to {path}")
    pictures = show.write_episode_pictures(episodes[0], out / "episode_0")
    print(f"episode {episodes[0].episode_id}: wrote " + ", ".join(map(str, pictures)))
    doc = evaluate_episodes(
        "scripted",
        episodes,
        load_env_config(),
        workers=args.workers,
        source={"episodes_file": str(path)},
    )
    write_json(out / "metrics.json", doc)
    print(format_table([doc]))
    print(f"\n{doc['episodes']} episodes in {doc['seconds']:.1f} s on {doc['device']}")
    print(f"wrote {out / 'metrics.json'}")
    return 0
