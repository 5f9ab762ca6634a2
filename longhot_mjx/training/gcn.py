"""Q-learning of HTP-GCN's exploration scores with the object-finding reward r^e (paper §3.2).

The paper: "r_t^e = I_success r^e_success + r^e_slack + sum_o I^o_found r^e_found ... the object [is] found if
the object is in the agent's field of view with distance less than maximum pre-defined distance". Here
(`GCNTrainConfig`, constants the paper does not give):

* found: the current frame's closeness of object o is above ``found_threshold`` (0) for the first time in
  the episode. Collection runs with the oracle closeness, the label ``max(1 - d / 5, 0)`` of an object
  visible in the frame, so "found" is "in view within 5 m"; every object the frame can show is one of the
  task's (its K targets, the container, the goal);
* r_found = +1 per newly found object, r_slack = -0.01 per step, r_success = +2 when all K + 2 task objects
  have been found (once per episode);
* a transition runs from one explore decision to the next of the same episode (`gcn_scores`' decisions:
  state = the padded graph, action = the chosen node-direction); its reward is the discounted sum of the
  per-step rewards between them, ``R = sum_k gamma^k r_{t+k}``, and its bootstrap discount ``gamma^tau``
  over the tau steps taken (a semi-MDP); it is terminal when the episode ended (or all objects were found)
  before another decision.

Learning (`make_update`, one jitted step): Huber TD loss on ``Q(s, a) - (R + gamma^tau max_a' Q_target(s',
a'))`` (the max over the next state's frontier-bearing node-directions; 0 if none or terminal), optax Adam
with gradient clipping, a target network copied every ``target_every`` updates. The replay buffer
(`ReplayBuffer`) holds padded graphs in float16 (states and next states). Behaviour: epsilon-greedy
(`gcn_scores.GraphExplorationScores`), epsilon decaying linearly over the collection rounds.

The simulator loop that plays the episodes is the HTP evaluation's (`evaluation.gcn_train`, which also has
the command); this module knows the rewards, the buffer and the update.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from longhot_mjx.agents.htp.gcn import GCNConfig, GraphState, raw_q_values
from longhot_mjx.agents.htp.interface import HTPObservation
from longhot_mjx.config import load_config


@dataclasses.dataclass(frozen=True)
class GCNTrainConfig:
    """One HTP-GCN Q-learning run; YAML twin ``configs/train/gcn.yaml`` (see the module docstring)."""

    network: GCNConfig = dataclasses.field(default_factory=GCNConfig)
    #: Collection episodes: `sample_episodes(split, level, episodes_per_round * rounds, num_objects, seed)`.
    split: str = "train"
    level: str = "default"
    num_objects: int = 4
    episode_seed: int = 0
    #: Rounds of (collect episodes_per_round episodes with the current network, then updates_per_round).
    rounds: int = 4
    episodes_per_round: int = 16
    #: Steps an episode may run during collection (shorter than the task's limit keeps collection cheap).
    max_episode_steps: int = 1500
    #: Worlds stepped together in collection.
    batch_size: int = 16
    updates_per_round: int = 200
    minibatch: int = 32
    replay_capacity: int = 20000
    gamma: float = 0.99
    lr: float = 1e-3
    max_grad_norm: float = 10.0
    huber_delta: float = 1.0
    target_every: int = 100
    epsilon_start: float = 0.5
    epsilon_end: float = 0.1
    r_found: float = 1.0
    r_slack: float = -0.01
    r_success: float = 2.0
    found_threshold: float = 0.0
    #: The F_A checkpoint whose latents the GCN reads (shipped with the GCN checkpoint).
    autoencoder: str = "checkpoints/autoencoder_cpu"
    param_dtype: str = "float16"
    seed: int = 0
    workers: int = 1
    #: Collection's agent processes (0: the agents in the training process) and device groups
    #: (`evaluation.htp.evaluate_htp_pool`'s `processes` and `groups`); the transitions do not depend on them.
    processes: int = 0
    groups: int = 1

    def __post_init__(self) -> None:
        for name in (
            "rounds",
            "episodes_per_round",
            "max_episode_steps",
            "batch_size",
            "minibatch",
            "replay_capacity",
            "target_every",
            "workers",
            "groups",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("updates_per_round", "processes"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        for name in ("epsilon_start", "epsilon_end"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.lr <= 0 or self.max_grad_norm <= 0 or self.huber_delta <= 0:
            raise ValueError("lr, max_grad_norm and huber_delta must be positive")

    def epsilon(self, round_index: int) -> float:
        """Behaviour epsilon of collection round `round_index` (linear from start to end)."""
        if self.rounds == 1:
            return self.epsilon_start
        f = round_index / (self.rounds - 1)
        return float(self.epsilon_start + f * (self.epsilon_end - self.epsilon_start))


def load_gcn_train_config(
    path: str | os.PathLike | None = None, overrides: Iterable[str] = ()
) -> GCNTrainConfig:
    """A `GCNTrainConfig` from YAML (``configs/train/gcn.yaml``) and dotted overrides."""
    return load_config(GCNTrainConfig, path, overrides)


# -- transitions (host) -------------------------------------------------------------------------------


@dataclasses.dataclass
class Transition:
    """One decision to the next: state, action (flat m * D + theta), discounted reward, gamma^tau, next
    state (None: terminal)."""

    state: GraphState
    action: int
    reward: float
    discount: float
    next_state: GraphState | None


class EpisodeLog:
    """The r^e rewards and transitions of one world's episodes (a `gcn_scores.DecisionLog`).

    `transitions` collects finished transitions; `reset` (a new episode) and `finish` (collection over)
    close the pending one as terminal. Counters: ``steps``, ``decisions``, ``found`` (objects), ``episodes``.
    """

    def __init__(self, config: GCNTrainConfig):
        self.config = config
        self.transitions: list[Transition] = []
        self.steps = self.decisions = self.found = self.episodes = self.successes = 0
        self._pending: tuple[GraphState, int] | None = None
        self._seen: np.ndarray | None = None
        self._done = False
        self._reward = 0.0
        self._tau = 0

    def reset(self) -> None:
        self._close(None)
        self._seen = None
        self._done = False

    def finish(self) -> None:
        """End of collection: the last episode's pending decision ends there."""
        self._close(None)

    def step_reward(self, obs: HTPObservation) -> float:
        """r^e of this step (and marks what it found)."""
        cfg = self.config
        close = np.asarray(obs.closeness, np.float64).reshape(-1) > cfg.found_threshold
        if self._seen is None:
            self._seen = np.zeros_like(close)
            self.episodes += 1
        new = close & ~self._seen
        self._seen |= close
        r = cfg.r_slack + cfg.r_found * int(new.sum())
        self.found += int(new.sum())
        wanted = len(np.asarray(obs.goal_state).reshape(-1)) + 2
        if not self._done and int(self._seen.sum()) >= wanted:
            self._done = True
            self.successes += 1
            r += cfg.r_success
        return r

    def step(self, obs: HTPObservation) -> None:
        self.steps += 1
        done_before = self._done
        r = self.step_reward(obs)
        if self._pending is not None and not done_before:
            self._reward += self.config.gamma**self._tau * r
            self._tau += 1
            if self._done:
                self._close(None)

    def decision(self, state: GraphState, action: int) -> None:
        if self._done:
            return
        self.decisions += 1
        self._close(state)
        self._pending = (state, int(action))

    def _close(self, next_state: GraphState | None) -> None:
        if self._pending is not None:
            state, action = self._pending
            disc = self.config.gamma**self._tau
            self.transitions.append(Transition(state, action, self._reward, disc, next_state))
        self._pending = None
        self._reward = 0.0
        self._tau = 0


