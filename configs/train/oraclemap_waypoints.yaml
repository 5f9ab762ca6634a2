# OracleMap-Waypoints (docs/task.md §7.8): recurrent PPO over waypoint decisions, each a bin of the 5 m x 5 m
# square around the agent x {Pickup, Drop}, reached by the path follower of longhot_mjx/env/waypoint_plan.py
# inside the jitted env step (longhot_mjx/env/waypoints.py). Loaded with
# longhot_mjx.training.ppo.load_train_config(path, overrides); unlisted keys keep TrainConfig's defaults.
agent: oraclemap_waypoints
# The decision env: the packaged configs/env/transport.yaml with these overrides. The agent reads the
# Occ+Obj oracle map, O_h, O_g and its previous decision, no image: nothing is rendered. The decision
# settings (WaypointsConfig): t_k = decision_steps transport steps per decision at most, the bins' square
# (bin_range, m), the arrival distance (m) at which the bin's PICKUP / DROP is taken, and the planner's
# crop (field_cells of the grid's 0.1 m cells) and its most relaxation sweeps (docs/task.md §7.8 says why).
env_config: null
env_overrides:
  - render=false
  - oracle_map=occ_obj
  - collision=analytic
  - decision_steps=8
  - bin_range=5.0
  - arrive_distance=0.4
  - field_cells=80
  - field_iterations=160
  # The shipped OracleMap (Occ+Obj)'s map (its architecture, as the paper's Waypoints has): 32 cells over
  # the same 10 m. (The first three GPU runs read the 64-cell default: results/training/README.md.)
  - map_size=32
  # r_fpd = -0.05 for a PICKUP or DROP that changes nothing (docs/task.md §5.2).
  - reward.fpd=-0.05
# Training episodes: sample_episodes(split, level, num_episodes, K, episode_seed).
split: train
level: default
num_episodes: 1000
episode_seed: 0
seed: 0
# Worlds stepped together (on a CPU pass e.g. num_envs=64) and rollout length in decisions (64 decisions
# run up to 512 transport steps): 32,768 decisions an update, so the 5M-decision budget is 152 updates, as
# the flat agents' 40M steps are (2,048 x 128 gave 19; its third GPU run used these; one H200 runs 44K
# decisions/s at 512 worlds, results/bench.md).
num_envs: 512
num_steps: 64
# PPO steps are decisions here: 5M decisions run at most 40M transport steps (the flat agents' budget);
# the updates report the transport steps actually run as primitive_steps.
total_env_steps: 5000000
# MultiON's PPO hyper-parameters (docs/task.md §7), as the flat agents; gamma discounts per decision.
update_epochs: 2
# The recipe (results/training/README.md): minibatches of 32 worlds (16 of them, 32 Adam steps per update),
# constant learning rate and clip.
num_minibatches: 16
# As OracleMap (Occ+Obj): a 32-world minibatch's gradient in one slice.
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
  state_features: 32
  action_embedding: 32
  map_embedding: 16
  map_features: 256
  cnn_padding: VALID
