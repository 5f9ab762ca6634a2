# OracleMap (Occ), the flat recurrent PPO agent of SPEC §7. Loaded with
# longhot_mjx.training.ppo.load_train_config(path, overrides); unlisted keys keep TrainConfig's defaults.
agent: oraclemap_occ
# The transport env: the packaged configs/env/transport.yaml with these overrides (64x64 RGB-D).
env_config: null
env_overrides: ["resolution=64", "render=true", "oracle_map=occ"]
# Training episodes: sample_episodes(split, level, num_episodes, K, episode_seed).
split: train
level: default
num_episodes: 1000
episode_seed: 0
seed: 0
# Worlds stepped together (a throughput setting: raise it on a GPU) and rollout length.
num_envs: 256
num_steps: 128
# The paper trains about 40M env steps.
total_env_steps: 40000000
# MultiON's PPO hyper-parameters (SPEC §7).
update_epochs: 2
num_minibatches: 4
lr: 2.5e-4
anneal_lr: true
clip_eps: 0.2
anneal_clip: true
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
