# NoMap at 128 x 128 RGB-D (the resolution row of the Standard table; the paper renders 256 x 256): the recipe
# of configs/train/nomap.yaml with four times the pixels. Half the worlds of nomap.yaml, since a 128-step
# rollout keeps ~115 KB of RGB-D per step and world (2,048 worlds: ~30 GB), and half the minibatches, so
# that a minibatch stays 32 worlds and the Adam steps per env step stay the recipe's. Loaded with
# longhot_mjx.training.ppo.load_train_config(path, overrides); unlisted keys keep TrainConfig's defaults.
agent: nomap
# The transport env: the packaged configs/env/transport.yaml with these overrides (128x128 RGB-D).
env_config: null
# Collision "analytic" is the exact disc-box test (equal to MJX's, tested) and ~10% faster.
# r_fpd = -0.05 for a PICKUP or DROP that changes nothing (docs/task.md §5.2).
env_overrides: ["resolution=128", "render=true", "oracle_map=none", "collision=analytic", "reward.fpd=-0.05"]
# Training episodes: sample_episodes(split, level, num_episodes, K, episode_seed).
split: train
level: default
num_episodes: 1000
episode_seed: 0
seed: 0
# Worlds stepped together (sized for one H100/H200; on a CPU pass e.g. num_envs=64) and rollout length.
num_envs: 1024
num_steps: 128
# The paper trains about 40M env steps.
total_env_steps: 40000000
# MultiON's PPO hyper-parameters (docs/task.md §7).
update_epochs: 2
# The recipe (results/training/README.md) at half the worlds: 32 minibatches of 32 worlds, 64 Adam steps
# per 131K-step update (nomap.yaml: 128 per 262K), constant learning rate and clip.
num_minibatches: 32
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
