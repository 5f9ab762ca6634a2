"""Recurrent PPO for the flat agents: rollout, GAE and minibatch updates as one jitted step.

`make_train(config, env)` gives a `Trainer`:

  init(rng) -> RunnerState                      params, optimiser state, env batch, network carry, counters
  update(runner) -> (RunnerState, metrics)      jitted: a `num_steps` rollout over `num_envs` worlds
                                                (`lax.scan`), GAE, `update_epochs` x `num_minibatches`
                                                Adam steps on minibatches of whole worlds
  train(rng, num_updates=None, callback=None)   host loop over `update` (steps/s measured here); a later
                                                caller may checkpoint the `RunnerState` between updates
  train_scan(rng)                               every update inside one `lax.scan` (no host logging)

Per-update metrics (float32 scalars): ``episodes`` finished in the rollout, their mean ``episode_return``
and every entry of the env's ``info["episode_metrics"]`` (``success`` ... of docs/task.md §6 for
transport), the mean per step of each reward term (``reward/<term>``), the fraction of each action
(``action_frac/<id>``), ``env_steps`` so far, the loss terms, and, from `train`, ``steps_per_second``.
An env whose one step runs several transport steps (OracleMap-Waypoints' decisions, `env.waypoints`) says
how many in ``info["primitive_steps"]``; the update then also reports ``primitive_steps``, their number in
its rollout (and `train` ``primitive_steps_per_second``).

The network's carry is any pytree of per-world arrays (leading axis B): the flat agents' GRU state
(B, H), or ProjNeuralMap's GRU state and neural map; the network zeroes it where an episode starts, the
rollout keeps it between steps, and each minibatch starts from its worlds' carries at the rollout's start.
The learning rate and the clip range decay linearly to zero over ``total_env_steps`` when ``anneal_lr`` /
``anneal_clip`` are set (MultiON's linear decays).

Data parallelism: `make_train(config, env, devices)` lays the worlds (and everything per world: env state,
GRU carry, rollout) out along one mesh axis over `devices` (default: every local device) and replicates the
parameters; XLA inserts the gradient all-reduce. Minibatches are drawn so that no world's data leaves its
device: the worlds form groups of `num_minibatches` consecutive indices and each group sends one member,
chosen at random, to each minibatch. The draw and every other random number depend on the seed only, so
a run on several devices follows the same trajectory as on one (up to the order of floating-point sums).

Host code: `train`; the run's config and env (`TrainConfig`, `load_train_config`, `load_task_config`,
`build_env`) are `training.train_config`'s, imported here too. Jittable: `init`, `update`, `train_scan`.
The minibatches and their gradients are `training.minibatch`'s, the loss `training.losses`'.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.envs.base import Env, State
from flax import struct
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from longhot_mjx.agents.kinds import agent_kind
from longhot_mjx.agents.networks import make_network
from longhot_mjx.env.wrappers import make_batched_env
from longhot_mjx.errors import ConfigError
from longhot_mjx.training.losses import categorical_log_prob, gae
from longhot_mjx.training.minibatch import minibatch_grad_fn, select_minibatch, world_groups
from longhot_mjx.training.train_config import TrainConfig, build_env, load_task_config, load_train_config


@struct.dataclass
class RunnerState:
    """Everything a run carries from one update to the next (a pytree; B = num_envs).

    Attributes:
      params, opt_state: network parameters and the optax state.
      env_state: the batched brax `State` (B worlds).
      carry: the network's carry before ``env_state.obs``: a pytree of (B, ...) arrays (the flat agents'
        float32 (B, H) GRU state).
      resets: bool (B,) True where ``env_state.obs`` starts an episode.
      episode_return: float32 (B,) return so far of each world's current episode.
      rng: the run's PRNG key.
      update: int32 () updates done.
    """

    params: Any
    opt_state: Any
    env_state: State
    carry: Any
    resets: jnp.ndarray
    episode_return: jnp.ndarray
    rng: jax.Array
    update: jnp.ndarray


@struct.dataclass
class Transition:
    """One rollout step of B worlds (time axis added by the scan)."""

    obs: dict[str, jnp.ndarray]
    resets: jnp.ndarray
    action: jnp.ndarray
    log_prob: jnp.ndarray
    value: jnp.ndarray
    reward: jnp.ndarray
    done: jnp.ndarray
    episode_return: jnp.ndarray
    episode_metrics: dict[str, jnp.ndarray]
    #: The env's per-step reward terms (``reward/<term>`` of ``state.metrics``).
    reward_terms: dict[str, jnp.ndarray]
    #: int32 transport steps the env step ran (1 unless the env reports ``info["primitive_steps"]``).
    primitive_steps: jnp.ndarray


@dataclasses.dataclass(frozen=True)
class Trainer:
    """The functions of one run (see the module docstring)."""

    config: TrainConfig
    network: nn.Module
    env: Env
    init: Callable[[jax.Array], RunnerState]
    update: Callable[[RunnerState], tuple[RunnerState, dict[str, jnp.ndarray]]]
    train_scan: Callable[[jax.Array], tuple[RunnerState, dict[str, jnp.ndarray]]]
    #: The devices the worlds are split over and the layout of a `RunnerState` on them.
    devices: tuple[jax.Device, ...] = ()
    runner_sharding: Any = None
    #: The jitted update taking (batched env, runner) and that env on the devices (`update_memory`).
    update_program: Any = None
    env_arg: Any = None
    #: Every world of a runner starts a new episode (carry zeroed, parameters and optimiser kept): used
    #: when the episode pool changes (`with_env`); and the jitted programs taking the env first.
    restart: Callable[[RunnerState], RunnerState] | None = None
    init_program: Any = None
    restart_program: Any = None
    env_sharding: Any = None

    def with_env(self, env: Env) -> Trainer:
        """The same programs on another unbatched env of the same config and pool shapes (another episode
        set, `training.episode_sets`): no recompilation when its pytree structure and shapes match."""
        benv = make_batched_env(env, self.config.num_envs)
        placed = jax.device_put(benv, self.env_sharding)
        return dataclasses.replace(
            self,
            env=benv,
            env_arg=placed,
            init=functools.partial(self.init_program, placed),
            update=functools.partial(self.update_program, placed),
            restart=functools.partial(self.restart_program, placed),
        )

    def update_memory(self) -> dict[str, int]:
        """XLA's memory analysis of the compiled `update` in bytes: ``arguments``, ``outputs`` and
        ``temporaries`` (compiles without running; host)."""
        runner = jax.eval_shape(self.init, jax.random.PRNGKey(0))
        stats = self.update_program.lower(self.env_arg, runner).compile().memory_analysis()
        return {
            "arguments": int(stats.argument_size_in_bytes),
            "outputs": int(stats.output_size_in_bytes),
            "temporaries": int(stats.temp_size_in_bytes),
        }

    def train(
        self,
        rng: jax.Array,
        num_updates: int | None = None,
        callback: Callable[[int, dict[str, float]], None] | None = None,
        runner: RunnerState | None = None,
    ) -> tuple[RunnerState, list[dict[str, float]]]:
        """Host loop: `num_updates` (default: the run's) calls of `update`, from `runner` or `init(rng)`.

        ``steps_per_second`` is wall-clock per update (the first call's includes compilation).
        """
        runner = self.init(rng) if runner is None else runner
        n = self.config.num_updates if num_updates is None else num_updates
        history: list[dict[str, float]] = []
        for _ in range(n):
            t0 = time.perf_counter()
            runner, metrics = self.update(runner)
            metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
            seconds = time.perf_counter() - t0
            metrics["steps_per_second"] = self.config.num_envs * self.config.num_steps / seconds
            if "primitive_steps" in metrics:
                metrics["primitive_steps_per_second"] = metrics["primitive_steps"] / seconds
            history.append(metrics)
            if callback is not None:
                callback(int(metrics["update"]), metrics)
        return runner, history

    __call__ = train

    def place(self, runner: RunnerState) -> RunnerState:
        """`runner` laid out over the trainer's devices (e.g. one rebuilt from a checkpoint)."""
        return jax.device_put(runner, self.runner_sharding)


def make_optimizer(config: TrainConfig) -> optax.GradientTransformation:
    """Adam with gradient-norm clipping and (optionally) a linear learning-rate decay to zero."""
    steps = config.num_updates * config.update_epochs * config.num_minibatches
    lr = optax.linear_schedule(config.lr, 0.0, steps) if config.anneal_lr else config.lr
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(lr, eps=config.adam_eps))


def _check_devices(config: TrainConfig, devices: Sequence[jax.Device] | None) -> list[jax.Device]:
    devices = list(jax.local_devices() if devices is None else devices)
    if not devices:
        raise ConfigError("devices: at least one device is needed")
    n = len(devices)
    if config.num_envs % (n * config.num_minibatches):
        raise ConfigError(
            f"num_envs ({config.num_envs}) must be a multiple of num_minibatches x devices "
            f"({config.num_minibatches} x {n}) to split the worlds evenly over {n} device(s)"
        )
    return devices


def make_train(
    config: TrainConfig,
    env: Env,
    devices: Sequence[jax.Device] | None = None,
    network: nn.Module | None = None,
) -> Trainer:
    """A `Trainer` of `config.agent` on `env` (one unbatched world: `TransportEnv`; batched here), its
    worlds split over `devices` (default: all local devices; see the module docstring).

    `network`: a module to train instead of the agent's own (same calling convention and an
    ``initial_carry(batch)`` method), e.g. to test the carry handling."""
    agent_kind(config.agent).check_env(env.unwrapped.config)
    devices = _check_devices(config, devices)
    benv = make_batched_env(env, config.num_envs)
    net = make_network(config.agent, config.network) if network is None else network
    num_actions = agent_kind(config.agent).num_actions
    tx = make_optimizer(config)
    b, t, m = config.num_envs, config.num_steps, config.num_minibatches
    mesh = Mesh(np.array(devices), ("worlds",))
    replicated = NamedSharding(mesh, PartitionSpec())

    # Every jitted function takes the batched env as its first argument: its episode pool goes into the
    # programs as data (`env.base.PoolEnv`), not as constants.

    def init(benv: Env, rng: jax.Array) -> RunnerState:
        rng, k_params, k_env = jax.random.split(rng, 3)
        env_state = benv.reset(jax.random.split(k_env, b))
        params = net.init(
            k_params,
            net.initial_carry(b),
            jax.tree.map(lambda x: x[None], env_state.obs),
            jnp.ones((1, b), bool),
        )
        return RunnerState(
            params=params,
            opt_state=tx.init(params),
            env_state=env_state,
            carry=net.initial_carry(b),
            resets=jnp.ones((b,), bool),
            episode_return=jnp.zeros((b,), jnp.float32),
            rng=rng,
            update=jnp.zeros((), jnp.int32),
        )

    def restart(benv: Env, runner: RunnerState) -> RunnerState:
        rng, k_env = jax.random.split(runner.rng)
        return runner.replace(
            env_state=benv.reset(jax.random.split(k_env, b)),
            carry=net.initial_carry(b),
            resets=jnp.ones((b,), bool),
            episode_return=jnp.zeros((b,), jnp.float32),
            rng=rng,
        )

    def rollout_step(benv: Env, runner: RunnerState) -> tuple[RunnerState, Transition]:
        rng, key = jax.random.split(runner.rng)
        obs = runner.env_state.obs
        carry, logits, value = net.apply(
            runner.params, runner.carry, jax.tree.map(lambda x: x[None], obs), runner.resets[None]
        )
        action = jax.random.categorical(key, logits[0]).astype(jnp.int32)
        state = benv.step(runner.env_state, action)
        done = state.done.astype(bool)
        ep_return = runner.episode_return + state.reward
        tr = Transition(
            obs=obs,
            resets=runner.resets,
            action=action,
            log_prob=categorical_log_prob(logits[0], action),
            value=value[0],
            reward=state.reward,
            done=state.done,
            episode_return=ep_return,
            episode_metrics=dict(state.info["episode_metrics"]),
            reward_terms={k: v for k, v in state.metrics.items() if k.startswith("reward/")},
            primitive_steps=state.info.get("primitive_steps", jnp.ones_like(action)),
        )
        runner = runner.replace(
            env_state=state,
            carry=carry,
            resets=done,
            episode_return=jnp.where(done, 0.0, ep_return),
            rng=rng,
        )
        return runner, tr

    grad_fn = minibatch_grad_fn(
        net.apply,
        vf_coef=config.vf_coef,
        ent_coef=config.ent_coef,
        clip_value=config.clip_value,
        normalize_advantages=config.normalize_advantages,
        grad_microbatches=config.grad_microbatches,
    )

    def update(benv: Env, runner: RunnerState) -> tuple[RunnerState, dict[str, jnp.ndarray]]:
        carry0 = runner.carry
        runner, traj = jax.lax.scan(lambda r, _: rollout_step(benv, r), runner, None, t)
        _, _, last_value = net.apply(
            runner.params,
            runner.carry,
            jax.tree.map(lambda x: x[None], runner.env_state.obs),
            runner.resets[None],
        )
        adv, ret = gae(traj.reward, traj.value, traj.done, last_value[0], config.gamma, config.gae_lambda)
        frac = jnp.maximum(1.0 - runner.update.astype(jnp.float32) / config.num_updates, 0.0)
        clip_eps = config.clip_eps * frac if config.anneal_clip else config.clip_eps

        def epoch(state, key):
            params, opt_state = state
            members = world_groups(key, b, m)  # (B/M, M)

            def minibatch(state, j):
                params, opt_state = state
                sel = members[:, j]
                take = lambda x: select_minibatch(x, sel, axis=1)  # noqa: E731
                (loss, aux), grads = grad_fn(
                    params,
                    jax.tree.map(lambda x: select_minibatch(x, sel, axis=0), carry0),
                    jax.tree.map(take, traj),
                    take(adv),
                    take(ret),
                    clip_eps,
                )
                updates, opt_state = tx.update(grads, opt_state, params)
                params = optax.apply_updates(params, updates)
                aux = dict(aux, loss=loss, grad_norm=optax.tree.norm(grads))
                return (params, opt_state), aux

            return jax.lax.scan(
                minibatch, (params, opt_state), jnp.arange(m), unroll=config.unroll_minibatches
            )

        rng, key = jax.random.split(runner.rng)
        (params, opt_state), aux = jax.lax.scan(
            epoch,
            (runner.params, runner.opt_state),
            jax.random.split(key, config.update_epochs),
            unroll=config.unroll_minibatches,
        )
        runner = runner.replace(params=params, opt_state=opt_state, rng=rng, update=runner.update + 1)

        done = traj.done
        episodes = done.sum()
        denom = jnp.maximum(episodes, 1.0)
        metrics = {k: v.mean() for k, v in aux.items()}
        metrics["episodes"] = episodes
        metrics["episode_return"] = (traj.episode_return * done).sum() / denom
        for k, v in traj.episode_metrics.items():
            metrics[k] = (v * done).sum() / denom
        metrics["reward_per_step"] = traj.reward.mean()
        for k, v in traj.reward_terms.items():
            metrics[k] = v.mean()  # per step, e.g. reward/fpd
        for a in range(num_actions):
            metrics[f"action_frac/{a}"] = (traj.action == a).mean()
        metrics["env_steps"] = (runner.update * (b * t)).astype(jnp.float32)
        if "primitive_steps" in runner.env_state.info:
            metrics["primitive_steps"] = traj.primitive_steps.sum().astype(jnp.float32)
        metrics["update"] = runner.update.astype(jnp.float32)
        metrics["clip_eps"] = jnp.asarray(clip_eps, jnp.float32)
        return runner, metrics

    def layout(x: jax.ShapeDtypeStruct) -> NamedSharding:
        per_world = len(x.shape) >= 1 and x.shape[0] == b
        return NamedSharding(mesh, PartitionSpec("worlds")) if per_world else replicated

    abstract = jax.eval_shape(init, benv, jax.random.PRNGKey(0))
    runner_sharding = RunnerState(
        params=jax.tree.map(lambda _: replicated, abstract.params),
        opt_state=jax.tree.map(lambda _: replicated, abstract.opt_state),
        env_state=jax.tree.map(layout, abstract.env_state),
        carry=jax.tree.map(layout, abstract.carry),
        resets=layout(abstract.resets),
        episode_return=layout(abstract.episode_return),
        rng=replicated,
        update=replicated,
    )
    # The episode pool (hundreds of MB to GB of fields for 1,000 episodes) goes in as an argument rather
    # than as constants baked into the programs: XLA copies captured constants into every executable,
    # which slows compilation and doubles their device memory.
    placed = jax.device_put(benv, replicated)
    init_jit = jax.jit(init, in_shardings=(replicated, replicated), out_shardings=runner_sharding)
    update_jit = jax.jit(
        update,
        in_shardings=(replicated, runner_sharding),
        out_shardings=(runner_sharding, replicated),
    )
    restart_jit = jax.jit(restart, in_shardings=(replicated, runner_sharding), out_shardings=runner_sharding)

    def train_scan(rng: jax.Array) -> tuple[RunnerState, dict[str, jnp.ndarray]]:
        if config.episode_sets > 1:
            raise ConfigError("train_scan runs one episode pool; episode_sets > 1 needs the host loop")
        return jax.lax.scan(lambda r, _: update(placed, r), init(placed, rng), None, config.num_updates)

    return Trainer(
        config=config,
        network=net,
        env=benv,
        init=functools.partial(init_jit, placed),
        update=functools.partial(update_jit, placed),
        train_scan=train_scan,
        devices=tuple(devices),
        runner_sharding=runner_sharding,
        update_program=update_jit,
        env_arg=placed,
        restart=functools.partial(restart_jit, placed),
        init_program=init_jit,
        restart_program=restart_jit,
        env_sharding=replicated,
    )


def mean_return(history: list[dict[str, float]]) -> float:
    """Mean episode return over updates, weighted by the episodes each finished (NaN if none did)."""
    n = np.array([h["episodes"] for h in history])
    r = np.array([h["episode_return"] for h in history])
    return float((n * r).sum() / n.sum()) if n.sum() > 0 else float("nan")


__all__ = [
    "RunnerState",
    "TrainConfig",
    "Trainer",
    "Transition",
    "build_env",
    "load_task_config",
    "load_train_config",
    "make_optimizer",
    "make_train",
    "mean_return",
]
