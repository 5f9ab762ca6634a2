# ProjNeuralMap on MultiON 3-ON (docs/task.md §9.6): the ProjNeuralMap network of docs/task.md §7.8 (NoMap
# plus MultiON's map of projected image features, kept in its carry; longhot_mjx/agents/projneural.py) with
# the current target's one-hot (8 colours) in place of O_h and O_g, and FOUND in place of PICKUP / DROP, as
# MultiON trains it. Loaded with longhot_mjx.training.ppo.load_train_config(path, overrides); unlisted keys
# keep TrainConfig's defaults.
agent: projneuralmap_multion
# The m-ON env: the packaged configs/env/multion.yaml (3-ON) with these overrides (64x64 RGB-D; the odometry
# observation gives the projection its pose).
env_config: null
env_overrides: ["resolution=64", "render=true", "oracle_map=none", "collision=analytic"]
# Training episodes: sample_multion_episodes(split, num_episodes, m, episode_seed), m the env's num_objects
# (`level` does not apply to MultiON).
split: train
num_episodes: 1000
episode_seed: 0
# Ten sets of 1,000 in turn (training.episode_sets), as the other 3-ON agents: 10,000 distinct training
# episodes, 1,000 on the device at a time.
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
# As the transport ProjNeuralMap: the gradient goes back through 128 steps of the map, so each 32-world
# minibatch's gradient is summed over 2 slices of 16 worlds.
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
  # MultiON's map, as the transport ProjNeuralMap: 0.8 m cells, a 51 x 51 egocentric crop; 112 cells reach
  # 44.8 m from the start along both axes.
  neural_map_cells: 112
  neural_map_cell: 0.8
  neural_map_crop: 51
