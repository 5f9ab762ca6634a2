"""Long-HOT task levels (docs/task.md §2, paper Table 1), read from ``configs/levels.yaml`` (host-only).

A level bounds the geodesic distances of an episode: every target, the container and the start lie within
``goal_range`` of the goal; every target is at least ``obj_dist_min`` from every other target and at most
``obj_dist_max`` from at least one other target.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import math
import os
from pathlib import Path
from typing import Any

import yaml

from longhot_mjx.errors import ConfigError

LEVELS_FILE = "levels.yaml"
_KEYS = ("goal_range", "obj_dist_min", "obj_dist_max")


@dataclasses.dataclass(frozen=True)
class TaskLevel:
    """One task level; all distances geodesic, in metres.

    Attributes:
      name: ``"default"``, ``"hard"`` or ``"harder"`` (or any name of a custom file).
      goal_range: ``(low, high)`` distance from the goal of the targets, the container and the start.
      obj_dist_min: least distance between any two targets.
      obj_dist_max: each target has at least one other target no farther than this.
    """

    name: str
    goal_range: tuple[float, float]
    obj_dist_min: float
    obj_dist_max: float

    def __post_init__(self) -> None:
        lo, hi = self.goal_range
        if not 0 <= lo < hi:
            raise ConfigError(f"level {self.name!r}: goal_range must satisfy 0 <= low < high, got {lo}, {hi}")
        if not 0 <= self.obj_dist_min <= self.obj_dist_max:
            raise ConfigError(
                f"level {self.name!r}: need 0 <= obj_dist_min <= obj_dist_max, got "
                f"{self.obj_dist_min}, {self.obj_dist_max}"
            )


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def parse_levels(data: Any, source: str = "<levels>") -> dict[str, TaskLevel]:
    """Levels from the mapping ``{name: {goal_range: [lo, hi], obj_dist_min: x, obj_dist_max: y}}``.

    Raises:
      ConfigError: naming the source and the offending key.
    """
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"{source}: expected a non-empty mapping of level names, got {type(data).__name__}")
    levels: dict[str, TaskLevel] = {}
    for name, body in data.items():
        if not isinstance(name, str):
            raise ConfigError(f"{source}: level names must be strings, got {name!r}")
        if not isinstance(body, dict):
            raise ConfigError(f"{source}: key {name!r} must be a mapping, got {type(body).__name__}")
        unknown = sorted(set(body) - set(_KEYS), key=str)
        if unknown:
            raise ConfigError(f"{source}: unknown key {name}.{unknown[0]} (known: {', '.join(_KEYS)})")
        for key in _KEYS:
            if key not in body:
                raise ConfigError(f"{source}: missing key {name}.{key}")
        rng = body["goal_range"]
        if not isinstance(rng, list | tuple) or len(rng) != 2:
            raise ConfigError(f"{source}: key {name}.goal_range must be a list [low, high], got {rng!r}")
        goal_range = (
            _number(rng[0], f"{source}: key {name}.goal_range[0]"),
            _number(rng[1], f"{source}: key {name}.goal_range[1]"),
        )
        try:
            levels[name] = TaskLevel(
                name=name,
                goal_range=goal_range,
                obj_dist_min=_number(body["obj_dist_min"], f"{source}: key {name}.obj_dist_min"),
                obj_dist_max=_number(body["obj_dist_max"], f"{source}: key {name}.obj_dist_max"),
            )
        except ConfigError as err:
            raise ConfigError(f"{source}: {err}") from None
    return levels


def load_levels(path: str | os.PathLike | None = None) -> dict[str, TaskLevel]:
    """All levels of `path`, or of the packaged ``configs/levels.yaml`` when `path` is None."""
    if path is None:
        return dict(_packaged_levels())
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read the levels file ({err.strerror})") from None
    return _read(str(path), text)


@functools.cache
def _packaged_levels() -> dict[str, TaskLevel]:
    res = importlib.resources.files("longhot_mjx.configs").joinpath(LEVELS_FILE)
    return _read(f"longhot_mjx/configs/{LEVELS_FILE}", res.read_text(encoding="utf-8"))


def _read(source: str, text: str) -> dict[str, TaskLevel]:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{source}: not valid YAML ({err})") from None
    return parse_levels(data, source)


def level_names() -> tuple[str, ...]:
    """Names of the packaged levels, in file order."""
    return tuple(_packaged_levels())


def get_level(name: str) -> TaskLevel:
    """The packaged level called `name`; raises ConfigError for an unknown name."""
    levels = _packaged_levels()
    if name not in levels:
        raise ConfigError(f"unknown task level {name!r}; known: {', '.join(levels)}")
    return levels[name]
