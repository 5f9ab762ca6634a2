"""Markdown tables of evaluation results: metrics.json documents -> the paper's table, with provenance.

Host-only. Each row is one metrics.json written by `longhot evaluate` (mean and 95% CI per metric, in
percent except Energy); below the table, each row's command, commit, device and wall time, so every figure
can be re-run. The paper's six metrics come first; SPL-R and PPL-R (against the reach-aware G_ref^R) follow,
"—" for a document that predates them, and the last column names the version of the episodes
(`scenes.records.EPISODE_GENERATOR_VERSION`, recorded as ``source.dataset_version``; documents written
before it was recorded used version 1).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from longhot_mjx.env.metrics import METRIC_NAMES, PAPER_METRICS
from longhot_mjx.errors import LongHotError
from longhot_mjx.files import write_text

HEADERS = {
    "success": "Success",
    "progress": "Progress",
    "spl": "SPL",
    "ppl": "PPL",
    "energy": "Energy",
    "picked": "%Picked",
    "spl_r": "SPL-R",
    "ppl_r": "PPL-R",
}


def read_metrics(path: str | os.PathLike) -> dict[str, Any]:
    """A metrics.json document (checked for the fields a table needs)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise LongHotError(f"{path}: not a readable metrics.json ({err})") from err
    missing = [k for k in ("method", "episodes", *PAPER_METRICS) if k not in doc]
    if missing:
        raise LongHotError(f"{path}: not a metrics.json of `longhot evaluate` (missing {missing})")
    return doc


def dataset_version(doc: dict[str, Any]) -> str:
    """The episodes' generator version of a metrics document ("1" if it predates the field)."""
    return str((doc.get("source") or {}).get("dataset_version", "1"))


def _cell(doc: dict[str, Any], key: str) -> str:
    if key not in doc:
        return "—"
    m, (lo, hi) = doc[key]["mean"], doc[key]["ci95"]
    if key == "energy":
        return f"{m:.2f} [{lo:.2f}, {hi:.2f}]"
    return f"{100 * m:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def markdown_table(docs: Sequence[dict[str, Any]], labels: Sequence[str] | None = None) -> str:
    """The table (one row per document) and a numbered provenance list under it."""
    labels = list(labels) if labels is not None else [d["method"] for d in docs]
    if len(labels) != len(docs):
        raise ValueError("one label per document")
    head = "| | Method | N | " + " | ".join(HEADERS[k] for k in METRIC_NAMES) + " | Episodes |"
    rule = "|---|---|---:|" + "---:|" * len(METRIC_NAMES) + "---:|"
    rows = [
        f"| {i + 1} | {label} | {d['episodes']} | "
        + " | ".join(_cell(d, k) for k in METRIC_NAMES)
        + f" | v{dataset_version(d)} |"
        for i, (label, d) in enumerate(zip(labels, docs, strict=True))
    ]
    notes = []
    for i, d in enumerate(docs):
        ck = f", checkpoint `{d['checkpoint']}`" if d.get("checkpoint") else ""
        secs = f", {d['seconds']:.0f} s" if d.get("seconds") is not None else ""
        cmd = d.get("command") or "(command not recorded)"
        notes.append(f"{i + 1}. `{cmd}` — commit {d.get('commit', '?')}, {d.get('device', '?')}{secs}{ck}")
    return "\n".join([head, rule, *rows, "", *notes]) + "\n"


def write_report(path: str | os.PathLike, title: str, intro: str, entries: Sequence[tuple[str, str]]) -> Path:
    """Write a markdown file: `title`, `intro`, then the table of (label, metrics.json path) entries."""
    docs = [read_metrics(p) for _, p in entries]
    text = f"# {title}\n\n{intro.strip()}\n\n" + markdown_table(docs, [label for label, _ in entries])
    return write_text(path, text)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m longhot_mjx.evaluation.report --out FILE --title T [--intro TEXT] LABEL=METRICS ...``"""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m longhot_mjx.evaluation.report", description=__doc__)
    ap.add_argument("--out", required=True)
    ap.add_argument("--title", required=True)
    ap.add_argument("--intro", default="")
    ap.add_argument("entries", nargs="+", metavar="LABEL=METRICS_JSON")
    args = ap.parse_args(argv)
    entries = []
    for e in args.entries:
        label, sep, path = e.rpartition("=")  # a label may hold "=", a path does not
        if not sep or not label or not path:
            print(f"report: error: {e!r} is not LABEL=METRICS_JSON", file=sys.stderr)
            return 2
        entries.append((label, path))
    try:
        out = write_report(args.out, args.title, args.intro, entries)
    except LongHotError as err:
        print(f"report: error: {err}", file=sys.stderr)
        return 2
    print(out.read_text(), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
