# HTP's exploration-score predictor F_E, GCN variant (paper §3.2, docs/task.md §7): a graph convolutional
# Q-network over node-directions (longhot_mjx/agents/htp/gcn.py) trained by Q-learning with the
# object-finding reward r^e on HTP episodes of the training split played in the simulator
# (longhot_mjx/training/gcn.py, longhot_mjx/evaluation/gcn_train.py). Run:
#   python -m longhot_mjx.evaluation.gcn_train --config configs/train/gcn.yaml --out DIR [key=value ...]
# This file is the GPU-scale run (scripts/train_gcn_gpu.sh); the shipped CPU checkpoint's overrides are in
# checkpoints/gcn_cpu.metrics.json (provenance.command).
network:
  # Padded graphs of 64 nodes x 12 directions; features: F_A latent (32), F_O closeness (10), frontier bit,
  # current-node bit.
  max_nodes: 64
  num_directions: 12
  latent: 32
  closeness: 10
  hidden: 64
  layers: 3
split: train
level: default
num_objects: 4
episode_seed: 0
# 20 rounds of 64 new episodes (1,280 episodes), each followed by 500 updates of 64 transitions.
rounds: 20
episodes_per_round: 64
max_episode_steps: 2500
batch_size: 64
updates_per_round: 500
minibatch: 64
replay_capacity: 50000
gamma: 0.99
lr: 1.0e-3
max_grad_norm: 10.0
huber_delta: 1.0
target_every: 200
epsilon_start: 0.5
epsilon_end: 0.05
# r^e: +1 per newly found object (closeness label > 0: in view within 5 m), -0.01 per step, +2 once all
# K + 2 task objects were found.
r_found: 1.0
r_slack: -0.01
r_success: 2.0
found_threshold: 0.0
autoencoder: checkpoints/autoencoder_cpu
param_dtype: float16
seed: 0
workers: 8
# Collection's agents in 14 worker processes beside 4 device groups (a 16-core GPU host; the transitions do
# not depend on either, tested); 0 keeps them in the training process.
processes: 14
groups: 4
