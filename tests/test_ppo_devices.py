"""Data-parallel PPO: the worlds split over 4 forced CPU devices follow the single-device run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from envkit import training_subprocess_env

TESTS = Path(__file__).resolve().parent

SCRIPT = r"""
import json, sys
import jax, numpy as np
from envkit import tiny_env
from longhot_mjx.agents.networks import NetworkConfig
from longhot_mjx.training.ppo import TrainConfig, make_train

assert len(jax.devices()) == 4, jax.devices()
env = tiny_env(render=True, resolution=16, max_steps=12,
               episode=dict(targets=[[3.2, 1.0]], target_colors=[0], reference_order=[0]))
cfg = TrainConfig(network=NetworkConfig(hidden_size=16, visual_features=16, cnn_padding="SAME"),
                  num_envs=16, num_steps=8, num_minibatches=2, total_env_steps=16 * 8 * 3, lr=1e-3)
out = {}
for n in (1, 4):
    trainer = make_train(cfg, env, devices=jax.devices()[:n])
    runner = trainer.init(jax.random.PRNGKey(7))
    spread = {str(d) for d in runner.carry.sharding.device_set}
    hist = []
    for _ in range(3):
        runner, m = trainer.update(runner)
        hist.append({k: float(v) for k, v in m.items()})
    out[n] = dict(devices=len(spread), hist=hist,
                  params=[np.asarray(x).ravel().tolist() for x in jax.tree.leaves(runner.params)][:4])
try:
    make_train(TrainConfig(num_envs=4, num_steps=4, total_env_steps=16, num_minibatches=2), env,
               devices=jax.devices())
except Exception as err:
    out["error"] = f"{type(err).__name__}: {err}"
json.dump(out, sys.stdout)
"""


@pytest.mark.slow
def test_four_devices_match_one():
    env = training_subprocess_env(devices=4)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    one, four = out["1"], out["4"]
    assert (one["devices"], four["devices"]) == (1, 4)
    for a, b in zip(one["hist"], four["hist"], strict=True):
        assert a.keys() == b.keys()
        for k in a:
            assert abs(a[k] - b[k]) <= 1e-4 * max(1.0, abs(a[k])), (k, a[k], b[k])
    for a, b in zip(one["params"], four["params"], strict=True):
        assert max(abs(x - y) for x, y in zip(a, b, strict=True)) < 1e-4
    # The env counts and the episodes finished are identical, not merely close.
    assert [h["episodes"] for h in one["hist"]] == [h["episodes"] for h in four["hist"]]
    assert out["error"].startswith("ConfigError") and "num_minibatches x devices" in out["error"]
