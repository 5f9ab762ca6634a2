"""Long-HOT episode dataset files, habitat style: ``{out}/{split}/{split}.json.gz`` (host-only).

A file is gzip-compressed JSON (UTF-8, no gzip time stamp or name, so the bytes are a pure function of
the episodes) holding one object::

    {"format": "longhot-episodes", "format_version": 1, "generator_version": "2",
     "scene_generator_version": "1", "split": "test", "level": "default", "num_objects": 4,
     "seed": 0, "count": N, "episodes": [Episode.to_dict(), ...]}

Loading parses JSON only (never code), rejects NaN/Infinity, checks every field's type and shape, and by
default re-validates every episode against its scene (`validation.validate_episode`, on exact geodesics),
grouped by scene and optionally in several processes. A file of another generator version (version "1"
measured distances on fast-marching fields and has no G_ref^R) is refused with the `longhot generate`
command that makes its episodes afresh.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import os
import zlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from longhot_mjx.errors import EpisodeError
from longhot_mjx.scenes.floorplan import GENERATOR_VERSION
from longhot_mjx.scenes.records import EPISODE_GENERATOR_VERSION, Episode
from longhot_mjx.scenes.validation import validate_episode
from longhot_mjx.scenes.workers import run_chunks, scene_chunks

FORMAT = "longhot-episodes"
FORMAT_VERSION = 1
#: Largest dataset file read, and the most its JSON may inflate to: `load_dataset` stops a gzip bomb there,
#: before it fills memory (an episode of K = 8 is ~490 bytes of JSON, so 10,000 of them ~5 MB).
MAX_FILE_BYTES = 64 * 2**20
MAX_JSON_BYTES = 256 * 2**20
#: Dataset seeds are 32-bit (numpy's and JAX's seeds; larger ones would alias smaller ones).
MAX_SEED = 2**32 - 1
_HEADER_TYPES: dict[str, type] = {
    "format": str,
    "format_version": int,
    "generator_version": str,
    "scene_generator_version": str,
    "split": str,
    "level": str,
    "num_objects": int,
    "seed": int,
    "count": int,
}


@dataclasses.dataclass(frozen=True)
class DatasetMeta:
    """The header of a dataset file.

    Attributes:
      split, level, num_objects, seed: the arguments the episodes were sampled with.
      count: number of episodes.
      generator_version: `EPISODE_GENERATOR_VERSION` of the episodes.
      scene_generator_version: `floorplan.GENERATOR_VERSION` of their scenes.
      format_version: `FORMAT_VERSION` of the file layout.
    """

    split: str
    level: str
    num_objects: int
    seed: int
    count: int
    generator_version: str = EPISODE_GENERATOR_VERSION
    scene_generator_version: str = GENERATOR_VERSION
    format_version: int = FORMAT_VERSION

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, **dataclasses.asdict(self)}


@dataclasses.dataclass(frozen=True)
class EpisodeDataset:
    """A loaded file: its header and its episodes (iterable and indexable like a list of episodes)."""

    meta: DatasetMeta
    episodes: tuple[Episode, ...]

    def __len__(self) -> int:
        return len(self.episodes)

    def __getitem__(self, i: int) -> Episode:
        return self.episodes[i]

    def __iter__(self) -> Iterator[Episode]:
        return iter(self.episodes)


def dataset_path(out: str | os.PathLike, split: str) -> Path:
    """``{out}/{split}/{split}.json.gz``."""
    return Path(out) / split / f"{split}.json.gz"


def meta_for(episodes: Sequence[Episode], split: str, level: str, num_objects: int, seed: int) -> DatasetMeta:
    """The header of `episodes` sampled with these arguments."""
    return DatasetMeta(
        split=split, level=level, num_objects=int(num_objects), seed=int(seed), count=len(episodes)
    )


def encode_dataset(episodes: Sequence[Episode], meta: DatasetMeta) -> bytes:
    """The file's bytes (gzip level 6, mtime 0, no file name)."""
    _check_consistent(episodes, meta)
    doc = {**meta.to_dict(), "episodes": [ep.to_dict() for ep in episodes]}
    text = json.dumps(doc, separators=(",", ":"), allow_nan=False)
    return gzip.compress(text.encode("utf-8"), compresslevel=6, mtime=0)