class ReplayBuffer:
    """A ring buffer of transitions with padded graphs in float16 / bool (host NumPy)."""

    def __init__(self, config: GCNConfig, capacity: int):
        m, d, f = config.max_nodes, config.num_directions, config.in_features
        self.capacity = int(capacity)
        self.size = self._next = 0
        c = self.capacity

        def states() -> dict[str, np.ndarray]:
            return {
                "features": np.zeros((c, m, d, f), np.float16),
                "adjacency": np.zeros((c, m, m), bool),
                "node_mask": np.zeros((c, m), bool),
                "action_mask": np.zeros((c, m, d), bool),
            }

        self.s, self.s2 = states(), states()
        self.action = np.zeros(c, np.int32)
        self.reward = np.zeros(c, np.float32)
        self.discount = np.zeros(c, np.float32)
        self.terminal = np.zeros(c, bool)

    def add(self, t: Transition) -> None:
        i = self._next
        for name, buf in self.s.items():
            buf[i] = getattr(t.state, name)
        for name, buf in self.s2.items():
            buf[i] = 0 if t.next_state is None else getattr(t.next_state, name)
        self.action[i], self.reward[i], self.discount[i] = t.action, t.reward, t.discount
        self.terminal[i] = t.next_state is None
        self._next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, n: int) -> dict[str, Any]:
        """A minibatch of `n` transitions drawn uniformly (with replacement) as a dict of arrays."""
        if self.size == 0:
            raise ValueError("the replay buffer is empty")
        idx = rng.integers(0, self.size, n)
        return self.take(idx)

    def take(self, idx: np.ndarray) -> dict[str, Any]:
        """The transitions at `idx` (the `make_update` batch)."""
        state = GraphState(**{k: v[idx] for k, v in self.s.items()})
        nxt = GraphState(**{k: v[idx] for k, v in self.s2.items()})
        return {
            "state": state,
            "next_state": nxt,
            "action": self.action[idx],
            "reward": self.reward[idx],
            "discount": self.discount[idx] * ~self.terminal[idx],
        }


