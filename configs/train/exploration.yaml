# HTP's exploration-score predictor F_E, CNN variant (paper §3.2, docs/task.md §7), trained by supervised
# learning on frames rendered inside jit (labels: training/exploration_frames.py). Loaded with
# longhot_mjx.training.exploration.load_exploration_train_config(path, overrides)
# (longhot_mjx.config.load_config); unlisted keys keep ExplorationTrainConfig's defaults. Run:
#   python -m longhot_mjx.training.exploration --config configs/train/exploration.yaml --out DIR [key=value ...]
# This file is the GPU-scale run (one command on one GPU); the shipped CPU checkpoint's overrides are in
# checkpoints/exploration_cpu.metrics.json (provenance.command).
network:
  resolution: 64
  max_depth: 5.0
  # docs/task.md §7's visual encoder (as F_O's): kernels 8/4/3, strides 4/2/1, channels 32/64/32
  # -> 512 -> 3 linear outputs (right, middle, left third of the view).
  kernels: [8, 4, 3]
  strides: [4, 2, 1]
  channels: [32, 64, 32]
  features: 512
  padding: VALID
  # Angle ranges (degrees, counter-clockwise from the heading) of the three scores.
  range_edges_deg: [-45.0, -15.0, 15.0, 45.0]
  # Labels max(max_o (d_ao - d_fo) / 5, 0) for the farthest frontier of each range.
  label_scale: 5.0
  # The frame's frontiers: occlusion edges of more than 0.5 m; points 0.3 m in front of obstacles.
  occlusion_jump: 0.5
  clearance: 0.3
sampling:
  # Exploring agents stand anywhere: most poses uniform over the navigable cells, 20% near an object.
  near_fraction: 0.2
  near_min: 0.25
  near_max: 5.0
  yaw_jitter_deg: 60.0
  hide_prob: 0.2
  min_visible_pixels: 1
  distance: euclidean
  tries: 16
# Training episodes (their scenes: the train split) and held-out evaluation episodes (val split scenes).
split: train
val_split: val
level: default
num_objects: 4
num_episodes: 1000
val_episodes: 300
episode_seed: 0
workers: 8
seed: 0
# 512 frames per step, 30,000 steps (15.4M frames), 500 steps per jitted call. On a CPU use
# steps_per_call=1: XLA:CPU runs convolution gradients inside a loop ~3x slower.
batch_size: 512
num_steps: 30000
steps_per_call: 500
lr: 5.0e-4
lr_schedule: cosine
max_grad_norm: 1.0
eval_frames: 16384
eval_batch: 1024
render_layers: 8
time_limit: null
