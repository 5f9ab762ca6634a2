"""MultiON episode files, habitat style like the transport ones: ``{out}/{split}/{split}.json.gz`` (host).

A file is gzip-compressed JSON (no gzip time stamp or name, so its bytes are a pure function of the
episodes) holding one object::

    {"format": "longhot-multion-episodes", "format_version": 1, "generator_version": "1",
     "scene_generator_version": "1", "split": "test", "num_objects": 3, "seed": 0, "count": N,
     "episodes": [MultiONEpisode.to_dict(), ...]}

Loading parses JSON only (the transport files' reader: size limits, no NaN), checks the header and every
field, and by default re-validates every episode in its scene (`validate_multion_episode`), grouped by
scene and optionally in several processes. A transport episode file given here (or a MultiON file given
to the transport loader) is refused by its ``format``.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from longhot_mjx.errors import EpisodeError
from longhot_mjx.scenes.dataset import MAX_SEED, _parse, dataset_path, is_dataset_file
from longhot_mjx.scenes.floorplan import GENERATOR_VERSION
from longhot_mjx.scenes.multion_episodes import (
    M_MIN,
    MULTION_GENERATOR_VERSION,
    MultiONEpisode,
    validate_multion_episode,
)
from longhot_mjx.scenes.objects import K_MAX
from longhot_mjx.scenes.splits import SPLITS
from longhot_mjx.scenes.workers import run_chunks, scene_chunks

FORMAT = "longhot-multion-episodes"
FORMAT_VERSION = 1
_HEADER_TYPES: dict[str, type] = {
    "format": str,
    "format_version": int,
    "generator_version": str,
    "scene_generator_version": str,
    "split": str,
    "num_objects": int,
    "seed": int,
    "count": int,
}


@dataclasses.dataclass(frozen=True)
class MultiONMeta:
    """The header of a MultiON episode file (the arguments the episodes were sampled with, and versions)."""

    split: str
    num_objects: int
    seed: int
    count: int
    generator_version: str = MULTION_GENERATOR_VERSION
    scene_generator_version: str = GENERATOR_VERSION
    format_version: int = FORMAT_VERSION

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, **dataclasses.asdict(self)}


@dataclasses.dataclass(frozen=True)
class MultiONDataset:
    """A loaded file: its header and its episodes (iterable and indexable like a list)."""

    meta: MultiONMeta
    episodes: tuple[MultiONEpisode, ...]

    def __len__(self) -> int:
        return len(self.episodes)

    def __getitem__(self, i: int) -> MultiONEpisode:
        return self.episodes[i]

    def __iter__(self) -> Iterator[MultiONEpisode]:
        return iter(self.episodes)


def multion_meta_for(
    episodes: Sequence[MultiONEpisode], split: str, num_objects: int, seed: int
) -> MultiONMeta:
    """The header of `episodes` sampled with these arguments."""
    return MultiONMeta(split=split, num_objects=int(num_objects), seed=int(seed), count=len(episodes))


def _check_consistent(episodes: Sequence[MultiONEpisode], meta: MultiONMeta, where: str) -> None:
    if meta.count != len(episodes):
        raise EpisodeError(f"{where}: header count {meta.count} but {len(episodes)} episodes")
    seen: set[str] = set()
    for i, ep in enumerate(episodes):
        for field, want in (
            ("split", meta.split),
            ("num_objects", meta.num_objects),
            ("generator_version", meta.generator_version),
        ):
            if getattr(ep, field) != want:
                raise EpisodeError(
                    f"{where}: episode index {i} ({ep.episode_id}): field {field!r} is "
                    f"{getattr(ep, field)!r}, the header says {want!r}"
                )
        if ep.episode_id in seen:
            raise EpisodeError(
                f"{where}: episode index {i}: field 'episode_id' {ep.episode_id!r} is repeated"
            )
        seen.add(ep.episode_id)


def encode_multion_dataset(episodes: Sequence[MultiONEpisode], meta: MultiONMeta) -> bytes:
    """The file's bytes (gzip level 6, mtime 0, no file name)."""
    _check_consistent(episodes, meta, "dataset")
    doc = {**meta.to_dict(), "episodes": [ep.to_dict() for ep in episodes]}
    text = json.dumps(doc, separators=(",", ":"), allow_nan=False)
    return gzip.compress(text.encode("utf-8"), compresslevel=6, mtime=0)


