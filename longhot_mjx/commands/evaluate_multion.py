"""`longhot evaluate` for the MultiON methods (task ``multion`` in `evaluation.registry`; host-only).

`longhot evaluate --method scripted-multion --split test --episodes 1000 --out DIR` (or
``--episodes-file`` with a file of `longhot generate --task multion`) runs a MultiON method on m-ON
episodes and writes DIR/metrics.json: Success, Progress, SPL and PPL with their 95% intervals, the
per-episode records, the settings and the command (docs/task.md §9.4). The flags that belong to the
transport task or to the transport HTP's host loop (`--early-termination`, `--processes`, `--groups`,
`--video`, `--level`, and `--closeness` but for the HTP methods with F_O) are refused. The HTP methods
(``htp-...-multion``) run `evaluation.htp_multion`; the others `evaluation.multion`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from longhot_mjx.errors import ConfigError

#: Flags of `longhot evaluate` that do not apply to a MultiON method (HTP's take --closeness).
REFUSED = ("--early-termination", "--closeness", "--processes", "--groups", "--video", "--level")


def multion_method_names() -> list[str]:
    """The registered methods of task ``multion``, sorted."""
    from longhot_mjx.evaluation.registry import METHODS

    return sorted(name for name, m in METHODS.items() if m.task == "multion")


def is_multion_method(name: str) -> bool:
    return name in multion_method_names()


def _given(args: argparse.Namespace, flag: str) -> bool:
    """Whether `flag` was on the command line (argparse's defaults cannot tell)."""
    argv = getattr(args, "_argv", None)
    if argv is not None:
        return any(a == flag or a.startswith(flag + "=") for a in argv)
    value = getattr(args, flag[2:].replace("-", "_"), None)
    return value not in (None, False, 0, "default")


def refuse_multion_file(args: argparse.Namespace) -> None:
    """A transport method given a MultiON episode file: a clear error naming the MultiON methods."""
    from longhot_mjx.scenes.multion_dataset import is_multion_dataset

    if args.episodes_file and is_multion_dataset(args.episodes_file):
        raise ConfigError(
            f"{args.episodes_file} holds MultiON episodes; evaluate them with a MultiON method "
            f"({', '.join(multion_method_names())})"
        )


def run_multion(args: argparse.Namespace, out: Path) -> int:
    """Evaluate MultiON method `args.method`; write `out` (metrics.json) and print the table."""
    from longhot_mjx.commands.settings import split_htp_settings, with_settings
    from longhot_mjx.env.multion import load_multion_config
    from longhot_mjx.evaluation.multion import evaluate_multion_episodes, format_multion_table
    from longhot_mjx.evaluation.registry import get_method, resolve_checkpoints, resolve_exploration
    from longhot_mjx.files import write_json_or_keep
    from longhot_mjx.training.run import latest_checkpoint

    method = get_method(args.method)
    htp = method.family == "htp"
    refused = [f for f in REFUSED if not (htp and f == "--closeness" and method.needs_closeness)]
    if not (htp and method.needs_exploration):
        refused.append("--exploration")
    given = [flag for flag in refused if _given(args, flag)]
    if given:
        raise ConfigError(f"method {method.name!r} (MultiON) does not take {', '.join(given)}")
    if not method.needs_checkpoint and args.checkpoint is not None:
        raise ConfigError(f"--checkpoint is for the learned methods; {method.name!r} takes none")
    checkpoint, closeness = resolve_checkpoints(method, args.checkpoint, args.closeness if htp else None)
    checkpoint = None if checkpoint is None else str(latest_checkpoint(checkpoint))
    env_sets, htp_sets = split_htp_settings(args.set)
    if htp_sets and not htp:
        raise ConfigError(
            f"--set htp.{htp_sets[0]}: method {method.name!r} is not an HTP variant and has no HTP config"
        )
    exploration = resolve_exploration(method, args.exploration) if htp else None
    episodes, source = multion_episodes(args)
    config = load_multion_config(args.env_config, [f"num_objects={episodes[0].num_objects}", *env_sets])
    common = dict(
        checkpoint=checkpoint,
        batch_size=args.batch,
        seed=args.seed,
        workers=args.workers,
        source=source,
        pool_episodes=args.pool_episodes,
        episode_range=args.range,
    )
    if htp:
        from longhot_mjx.evaluation.htp_multion import evaluate_htp_multion_episodes

        doc = evaluate_htp_multion_episodes(
            method.name,
            episodes,
            config,
            closeness=closeness,
            exploration=exploration,
            htp_sets=htp_sets,
            **common,
        )
        args.closeness, args.exploration = closeness, exploration
    else:
        doc = evaluate_multion_episodes(method.name, episodes, config, **common)
    doc = with_settings(doc, args, episodes, checkpoint, flat=not htp)
    write_json_or_keep(out, doc)
    print(format_multion_table([doc]))
    print(f"\n{doc['episodes']} episodes in {doc['seconds']:.1f} s on {doc['device']}; wrote {out}")
    return 0


def multion_episodes(args: argparse.Namespace) -> tuple[list, dict]:
    """The m-ON episodes to evaluate (a file of `longhot generate --task multion`, or sampled)."""
    from longhot_mjx.scenes.multion_dataset import load_multion_dataset
    from longhot_mjx.scenes.multion_episodes import DEFAULT_TARGETS, sample_multion_episodes

    if args.episodes_file:
        episodes = list(load_multion_dataset(args.episodes_file, validate=True, workers=args.workers))
        return episodes, {"episodes_file": str(args.episodes_file)}
    m = DEFAULT_TARGETS if args.objects is None else args.objects
    episodes = sample_multion_episodes(args.split, args.episodes, m, args.seed, args.workers)
    return episodes, {
        "task": "multion",
        "split": args.split,
        "episodes": args.episodes,
        "objects": m,
        "seed": args.seed,
    }


__all__ = ["is_multion_method", "multion_method_names", "refuse_multion_file", "run_multion"]
