"""Merge the metrics documents of parts of one evaluation into the whole's (host-only).

`longhot evaluate --range START:STOP` runs only episodes START..STOP-1 of an evaluation, with the batches and
keys of the whole, so its records are the whole run's for those episodes. `merge_docs` checks each part's
layout (`check_part`: types, ranges, finite record values), that the parts are of one evaluation (same
method, checkpoint, episode source, env and HTP configs, commit, and ``settings``: the seed, the batch of a
flat method and the digests of the episodes and checkpoints, so parts run with another seed, batch or a
regenerated episode file are refused, naming the field) and that their ranges follow each other without gap
or overlap, then concatenates the records in episode order and recomputes the aggregate metrics. Parts that
cover every episode give the whole evaluation's document (its source without a range); with
``partial=True``, parts that cover less give one larger part (range: first start to last stop), which
merges again later. Each part's range, device, seconds and command stay under ``"parts"``. MultiON
documents (``"task": "multion"``) merge alike, with their own record fields and aggregates
(`evaluation.multion.aggregate_multion`), so an HTP evaluation on m-ON can run as parts in parallel
processes; a transport part and a MultiON part do not merge.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from longhot_mjx.env.metrics import BINARY_METRICS, METRIC_NAMES, aggregate
from longhot_mjx.env.multion import RECORD_NAMES as MULTION_RECORD_NAMES
from longhot_mjx.errors import ConfigError

#: Keys that every part must share (besides the episode source without its range).
SHARED = ("method", "checkpoint", "env_config", "commit", "settings")
#: Keys of a part's ``"htp"`` section that every part must share.
HTP_SHARED = ("closeness", "object_nav", "exploration", "config")
#: Number fields of every record (the metrics, the path length and steps, G_ref), by task (a MultiON
#: document says ``"task": "multion"``; a transport one has no task key).
RECORD_NUMBERS = (*METRIC_NAMES, "g_pl", "steps", "g_ref")
TASK_RECORD_NUMBERS = {"transport": RECORD_NUMBERS, "multion": (*MULTION_RECORD_NAMES, "g_ref")}


def task_of(doc: dict[str, Any]) -> str:
    """The task of a metrics document: ``"multion"`` or ``"transport"``."""
    return doc.get("task", "transport")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _range(doc: dict[str, Any], name: str) -> tuple[int, int, int]:
    source = doc.get("source")
    if not isinstance(source, dict) or "range" not in source or "of" not in source:
        raise ConfigError(f"{name}: not a part of an evaluation (its source has no range; see --range)")
    rng, of = source["range"], source["of"]
    if not (isinstance(rng, list) and len(rng) == 2 and all(_is_int(x) for x in rng)):
        raise ConfigError(f"{name}: source.range must be [start, stop] (two integers), got {rng!r}")
    if not _is_int(of) or not 0 <= rng[0] < rng[1] <= of:
        raise ConfigError(f"{name}: source.range {rng!r} is not within source.of {of!r} episodes")
    return rng[0], rng[1], of


def check_part(doc: Any, name: str) -> tuple[int, int, int]:
    """Check the layout of the part document `doc` (named `name` in errors); returns its (start, stop, of).

    Raises `ConfigError` naming the first field that is missing, of the wrong type or out of range.
    """
    if not isinstance(doc, dict):
        raise ConfigError(f"{name}: not a metrics document (a JSON object)")
    for key, types in (
        ("method", str),
        ("commit", str),
        ("device", str),
        ("checkpoint", (str, type(None))),
        ("env_config", dict),
        ("records", list),
    ):
        if not isinstance(doc.get(key), types):
            raise ConfigError(f"{name}: field {key!r} is missing or not a {_type_names(types)}")
    for key in ("settings", "htp"):
        if key in doc and not isinstance(doc[key], dict):
            raise ConfigError(f"{name}: field {key!r} must be a JSON object")
    if "seconds" in doc and not (_is_number(doc["seconds"]) and doc["seconds"] >= 0):
        raise ConfigError(f"{name}: field 'seconds' must be a non-negative number, got {doc['seconds']!r}")
    if "parts" in doc and not (
        isinstance(doc["parts"], list) and all(isinstance(p, dict) for p in doc["parts"])
    ):
        raise ConfigError(f"{name}: field 'parts' must be a list of JSON objects")
    if task_of(doc) not in TASK_RECORD_NUMBERS:
        raise ConfigError(f"{name}: unknown task {doc['task']!r}; known: {', '.join(TASK_RECORD_NUMBERS)}")
    numbers = TASK_RECORD_NUMBERS[task_of(doc)]
    start, stop, of = _range(doc, name)
    for i, rec in enumerate(doc["records"]):
        where = f"{name}: records[{i}]"
        if not isinstance(rec, dict):
            raise ConfigError(f"{where}: not a JSON object")
        for key in ("episode_id", "scene_id"):
            if not isinstance(rec.get(key), str):
                raise ConfigError(f"{where}: field {key!r} is missing or not a string")
        for key in numbers:
            if not _is_number(rec.get(key)):
                raise ConfigError(f"{where}: field {key!r} is missing or not a finite number")
        for key in BINARY_METRICS:
            if rec[key] not in (0, 1):
                raise ConfigError(f"{where}: field {key!r} must be 0 or 1, got {rec[key]!r}")
    if "htp" in doc:
        htp = doc["htp"]
        if not (_is_int(htp.get("agent_steps")) and htp["agent_steps"] >= 0):
            raise ConfigError(f"{name}: htp.agent_steps must be a non-negative integer")
        rate = htp.get("agent_steps_per_second")
        if not (_is_number(rate) and rate >= 0):
            raise ConfigError(f"{name}: htp.agent_steps_per_second must be a non-negative number")
    return start, stop, of


def _type_names(types: type | tuple[type, ...]) -> str:
    names = {str: "string", dict: "JSON object", list: "list", type(None): "null"}
    return " or ".join(names[t] for t in (types if isinstance(types, tuple) else (types,)))


def first_difference(a: Any, b: Any, where: str) -> str | None:
    """The dotted key of the first value that differs between `a` and `b` (`where` if they differ as a
    whole), or None when they are equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            found = first_difference(a.get(k), b.get(k), f"{where}.{k}")
            if found:
                return found
        return None
    return None if a == b and type(a) is type(b) else where