def save_multion_dataset(
    path: str | os.PathLike, episodes: Sequence[MultiONEpisode], meta: MultiONMeta
) -> Path:
    """Write `episodes` under `meta` to `path` atomically (temp file in the same folder, then rename)."""
    from longhot_mjx.files import write_bytes

    return write_bytes(path, encode_multion_dataset(episodes, meta))


def _header(path: Path, doc: dict[str, Any]) -> MultiONMeta:
    if doc.get("format") != FORMAT:
        raise EpisodeError(f"{path}: header field 'format' is {doc.get('format')!r}, not {FORMAT!r}")
    for key, t in _HEADER_TYPES.items():
        if key not in doc:
            raise EpisodeError(f"{path}: header field {key!r} is missing")
        if isinstance(doc[key], bool) or not isinstance(doc[key], t):
            raise EpisodeError(f"{path}: header field {key!r} must be {t.__name__}, got {doc[key]!r}")
    extra = sorted(set(doc) - set(_HEADER_TYPES) - {"episodes"})
    if extra:
        raise EpisodeError(f"{path}: header field {extra[0]!r} is not a dataset field")
    wanted = (
        ("format_version", FORMAT_VERSION),
        ("generator_version", MULTION_GENERATOR_VERSION),
        ("scene_generator_version", GENERATOR_VERSION),
    )
    for key, want in wanted:
        if doc[key] != want:
            raise EpisodeError(f"{path}: header field {key!r} {doc[key]!r} is not this code's {want!r}")
    if doc["split"] not in SPLITS:
        raise EpisodeError(f"{path}: header field 'split' {doc['split']!r} is not one of {', '.join(SPLITS)}")
    for key, lo, hi in (("num_objects", M_MIN, K_MAX), ("seed", 0, MAX_SEED), ("count", 1, None)):
        v = doc[key]
        if v < lo or (hi is not None and v > hi):
            span = f"{lo}..{hi}" if hi is not None else f">= {lo}"
            raise EpisodeError(f"{path}: header field {key!r} must be {span}, got {v}")
    if not isinstance(doc.get("episodes"), list):
        raise EpisodeError(f"{path}: field 'episodes' must be a list")
    return MultiONMeta(**{k: doc[k] for k in _HEADER_TYPES if k != "format"})


def _validate_chunk(episodes: list[tuple[int, MultiONEpisode]]) -> list[int]:
    for i, ep in episodes:
        try:
            validate_multion_episode(ep)
        except EpisodeError as err:
            raise EpisodeError(f"episode index {i}: {err}") from None
    return [i for i, _ in episodes]


def load_multion_dataset(
    path: str | os.PathLike,
    validate: bool = True,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> MultiONDataset:
    """Read a MultiON episode file; with `validate`, re-check every episode in its scene.

    Raises:
      EpisodeError: naming the file, the episode index and id, and the field at fault.
    """
    path = Path(path)
    doc = _parse(path)
    meta = _header(path, doc)
    episodes = []
    for i, d in enumerate(doc["episodes"]):
        try:
            episodes.append(MultiONEpisode.from_dict(d))
        except EpisodeError as err:
            raise EpisodeError(f"{path}: episode index {i}: {err}") from None
    _check_consistent(episodes, meta, str(path))
    if validate:
        chunks = scene_chunks([(ep.scene_family, ep.scene_seed) for ep in episodes], workers)
        tasks = [[(i, episodes[i]) for i in c] for c in chunks]
        try:
            run_chunks(_validate_chunk, tasks, [len(c) for c in chunks], workers, progress)
        except EpisodeError as err:
            raise EpisodeError(f"{path}: {err}") from None
    return MultiONDataset(meta=meta, episodes=tuple(episodes))


def is_multion_dataset(path: str | os.PathLike) -> bool:
    """Whether `path` is a gzip file whose header names this format (reads the file; no validation)."""
    path = Path(path)
    if not path.is_file() or not is_dataset_file(path):
        return False
    try:
        return _parse(path).get("format") == FORMAT
    except EpisodeError:
        return False


__all__ = [
    "FORMAT",
    "MultiONDataset",
    "MultiONMeta",
    "dataset_path",
    "encode_multion_dataset",
    "is_multion_dataset",
    "load_multion_dataset",
    "multion_meta_for",
    "save_multion_dataset",
]
