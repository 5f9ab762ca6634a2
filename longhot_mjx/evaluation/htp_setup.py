"""HTP evaluation setup: a method's checkpoints loaded and checked against the task, and its agent config.

Host-only. `make_setup` loads what HTP method `name` (the registry's ``htp`` family, `evaluation.registry`)
needs on the device: the F_O closeness network unless the method uses the oracle closeness, the
object-nav policy unless it uses the colour object-nav, HTP-CNN's F_E network, or HTP-GCN's F_E GCN with
the F_A encoder it carries (the step then encodes every frame); each must have been trained on the images
the evaluation renders. ``HTPSetup.scores`` makes each agent's exploration-score source. `htp_config_for`
is the default `HTPConfig` with the task's hand capacity and motion, and the overrides of ``longhot evaluate
--set htp.KEY=VALUE`` (the ablations' switches among them).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from typing import Any

from longhot_mjx.agents.htp.agent import HTPConfig
from longhot_mjx.agents.htp.astar import ControllerConfig
from longhot_mjx.config import override_config
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.errors import CheckpointError, ConfigError
from longhot_mjx.evaluation.htp_methods import HTPMethod
from longhot_mjx.evaluation.htp_step import StepSpec
from longhot_mjx.evaluation.registry import htp_method


@dataclasses.dataclass(frozen=True)
class HTPSetup:
    """What a method needs on the device (`spec`, `params`) and says about itself (`provenance`).

    ``scores``: a picklable factory of each agent's `weighting.ExplorationScores` source (None:
    NearestFrontier; `weighting.FrameExplorationScores` for HTP-CNN; `gcn_scores.GCNScoresFactory` for
    HTP-GCN).
    """

    method: HTPMethod
    spec: StepSpec
    params: dict[str, Any]
    provenance: dict[str, Any]
    scores: Callable[[], Any] | None = None


def make_setup(
    name: str,
    config: EnvConfig,
    checkpoint: str | None = None,
    closeness: str | None = None,
    greedy_nav: bool = False,
    exploration: str | None = None,
) -> HTPSetup:
    """Load the checkpoints of HTP method `name` and check them against the task `config`.

    Raises:
      ConfigError: an unknown method, or a checkpoint given that the method does not use.
      CheckpointError: a missing checkpoint, or one trained for other images.
    """
    method = htp_method(name)
    params: dict[str, Any] = {}
    prov: dict[str, Any] = {}
    closeness_config = None
    if method.needs_closeness:
        if closeness is None:
            raise CheckpointError(f"method {name!r} needs an F_O checkpoint folder (--closeness PATH)")
        from longhot_mjx.agents.htp.closeness import load_closeness

        loaded = load_closeness(closeness)
        _check_images(
            "F_O checkpoint " + str(closeness), loaded.config.resolution, loaded.config.max_depth, config
        )
        closeness_config = loaded.config
        params["closeness"] = loaded.params
        prov["closeness"] = {"checkpoint": str(closeness), "step": loaded.step}
    else:
        if closeness is not None:
            raise ConfigError(f"method {name!r} uses the oracle closeness and takes no --closeness")
        prov["closeness"] = "oracle (ground-truth labels of the current frame)"
    nav = None
    if method.needs_checkpoint:
        if checkpoint is None:
            raise CheckpointError(
                f"method {name!r} needs an object-nav checkpoint folder (--checkpoint PATH)"
            )
        from longhot_mjx.training.checkpoint import load_policy

        policy = load_policy(checkpoint, "objectnav")
        trained = policy.info.env_config
        _check_images(
            "object-nav checkpoint " + str(checkpoint), trained.resolution, trained.max_depth, config
        )
        nav = policy.network
        params["nav"] = policy.params
        prov["object_nav"] = {"checkpoint": str(checkpoint), "step": policy.info.step, "greedy": greedy_nav}
    else:
        if checkpoint is not None:
            raise ConfigError(f"method {name!r} uses the colour object-nav and takes no --checkpoint")
        prov["object_nav"] = "colour detection + A* (no checkpoint)"
    exploration_config = None
    autoencoder_config = None
    scores: Callable[[], Any] | None = None
    if method.exploration == "gcn":
        if exploration is None:
            raise CheckpointError(f"method {name!r} needs an HTP-GCN checkpoint folder (--exploration PATH)")
        from longhot_mjx.agents.htp.gcn_checkpoint import load_gcn
        from longhot_mjx.agents.htp.gcn_scores import GCNScoresFactory

        gcn = load_gcn(exploration)
        fa = gcn.autoencoder
        if fa.config.resolution != config.resolution:
            raise CheckpointError(
                f"the F_A of HTP-GCN checkpoint {exploration} was trained on {fa.config.resolution}x"
                f"{fa.config.resolution} images; the evaluation renders {config.resolution}x"
                f"{config.resolution} (set resolution to match)"
            )
        autoencoder_config = fa.config
        params["autoencoder"] = fa.params
        scores = GCNScoresFactory(gcn.config, gcn.params)
        prov["exploration"] = {
            "checkpoint": str(exploration),
            "model": "gcn",
            "step": gcn.step,
            "autoencoder_step": fa.step,
        }
    elif method.needs_exploration:
        if exploration is None:
            raise CheckpointError(f"method {name!r} needs an F_E checkpoint folder (--exploration PATH)")
        from longhot_mjx.agents.htp.exploration import load_exploration

        fe = load_exploration(exploration)
        _check_images("F_E checkpoint " + str(exploration), fe.config.resolution, fe.config.max_depth, config)
        exploration_config = fe.config
        params["exploration"] = fe.params
        prov["exploration"] = {"checkpoint": str(exploration), "step": fe.step}
        from longhot_mjx.agents.htp.weighting import FrameExplorationScores

        scores = FrameExplorationScores
    elif exploration is not None:
        raise ConfigError(f"method {name!r} explores by the nearest frontier and takes no --exploration")
    spec = StepSpec(
        env=config,
        closeness=closeness_config,
        nav=nav,
        greedy_nav=greedy_nav,
        detections=True,  # the colour object-nav, and the objects the planner treats as passable
        exploration=exploration_config,
        autoencoder=autoencoder_config,
    )
    return HTPSetup(method, spec, params, prov, scores)


def htp_config_for(config: EnvConfig, overrides: Iterable[str] = ()) -> HTPConfig:
    """The default `HTPConfig` with the task's hand capacity and motion, then `overrides` (``KEY=VALUE``
    strings of `HTPConfig` fields, dotted into its modules' configs; `ConfigError` names ``htp.KEY``)."""
    controller = ControllerConfig(
        forward_step=config.forward_step, turn_degrees=config.turn_degrees, mark_collisions=False
    )
    base = HTPConfig(
        hand_capacity=config.hand_capacity, forward_step=config.forward_step, controller=controller
    )
    return override_config(base, overrides, "htp.") if overrides else base


def _check_images(what: str, resolution: int, max_depth: float, config: EnvConfig) -> None:
    if resolution != config.resolution or abs(max_depth - config.max_depth) > 1e-9:
        raise CheckpointError(
            f"{what} was trained on {resolution}x{resolution} images with depth clipped at {max_depth} m; "
            f"the evaluation renders {config.resolution}x{config.resolution} at {config.max_depth} m "
            "(set resolution / max_depth to match)"
        )


__all__ = ["HTPSetup", "htp_config_for", "make_setup"]
