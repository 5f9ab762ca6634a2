# ProjNeuralMap (docs/task.md §7.8): NoMap plus MultiON's map of projected image features, which the
# network keeps in its carry (longhot_mjx/agents/projneural.py). Loaded with
# longhot_mjx.training.ppo.load_train_config(path, overrides); unlisted keys keep TrainConfig's defaults.
agent: projneuralmap
# The transport env: the packaged configs/env/transport.yaml with these overrides (64x64 RGB-D; the
# odometry observation gives the projection its pose).
env_config: null
# r_fpd = -0.05 for a PICKUP or DROP that changes nothing (docs/task.md §5.2).
env_overrides: ["resolution=64", "render=true", "oracle_map=none", "collision=analytic", "reward.fpd=-0.05"]
# Training episodes: sample_episodes(split, level, num_episodes, K, episode_seed).
split: train
level: default
num_episodes: 1000
episode_seed: 0
seed: 0
# Worlds stepped together (sized for one H100/H200; on a CPU pass e.g. num_envs=64) and rollout length.
num_envs: 2048
num_steps: 128
# The paper trains about 40M env steps.
total_env_steps: 40000000
# MultiON's PPO hyper-parameters (docs/task.md §7).
update_epochs: 2
# The recipe (results/training/README.md): 64 minibatches of 32 worlds, 128 Adam steps per 262K-step update
# (4x MultiON's ratio of optimisation to data at this batch), constant learning rate and clip.
num_minibatches: 64
# The gradient goes back through 128 steps of the map (a 112 x 112 x 32 float32 map, 1.6 MB, kept per
# step and world): each 32-world minibatch's gradient is summed over 2 slices of 16 worlds.
grad_microbatches: 2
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
  map_features: 256
  cnn_padding: VALID
  max_depth: 5.0
  # MultiON's map: 0.8 m cells, a 51 x 51 egocentric crop for the map encoder; 112 cells reach 44.8 m
  # from the start along both axes (every point of a standard scene).
  neural_map_cells: 112
  neural_map_cell: 0.8
  neural_map_crop: 51
