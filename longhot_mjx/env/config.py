"""Configuration of the transport environment (docs/task.md §3–5);
the YAML twin is ``configs/env/transport.yaml``."""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import os
from collections.abc import Iterable
from typing import Literal

#: Action ids (docs/task.md §3).
FORWARD, TURN_LEFT, TURN_RIGHT, PICKUP, DROP = 0, 1, 2, 3, 4
NUM_ACTIONS = 5
ACTION_NAMES = ("FORWARD", "TURN_LEFT", "TURN_RIGHT", "PICKUP", "DROP")


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Reward constants of the flat PPO agents (docs/task.md §5 defaults)."""

    success: float = 3.0
    pick: float = 1.0
    goal: float = 3.0
    collision: float = -0.01
    slack: float = -0.01
    #: r_fpd: a PICKUP or DROP that changes nothing (nothing pickable within R, a forbidden candidate, or
    #: empty hands). 0.0 leaves the term out.
    fpd: float = 0.0
    #: Scales of the two geodesic shaping terms (1.0 = metres of decrease).
    d2o: float = 1.0
    d2g: float = 1.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # every term, whatever its sign, is a finite number
            _check_number(f"reward.{f.name}", getattr(self, f.name), float)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The transport task: agent motion, rules, episode length, observations and rewards."""

    num_objects: int = 4
    max_steps: int = 2500
    forward_step: float = 0.25
    turn_degrees: float = 30.0
    pickup_radius: float = 1.5
    #: Most targets held at once without the container.
    hand_capacity: int = 2
    early_termination: bool = False
    #: Image size of the egocentric RGB-D (square).
    resolution: int = 64
    max_depth: float = 5.0
    #: "none", "occ" (OracleMap Occ) or "occ_obj" (OracleMap Occ+Obj): the top-down map observation.
    oracle_map: Literal["none", "occ", "occ_obj"] = "none"
    map_size: int = 64
    map_extent: float = 10.0
    #: "mjx" (mjx.kinematics + mjx.collision on the MJCF template, each world's boxes as data) or
    #: "analytic" (the same disc-box test written directly in JAX; equal results, ~1.1x faster on a GPU).
    collision: Literal["analytic", "mjx"] = "mjx"
    #: Render RGB-D inside the step (off for rule tests and the scripted agent's fast path).
    render: bool = True
    reward: RewardConfig = dataclasses.field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        for name, lo, hi in _INT_RANGES:
            _check_number(name, getattr(self, name), int, lo, hi)
        for name in _POSITIVE:
            _check_number(name, getattr(self, name), float, 0.0, None, open_low=True)
        _check_number("turn_degrees", self.turn_degrees, float, 0.0, 180.0, open_low=True)
        for name in ("early_termination", "render"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if self.oracle_map not in ("none", "occ", "occ_obj"):
            raise ValueError(f"oracle_map must be none, occ or occ_obj, got {self.oracle_map!r}")
        if self.collision not in ("analytic", "mjx"):
            raise ValueError(f"collision must be analytic or mjx, got {self.collision!r}")
        if not isinstance(self.reward, RewardConfig):
            raise ValueError(f"reward must be a RewardConfig, got {type(self.reward).__name__}")


#: (field, least, most) of the integer settings: K, the episode length (the step counter is int32), the
#: targets held without the container (0: none, only the container), and image and map sizes in cells.
_INT_RANGES = (
    ("num_objects", 1, 8),
    ("max_steps", 1, 10_000_000),
    ("hand_capacity", 0, 8),
    ("resolution", 1, 1024),
    ("map_size", 1, 1024),
)
#: Lengths that must be positive (and finite): metres.
_POSITIVE = ("forward_step", "pickup_radius", "max_depth", "map_extent")


def _check_number(
    name: str,
    value: object,
    kind: type,
    lo: float | None = None,
    hi: float | None = None,
    open_low: bool = False,
) -> None:
    """Raise ValueError naming `name` unless `value` is a finite `kind` (int: not bool) within [lo, hi]
    (lo excluded with `open_low`)."""
    ok_type = int if kind is int else (int, float)
    if isinstance(value, bool) or not isinstance(value, ok_type):
        raise ValueError(f"{name} must be {'an integer' if kind is int else 'a number'}, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    below = lo is not None and (value <= lo if open_low else value < lo)
    if below or (hi is not None and value > hi):
        low = "" if lo is None else (f"> {lo:g}" if open_low else f">= {lo:g}")
        high = "" if hi is None else f"<= {hi:g}"
        raise ValueError(f"{name} must be {' and '.join(x for x in (low, high) if x)}, got {value!r}")


CONFIG_FILE = "env/transport.yaml"


def load_env_config(path: str | os.PathLike | None = None, overrides: Iterable[str] = ()) -> EnvConfig:
    """`EnvConfig` from `path` (default: the packaged ``configs/env/transport.yaml``) and dotted overrides."""
    from longhot_mjx.config import load_config

    if path is not None:
        return load_config(EnvConfig, path, overrides)
    res = importlib.resources.files("longhot_mjx.configs").joinpath(CONFIG_FILE)
    with importlib.resources.as_file(res) as p:
        return load_config(EnvConfig, p, overrides)
