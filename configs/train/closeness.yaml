# HTP's object-closeness predictor F_O (paper §3.1.2, docs/task.md §7),
# trained by supervised learning on frames
# rendered inside jit. Loaded with longhot_mjx.training.closeness_config.load_closeness_train_config(path, overrides)
# (longhot_mjx.config.load_config); unlisted keys keep ClosenessTrainConfig's defaults. Run:
#   python -m longhot_mjx.training.supervised --config configs/train/closeness.yaml --out DIR [key=value ...]
network:
  resolution: 64
  max_depth: 5.0
  # docs/task.md §7's visual encoder: kernels 8/4/3, strides 4/2/1, channels 32/64/32
  # -> 512 -> 10 sigmoid outputs.
  kernels: [8, 4, 3]
  strides: [4, 2, 1]
  channels: [32, 64, 32]
  features: 512
  padding: VALID
  # Labels max(1 - d / 5, 0); F_O^th = 0.7 <=> d = 1.5 m (the pickup radius).
  label_range: 5.0
  threshold: 0.7
sampling:
  near_fraction: 0.6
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
# A GPU run (not yet timed on one): 512 frames per step, 30,000 steps (15.4M frames), 500 steps per jitted
# call. On a CPU use steps_per_call=1: XLA:CPU runs convolution gradients inside a loop ~3x slower.
batch_size: 512
num_steps: 30000
steps_per_call: 500
lr: 5.0e-4
lr_schedule: cosine
max_grad_norm: 1.0
loss: bce
eval_frames: 16384
eval_batch: 1024
eval_near_fraction: null
render_layers: 8
