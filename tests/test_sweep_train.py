"""bench/sweep_train.py's sweep files and pool sharing, and bench/bench_train.py's minibatch sizes
(configs only: nothing is sampled or trained)."""

import importlib.util
import sys
from pathlib import Path

import pytest

from longhot_mjx.errors import ConfigError
from longhot_mjx.training.ppo import load_train_config

ROOT = Path(__file__).resolve().parents[1]


def _sweep():
    path = ROOT / "bench" / "sweep_train.py"
    spec = importlib.util.spec_from_file_location("bench_sweep_train", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_transport_tasks_share_a_pool_and_multion_and_other_episodes_do_not():
    sweep = _sweep()
    train = ROOT / "configs" / "train"
    key = {
        n: sweep.pool_key(load_train_config(train / f"{n}.yaml"))
        for n in ("nomap", "objectnav", "oraclemap_waypoints", "projneuralmap", "nomap_multion")
    }
    # NoMap, object-nav (its 4 objects), Waypoints and ProjNeuralMap sample the same transport episodes.
    assert key["nomap"] == key["objectnav"] == key["oraclemap_waypoints"] == key["projneuralmap"]
    assert key["nomap_multion"] != key["nomap"]
    other = sweep.pool_key(load_train_config(train / "nomap.yaml", ["episode_seed=1"]))
    fewer = sweep.pool_key(load_train_config(train / "objectnav.yaml", ["objectnav_num_objects=3"]))
    assert other != key["nomap"] and fewer != key["objectnav"]


def test_every_recipe_sweep_loads_and_bad_files_are_refused(tmp_path):
    sweep = _sweep()
    for f in sorted((ROOT / "configs" / "sweeps").glob("*.yaml")):
        base, common, variants = sweep.load_sweep(str(f))
        for overrides in variants.values():
            load_train_config(ROOT / base, [*common, *overrides])
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: configs/train/nomap.yaml\nvariants: {}\n")
    with pytest.raises(ConfigError, match="non-empty mapping 'variants'"):
        sweep.load_sweep(str(bad))


def test_bench_train_times_the_configs_own_minibatch_size():
    path = ROOT / "bench" / "bench_train.py"
    spec = importlib.util.spec_from_file_location("bench_train_module", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    cfg = load_train_config(ROOT / "configs" / "train" / "oraclemap_occ_obj.yaml")
    assert (cfg.num_envs, cfg.num_minibatches) == (2048, 64)
    # The recipe's 32 worlds per minibatch at any --worlds: its own 64 at 2,048, 128 at 4,096.
    assert [bench.scaled_minibatches(cfg, w) for w in (2048, 4096, 256)] == [64, 128, 8]
    with pytest.raises(SystemExit, match="not a multiple"):
        bench.scaled_minibatches(cfg, 100)