# -- the update (jitted) -------------------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class QState:
    """Online and target parameters, the optimiser state and the update count."""

    params: Any
    target: Any
    opt_state: Any
    step: Any


def td_loss(params: Any, target: Any, batch: dict[str, Any], config: GCNConfig, delta: float):
    """(mean Huber TD loss, mean Q(s, a)) of a batch (jittable; see the module docstring)."""
    q = raw_q_values(params, batch["state"], config)  # (B, M, D)
    b = q.shape[0]
    q_sa = q.reshape(b, -1)[jnp.arange(b), batch["action"]]
    q2 = raw_q_values(target, batch["next_state"], config).reshape(b, -1)
    mask2 = batch["next_state"].action_mask.reshape(b, -1)
    best = jnp.max(jnp.where(mask2, q2, -jnp.inf), axis=-1)
    best = jnp.where(jnp.any(mask2, axis=-1), best, 0.0)
    y = batch["reward"] + batch["discount"] * jax.lax.stop_gradient(best)
    loss = optax.huber_loss(q_sa, y, delta=delta).mean()
    return loss, q_sa.mean()


def make_optimizer(config: GCNTrainConfig) -> optax.GradientTransformation:
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(config.lr))


def init_qstate(params: Any, config: GCNTrainConfig) -> QState:
    return QState(params, params, make_optimizer(config).init(params), jnp.zeros((), jnp.int32))


def make_update(config: GCNTrainConfig):
    """``(QState, batch) -> (QState, {"loss", "q"})``: one jitted Q-learning step (target copied every
    ``target_every`` steps)."""
    opt = make_optimizer(config)
    net = config.network

    @jax.jit
    def update(state: QState, batch: dict[str, Any]):
        (loss, q), grads = jax.value_and_grad(td_loss, has_aux=True)(
            state.params, state.target, batch, net, config.huber_delta
        )
        updates, opt_state = opt.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        step = state.step + 1
        copy = step % config.target_every == 0
        target = jax.tree.map(lambda p, t: jnp.where(copy, p, t), params, state.target)
        return QState(params, target, opt_state, step), {"loss": loss, "q": q}

    return update


__all__ = [
    "EpisodeLog",
    "GCNTrainConfig",
    "QState",
    "ReplayBuffer",
    "Transition",
    "init_qstate",
    "load_gcn_train_config",
    "make_optimizer",
    "make_update",
    "td_loss",
]