def _lookup(doc: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        doc = doc.get(part) if isinstance(doc, dict) else None
    return doc


def merge_docs(
    docs: Sequence[dict[str, Any]], names: Sequence[str] | None = None, partial: bool = False
) -> dict[str, Any]:
    """The metrics document of the whole evaluation from those of its parts (`names` label errors).

    `partial`: parts that leave episodes at either end out give one larger part instead of an error.
    """
    if not docs:
        raise ConfigError("nothing to merge")
    names = list(names) if names is not None else [f"part {i}" for i in range(len(docs))]
    ranges = [check_part(doc, name) for doc, name in zip(docs, names, strict=True)]
    parts = sorted(zip(docs, names, ranges, strict=True), key=lambda dnr: dnr[2][0])
    first, first_name, (begin, _, size) = parts[0]
    base_source = {k: v for k, v in first["source"].items() if k not in ("range", "of")}
    expected = begin
    seen: dict[str, str] = {}
    for doc, name, (start, stop, of) in parts:
        if task_of(doc) != task_of(first):
            raise ConfigError(f"{name}: a {task_of(doc)} evaluation, {first_name} a {task_of(first)} one")
        for key in SHARED:
            field = first_difference(doc.get(key), first.get(key), key)
            if field:
                raise ConfigError(
                    f"{name}: {field} differs from {first_name}'s ({_lookup(doc, field)!r} vs "
                    f"{_lookup(first, field)!r}); only parts of one evaluation merge"
                )
        source = {k: v for k, v in doc["source"].items() if k not in ("range", "of")}
        field = first_difference(source, base_source, "source") or (None if of == size else "source.of")
        if field:
            raise ConfigError(
                f"{name}: its episodes are not those of {first_name} ({field}: {_lookup(doc, field)!r} vs "
                f"{_lookup(first, field)!r})"
            )
        if ("htp" in doc) != ("htp" in first):
            raise ConfigError(f"{name}: its HTP set-up differs from {first_name}'s (one has none)")
        for key in HTP_SHARED if "htp" in doc else ():
            field = first_difference(doc["htp"].get(key), first["htp"].get(key), f"htp.{key}")
            if field:
                raise ConfigError(f"{name}: its HTP set-up differs from {first_name}'s ({field})")
        if start != expected:
            what = (
                "overlaps the part before it"
                if start < expected
                else f"leaves episodes {expected}:{start} out"
            )
            raise ConfigError(f"{name}: range {start}:{stop} {what}")
        if len(doc["records"]) != stop - start:
            raise ConfigError(f"{name}: {len(doc['records'])} records for the range {start}:{stop}")
        for rec in doc["records"]:
            if rec["episode_id"] in seen:
                raise ConfigError(
                    f"{name}: episode {rec['episode_id']!r} is also in {seen[rec['episode_id']]}"
                )
            seen[rec["episode_id"]] = name
        expected = stop
    whole = begin == 0 and expected == size
    if not whole and not partial:
        missing = ", ".join(f"{a}:{b}" for a, b in ((0, begin), (expected, size)) if a < b)
        raise ConfigError(
            f"the parts cover episodes {begin}:{expected} of 0:{size}; {missing} missing "
            "(--partial writes them as one larger part, which merges on later)"
        )

    records = [r for doc, _, _ in parts for r in doc["records"]]
    devices = sorted({doc["device"] for doc, _, _ in parts})
    merged: dict[str, Any] = {"task": "multion"} if task_of(first) == "multion" else {}
    merged |= {
        "method": first["method"],
        "checkpoint": first["checkpoint"],
        "episodes": len(records),
        "commit": first["commit"],
        "device": devices[0] if len(devices) == 1 else "; ".join(devices),
        "source": base_source if whole else {**base_source, "range": [begin, expected], "of": size},
        "env_config": first["env_config"],
    }
    if "settings" in first:
        merged["settings"] = first["settings"]
    if task_of(first) == "multion":
        from longhot_mjx.evaluation.multion import aggregate_multion

        merged.update(aggregate_multion(records))
    else:
        merged.update(aggregate(records))
    merged["seconds"] = round(sum(float(doc.get("seconds", 0.0)) for doc, _, _ in parts), 2)
    merged["records"] = records
    if "htp" in first:
        steps = sum(int(doc["htp"]["agent_steps"]) for doc, _, _ in parts)
        loop_seconds = sum(
            int(doc["htp"]["agent_steps"]) / float(doc["htp"]["agent_steps_per_second"])
            for doc, _, _ in parts
            if float(doc["htp"]["agent_steps_per_second"]) > 0
        )
        merged["htp"] = {
            **{k: first["htp"][k] for k in first["htp"] if k in HTP_SHARED},
            "agent_steps": steps,
            "agent_steps_per_second": round(steps / loop_seconds, 1) if loop_seconds else 0.0,
        }
    # A part that is itself a merge lists its own parts.
    merged["parts"] = [sub for doc, _, _ in parts for sub in (doc.get("parts") or [_part_entry(doc)])]
    return merged


def _part_entry(doc: dict[str, Any]) -> dict[str, Any]:
    return {
        "range": doc["source"]["range"],
        "device": doc["device"],
        "seconds": doc.get("seconds"),
        "command": doc.get("command"),
        **({"agent_steps_per_second": doc["htp"]["agent_steps_per_second"]} if "htp" in doc else {}),
    }
