"""The Long-HOT episode record: its fields, its JSON form and the strict parser of that form.

Host-only (NumPy). An `Episode` is what `scenes.episodes` samples, `scenes.validation` checks against its
scene and `scenes.dataset` stores: positions planar ``(x, y)`` in metres, rounded to a millimetre
(`POSITION_DECIMALS`) and yaws to a micro-radian (`YAW_DECIMALS`) in its JSON form, so that a file's bytes
are a pure function of the episodes. `Episode.from_dict` accepts exactly the keys, JSON types and shapes
`Episode.to_dict` writes, finite numbers only, and names the episode and the field at fault.

Also the constants every episode satisfies whatever its level: the dataset (generator) version, the
range of K and the planar separations of its objects (docs/task.md §2.2).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from longhot_mjx.errors import EpisodeError
from longhot_mjx.scenes.objects import K_MAX, OBJECT_RADIUS

#: Version of the sampler and of the reference routes. "2": exact geodesics for the constraints, G_ref and
#: its order, and G_ref^R (version "1" read distances from fast-marching fields).
EPISODE_GENERATOR_VERSION = "2"
K_MIN = 1
#: Least planar distance (m) of the container from the goal and every target, and of the start from
#: every object (goal, targets, container).
OBJECT_CLEARANCE = 1.0
#: Least planar distance (m) between two targets and between a target and the goal (cylinders never touch).
TARGET_SEPARATION = 2 * OBJECT_RADIUS + 0.1
#: Decimals of stored positions (a millimetre) and yaws (a micro-radian).
POSITION_DECIMALS = 3
YAW_DECIMALS = 6
#: ``"{split}-{level}-k{K}-s{seed}-{index:06d}"``, as `episode_id` writes it.
EPISODE_ID_RE = re.compile(
    r"^(?P<split>[a-z]+)-(?P<level>[a-z]+)-k(?P<k>\d+)-s(?P<seed>\d+)-(?P<index>\d{6,})$"
)


def dataset_version(episodes: Iterable[Any]) -> str | None:
    """The dataset (generator) version of `episodes` as a metrics document records it (``"2"``; several
    distinct versions joined by ", "), or None when no episode carries one (objects with some of
    `Episode`'s fields only)."""
    versions = sorted({str(v) for ep in episodes if (v := getattr(ep, "generator_version", None))})
    return ", ".join(versions) if versions else None


def episode_id(split: str, level: str, num_objects: int, seed: int, index: int) -> str:
    """``"{split}-{level}-k{K}-s{seed}-{index:06d}"``."""
    return f"{split}-{level}-k{int(num_objects)}-s{int(seed)}-{int(index):06d}"


@dataclasses.dataclass(frozen=True, eq=False)
class Episode:
    """One Long-HOT episode. Lengths in metres, angles in radians, positions planar ``(x, y)``.

    Attributes:
      episode_id: ``"{split}-{level}-k{K}-s{seed}-{index:06d}"``.
      scene_id: ``"{family}-{seed:05d}"`` of the scene it is set in.
      scene_family, scene_seed: the scene's generator family and seed.
      split: ``train``, ``val``, ``test`` or ``large``.
      level: task level name (`levels.get_level`).
      num_objects: K, the number of targets (1..`K_MAX`).
      start_position: float64 ``(2,)`` agent start.
      start_yaw: agent heading in ``[0, 2π)``, counter-clockwise from +x.
      goal: float64 ``(2,)`` goal (green cylinder).
      targets: float64 ``(K, 2)`` target cylinders.
      target_colors: K distinct indices into `objects.TARGET_PALETTE`.
      container: float64 ``(2,)`` container (yellow cylinder).
      g_ref: reference path length G_ref (docs/task.md §6), centre to centre on exact geodesics.
      reference_order: the targets' indices in G_ref's visiting order.
      g_ref_r: G_ref^R, the shortest route in that order coming within R of each object (docs/task.md §6).
      generator_version: `EPISODE_GENERATOR_VERSION` of the code that made it.
    """

    episode_id: str
    scene_id: str
    scene_family: str
    scene_seed: int
    split: str
    level: str
    num_objects: int
    start_position: np.ndarray
    start_yaw: float
    goal: np.ndarray
    targets: np.ndarray
    target_colors: tuple[int, ...]
    container: np.ndarray
    g_ref: float
    reference_order: tuple[int, ...]
    g_ref_r: float
    generator_version: str = EPISODE_GENERATOR_VERSION

    def __post_init__(self) -> None:
        for name in ("start_position", "goal", "targets", "container"):
            a = np.array(getattr(self, name), dtype=np.float64)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "target_colors", tuple(int(c) for c in self.target_colors))
        object.__setattr__(self, "reference_order", tuple(int(c) for c in self.reference_order))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Episode) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(self.episode_id)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (positions rounded to a millimetre)."""
        return {
            "episode_id": self.episode_id,
            "scene_id": self.scene_id,
            "scene_family": self.scene_family,
            "scene_seed": int(self.scene_seed),
            "split": self.split,
            "level": self.level,
            "num_objects": int(self.num_objects),
            "start_position": _round_list(self.start_position),
            "start_yaw": round(float(self.start_yaw), YAW_DECIMALS),
            "goal": _round_list(self.goal),
            "targets": _round_list(self.targets),
            "target_colors": list(self.target_colors),
            "container": _round_list(self.container),
            "g_ref": round(float(self.g_ref), POSITION_DECIMALS),
            "reference_order": list(self.reference_order),
            "g_ref_r": round(float(self.g_ref_r), POSITION_DECIMALS),
            "generator_version": self.generator_version,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Episode:
        """Strict inverse of `to_dict`: exact keys, JSON types, shapes and finite numbers.

        Raises:
          EpisodeError: naming the episode id (when readable) and the field.
        """
        if not isinstance(d, Mapping):
            raise EpisodeError(f"episode must be a JSON object, got {type(d).__name__}")
        eid = d.get("episode_id") if isinstance(d.get("episode_id"), str) else "<no id>"
        missing = [f for f in _FIELDS if f not in d]
        if missing:
            raise EpisodeError(f"episode {eid}: field {missing[0]!r} is missing")
        extra = sorted(k for k in d if k not in _FIELDS)
        if extra:
            raise EpisodeError(f"episode {eid}: field {extra[0]!r} is not an episode field")
        fields: dict[str, Any] = {}
        for name in ("episode_id", "scene_id", "scene_family", "split", "level", "generator_version"):
            fields[name] = _as_str(d[name], eid, name)
        fields["scene_seed"] = _as_int(d["scene_seed"], eid, "scene_seed")
        k = fields["num_objects"] = _as_int(d["num_objects"], eid, "num_objects")
        if not K_MIN <= k <= K_MAX:
            raise EpisodeError(f"episode {eid}: field 'num_objects' must be in {K_MIN}..{K_MAX}, got {k}")
        fields["start_yaw"] = _as_float(d["start_yaw"], eid, "start_yaw")
        for name in ("g_ref", "g_ref_r"):
            fields[name] = _as_float(d[name], eid, name)
        for name in ("start_position", "goal", "container"):
            fields[name] = _as_points(d[name], eid, name, None)
        fields["targets"] = _as_points(d["targets"], eid, "targets", k)
        for name in ("target_colors", "reference_order"):
            v = d[name]
            if not isinstance(v, list) or len(v) != k:
                raise EpisodeError(f"episode {eid}: field {name!r} must be a list of {k} integers, got {v!r}")
            fields[name] = tuple(_as_int(x, eid, name) for x in v)
        return cls(**fields)


_FIELDS = tuple(f.name for f in dataclasses.fields(Episode))


def _round_list(a: np.ndarray) -> list:
    return np.round(np.asarray(a, np.float64), POSITION_DECIMALS).tolist()


def _as_str(v: Any, eid: str, name: str) -> str:
    if not isinstance(v, str):
        raise EpisodeError(f"episode {eid}: field {name!r} must be a string, got {v!r}")
    return v


def _as_int(v: Any, eid: str, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise EpisodeError(f"episode {eid}: field {name!r} must hold integers, got {v!r}")
    return v


def _as_float(v: Any, eid: str, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise EpisodeError(f"episode {eid}: field {name!r} must hold finite numbers, got {v!r}")
    return float(v)


def _as_points(v: Any, eid: str, name: str, k: int | None) -> np.ndarray:
    """A point ``[x, y]`` (k None) or a list of k points."""
    rows = [v] if k is None else v
    if not isinstance(rows, list) or (k is not None and len(rows) != k):
        raise EpisodeError(f"episode {eid}: field {name!r} must be a list of {k} points [x, y], got {v!r}")
    for row in rows:
        if not isinstance(row, list) or len(row) != 2:
            what = "a point [x, y]" if k is None else f"a list of {k} points [x, y]"
            raise EpisodeError(f"episode {eid}: field {name!r} must be {what}, got {v!r}")
        for x in row:
            _as_float(x, eid, name)
    return np.asarray(v, np.float64)


# ---------------------------------------------------------------------------------------------------------
# Geodesic fields of one scene
