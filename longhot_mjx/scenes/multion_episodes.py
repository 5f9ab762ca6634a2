"""MultiON episodes on the procedural apartments: sampling, the reference legs, validation (docs/task.md §9).

Host-only (NumPy / scikit-fmm); nothing here runs under `jit`.

An m-ON episode (m = 3 for 3-ON) is a start pose and m target cylinders of distinct palette colours, to
be found in the order they are listed. Placement (docs/task.md §9.2): the start uniformly over the
navigable cells of a scene of the split; then each target in turn uniformly among the cells whose geodesic
distance from the previous stop (the start, then the previous target) lies in `LEG_RANGE` and whose
geodesic distance from every earlier stop is at least `MIN_STOP_DISTANCE`; the colours drawn without
replacement from the eight target colours. A draw without candidates starts over from a new start
(`MAX_PLACEMENT_TRIES` per scene), then in a new scene (`MAX_SCENE_DRAWS`); an episode that still cannot
be placed is an error, never a relaxed one.

The reference path (MultiON's, for SPL and PPL) runs start -> target 1 -> ... -> target m; its legs are
stored. Every distance involving target i is read from target i's field (the field the environment reads
when the agent looks for it): leg i from target i's field at the previous stop, the separation of target i
from an earlier stop likewise. Sampling reads the previous stop's field and stays `SAMPLING_MARGIN` inside
every bound, so that an episode passes `validate_multion_episode`, which checks the exact bounds, although
fast marching is not exactly symmetric.

Determinism: episode ``i`` of ``(split, m, seed)`` draws from its own PCG64 stream seeded with
``(MULTION_GENERATOR_VERSION, "multion", split, m, seed, i)``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from longhot_mjx.errors import ConfigError, EpisodeError
from longhot_mjx.scenes.field_cache import GeodesicCache, scene_cache
from longhot_mjx.scenes.objects import K_MAX, TARGET_NAMES
from longhot_mjx.scenes.splits import SPLITS, parse_scene_id, scene_id, scene_seeds
from longhot_mjx.scenes.workers import check_count, run_chunks, scene_chunks

MULTION_GENERATOR_VERSION = "1"
#: The kind of field (`field_cache.FIELD_KINDS`) version 1 samples and checks its legs on: fast marching on
#: the navigable cells (`OccupancyGrid.geodesic_field`), the fields of MultiON's episode pool.
MULTION_FIELDS = "navigable"
#: MultiON's benchmark task is 3-ON; m-ON with 1..K_MAX targets (one per palette colour) is allowed.
DEFAULT_TARGETS = 3
M_MIN = 1
#: Geodesic length (m) of every leg of the reference path: start -> target 1, target i -> target i + 1.
#: The upper bound makes the reference lengths of the apartments' 3-ON episodes match those of MultiON's
#: public minival set (docs/task.md §9.2).
LEG_RANGE = (2.0, 13.0)
#: Least geodesic distance (m) between any two stops (start and targets): more than the success distance
#: (1.5 m), so no spot lets the agent find two targets, nor find the first where it starts.
MIN_STOP_DISTANCE = 2.0
#: Least planar distance (m) of the start from every target (implied by MIN_STOP_DISTANCE; checked apart).
START_CLEARANCE = 1.0
SAMPLING_MARGIN = 0.05
MAX_PLACEMENT_TRIES = 20
MAX_SCENE_DRAWS = 8
#: Allowed difference (m) between a stored leg and its recomputation.
LEG_TOLERANCE = 0.02
POSITION_DECIMALS = 3
YAW_DECIMALS = 6

_TWO_PI = 2 * math.pi
_ID_RE = re.compile(r"^multion-(?P<split>[a-z]+)-m(?P<m>\d+)-s(?P<seed>\d+)-(?P<index>\d{6,})$")


@dataclasses.dataclass(frozen=True, eq=False)
class MultiONEpisode:
    """One m-ON episode. Lengths in metres, angles in radians, positions planar ``(x, y)``.

    Attributes:
      episode_id: ``"multion-{split}-m{m}-s{seed}-{index:06d}"``.
      scene_id, scene_family, scene_seed, split: the scene it is set in and its split.
      num_objects: m, the number of targets (1..`K_MAX`).
      start_position: float64 ``(2,)``; start_yaw: in ``[0, 2π)``, counter-clockwise from +x.
      targets: float64 ``(m, 2)`` the targets in the order they must be found.
      target_colors: m distinct indices into `objects.TARGET_PALETTE`, in the same order.
      legs: m geodesic lengths: start -> targets[0], then targets[i - 1] -> targets[i].
      generator_version: `MULTION_GENERATOR_VERSION` of the code that made it.
    """

    episode_id: str
    scene_id: str
    scene_family: str
    scene_seed: int
    split: str
    num_objects: int
    start_position: np.ndarray
    start_yaw: float
    targets: np.ndarray
    target_colors: tuple[int, ...]
    legs: tuple[float, ...]
    generator_version: str = MULTION_GENERATOR_VERSION

    def __post_init__(self) -> None:
        for name in ("start_position", "targets"):
            a = np.array(getattr(self, name), dtype=np.float64)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "target_colors", tuple(int(c) for c in self.target_colors))
        object.__setattr__(self, "legs", tuple(float(x) for x in self.legs))

    @property
    def g_ref(self) -> float:
        """The reference path length: the sum of the legs (m)."""
        return float(sum(self.legs))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, MultiONEpisode) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(self.episode_id)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (positions and legs rounded to a millimetre)."""
        return {
            "episode_id": self.episode_id,
            "scene_id": self.scene_id,
            "scene_family": self.scene_family,
            "scene_seed": int(self.scene_seed),
            "split": self.split,
            "num_objects": int(self.num_objects),
            "start_position": np.round(self.start_position, POSITION_DECIMALS).tolist(),
            "start_yaw": round(float(self.start_yaw), YAW_DECIMALS),
            "targets": np.round(self.targets, POSITION_DECIMALS).tolist(),
            "target_colors": list(self.target_colors),
            "legs": [round(float(x), POSITION_DECIMALS) for x in self.legs],
            "generator_version": self.generator_version,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MultiONEpisode:
        """Strict inverse of `to_dict`: exact keys, JSON types, shapes, finite numbers.

        Raises:
          EpisodeError: naming the episode id (when readable) and the field.
        """
        if not isinstance(d, Mapping):
            raise EpisodeError(f"episode must be a JSON object, got {type(d).__name__}")
        eid = d.get("episode_id") if isinstance(d.get("episode_id"), str) else "<no id>"
        missing = [f for f in _FIELDS if f not in d]
        if missing:
            raise EpisodeError(f"episode {eid}: field {missing[0]!r} is missing")
        extra = sorted(str(k) for k in d if k not in _FIELDS)
        if extra:
            raise EpisodeError(f"episode {eid}: field {extra[0]!r} is not a MultiON episode field")
        out: dict[str, Any] = {}
        for name in ("episode_id", "scene_id", "scene_family", "split", "generator_version"):
            if not isinstance(d[name], str):
                raise EpisodeError(f"episode {eid}: field {name!r} must be a string, got {d[name]!r}")
            out[name] = d[name]
        out["scene_seed"] = _int(d["scene_seed"], eid, "scene_seed")
        m = out["num_objects"] = _int(d["num_objects"], eid, "num_objects")
        if not M_MIN <= m <= K_MAX:
            raise EpisodeError(f"episode {eid}: field 'num_objects' must be in {M_MIN}..{K_MAX}, got {m}")
        out["start_yaw"] = _float(d["start_yaw"], eid, "start_yaw")
        out["start_position"] = _points(d["start_position"], eid, "start_position", None)
        out["targets"] = _points(d["targets"], eid, "targets", m)
        for name, conv in (("target_colors", _int), ("legs", _float)):
            v = d[name]
            if not isinstance(v, list) or len(v) != m:
                raise EpisodeError(f"episode {eid}: field {name!r} must be a list of {m} numbers, got {v!r}")
            out[name] = tuple(conv(x, eid, name) for x in v)
        return cls(**out)


_FIELDS = tuple(f.name for f in dataclasses.fields(MultiONEpisode))


def _int(v: Any, eid: str, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise EpisodeError(f"episode {eid}: field {name!r} must hold integers, got {v!r}")
    return v


def _float(v: Any, eid: str, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise EpisodeError(f"episode {eid}: field {name!r} must hold finite numbers, got {v!r}")
    return float(v)


def _points(v: Any, eid: str, name: str, m: int | None) -> np.ndarray:
    rows = [v] if m is None else v
    what = "a point [x, y]" if m is None else f"a list of {m} points [x, y]"
    if not isinstance(rows, list) or (m is not None and len(rows) != m):
        raise EpisodeError(f"episode {eid}: field {name!r} must be {what}, got {v!r}")
    for row in rows:
        if not isinstance(row, list) or len(row) != 2:
            raise EpisodeError(f"episode {eid}: field {name!r} must be {what}, got {v!r}")
        for x in row:
            _float(x, eid, name)
    return np.asarray(v, np.float64)


# ---------------------------------------------------------------------------------------------------------
# Sampling


def multion_episode_id(split: str, num_objects: int, seed: int, index: int) -> str:
    """``"multion-{split}-m{m}-s{seed}-{index:06d}"``."""
    return f"multion-{split}-m{int(num_objects)}-s{int(seed)}-{int(index):06d}"


def _key(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def multion_rng(split: str, num_objects: int, seed: int, index: int) -> np.random.Generator:
    """The PCG64 stream of episode `index` of ``(split, m, seed)``."""
    words = [int(MULTION_GENERATOR_VERSION), _key("multion"), _key(split), int(num_objects), int(seed)]
    return np.random.Generator(np.random.PCG64([*words, int(index)]))


def check_multion_args(split: str, num_objects: int, seed: int) -> None:
    """Raise `ConfigError` for an unknown split, m outside 1..K_MAX or a negative seed."""
    if split not in SPLITS:
        raise ConfigError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")
    if isinstance(num_objects, bool) or not isinstance(num_objects, int | np.integer):
        raise ConfigError(f"num_objects must be an integer, got {num_objects!r}")
    if not M_MIN <= int(num_objects) <= K_MAX:
        raise ConfigError(f"num_objects must be in {M_MIN}..{K_MAX}, got {num_objects}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or int(seed) < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")


def _place(cache: GeodesicCache, m: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
    """(start (2,), targets (m, 2)) drawn by the rules of the module docstring, or None (no candidate)."""
    pts, band = cache.centres, LEG_RANGE[1]
    lo, hi = LEG_RANGE[0] + SAMPLING_MARGIN, LEG_RANGE[1] - SAMPLING_MARGIN
    start = pts[int(rng.integers(len(pts)))]
    stops = [start]
    free = cache.at_cells(start, band) >= MIN_STOP_DISTANCE + SAMPLING_MARGIN
    for _ in range(m):
        d = cache.at_cells(stops[-1], band)
        cand = np.flatnonzero(free & (d >= lo) & (d <= hi))
        if len(cand) == 0:
            return None
        t = pts[int(cand[rng.integers(len(cand))])]
        stops.append(t)
        free &= cache.at_cells(t, band) >= MIN_STOP_DISTANCE + SAMPLING_MARGIN
    return start, np.asarray(stops[1:])


def reference_legs(cache: GeodesicCache, start: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """float64 ``(m,)``: leg i read from target i's field at the previous stop (inf beyond `LEG_RANGE`)."""
    stops = np.vstack([np.asarray(start, np.float64).reshape(1, 2), targets])
    return np.array(
        [float(cache.distance(stops[i + 1], stops[i], LEG_RANGE[1])) for i in range(len(targets))]
    )


def sample_multion_episode(split: str, num_objects: int, seed: int, index: int) -> MultiONEpisode:
    """Episode `index` of ``(split, m, seed)``, made alone (the same as in `sample_multion_episodes`).

    Raises:
      ConfigError: bad arguments. EpisodeError: no scene draw of its stream admits the episode.
    """
    check_multion_args(split, num_objects, seed)
    m = int(num_objects)
    family, seeds = scene_seeds(split)
    rng = multion_rng(split, m, seed, index)
    for _ in range(MAX_SCENE_DRAWS):
        sseed = int(seeds[int(rng.integers(len(seeds)))])
        cache = scene_cache(family, sseed, MULTION_FIELDS)
        for _ in range(MAX_PLACEMENT_TRIES):
            placed = _place(cache, m, rng)
            if placed is None:
                continue
            start, targets = placed
            yaw = round(float(rng.uniform(0.0, _TWO_PI)), YAW_DECIMALS) % _TWO_PI
            colors = tuple(int(c) for c in rng.choice(len(TARGET_NAMES), size=m, replace=False))
            legs = reference_legs(cache, start, targets)
            return MultiONEpisode(
                episode_id=multion_episode_id(split, m, seed, index),
                scene_id=scene_id(family, sseed),
                scene_family=family,
                scene_seed=sseed,
                split=split,
                num_objects=m,
                start_position=start,
                start_yaw=yaw,
                targets=targets,
                target_colors=colors,
                legs=tuple(round(float(x), POSITION_DECIMALS) for x in legs),
            )
    raise EpisodeError(
        f"cannot place MultiON episode {index} of split {split!r}, m={m}, seed {seed}: no placement in "
        f"{MAX_SCENE_DRAWS} scene draws x {MAX_PLACEMENT_TRIES} tries"
    )


def _first_scene(split: str, m: int, seed: int, index: int) -> int:
    _, seeds = scene_seeds(split)
    return int(seeds[int(multion_rng(split, m, seed, index).integers(len(seeds)))])


def _sample_chunk(args: tuple[str, int, int, list[int]]) -> list[MultiONEpisode]:
    split, m, seed, indices = args
    return [sample_multion_episode(split, m, seed, i) for i in indices]


def sample_multion_episodes(
    split: str,
    num_episodes: int,
    num_objects: int = DEFAULT_TARGETS,
    seed: int = 0,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    start: int = 0,
) -> list[MultiONEpisode]:
    """Episodes ``start..start+num_episodes-1`` of ``(split, m, seed)``; identical for any `workers` and
    any range holding them (grouped by each episode's first scene draw, so a process builds a scene's grid
    once)."""
    check_multion_args(split, num_objects, seed)
    check_count(num_episodes, workers, start)
    m, seed, start = int(num_objects), int(seed), int(start)
    indices = range(start, start + int(num_episodes))
    chunks = scene_chunks([_first_scene(split, m, seed, i) for i in indices], workers)
    tasks = [(split, m, seed, [start + j for j in c]) for c in chunks]
    done = run_chunks(_sample_chunk, tasks, [len(c) for c in chunks], workers, progress)
    out: list[MultiONEpisode | None] = [None] * int(num_episodes)
    for chunk, eps in zip(chunks, done, strict=True):
        for j, ep in zip(chunk, eps, strict=True):
            out[j] = ep
    return out  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------------------
# Validation


def _fail(ep: MultiONEpisode, field: str, problem: str) -> EpisodeError:
    return EpisodeError(f"episode {ep.episode_id}: field {field!r}: {problem}")


def _check_record(ep: MultiONEpisode) -> None:
    """The checks that need no scene: version, ids, split, shapes, colours, yaw."""
    if ep.generator_version != MULTION_GENERATOR_VERSION:
        raise _fail(
            ep,
            "generator_version",
            f"{ep.generator_version!r} is not this code's {MULTION_GENERATOR_VERSION!r}",
        )
    if ep.split not in SPLITS:
        raise _fail(ep, "split", f"unknown split {ep.split!r}")
    family, seeds = SPLITS[ep.split]
    if ep.scene_family != family:
        raise _fail(ep, "scene_family", f"split {ep.split!r} uses family {family!r}, not {ep.scene_family!r}")
    if ep.scene_seed not in seeds:
        raise _fail(ep, "scene_seed", f"{ep.scene_seed} is not a scene seed of split {ep.split!r}")
    try:
        sid = parse_scene_id(ep.scene_id)
    except ValueError as err:
        raise _fail(ep, "scene_id", str(err)) from None
    if sid != (ep.scene_family, ep.scene_seed):
        raise _fail(ep, "scene_id", f"{ep.scene_id!r} does not match {ep.scene_family}/{ep.scene_seed}")
    m = ep.num_objects
    if not M_MIN <= m <= K_MAX:
        raise _fail(ep, "num_objects", f"must be in {M_MIN}..{K_MAX}, got {m}")
    match = _ID_RE.match(ep.episode_id)
    if not match or (match["split"], int(match["m"])) != (ep.split, m):
        raise _fail(ep, "episode_id", f"expected 'multion-{ep.split}-m{m}-s<seed>-<index>'")
    for name, shape in (("start_position", (2,)), ("targets", (m, 2))):
        a = getattr(ep, name)
        if a.shape != shape or not np.all(np.isfinite(a)):
            raise _fail(ep, name, f"shape {a.shape} (expected {shape}) or not finite")
    colors = ep.target_colors
    if len(colors) != m or len(set(colors)) != m or not all(0 <= c < len(TARGET_NAMES) for c in colors):
        raise _fail(
            ep, "target_colors", f"need {m} distinct indices in 0..{len(TARGET_NAMES) - 1}, got {colors}"
        )
    if len(ep.legs) != m:
        raise _fail(ep, "legs", f"need {m} lengths, got {len(ep.legs)}")
    if not (math.isfinite(ep.start_yaw) and 0.0 <= ep.start_yaw < _TWO_PI):
        raise _fail(ep, "start_yaw", f"{ep.start_yaw} is not in [0, 2π)")


def validate_multion_episode(ep: MultiONEpisode, cache: GeodesicCache | None = None) -> None:
    """Re-check every rule of `ep` in its scene (`cache`: the scene's, else loaded from its split).

    Checks the record (`_check_record`), that every position is a navigable cell's centre, the legs'
    geodesic bounds and their stored lengths (within `LEG_TOLERANCE`), the stops' separations and the
    start's planar clearance.

    Raises:
      EpisodeError: naming the episode id and the field at fault.
    """
    _check_record(ep)
    cache = scene_cache(ep.scene_family, ep.scene_seed, MULTION_FIELDS) if cache is None else cache
    g = cache.grid
    stops = np.vstack([ep.start_position[None], ep.targets])
    labels = ["start_position"] + [f"targets[{i}]" for i in range(ep.num_objects)]
    centre = g.to_world(g.to_cell(stops))
    nav = g.is_navigable(stops)
    for i, p in enumerate(stops):
        if not nav[i]:
            raise _fail(ep, labels[i], f"({p[0]:.3f}, {p[1]:.3f}) is not on a navigable cell")
        if np.max(np.abs(p - centre[i])) > 1.5 * 10**-POSITION_DECIMALS:
            raise _fail(ep, labels[i], f"({p[0]:.3f}, {p[1]:.3f}) is not a cell centre")
    lo, hi = LEG_RANGE
    for i in range(ep.num_objects):
        d = cache.distance(stops[i + 1], stops[: i + 1], hi)  # target i's field at every earlier stop
        if not lo <= d[i] <= hi:
            raise _fail(ep, f"legs[{i}]", f"geodesic leg {d[i]:.3f} m is outside [{lo}, {hi}]")
        if abs(d[i] - ep.legs[i]) > LEG_TOLERANCE:
            raise _fail(ep, f"legs[{i}]", f"stored {ep.legs[i]:.3f} m, recomputed {d[i]:.3f} m")
        close = np.flatnonzero(d < MIN_STOP_DISTANCE)
        if len(close):
            raise _fail(
                ep,
                labels[i + 1],
                f"geodesic distance {d[close[0]]:.3f} m to {labels[close[0]]} is below {MIN_STOP_DISTANCE} m",
            )
        if float(np.hypot(*(stops[i + 1] - stops[0]))) < START_CLEARANCE:
            raise _fail(ep, labels[i + 1], f"closer than {START_CLEARANCE} m (planar) to the start")


__all__ = [
    "DEFAULT_TARGETS",
    "LEG_RANGE",
    "MIN_STOP_DISTANCE",
    "MULTION_FIELDS",
    "MULTION_GENERATOR_VERSION",
    "MultiONEpisode",
    "check_multion_args",
    "multion_episode_id",
    "reference_legs",
    "sample_multion_episode",
    "sample_multion_episodes",
    "validate_multion_episode",
]