def save_dataset(path: str | os.PathLike, episodes: Sequence[Episode], meta: DatasetMeta) -> Path:
    """Write `episodes` under `meta` to `path` atomically (temp file in the same folder, then rename).

    Raises:
      EpisodeError: if an episode disagrees with the header (split, level, K, count, version, ids).
    """
    from longhot_mjx.files import write_bytes

    return write_bytes(path, encode_dataset(episodes, meta))


def is_dataset_file(path: Path) -> bool:
    """Whether `path` starts like a file `save_dataset` writes (gzip; what a command may replace)."""
    from longhot_mjx.files import starts_with

    return starts_with(b"\x1f\x8b")(path)


def _check_consistent(episodes: Sequence[Episode], meta: DatasetMeta, where: str = "dataset") -> None:
    if meta.count != len(episodes):
        raise EpisodeError(f"{where}: header count {meta.count} but {len(episodes)} episodes")
    seen: set[str] = set()
    for i, ep in enumerate(episodes):
        for field, want in (
            ("split", meta.split),
            ("level", meta.level),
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


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


def _inflate(path: Path, raw: bytes) -> bytes:
    """The gzip members of `raw` inflated, stopping with an error past `MAX_JSON_BYTES`."""
    out, size, data = [], 0, raw
    while data:
        d = zlib.decompressobj(16 + zlib.MAX_WBITS)
        while True:
            chunk = d.decompress(data, 2**20)
            size += len(chunk)
            if size > MAX_JSON_BYTES:
                raise EpisodeError(
                    f"{path}: inflates past {MAX_JSON_BYTES:,} bytes, more than an episode file may hold"
                )
            out.append(chunk)
            data = d.unconsumed_tail
            if d.eof or not data:
                break
        if not d.eof:
            raise EpisodeError(f"{path}: not a complete gzip file (it ends inside the compressed data)")
        data = d.unused_data
    return b"".join(out)


def _parse(path: Path) -> dict[str, Any]:
    """The JSON object of the file: at most `MAX_FILE_BYTES` read, `MAX_JSON_BYTES` inflated, no NaN."""
    try:
        if path.is_dir():
            raise EpisodeError(f"{path}: a folder, not an episode file")
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise EpisodeError(
                f"{path}: {size:,} bytes, larger than an episode file may be ({MAX_FILE_BYTES:,})"
            )
        raw = path.read_bytes()
    except OSError as err:
        raise EpisodeError(f"{path}: cannot read ({err.strerror})") from None
    if not raw:
        raise EpisodeError(f"{path}: an empty file, not an episode file")
    try:
        text = _inflate(path, raw)
    except zlib.error as err:
        raise EpisodeError(f"{path}: not a complete gzip file ({err})") from None
    try:
        doc = json.loads(text.decode("utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError) as err:
        raise EpisodeError(f"{path}: not valid JSON ({err})") from None
    except RecursionError:
        raise EpisodeError(f"{path}: not valid JSON (nested too deeply to read)") from None
    if not isinstance(doc, dict):
        raise EpisodeError(f"{path}: the top level must be a JSON object, got {type(doc).__name__}")
    return doc


def _header(path: Path, doc: dict[str, Any]) -> DatasetMeta:
    expected = set(_HEADER_TYPES) | {"episodes"}
    for key in _HEADER_TYPES:
        if key not in doc:
            raise EpisodeError(f"{path}: header field {key!r} is missing")
        v, t = doc[key], _HEADER_TYPES[key]
        if isinstance(v, bool) or not isinstance(v, t):
            raise EpisodeError(f"{path}: header field {key!r} must be {t.__name__}, got {v!r}")
    extra = sorted(set(doc) - expected)
    if extra:
        raise EpisodeError(f"{path}: header field {extra[0]!r} is not a dataset field")
    if doc["format"] != FORMAT:
        raise EpisodeError(f"{path}: header field 'format' is {doc['format']!r}, not {FORMAT!r}")
    if doc["format_version"] != FORMAT_VERSION:
        raise EpisodeError(
            f"{path}: header field 'format_version' {doc['format_version']} is not {FORMAT_VERSION}"
        )
    if doc["scene_generator_version"] != GENERATOR_VERSION:
        raise EpisodeError(
            f"{path}: header field 'scene_generator_version' {doc['scene_generator_version']!r} is not this "
            f"code's {GENERATOR_VERSION!r}"
        )
    if "episodes" not in doc or not isinstance(doc["episodes"], list):
        raise EpisodeError(f"{path}: field 'episodes' must be a list")
    _check_header_values(path, doc)
    if doc["generator_version"] != EPISODE_GENERATOR_VERSION:  # after the values the command names
        again = (
            f"longhot generate --split {doc['split']} --level {doc['level']} --episodes {doc['count']} "
            f"--objects {doc['num_objects']} --seed {doc['seed']} --out DIR"
        )
        raise EpisodeError(
            f"{path}: header field 'generator_version' {doc['generator_version']!r} is not this code's "
            f"{EPISODE_GENERATOR_VERSION!r} (version {EPISODE_GENERATOR_VERSION} measures every distance, "
            f"G_ref and G_ref^R on exact geodesics); make the episodes afresh with `{again}`"
        )
    return DatasetMeta(**{k: doc[k] for k in _HEADER_TYPES if k != "format"})


def _check_header_values(path: Path, doc: dict[str, Any]) -> None:
    """The header's split, level, K, seed and count within what the generator writes."""
    from longhot_mjx.scenes.levels import level_names
    from longhot_mjx.scenes.objects import K_MAX
    from longhot_mjx.scenes.records import K_MIN
    from longhot_mjx.scenes.splits import SPLITS

    if doc["split"] not in SPLITS:
        raise EpisodeError(f"{path}: header field 'split' {doc['split']!r} is not one of {', '.join(SPLITS)}")
    if doc["level"] not in level_names():
        raise EpisodeError(
            f"{path}: header field 'level' {doc['level']!r} is not one of {', '.join(level_names())}"
        )
    for key, lo, hi in (("num_objects", K_MIN, K_MAX), ("seed", 0, MAX_SEED), ("count", 1, None)):
        v = doc[key]
        if v < lo or (hi is not None and v > hi):
            span = f"{lo}..{hi}" if hi is not None else f">= {lo}"
            raise EpisodeError(f"{path}: header field {key!r} must be {span}, got {v}")


def _validate_chunk(episodes: list[tuple[int, Episode]]) -> list[int]:
    """Validate ``(index, episode)`` pairs in their scenes; returns the indices."""
    for i, ep in episodes:
        try:
            validate_episode(ep)  # checks the split, family and seed before it builds a scene
        except EpisodeError as err:
            raise EpisodeError(f"episode index {i}: {err}") from None
    return [i for i, _ in episodes]


def load_dataset(
    path: str | os.PathLike,
    validate: bool = True,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> EpisodeDataset:
    """Read a dataset file; with `validate`, re-check every constraint of every episode in its scene.

    Args:
      path: the ``.json.gz`` file.
      validate: re-validate against the scenes (`validate_episode`); the format is always checked.
      workers: processes for the validation (the result does not depend on it).
      progress: called with n as batches of n episodes are validated.
    Raises:
      EpisodeError: naming the file, the episode index and id, and the field at fault.
    """
    path = Path(path)
    doc = _parse(path)
    meta = _header(path, doc)
    episodes = []
    for i, d in enumerate(doc["episodes"]):
        try:
            episodes.append(Episode.from_dict(d))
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
    return EpisodeDataset(meta=meta, episodes=tuple(episodes))
