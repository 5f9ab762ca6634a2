"""`longhot merge`: join the metrics of parts of one evaluation (``evaluate --range``) (host-only)."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

NAME = "merge"
HELP = (
    "Merge the metrics.json of consecutive parts of one evaluation (longhot evaluate --range) into the "
    "whole's; with --partial, parts that do not cover every episode yet into one larger part."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("parts", nargs="+", help="output folders (or metrics.json files) of the parts")
    parser.add_argument("--out", required=True, help="output folder for the merged metrics.json")
    parser.add_argument(
        "--partial",
        action="store_true",
        help="the parts may leave episodes out at the ends: write one larger part, which merges on later",
    )


def _file(path: Path) -> Path:
    return path / "metrics.json" if path.is_dir() else path


def _read(path: Path) -> dict:
    from longhot_mjx.errors import ConfigError
    from longhot_mjx.files import read_json

    file = _file(path)
    if not file.exists():
        raise ConfigError(f"{file}: no metrics document there")
    doc = read_json(file, ConfigError, "metrics document")
    if not isinstance(doc, dict) or not isinstance(doc.get("records"), list):
        raise ConfigError(f"{file}: not a metrics document (no records)")
    return doc


def run(args: argparse.Namespace) -> int:
    from longhot_mjx.commands.common import check_metrics_file, check_out
    from longhot_mjx.errors import ConfigError
    from longhot_mjx.evaluation.evaluate import format_table
    from longhot_mjx.evaluation.merge import merge_docs
    from longhot_mjx.files import write_json_or_keep

    paths = [Path(p) for p in args.parts]
    out = Path(args.out) / "metrics.json"
    check_out(args.out)
    for p in paths:
        if _file(p).exists() and _file(p).resolve() == out.resolve():
            raise ConfigError(f"--out {args.out} is the folder of the part {p}; the merge would replace it")
    check_metrics_file(out)
    docs = [_read(p) for p in paths]
    doc = merge_docs(docs, [str(p) for p in paths], partial=args.partial)
    doc["command"] = shlex.join(["longhot", *getattr(args, "_argv", [])])  # the parts' are under "parts"
    write_json_or_keep(out, doc)
    if doc.get("task") == "multion":
        from longhot_mjx.evaluation.multion import format_multion_table

        print(format_multion_table([doc]))
    else:
        print(format_table([doc]))
    cover = doc["source"].get("range")
    what = f"part {cover[0]}:{cover[1]} of {doc['source']['of']}" if cover else "the whole evaluation"
    print(f"\n{doc['episodes']} episodes from {len(paths)} parts ({what}); wrote {out}")
    return 0
