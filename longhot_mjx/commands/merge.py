"""`longhot merge`: join the metrics of parts of one evaluation (``evaluate --range``) (host-only)."""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path

NAME = "merge"
HELP = (
    "Merge the metrics.json of consecutive parts of one evaluation (longhot evaluate --range): the whole's "
    "once they cover every episode, else one larger part."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("parts", nargs="+", help="output folders (or metrics.json files) of the parts")
    parser.add_argument("--out", required=True, help="output folder for the merged metrics.json")


def _read(path: Path) -> dict:
    from longhot_mjx.errors import ConfigError

    file = path / "metrics.json" if path.is_dir() else path
    try:
        doc = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{file}: not a readable metrics document ({err})") from err
    if not isinstance(doc, dict) or not isinstance(doc.get("records"), list):
        raise ConfigError(f"{file}: not a metrics document (no records)")
    return doc


def run(args: argparse.Namespace) -> int:
    from longhot_mjx.evaluation.evaluate import format_table, write_json
    from longhot_mjx.evaluation.merge import merge_docs

    paths = [Path(p) for p in args.parts]
    doc = merge_docs([_read(p) for p in paths], [str(p) for p in paths])
    doc["command"] = shlex.join(["longhot", *getattr(args, "_argv", [])])  # the parts' are under "parts"
    out = Path(args.out) / "metrics.json"
    write_json(out, doc)
    print(format_table([doc]))
    print(f"\n{doc['episodes']} episodes from {len(paths)} parts; wrote {out}")
    return 0
