"""`longhot demo`: the bundled default job (host-only).

Samples a small default test set and draws its first episode, then evaluates, in the batched environment,
HTP-NearestFrontier with the shipped object-closeness checkpoint (``checkpoints/closeness_cpu``, F_O trained
on frames of the training scenes) and colour object-nav on the first ``--htp-episodes`` of them, and the
shipped NoMap policy (``checkpoints/nomap``, PPO on the GPU) and the scripted ground-truth agent on all of
them, printing one metrics table. Writes ``OUT/episodes/``, ``OUT/episode_0/``, ``OUT/metrics.json``
(scripted), ``OUT/nomap/metrics.json`` and ``OUT/htp/metrics.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from longhot_mjx.commands.generate import _non_negative, _positive

NAME = "demo"
HELP = (
    "Generate a small default test set, draw its first episode and print the metrics of HTP with the "
    "shipped closeness checkpoint, of the shipped NoMap policy and of the scripted agent."
)
#: HTP method of the demo: learned F_O (the shipped checkpoint), colour object-nav.
HTP_METHOD = "htp-nearest-frontier-colour-nav"
SHIPPED_CLOSENESS = Path("checkpoints") / "closeness_cpu"
SHIPPED_NOMAP = Path("checkpoints") / "nomap"


def shipped(path: Path) -> Path:
    """A shipped checkpoint: under the working directory, else beside the package (a clone)."""
    if path.is_dir():
        return path
    return Path(__file__).resolve().parents[2] / path


def shipped_closeness() -> Path:
    """The shipped F_O checkpoint (see `shipped`)."""
    return shipped(SHIPPED_CLOSENESS)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="demo_out", help="output folder")
    parser.add_argument("--episodes", type=_positive, default=16, help="number of default test episodes")
    parser.add_argument(
        "--htp-episodes",
        type=_non_negative,
        default=None,
        help="of which HTP runs the first N (default min(8, E); 0: skip)",
    )
    parser.add_argument(
        "--closeness",
        default=None,
        help="F_O checkpoint for HTP (default: the shipped checkpoints/closeness_cpu)",
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        help="NoMap checkpoint evaluated on every episode (default: the shipped checkpoints/nomap; "
        "'none': skip)",
    )
    parser.add_argument("--workers", type=_positive, default=2, help="host processes")


def run(args: argparse.Namespace) -> int:
    from longhot_mjx.commands import show
    from longhot_mjx.commands.common import check_dataset_file, check_metrics_file, check_out, check_png
    from longhot_mjx.env.config import load_env_config
    from longhot_mjx.errors import ConfigError
    from longhot_mjx.evaluation.evaluate import evaluate_episodes, format_table
    from longhot_mjx.evaluation.htp import evaluate_htp_episodes
    from longhot_mjx.files import write_json_or_keep as write_json
    from longhot_mjx.scenes.dataset import dataset_path, meta_for, save_dataset
    from longhot_mjx.scenes.episodes import sample_episodes
    from longhot_mjx.training.checkpoint import read_checkpoint_info
    from longhot_mjx.training.run import latest_checkpoint

    if args.htp_episodes is None:
        args.htp_episodes = min(8, args.episodes)
    if not 0 <= args.htp_episodes <= args.episodes:
        raise ConfigError(f"--htp-episodes must be in 0..{args.episodes}, got {args.htp_episodes}")
    closeness = Path(args.closeness) if args.closeness is not None else shipped_closeness()
    if args.htp_episodes and not closeness.is_dir():
        raise ConfigError(
            f"{closeness}: no closeness checkpoint there; pass --closeness DIR or --htp-episodes 0"
        )
    nomap = None
    if args.checkpoint != "none":
        nomap = Path(args.checkpoint) if args.checkpoint is not None else shipped(SHIPPED_NOMAP)
        if not nomap.is_dir():
            raise ConfigError(
                f"{nomap}: no NoMap checkpoint there; pass --checkpoint DIR or --checkpoint none"
            )
        read_checkpoint_info(latest_checkpoint(nomap), "nomap")  # the right checkpoint, before any work
    out = check_out(args.out)
    for name in show.PICTURES:
        check_png(out / "episode_0" / name)
    check_dataset_file(dataset_path(out / "episodes", "test"))
    for sub in ("", "nomap", "htp"):
        check_metrics_file(out / sub / "metrics.json")
    config = load_env_config()
    episodes = sample_episodes("test", "default", args.episodes, 4, 0, args.workers)
    path = save_dataset(
        dataset_path(out / "episodes", "test"), episodes, meta_for(episodes, "test", "default", 4, 0)
    )
    print(f"wrote {len(episodes)} default test episodes to {path}")
    pictures = show.write_episode_pictures(episodes[0], out / "episode_0")
    print(f"episode {episodes[0].episode_id}: wrote " + ", ".join(map(str, pictures)))
    docs = []
    if args.htp_episodes:
        print(
            f"HTP-NearestFrontier with F_O from {closeness} on {args.htp_episodes} episodes ...", flush=True
        )
        htp = evaluate_htp_episodes(
            HTP_METHOD,
            episodes[: args.htp_episodes],
            config,
            closeness=str(closeness),
            batch_size=args.htp_episodes,
            workers=args.workers,
            source={"episodes_file": str(path), "first": args.htp_episodes},
        )
        write_json(out / "htp" / "metrics.json", htp)
        docs.append(htp)
    if nomap is not None:
        print(f"NoMap from {nomap} on {len(episodes)} episodes ...", flush=True)
        flat = evaluate_episodes(
            "nomap",
            episodes,
            config,
            checkpoint=str(nomap),
            workers=args.workers,
            source={"episodes_file": str(path)},
        )
        write_json(out / "nomap" / "metrics.json", flat)
        docs.append(flat)
    doc = evaluate_episodes(
        "scripted", episodes, config, workers=args.workers, source={"episodes_file": str(path)}
    )
    write_json(out / "metrics.json", doc)
    docs.append(doc)
    print(format_table(docs))
    for d in docs:
        print(f"{d['method']}: {d['episodes']} episodes in {d['seconds']:.1f} s on {d['device']}")
    written = [out / "metrics.json"]
    written += [out / "nomap" / "metrics.json"] if nomap is not None else []
    written += [out / "htp" / "metrics.json"] if args.htp_episodes else []
    print("wrote " + ", ".join(map(str, written)))
    return 0
