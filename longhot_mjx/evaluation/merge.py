"""Merge the metrics documents of parts of one evaluation into the whole's (host-only).

`longhot evaluate --range START:STOP` runs only episodes START..STOP-1 of an evaluation, with the batches and
keys of the whole, so its records are the whole run's for those episodes. `merge_docs` checks that the parts
are of one evaluation (same method, checkpoint, episode source, env and HTP configs, and commit) and that
their ranges follow each other without gap or overlap, then concatenates the records in episode order and
recomputes the aggregate metrics. Parts that cover every episode give the whole evaluation's document (its
source without a range); parts that cover less give one larger part (range: first start to last stop), which
merges again later. Each part's range, device, seconds and command stay under ``"parts"``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from longhot_mjx.env.metrics import aggregate
from longhot_mjx.errors import ConfigError

#: Keys that every part must share (besides the episode source without its range).
SHARED = ("method", "checkpoint", "env_config", "commit")
#: Keys of a part's ``"htp"`` section that every part must share.
HTP_SHARED = ("closeness", "object_nav", "config")


def _range(doc: dict[str, Any], name: str) -> tuple[int, int, int]:
    source = doc.get("source") or {}
    if "range" not in source or "of" not in source:
        raise ConfigError(f"{name}: not a part of an evaluation (its source has no range; see --range)")
    start, stop = source["range"]
    return int(start), int(stop), int(source["of"])


def merge_docs(docs: Sequence[dict[str, Any]], names: Sequence[str] | None = None) -> dict[str, Any]:
    """The metrics document of the whole evaluation from those of its parts (`names` label errors)."""
    if not docs:
        raise ConfigError("nothing to merge")
    names = list(names) if names is not None else [f"part {i}" for i in range(len(docs))]
    parts = sorted(zip(docs, names, strict=True), key=lambda dn: _range(*dn)[0])
    first, first_name = parts[0]
    base_source = {k: v for k, v in first["source"].items() if k not in ("range", "of")}
    begin, _, size = _range(first, first_name)
    expected = begin
    for doc, name in parts:
        start, stop, of = _range(doc, name)
        for key in SHARED:
            if doc.get(key) != first.get(key):
                raise ConfigError(
                    f"{name}: {key} differs from {first_name}'s ({doc.get(key)!r} vs {first.get(key)!r}); "
                    "only parts of one evaluation merge"
                )
        source = {k: v for k, v in doc["source"].items() if k not in ("range", "of")}
        if source != base_source or of != size:
            raise ConfigError(f"{name}: its episodes are not those of {first_name} ({doc['source']})")
        if ("htp" in doc) != ("htp" in first) or any(
            doc["htp"].get(k) != first["htp"].get(k) for k in HTP_SHARED if "htp" in doc
        ):
            raise ConfigError(f"{name}: its HTP set-up differs from {first_name}'s")
        if start != expected:
            what = (
                "overlaps the part before it"
                if start < expected
                else f"leaves episodes {expected}:{start} out"
            )
            raise ConfigError(f"{name}: range {start}:{stop} {what}")
        if len(doc["records"]) != stop - start:
            raise ConfigError(f"{name}: {len(doc['records'])} records for the range {start}:{stop}")
        expected = stop
    whole = begin == 0 and expected == size

    records = [r for doc, _ in parts for r in doc["records"]]
    devices = sorted({doc["device"] for doc, _ in parts})
    merged: dict[str, Any] = {
        "method": first["method"],
        "checkpoint": first["checkpoint"],
        "episodes": len(records),
        "commit": first["commit"],
        "device": devices[0] if len(devices) == 1 else "; ".join(devices),
        "source": base_source if whole else {**base_source, "range": [begin, expected], "of": size},
        "env_config": first["env_config"],
    }
    merged.update(aggregate(records))
    merged["seconds"] = round(sum(float(doc.get("seconds", 0.0)) for doc, _ in parts), 2)
    merged["records"] = records
    if "htp" in first:
        steps = sum(int(doc["htp"]["agent_steps"]) for doc, _ in parts)
        loop_seconds = sum(
            int(doc["htp"]["agent_steps"]) / float(doc["htp"]["agent_steps_per_second"])
            for doc, _ in parts
            if float(doc["htp"]["agent_steps_per_second"]) > 0
        )
        merged["htp"] = {
            **{k: first["htp"][k] for k in first["htp"] if k in HTP_SHARED},
            "agent_steps": steps,
            "agent_steps_per_second": round(steps / loop_seconds, 1) if loop_seconds else 0.0,
        }
    # A part that is itself a merge lists its own parts.
    merged["parts"] = [sub for doc, _ in parts for sub in (doc.get("parts") or [_part_entry(doc)])]
    return merged


def _part_entry(doc: dict[str, Any]) -> dict[str, Any]:
    return {
        "range": doc["source"]["range"],
        "device": doc["device"],
        "seconds": doc.get("seconds"),
        "command": doc.get("command"),
        **({"agent_steps_per_second": doc["htp"]["agent_steps_per_second"]} if "htp" in doc else {}),
    }
