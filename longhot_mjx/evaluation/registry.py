"""The registry of evaluation methods: every name `longhot evaluate --method` accepts, in one table.

A `Method` says its family (how it runs: a batched policy inside jit, HTP's host loop, or the object-nav
policy on its own task), which learned parts it needs (an agent checkpoint, an F_O checkpoint) and where its
shipped ones are, which optional flags it accepts, and how its policy is built. The command line takes its
choices, its per-flag checks and the names it writes to metrics.json from here, so adding a method is one
module (its policy or agent) and one `register_method` call:

    register_method(Method(
        "my-agent", "flat", "my trained agent", agent_kind="my_agent", default_checkpoint="my_agent",
        build=_flat("my_agent"),
    ))

This module imports nothing heavy (the parser reads it); `build` imports the method's stack when called.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

from longhot_mjx.errors import ConfigError

Family = Literal["flat", "htp", "objectnav"]
#: The tasks whose episodes a method runs on.
TASKS = ("transport", "multion")

#: The optional flags of `longhot evaluate` that only some methods accept, by family.
FAMILY_FLAGS: dict[str, frozenset[str]] = {
    "flat": frozenset({"--early-termination", "--env-config", "--set", "--range", "--video"}),
    "htp": frozenset(
        {"--early-termination", "--env-config", "--set", "--range", "--video", "--processes", "--groups"}
    ),
    "objectnav": frozenset(),
}


@dataclasses.dataclass(frozen=True)
class Method:
    """One evaluation method (see the module docstring).

    Attributes:
      name: the CLI name, also written to metrics.json (``method``).
      family: ``flat`` (a batched policy stepped in jit with the env), ``htp`` (HTP's host loop around the
        batched env) or ``objectnav`` (HTP's object-nav policy on its own task).
      description: one line for ``--help`` and the README.
      agent_kind: the `agents.kinds` kind of its ``--checkpoint`` (None: it takes none).
      needs_closeness: it reads an F_O checkpoint (``--closeness``).
      needs_exploration: it reads an F_E checkpoint (``--exploration``: HTP-CNN's CNN, or HTP-GCN's GCN
        with its F_A).
      default_checkpoint, default_closeness, default_exploration: the shipped checkpoints it uses when the
        flag is not given, as folder names under the repository's ``checkpoints/``.
      build: a function returning the family's object: for ``flat`` a policy factory
        ``(pool, env_config, checkpoint) -> evaluation.methods.Policy``; for ``htp`` its
        `evaluation.htp_methods.HTPMethod`; unused for ``objectnav``.
      task: the task its episodes come from: ``transport`` (Long-HOT) or ``multion`` (m-ON, whose
        episodes, pools and evaluation are `scenes.multion_episodes`, `env.multion_pool` and
        `evaluation.multion`).
    """

    name: str
    family: Family
    description: str
    agent_kind: str | None = None
    needs_closeness: bool = False
    needs_exploration: bool = False
    default_checkpoint: str | None = None
    default_closeness: str | None = None
    default_exploration: str | None = None
    build: Callable[[], Any] | None = None
    task: Literal["transport", "multion"] = "transport"

    def __post_init__(self) -> None:
        if self.family not in FAMILY_FLAGS:
            raise ValueError(f"method {self.name!r}: family must be one of {', '.join(FAMILY_FLAGS)}")
        if self.task not in TASKS:
            raise ValueError(f"method {self.name!r}: task must be one of {', '.join(TASKS)}")

    @property
    def needs_checkpoint(self) -> bool:
        return self.agent_kind is not None

    @property
    def flags(self) -> frozenset[str]:
        """The optional flags this method accepts."""
        own = {"--checkpoint"} if self.needs_checkpoint else set()
        if self.needs_closeness:
            own.add("--closeness")
        if self.needs_exploration:
            own.add("--exploration")
        return FAMILY_FLAGS[self.family] | own


METHODS: dict[str, Method] = {}


def register_method(method: Method) -> Method:
    """Add `method` to the registry (its name must be new)."""
    if method.name in METHODS:
        raise ValueError(f"method {method.name!r} is registered already")
    METHODS[method.name] = method
    return method


def get_method(name: str) -> Method:
    """The registered method `name`; `ConfigError` naming the known ones otherwise."""
    try:
        return METHODS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown method {name!r}; known: {', '.join(sorted(METHODS))}") from None


def check_flags(method: Method, given: dict[str, bool]) -> None:
    """Raise `ConfigError` naming every flag in `given` (flag -> it was passed) that `method` refuses."""
    refused = sorted(flag for flag, on in given.items() if on and flag not in method.flags)
    if refused:
        what = {"flat": "a batched policy", "htp": "an HTP variant", "objectnav": "the object-nav task"}
        raise ConfigError(
            f"method {method.name!r} ({what[method.family]}) does not take {', '.join(refused)}"
        )


def shipped_checkpoint(folder: str) -> Path:
    """The repository's shipped checkpoint ``checkpoints/<folder>`` (beside the package in a checkout),
    relative to the working directory when it lies below it (as metrics.json then records it)."""
    import os

    import longhot_mjx

    path = Path(longhot_mjx.__file__).resolve().parent.parent / "checkpoints" / folder
    if not path.is_dir():
        raise ConfigError(
            f"the shipped checkpoint checkpoints/{folder} is not here (it comes with a checkout of the "
            "repository); pass the folder explicitly"
        )
    cwd = Path.cwd().resolve()
    return Path(os.path.relpath(path, cwd)) if path.is_relative_to(cwd) else path


def resolve_checkpoints(method: Method, checkpoint: str | None, closeness: str | None) -> tuple:
    """(checkpoint, closeness) paths for `method`: the flags if given, else its shipped defaults."""
    if method.needs_checkpoint and checkpoint is None:
        if method.default_checkpoint is None:
            raise ConfigError(f"method {method.name!r} needs a checkpoint folder (--checkpoint PATH)")
        checkpoint = str(shipped_checkpoint(method.default_checkpoint))
    if method.needs_closeness and closeness is None:
        if method.default_closeness is None:
            raise ConfigError(f"method {method.name!r} needs an F_O checkpoint (--closeness PATH)")
        closeness = str(shipped_checkpoint(method.default_closeness))
    return checkpoint, closeness


def resolve_exploration(method: Method, exploration: str | None) -> str | None:
    """The F_E checkpoint of `method`: the flag if given, else its shipped default (None: it takes none)."""
    if not method.needs_exploration:
        return None
    if exploration is None:
        if method.default_exploration is None:
            raise ConfigError(f"method {method.name!r} needs an F_E checkpoint (--exploration PATH)")
        exploration = str(shipped_checkpoint(method.default_exploration))
    return exploration


def make_policy(name: str, pool: Any, config: Any, checkpoint: str | None = None) -> Any:
    """The `evaluation.methods.Policy` of the registered flat method `name` for episodes `pool` (an
    `env.pool.EpisodePool`) and env config `config`, loading `checkpoint` if it is a learned one."""
    method = get_method(name)
    if method.family != "flat":
        raise ConfigError(f"method {name!r} is not a batched policy (family {method.family!r})")
    return method.build()(pool, config, checkpoint)


def htp_method(name: str) -> Any:
    """The `evaluation.htp_methods.HTPMethod` of the registered HTP variant `name` (`ConfigError` for
    anything else)."""
    method = get_method(name)
    if method.family != "htp":
        raise ConfigError(f"method {name!r} is not an HTP variant")
    return method.build()


def htp_method_names() -> list[str]:
    """The registered HTP variants' names, sorted."""
    return sorted(name for name, m in METHODS.items() if m.family == "htp")


def _flat(kind: str) -> Callable[[], Any]:
    def build() -> Any:
        from longhot_mjx.evaluation.methods import checkpoint_policy

        return checkpoint_policy(kind)

    return build


def _scripted() -> Any:
    from longhot_mjx.evaluation.methods import scripted_policy

    return scripted_policy


def _multion_scripted() -> Any:
    from longhot_mjx.evaluation.multion_scripted import multion_scripted_policy

    return multion_scripted_policy


def _htp(
    name: str, oracle_closeness: bool, colour_nav: bool, exploration: str = "nearest_frontier"
) -> Callable[[], Any]:
    def build() -> Any:
        from longhot_mjx.evaluation.htp_methods import HTPMethod

        return HTPMethod(
            name, oracle_closeness=oracle_closeness, colour_nav=colour_nav, exploration=exploration
        )

    return build


register_method(
    Method(
        "scripted",
        "flat",
        "the privileged ground-truth agent (object positions, geodesic fields)",
        build=lambda: _scripted(),
    )
)
for _kind, _folder, _what in (
    ("nomap", "nomap", "NoMap: recurrent PPO on RGB-D, O_h and O_g"),
    ("oraclemap_occ", "oraclemap_occ", "OracleMap (Occ): NoMap plus the ground-truth occupancy map"),
    ("oraclemap_occ_obj", "oraclemap_occ_obj", "OracleMap (Occ+Obj): plus the objects on the map"),
):
    register_method(
        Method(
            _kind.replace("_", "-"),
            "flat",
            _what,
            agent_kind=_kind,
            default_checkpoint=_folder,
            build=_flat(_kind),
        )
    )


def _waypoints() -> Any:
    from longhot_mjx.evaluation.waypoints_policy import waypoints_policy

    return waypoints_policy


def _scripted_waypoints() -> Any:
    from longhot_mjx.evaluation.waypoints_policy import scripted_waypoints_policy

    return scripted_waypoints_policy


register_method(
    Method(
        "scripted-waypoints",
        "flat",
        "the privileged scripted agent through OracleMap-Waypoints' decisions (bins x {Pickup, Drop}), "
        "planner and follower: what the decision interface allows",
        build=lambda: _scripted_waypoints(),
    )
)
# OracleMap-Waypoints has no shipped checkpoint yet: it needs --checkpoint.
register_method(
    Method(
        "oraclemap-waypoints",
        "flat",
        "OracleMap-Waypoints: a waypoint bin x {Pickup, Drop} every t_k steps from the Occ+Obj map, "
        "reached by a distance-field path follower",
        agent_kind="oraclemap_waypoints",
        build=_waypoints,
    )
)
register_method(
    Method(
        "projneuralmap",
        "flat",
        "ProjNeuralMap: NoMap plus MultiON's top-down map of projected image features",
        agent_kind="projneuralmap",
        default_checkpoint="projneuralmap",
        build=_flat("projneuralmap"),
    )
)
for _suffix, _oracle, _colour, _what in (
    ("", False, False, "HTP-NearestFrontier: F_O closeness and the PPO object-nav policy"),
    ("-oracle-closeness", True, False, "HTP-NearestFrontier with F_O's ground-truth labels (privileged)"),
    ("-colour-nav", False, True, "HTP-NearestFrontier with A* to the target located by colour"),
    ("-oracle-closeness-colour-nav", True, True, "both of the above (privileged)"),
):
    register_method(
        Method(
            f"htp-nearest-frontier{_suffix}",
            "htp",
            _what,
            agent_kind=None if _colour else "objectnav",
            needs_closeness=not _oracle,
            default_checkpoint=None if _colour else "objectnav",
            default_closeness=None if _oracle else "closeness_cpu",
            build=_htp(f"htp-nearest-frontier{_suffix}", _oracle, _colour),
        )
    )


def _weighted_htp(
    name: str, what: str, oracle: bool, colour: bool, variant: str, default_fe: str, task: str = "transport"
) -> Method:
    """An HTP method with weighted frontier exploration (HTP-CNN or HTP-GCN, `variant`) on `task`."""
    return Method(
        name,
        "htp",
        what,
        agent_kind=None if colour else "objectnav",
        needs_closeness=not oracle,
        needs_exploration=True,
        default_checkpoint=None if colour else "objectnav",
        default_closeness=None if oracle else "closeness_cpu",
        default_exploration=default_fe,
        build=_htp(name, oracle, colour, variant),
        task=task,
    )


# HTP with weighted frontier exploration: F_E as the CNN of the current view, or as the GCN's Q-values over
# the graph of F_A latents (docs/task.md §7.5); each with the learned parts, or the oracle and colour ones.
for _variant, _name, _fe, _default_fe in (
    ("cnn", "HTP-CNN", "F_E (CNN)", "exploration_cpu"),
    ("gcn", "HTP-GCN", "F_E (GCN Q-values over the graph of F_A latents)", "gcn_cpu"),
):
    for _suffix, _oracle, _colour, _what in (
        ("", False, False, f"{_name}: weighted frontier exploration by {_fe}, F_O and the PPO object-nav"),
        (
            "-oracle-closeness-colour-nav",
            True,
            True,
            f"{_name} with F_O's ground-truth labels and colour object-nav",
        ),
    ):
        register_method(
            _weighted_htp(f"htp-{_variant}{_suffix}", _what, _oracle, _colour, _variant, _default_fe)
        )
# MultiON m-ON (docs/task.md §9): the same families on the MultiON task (`evaluation.multion`).
register_method(
    Method(
        "scripted-multion",
        "flat",
        "m-ON: the privileged ground-truth agent (target positions, geodesic fields)",
        build=lambda: _multion_scripted(),
        task="multion",
    )
)
for _kind, _what in (
    ("nomap_multion", "m-ON NoMap: recurrent PPO on RGB-D and the current target's one-hot"),
    ("oraclemap_occ_multion", "m-ON OracleMap (Occ): NoMap plus the ground-truth occupancy map"),
    ("oraclemap_occ_obj_multion", "m-ON OracleMap (Occ+Obj): plus the targets on the map"),
    ("projneuralmap_multion", "m-ON ProjNeuralMap: NoMap plus MultiON's map of projected image features"),
):
    register_method(
        Method(
            _kind.replace("_", "-"),
            "flat",
            _what,
            agent_kind=_kind,
            build=_flat(_kind),
            task="multion",
        )
    )
for _suffix, _oracle, _colour, _what in (
    ("", False, False, "m-ON HTP-NearestFrontier: F_O closeness and the PPO object-nav policy"),
    (
        "-oracle-closeness",
        True,
        False,
        "m-ON HTP-NearestFrontier with F_O's ground-truth labels (privileged)",
    ),
    ("-colour-nav", False, True, "m-ON HTP-NearestFrontier with A* to the target located by colour"),
    ("-oracle-closeness-colour-nav", True, True, "m-ON HTP with both of the above (privileged)"),
):
    register_method(
        Method(
            f"htp-nearest-frontier{_suffix}-multion",
            "htp",
            _what,
            agent_kind=None if _colour else "objectnav",
            needs_closeness=not _oracle,
            default_checkpoint=None if _colour else "objectnav",
            default_closeness=None if _oracle else "closeness_cpu",
            build=_htp(f"htp-nearest-frontier{_suffix}-multion", _oracle, _colour),
            task="multion",
        )
    )
for _variant, _name, _default_fe in (("cnn", "HTP-CNN", "exploration_cpu"), ("gcn", "HTP-GCN", "gcn_cpu")):
    for _suffix, _oracle, _colour, _what in (
        ("", False, False, f"m-ON {_name}: weighted frontier exploration by F_E, F_O and the PPO object-nav"),
        (
            "-oracle-closeness-colour-nav",
            True,
            True,
            f"m-ON {_name} with F_O's ground-truth labels and colour object-nav (privileged)",
        ),
    ):
        register_method(
            _weighted_htp(
                f"htp-{_variant}{_suffix}-multion", _what, _oracle, _colour, _variant, _default_fe, "multion"
            )
        )
register_method(
    Method(
        "objectnav",
        "objectnav",
        "HTP's object-nav policy on its own task, one navigation per object of each episode",
        agent_kind="objectnav",
        default_checkpoint="objectnav",
    )
)

__all__ = [
    "FAMILY_FLAGS",
    "METHODS",
    "Method",
    "TASKS",
    "check_flags",
    "get_method",
    "htp_method",
    "htp_method_names",
    "make_policy",
    "register_method",
    "resolve_checkpoints",
    "resolve_exploration",
    "shipped_checkpoint",
]
