"""`longhot evaluate`: run a method on episodes, write DIR/metrics.json, print the table (host-only)."""

from __future__ import annotations

import argparse
import functools
from pathlib import Path

from longhot_mjx.commands.common import seed as _seed
from longhot_mjx.commands.generate import _non_negative, _num_objects, _positive
from longhot_mjx.commands.settings import split_htp_settings, with_settings
from longhot_mjx.scenes.levels import level_names
from longhot_mjx.scenes.splits import SPLITS

NAME = "evaluate"
HELP = (
    "Evaluate a method (and checkpoint) on Long-HOT episodes; writes DIR/metrics.json and prints the table."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from longhot_mjx.evaluation.registry import METHODS
    from longhot_mjx.evaluation.rollout import POOL_EPISODES

    parser.add_argument(
        "--method",
        required=True,
        choices=sorted(METHODS),
        help="method to evaluate (the registry of `longhot_mjx.evaluation.registry`; objectnav: HTP's "
        "object-nav policy on its own task, one navigation per object of each episode; *-multion: on "
        "MultiON m-ON episodes)",
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        help="checkpoint folder, or a run folder for its newest (learned methods; htp-*: object-nav); "
        "default: the method's shipped checkpoint under checkpoints/",
    )
    parser.add_argument(
        "--closeness",
        default=None,
        help="HTP's F_O checkpoint folder (htp-* methods; default: the shipped one under checkpoints/)",
    )
    parser.add_argument(
        "--exploration",
        default=None,
        help="HTP-CNN's F_E checkpoint folder (htp-cnn* methods; default: the shipped one in checkpoints/)",
    )
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--episodes-file", default=None, help="a dataset file written by `longhot generate`")
    src.add_argument("--split", choices=sorted(SPLITS), help="sample episodes of this split on the fly")
    parser.add_argument("--level", choices=level_names(), default="default", help="task level (with --split)")
    parser.add_argument("--episodes", type=_positive, default=100, help="number of episodes (with --split)")
    parser.add_argument(
        "--objects",
        type=_num_objects,
        default=None,
        help="targets per episode K (with --split; default 4, MultiON methods 3)",
    )
    parser.add_argument(
        "--seed", type=_seed, default=0, help="episode seed (with --split) and policy seed (0..2^32-1)"
    )
    parser.add_argument(
        "--early-termination", action="store_true", help="a PICKUP with nothing in range ends it"
    )
    parser.add_argument("--env-config", default=None, help="transport config YAML (default: packaged)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key (repeatable): the env config's, or with htp.KEY an HTP method's agent "
        "config (`HTPConfig`, e.g. htp.graph_memory=false for an ablation)",
    )
    parser.add_argument("--batch", type=_positive, default=256, help="worlds stepped together")
    parser.add_argument("--workers", type=_positive, default=2, help="host processes for episodes and fields")
    parser.add_argument(
        "--processes",
        type=_non_negative,
        default=None,
        help="htp-*: processes that hold the worlds' agents while this one drives the device "
        "(e.g. cores - 1; default 0: the agents in this process); the records do not depend on it",
    )
    parser.add_argument(
        "--groups",
        type=_positive,
        default=None,
        help="htp-*: device groups of worlds, so device and host work overlap (default 2)",
    )
    parser.add_argument(
        "--pool-episodes",
        type=_positive,
        default=POOL_EPISODES,
        help="episodes held in memory at once (a large-scene one takes ~8 MB); results do not depend on it",
    )
    parser.add_argument(
        "--range",
        type=_episode_range,
        default=None,
        metavar="START:STOP",
        help="run only episodes START..STOP-1 of the set, as the whole evaluation runs them (flat methods: "
        "multiples of --batch); `longhot merge` joins the parts",
    )
    parser.add_argument("--out", required=True, help="output folder for metrics.json")
    parser.add_argument(
        "--video",
        type=_non_negative,
        default=0,
        metavar="K",
        help="also write videos of the first K episodes to OUT/videos/episode_XXXX.mp4 "
        "(htp-*: htp_episode_XXXX.mp4 and PNG stills)",
    )


def _episode_range(text: str) -> tuple[int, int]:
    start, sep, stop = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return int(start), int(stop)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START:STOP (two integers), got {text!r}") from None


def run(args: argparse.Namespace) -> int:
    from longhot_mjx.commands.common import check_metrics_file, check_out
    from longhot_mjx.env.config import load_env_config
    from longhot_mjx.evaluation.evaluate import evaluate_episodes, format_table
    from longhot_mjx.evaluation.htp_video import evaluate_htp_with_videos
    from longhot_mjx.evaluation.registry import (
        check_flags,
        get_method,
        resolve_checkpoints,
        resolve_exploration,
    )
    from longhot_mjx.files import write_json_or_keep
    from longhot_mjx.training.checkpoint import read_checkpoint_info
    from longhot_mjx.training.run import latest_checkpoint

    # Where the results go, and the flags of the method, before any work.
    check_out(args.out)
    out = Path(args.out) / "metrics.json"
    check_metrics_file(out)
    if args.video:
        check_out(Path(args.out) / "videos")
    from longhot_mjx.commands.evaluate_multion import is_multion_method, refuse_multion_file, run_multion

    if is_multion_method(args.method):
        return run_multion(args, out)
    refuse_multion_file(args)
    if args.objects is None:
        args.objects = 4
    method = get_method(args.method)
    check_flags(
        method,
        {
            "--checkpoint": args.checkpoint is not None,
            "--closeness": args.closeness is not None,
            "--exploration": args.exploration is not None,
            "--processes": args.processes is not None,
            "--groups": args.groups is not None,
            "--early-termination": args.early_termination,
            "--env-config": args.env_config is not None,
            "--set": bool(args.set),
            "--range": args.range is not None,
            "--video": bool(args.video),
        },
    )
    env_sets, htp_sets = split_htp_settings(args.set)
    if htp_sets and method.family != "htp":
        from longhot_mjx.errors import ConfigError

        raise ConfigError(
            f"--set htp.{htp_sets[0]}: method {args.method!r} is not an HTP variant and has no HTP config"
        )
    if htp_sets:  # refused before any work (the run applies them to the task's config again)
        from longhot_mjx.agents.htp.interface import HTPConfig
        from longhot_mjx.config import override_config

        override_config(HTPConfig(), htp_sets, "htp.")
    checkpoint, args.closeness = resolve_checkpoints(method, args.checkpoint, args.closeness)
    args.exploration = resolve_exploration(method, args.exploration)
    if checkpoint is not None:
        checkpoint = str(latest_checkpoint(checkpoint))
        read_checkpoint_info(checkpoint, method.agent_kind)  # the right kind of checkpoint, before any work
    if method.family == "objectnav":
        return _run_objectnav(args, out, checkpoint)
    episodes, source = _episodes(args)
    overrides = [f"num_objects={episodes[0].num_objects}", *env_sets]
    if args.early_termination:
        overrides.append("early_termination=true")
    config = load_env_config(args.env_config, overrides)
    if method.family == "htp":
        from longhot_mjx.evaluation.htp_setup import htp_config_for

        evaluate = functools.partial(
            evaluate_htp_with_videos,
            htp_config=htp_config_for(config, htp_sets),
            closeness=args.closeness,
            exploration=args.exploration,
            processes=0 if args.processes is None else args.processes,
            groups=2 if args.groups is None else args.groups,
        )
    else:
        evaluate = evaluate_episodes
        if checkpoint is not None:
            _check_against_checkpoint(args, config, checkpoint, method.agent_kind)
    doc = evaluate(
        args.method,
        episodes,
        config,
        checkpoint=checkpoint,
        batch_size=args.batch,
        seed=args.seed,
        workers=args.workers,
        source=source,
        videos=args.video,
        video_dir=Path(args.out) / "videos",
        pool_episodes=args.pool_episodes,
        episode_range=args.range,
    )
    doc = with_settings(doc, args, episodes, checkpoint, flat=method.family == "flat")
    write_json_or_keep(out, doc)
    print(format_table([doc]))
    print(f"\n{doc['episodes']} episodes in {doc['seconds']:.1f} s on {doc['device']}; wrote {out}")
    for v in doc.get("videos", []):
        print(f"wrote {v['file']} ({v['frames']} frames)")
    return 0


def _episodes(args: argparse.Namespace) -> tuple[list, dict]:
    """The episodes to evaluate (a file, or sampled) and the document's ``source``."""
    from longhot_mjx.scenes.dataset import load_dataset
    from longhot_mjx.scenes.episodes import sample_episodes

    if args.episodes_file:
        episodes = list(load_dataset(args.episodes_file, validate=True, workers=args.workers))
        return episodes, {"episodes_file": str(args.episodes_file)}
    episodes = sample_episodes(args.split, args.level, args.episodes, args.objects, args.seed, args.workers)
    source = {
        "split": args.split,
        "level": args.level,
        "episodes": args.episodes,
        "objects": args.objects,
        "seed": args.seed,
    }
    return episodes, source


def _explicit_keys(args: argparse.Namespace) -> dict[str, str]:
    """Top-level env config keys the user set, and where (``--set KEY=...`` or ``--env-config FILE``)."""
    from longhot_mjx.config import read_config_file

    keys: dict[str, str] = {}
    if args.env_config is not None:
        keys.update({str(k): f"--env-config {args.env_config}" for k in read_config_file(args.env_config)})
    for text in args.set:
        key = str(text).partition("=")[0].strip().split(".")[0]
        keys[key] = f"--set {text}"
    return keys


def _check_against_checkpoint(args: argparse.Namespace, config, checkpoint: str, kind: str) -> None:
    """Refuse an env setting that the checkpoint fixes (what its agent observes) set to another value: the
    evaluation runs with the checkpoint's, and the results would be labelled with a setting that did not
    run."""
    from longhot_mjx.errors import ConfigError
    from longhot_mjx.evaluation.methods import CHECKPOINT_ENV_FIELDS
    from longhot_mjx.training.checkpoint import read_checkpoint_info

    trained = read_checkpoint_info(checkpoint, kind).env_config
    if trained.num_objects != config.num_objects:
        raise ConfigError(
            f"{checkpoint}: the agent was trained with K={trained.num_objects} targets, the episodes have "
            f"K={config.num_objects}"
        )
    for key, where in _explicit_keys(args).items():
        if key in CHECKPOINT_ENV_FIELDS and getattr(config, key) != getattr(trained, key):
            raise ConfigError(
                f"{where}: {key} is {getattr(config, key)!r}, but the checkpoint {checkpoint} was trained "
                f"with {getattr(trained, key)!r}, which the evaluation uses; drop the setting"
            )


def _run_objectnav(args: argparse.Namespace, out: Path, checkpoint: str) -> int:
    """`--method objectnav`: the object-nav checkpoint on every object of the episodes, in its own task."""
    from longhot_mjx.evaluation.objectnav import evaluate_objectnav_episodes, format_objectnav_table
    from longhot_mjx.files import write_json_or_keep

    episodes, source = _episodes(args)
    doc = evaluate_objectnav_episodes(
        episodes,
        checkpoint,
        batch_size=args.batch,
        seed=args.seed,
        workers=args.workers,
        source=source,
    )
    doc = with_settings(doc, args, episodes, checkpoint, flat=True)
    write_json_or_keep(out, doc)
    print(format_objectnav_table(doc))
    n, e = doc["tasks"], doc["episodes"]
    print(f"\n{n} navigations ({e} episodes) in {doc['seconds']:.1f} s on {doc['device']}")
    print(f"wrote {out}")
    return 0
