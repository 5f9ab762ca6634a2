# OracleMap (Occ), the flat recurrent PPO agent of docs/task.md §7. Loaded with
# longhot_mjx.training.ppo.load_train_config(path, overrides); unlisted keys keep TrainConfig's defaults.
agent: oraclemap_occ
# The transport env: the packaged configs/env/transport.yaml with these overrides (64x64 RGB-D).
env_config: null
# Collision "analytic" is the exact disc-box test (equal to MJX's, tested) and ~10% faster.
# A 32-cell map over the same 10 m (0.31 m cells) and r_fpd = -0.05 for a PICKUP or DROP that changes
# nothing (docs/task.md §5.2).
env_overrides: ["resolution=64", "render=true", "oracle_map=occ", "map_size=32", "collision=analytic",
                "reward.fpd=-0.05"]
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
# A 32-world minibatch's gradient fits the GPU in one slice (a 128-world one overflowed an 80 GB H100).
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
