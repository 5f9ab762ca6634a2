# OracleMap (Occ) on MultiON 3-ON (docs/task.md §9.6): the flat recurrent PPO agent of
# docs/task.md §7.3 with the current target's one-hot (8 colours) in place of O_h and O_g, and FOUND in
# place of PICKUP / DROP. Loaded with longhot_mjx.training.ppo.load_train_config(path, overrides);
# unlisted keys keep TrainConfig's defaults.
agent: oraclemap_occ_multion
# The m-ON env: the packaged configs/env/multion.yaml (3-ON) with these overrides (64x64 RGB-D).
env_config: null
# Collision "analytic" is the exact disc-box test (equal to MJX's, tested) and ~10% faster.
env_overrides: ["resolution=64", "render=true", "oracle_map=occ", "collision=analytic"]
# Training episodes: sample_multion_episodes(split, num_episodes, m, episode_seed), m the env's num_objects
# (`level` does not apply to MultiON).
split: train
num_episodes: 1000
episode_seed: 0
# Ten sets of 1,000 in turn (training.episode_sets): 10,000 distinct training episodes, 1,000 (1.2 GB of
# fields) on the device at a time. On one set of 1,000 the agents learnt the episodes rather than the task
# (Occ+Obj: 56% on its training episodes, 3% on new ones of the same scenes; results/multion_3on.md).
episode_sets: 10
seed: 0
# Worlds stepped together (sized for one H100/H200; on a CPU pass e.g. num_envs=64) and rollout length.
num_envs: 2048
num_steps: 128
# About 40M env steps: the Long-HOT recipe of the transport agents (docs/task.md §7.3).
total_env_steps: 40000000
# MultiON's PPO hyper-parameters (docs/task.md §7).
update_epochs: 2
# The transport agents' recipe (results/training/README.md): 64 minibatches of 32 worlds, 128 Adam steps per
# 262K-step update, constant learning rate and clip.
num_minibatches: 64
# A 32-world minibatch's gradient in one slice (a 128-world one overflowed an 80 GB H100).
grad_microbatches: 1
lr: 2.5e-4
anneal_lr: false
clip_eps: 0.2
anneal_clip: false
gamma: 0.99
gae_lambda: 0.95
ent_coef: 0.01
vf_coef: 0.5
max_grad_norm: 0.2
network:
  hidden_size: 512
  visual_features: 512
  state_features: 32
  action_embedding: 32
  map_embedding: 16
  map_features: 256
  cnn_padding: VALID
  max_depth: 5.0
