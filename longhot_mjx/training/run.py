"""One training run in a folder: config files, logs, periodic checkpoints, resuming (host-only).

The run folder `out` holds:

  train_config.json, env_config.json   the full configs, written before training starts
  progress.csv, tensorboard/           per-update metrics (`RunLogger`)
  checkpoints/update_NNNNNNNN/         orbax checkpoints (`save_runner`), the last `keep` of them
  summary.json                         written at the end: final metrics, throughput, device, commit

`run_training` validates everything it can (config, env config, seeds, devices, the folder, and with
``resume=True`` the checkpoint it resumes from) before building the episode pool or compiling, and stops
cleanly (checkpoint first) after ``max_updates`` updates, after ``time_limit`` seconds, or on SIGTERM/SIGINT.

A run killed at any moment resumes with at most one checkpoint interval lost: checkpoints are written to
hidden temporary folders and renamed into place, old ones pruned by a rename first, so every
``update_NNNNNNNN`` folder is complete or absent. ``resume=True`` removes the temporaries a killed run left,
and if the newest checkpoint cannot be read (a damaged disk, a hand edit) it is set aside as
``update_NNNNNNNN.corrupt`` and the run resumes from the newest one that can, saying so.

Over several processes (`longhot_mjx.training.distributed`) every process runs this function on the same
arguments: the worlds are split over every device of every process, process 0 alone writes the folder, and
the processes agree on stopping (the first to hit its time limit or a signal stops them all).
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import signal
import threading
import time
from pathlib import Path

import jax

from longhot_mjx.config import config_from_dict, save_config_json, to_dict
from longhot_mjx.env.objectnav import ObjectNavEnv
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.errors import CheckpointError, ConfigError, LongHotError
from longhot_mjx.files import (
    check_output_folder,
    find_nonfinite,
    remove_stale_temporaries,
    remove_tree,
    write_json,
)
from longhot_mjx.training.distributed import any_process, barrier, is_primary
from longhot_mjx.training.ppo import make_train
from longhot_mjx.training.train_config import TrainConfig, build_env, load_task_config

CHECKPOINT_RE = re.compile(r"^update_(\d{8})$")
#: Temporaries of checkpoint writes by earlier versions (``.update_NNNNNNNN.XXXXXXXX.tmp``, ``.old``).
_LEGACY_TEMP_RE = re.compile(r"^\.update_\d{8}\.(.+\.tmp|old)$")
#: What a run folder holds; a fresh run refuses a non-empty --out with anything else in it.
RUN_ENTRIES = frozenset(
    {"train_config.json", "env_config.json", "progress.csv", "tensorboard", "checkpoints", "summary.json"}
)
#: Seeds are 32-bit (`jax.random.PRNGKey`, numpy); larger ones would alias smaller ones.
MAX_SEED = 2**32 - 1


def checkpoint_name(update: int) -> str:
    return f"update_{update:08d}"


def list_checkpoints(out: str | os.PathLike) -> list[tuple[int, Path]]:
    """Complete checkpoints of a run folder, oldest first, as (update, path)."""
    root = Path(out) / "checkpoints"
    if not root.is_dir():
        return []
    found = []
    for p in root.iterdir():
        m = CHECKPOINT_RE.match(p.name)
        if m and (p / "meta.json").is_file():
            found.append((int(m.group(1)), p))
    return sorted(found)


def latest_checkpoint(path: str | os.PathLike) -> Path:
    """The newest checkpoint of `path` if it is a run folder (it has ``checkpoints/``), else `path` itself
    (which `load_policy` then checks as a checkpoint folder)."""
    path = Path(path)
    if (path / "meta.json").exists() or not (path / "checkpoints").is_dir():
        return path
    found = list_checkpoints(path)
    if not found:
        raise CheckpointError(f"{path}: a run folder without any complete checkpoint")
    return found[-1][1]


def saved_train_config(out: str | os.PathLike) -> TrainConfig:
    """The `TrainConfig` a run folder was started with."""
    from longhot_mjx.files import read_json

    path = Path(out) / "train_config.json"
    if not path.is_file():
        raise ConfigError(f"{out}: no train_config.json; not a run folder")
    data = read_json(path, ConfigError, "train config", 2**22, "unreadable")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: unreadable (expected a JSON object, got {type(data).__name__})")
    return config_from_dict(TrainConfig, data, str(path))


def check_run_folder(out: Path, resume: bool) -> None:
    """Refuse, before any work, an --out that cannot hold this run: not writable, a file, an existing run
    without ``resume``, or a folder holding other things (a fresh run writes only into a new, empty or
    run folder, so it never mixes its files with others)."""
    check_output_folder(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a run folder")
    if resume or not out.is_dir():
        return
    if list_checkpoints(out) or (out / "progress.csv").exists():
        raise ConfigError(f"{out}: already holds a run; pass --resume to continue it or choose another --out")
    foreign = sorted(
        p.name for p in out.iterdir() if p.name not in RUN_ENTRIES and not p.name.startswith(".")
    )
    if foreign:
        raise ConfigError(
            f"--out {out} is not empty and not a run folder (it holds {foreign[0]!r}); choose a new folder"
        )


def remove_run_temporaries(out: Path) -> list[Path]:
    """Remove the temporaries a killed run left in its folder and its checkpoints (the caller resumes the
    run, so it owns them all); returns what it removed."""
    removed = remove_stale_temporaries(out)
    ckpts = out / "checkpoints"
    removed += remove_stale_temporaries(ckpts, every_process=True)
    if ckpts.is_dir():
        for p in ckpts.iterdir():
            if _LEGACY_TEMP_RE.match(p.name):
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p)
    return removed


def pick_resume_checkpoint(out: Path, agent: str, primary: bool = True) -> tuple[tuple | None, list[str]]:
    """The newest checkpoint of run folder `out` that loads (`load_train_state`), and notes for the log.

    A newer one that does not load is renamed ``update_NNNNNNNN.corrupt`` by the `primary` process (kept,
    no longer listed). None when the folder has no checkpoint; `CheckpointError` when none of them loads.
    """
    from longhot_mjx.training.checkpoint import load_train_state

    found = list_checkpoints(out)
    failed: list[tuple[Path, CheckpointError]] = []
    for _, path in reversed(found):
        try:
            loaded = load_train_state(path, agent)
        except CheckpointError as err:
            failed.append((path, err))
            continue
        notes = []
        for bad, err in failed:  # set aside only once a good one is found: a refusal changes nothing
            aside = bad.with_name(bad.name + ".corrupt")
            if primary and not aside.exists():
                os.replace(bad, aside)
                notes.append(f"{bad.name} cannot be read, set aside as {aside.name}: {err}")
            else:
                notes.append(f"{bad.name} cannot be read, skipped: {err}")
        return loaded, notes
    if failed:
        newest = failed[0][1]
        raise CheckpointError(f"{out}: none of its {len(found)} checkpoints can be read; newest: {newest}")
    return None, []


def _check_seeds(config: TrainConfig) -> None:
    for key in ("seed", "episode_seed"):
        value = getattr(config, key)
        if not 0 <= value <= MAX_SEED:
            raise ConfigError(f"key {key!r}: a seed must be in 0..{MAX_SEED}, got {value}")


def _json_safe(doc):
    """`doc` with NaN and infinite floats as None (a metric of an update without finished episodes)."""
    if isinstance(doc, float):
        return doc if find_nonfinite(doc) is None else None
    if isinstance(doc, dict):
        return {k: _json_safe(v) for k, v in doc.items()}
    if isinstance(doc, list | tuple):
        return [_json_safe(v) for v in doc]
    return doc


@dataclasses.dataclass
class _StopFlag:
    reason: str | None = None

    def __call__(self, signum, frame) -> None:  # noqa: ANN001 (signal handler signature)
        self.reason = signal.Signals(signum).name


def run_training(
    config: TrainConfig,
    out: str | os.PathLike,
    resume: bool = False,
    checkpoint_every: int = 50,
    keep: int = 3,
    log_every: int = 1,
    max_updates: int | None = None,
    time_limit: float | None = None,
    devices: int | None = None,
    tensorboard: bool = True,
    workers: int = 1,
    env: TransportEnv | ObjectNavEnv | None = None,
) -> dict:
    """Train `config` in the run folder `out` (see the module docstring); returns the summary dict.

    `env` (optional) is the training env already built, e.g. one pool shared by the runs of a sweep: its
    env config must be the one `config` asks for and its pool must hold `config.num_episodes` episodes
    (the caller built it from the same episode settings).
    """
    from longhot_mjx import provenance
    from longhot_mjx.training.checkpoint import resume_runner, save_runner
    from longhot_mjx.training.logger import RunLogger

    out = Path(out)
    if checkpoint_every <= 0 or keep <= 0:
        raise ConfigError("checkpoint_every and keep must be positive")
    _check_seeds(config)
    env_config = load_task_config(config)  # validates the env config and the agent's needs
    if env is not None:
        if env.config != env_config:
            raise ConfigError("the env passed to run_training has another env config than the train config's")
        if env.pool.size != config.num_episodes:
            raise ConfigError(
                f"the env passed to run_training holds {env.pool.size} episodes, the config "
                f"{config.num_episodes}"
            )
    all_devices = jax.local_devices()
    if devices is not None and not 1 <= devices <= len(all_devices):
        raise ConfigError(f"devices: asked for {devices}, this host has {len(all_devices)}")
    processes = jax.process_count()
    if processes > 1 and devices not in (None, len(all_devices)):
        raise ConfigError(f"devices: a run over {processes} processes uses every local device of each")
    use = jax.devices() if processes > 1 else all_devices[: devices or len(all_devices)]
    if config.num_envs % (len(use) * config.num_minibatches):
        raise ConfigError(
            f"num_envs ({config.num_envs}) must be a multiple of num_minibatches x devices "
            f"({config.num_minibatches} x {len(use)})"
        )
    check_run_folder(out, resume)
    notes: list[str] = []
    loaded = None
    if resume:
        if (out / "train_config.json").is_file() and saved_train_config(out) != config:
            a, b = to_dict(saved_train_config(out)), to_dict(config)
            keys = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
            raise ConfigError(f"{out}: the run was started with another config; differing keys: {keys}")
        removed = remove_run_temporaries(out) if is_primary() else []
        if removed:
            notes.append(f"removed {len(removed)} temporary file(s) or folder(s) left by a stopped run")
        barrier("longhot: run temporaries removed")
        try:
            loaded, picked = pick_resume_checkpoint(out, config.agent, is_primary())
        except LongHotError as err:
            raise CheckpointError(str(err)) from None
        notes += picked
        if loaded is not None:
            from longhot_mjx.training.checkpoint import check_same_config

            check_same_config(loaded[0], config)
        elif (out / "progress.csv").exists():
            notes.append("no checkpoint yet: the run starts again from update 0")

    barrier("longhot: run folder checked")  # every process has seen the folder before process 0 writes
    primary = is_primary()
    if primary:
        out.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(out)
        save_config_json(config, out / "train_config.json")
        save_config_json(env_config, out / "env_config.json")

    t_build = time.perf_counter()
    sets, set_note = None, None
    if config.episode_sets > 1:
        from longhot_mjx.training.episode_sets import EpisodeSets, set_index, set_range

        # The set of the update the run starts at (a resumed run continues on its checkpoint's set).
        current = set_index(config, int(loaded[0].step) if loaded is not None else 0)
        sets = EpisodeSets(config, workers=workers)
        if env is not None and current == 0:
            env = sets.env_from_pool(env.pool)
        else:
            env, _ = sets.env(current)
        first, last = set_range(config, current)
        set_note = f"episode set {current + 1} of {config.episode_sets}: episodes {first}..{last - 1}"
    elif env is None:
        env = build_env(config, workers=workers)
    trainer = make_train(config, env, devices=use)
    base_key = jax.random.PRNGKey(config.seed)
    if loaded is not None:
        info = loaded[0]
        runner = resume_runner(trainer, jax.random.fold_in(base_key, info.step), info.path, loaded)
        start = int(runner.update)
        del loaded
    else:
        runner, start = trainer.init(base_key), 0
    logger = (
        RunLogger(
            out,
            config.num_updates,
            resume_from=start if resume else None,
            steps_per_update=config.num_envs * config.num_steps,
            tensorboard=tensorboard,
            every=log_every,
        )
        if primary
        else _NoLogger()
    )
    for note in notes:
        logger.message(f"resume: {note}")
    where = f" in {processes} processes" if processes > 1 else ""
    logger.message(
        f"{config.agent}: {config.num_updates} updates of {config.num_envs} worlds x {config.num_steps} "
        f"steps on {len(use)} device(s){where} ({provenance.device()}); "
        + (f"resumed at update {start}" if start else "from scratch")
        + f"; pool and trainer built in {time.perf_counter() - t_build:.1f} s"
    )
    if set_note:
        logger.message(set_note)

    stop = _StopFlag()
    in_main = threading.current_thread() is threading.main_thread()
    old = {s: signal.signal(s, stop) for s in (signal.SIGTERM, signal.SIGINT)} if in_main else {}
    t0 = time.perf_counter()
    last_saved = start
    rates: list[float] = []
    metrics: dict[str, float] = {}
    stopped = None
    try:
        done_here = 0
        while int(runner.update) < config.num_updates:
            if sets is not None and set_index(config, int(runner.update)) != current:
                current = set_index(config, int(runner.update))
                env, waited = sets.env(current)
                trainer = trainer.with_env(env)
                runner = trainer.restart(runner)
                first, last = set_range(config, current)
                logger.message(
                    f"update {int(runner.update)}: episode set {current + 1} of {config.episode_sets} "
                    f"(episodes {first}..{last - 1}; waited {waited:.1f} s for it)"
                )
            t = time.perf_counter()
            runner, m = trainer.update(runner)
            metrics = {k: float(v) for k, v in jax.device_get(m).items()}
            dt = time.perf_counter() - t
            metrics["steps_per_second"] = config.num_envs * config.num_steps / dt
            metrics["wall_time"] = time.perf_counter() - t0
            if done_here > 0:
                rates.append(metrics["steps_per_second"])
            else:
                logger.message(f"first update (compile included): {dt:.1f} s")
            done_here += 1
            logger.log(metrics)
            update = int(runner.update)
            if time_limit is not None and time.perf_counter() - t0 >= time_limit:
                stopped = f"time limit {time_limit:g} s"
            if max_updates is not None and done_here >= max_updates:
                stopped = f"max_updates {max_updates}"
            stopped = stopped or stop.reason
            if any_process(stopped is not None):
                stopped = stopped or "another process stopped"
            if update % checkpoint_every == 0 or update == config.num_updates or stopped:
                if primary:
                    save_runner(out / "checkpoints" / checkpoint_name(update), runner, config, env_config)
                    for _, p in list_checkpoints(out)[:-keep]:
                        remove_tree(p)  # renamed away first: a kill never leaves half a checkpoint
                barrier(f"longhot: checkpoint {update} saved")
                last_saved = update
            if stopped:
                logger.message(f"stopped ({stopped}) after update {update}; checkpoint saved")
                break
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        logger.close()
        if sets is not None:
            sets.close()

    total = time.perf_counter() - t0
    summary = {
        "agent": config.agent,
        "updates": int(runner.update),
        "num_updates": config.num_updates,
        "env_steps": int(runner.update) * config.num_envs * config.num_steps,
        "finished": int(runner.update) >= config.num_updates,
        "stopped": stopped,
        "last_checkpoint": checkpoint_name(last_saved) if last_saved else None,
        "wall_time_s": total,
        # Median over the updates of this invocation after the first (which compiles).
        "steps_per_second": sorted(rates)[len(rates) // 2] if rates else None,
        "final_metrics": metrics,
        "devices": len(use),
        "processes": processes,
        "device": provenance.device(),
        "commit": provenance.commit(),
    }
    if primary:
        write_json(out / "summary.json", _json_safe(summary))
    barrier("longhot: run finished")
    return summary


class _NoLogger:
    """The logger of processes other than 0: their metrics are the same, process 0 writes them."""

    def log(self, metrics: dict[str, float]) -> None:
        pass

    def message(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass
