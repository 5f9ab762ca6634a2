# HTP's object-nav policy (paper §3.1.4, docs/task.md §7): RGB-D and the one-hot target -> FORWARD/LEFT/RIGHT,
# trained on the object-nav task (configs/env/objectnav.yaml). Loaded with
# longhot_mjx.training.ppo.load_train_config(path, overrides); unlisted keys keep TrainConfig's defaults.
agent: objectnav
# The object-nav env: the packaged configs/env/objectnav.yaml with these overrides (64x64 RGB-D).
env_config: null
env_overrides: ["resolution=64", "render=true", "collision=analytic"]
# Each episode's objects (K targets, the container and the goal) are the navigation targets.
objectnav_num_objects: 4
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
