"""The settings of one F_O training run (`training.supervised`) and their YAML loader.

`ClosenessTrainConfig` is the schema of ``configs/train/closeness.yaml``: the network and frame sampling,
the training and validation episodes, the optimiser, the evaluation frames and the renderer's object
layers; `load_closeness_train_config` reads it with dotted overrides (`config.load_config`: unknown keys
and bad values are one-line errors).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable
from typing import Literal

from longhot_mjx.agents.htp.closeness import ClosenessConfig
from longhot_mjx.config import load_config
from longhot_mjx.render import raycast
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.training.closeness_frames import SamplingConfig


@dataclasses.dataclass(frozen=True)
class ClosenessTrainConfig:
    """One F_O training run; YAML twin ``configs/train/closeness.yaml``."""

    network: ClosenessConfig = dataclasses.field(default_factory=ClosenessConfig)
    sampling: SamplingConfig = dataclasses.field(default_factory=SamplingConfig)
    #: Episodes: `sample_episodes(split, level, num_episodes, num_objects, episode_seed)`, and the same of
    #: `val_split` with `val_episodes` for evaluation (held-out scenes).
    split: str = "train"
    val_split: str = "val"
    level: str = "default"
    num_objects: int = 4
    num_episodes: int = 1000
    val_episodes: int = 200
    episode_seed: int = 0
    #: Processes for episode sampling and geodesic fields (results do not depend on it).
    workers: int = 1
    seed: int = 0
    batch_size: int = 256
    num_steps: int = 20000
    #: Steps per jitted call (one `lax.scan`); progress is printed between calls.
    steps_per_call: int = 200
    lr: float = 3e-4
    lr_schedule: Literal["constant", "cosine"] = "cosine"
    max_grad_norm: float = 1.0
    loss: Literal["bce", "mse"] = "bce"
    eval_frames: int = 8192
    eval_batch: int = 512
    #: Sampling of the evaluation frames: `sampling` with this near_fraction (None: the same).
    eval_near_fraction: float | None = None
    #: Non-wall objects the ray caster tests per column (`raycast.render`'s `layers`).
    render_layers: int = raycast.DEFAULT_LAYERS
    #: Stop training (then save and evaluate) after this many seconds, if set (short GPU spells).
    time_limit: float | None = None

    def __post_init__(self) -> None:
        for name in ("num_objects", "num_episodes", "val_episodes", "workers", "batch_size", "num_steps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("steps_per_call", "eval_frames", "eval_batch"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 1 <= self.num_objects <= objects.K_MAX:
            raise ValueError(f"num_objects must be in 1..{objects.K_MAX}, got {self.num_objects}")
        if self.lr <= 0 or self.max_grad_norm <= 0:
            raise ValueError("lr and max_grad_norm must be positive")
        if self.eval_near_fraction is not None and not 0 <= self.eval_near_fraction <= 1:
            raise ValueError(f"eval_near_fraction must be in [0, 1], got {self.eval_near_fraction}")
        if not 1 <= self.render_layers <= raycast.MAX_LAYERS:
            raise ValueError(f"render_layers must be in 1..{raycast.MAX_LAYERS}, got {self.render_layers}")

    @property
    def camera(self) -> CameraConfig:
        """The camera of the frames: the network's resolution and depth clip, the env's optics."""
        r = self.network.resolution
        return CameraConfig(height_px=r, width_px=r, max_depth=self.network.max_depth)

    @property
    def eval_sampling(self) -> SamplingConfig:
        """`sampling` with `eval_near_fraction` applied."""
        if self.eval_near_fraction is None:
            return self.sampling
        return dataclasses.replace(self.sampling, near_fraction=self.eval_near_fraction)


def load_closeness_train_config(
    path: str | os.PathLike | None = None, overrides: Iterable[str] = ()
) -> ClosenessTrainConfig:
    """A `ClosenessTrainConfig` from YAML (e.g. ``configs/train/closeness.yaml``) and dotted overrides."""
    return load_config(ClosenessTrainConfig, path, overrides)


__all__ = ["ClosenessTrainConfig", "load_closeness_train_config"]
