# HTP's auto-encoder F_A (paper supplement "Pre-trained Encoder", docs/task.md §7): a ResNet-18-style
# encoder-decoder on the egocentric RGB with a 32-d latent, trained with the weighted MSE (target-object pixels
# weighted lambda = 2) on frames rendered inside jit from episodes of the training split. Loaded with
# longhot_mjx.training.autoencoder.load_autoencoder_train_config(path, overrides); unlisted keys keep
# AutoencoderTrainConfig's defaults. Run:
#   python -m longhot_mjx.training.autoencoder --config configs/train/autoencoder.yaml --out DIR [key=value ...]
network:
  resolution: 64
  # ResNet-18's four stages of two basic blocks, narrower (ResNet-18: 64/128/256/512); 64 px -> 4 x 4 x 128
  # -> Dense 32. The 2-core CPU's shipped model uses network.widths=[8,16,32,64].
  widths: [16, 32, 64, 128]
  blocks: [2, 2, 2, 2]
  latent: 32
  norm_groups: 8
sampling:
  # Half the frames face an object from 0.25-5 m, half are uniform over the navigable cells.
  near_fraction: 0.5
  near_min: 0.25
  near_max: 5.0
  yaw_jitter_deg: 60.0
  hide_prob: 0.2
  min_visible_pixels: 1
  distance: euclidean
  tries: 16
# lambda of the weighted MSE and the classes it weighs (target, container, goal: the paper weighs targets).
target_weight: 2.0
weighted_classes: [target]
split: train
val_split: val
level: default
num_objects: 4
num_episodes: 1000
val_episodes: 200
episode_seed: 0
workers: 8
seed: 0
# A GPU run: 256 frames per step, 20,000 steps (5.1M frames), 200 steps per jitted call. On a CPU use
# steps_per_call=1 (XLA:CPU runs convolution gradients inside a loop slower).
batch_size: 256
num_steps: 20000
steps_per_call: 200
lr: 1.0e-3
lr_schedule: cosine
max_grad_norm: 1.0
eval_frames: 4096
eval_batch: 256
render_layers: 8
time_limit: null
# Parameters stored as float16 in the checkpoint (loaded back as float32).
param_dtype: float16
