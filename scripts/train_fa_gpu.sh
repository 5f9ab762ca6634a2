#!/usr/bin/env bash
# Train HTP's auto-encoder F_A (configs/train/autoencoder.yaml: ResNet-18-style, widths 16/32/64/128, 32-d
# latent, weighted MSE with lambda = 2 on target pixels) at GPU scale in one call, then draw its
# reconstructions of held-out frames.
#
#   scripts/train_fa_gpu.sh OUT [FRAMES=5120000] [BATCH=256] [LIMIT=400]
#
# FRAMES training frames of the 1,000 default-level training episodes in steps of BATCH (num_steps rounded up
# to whole jitted chunks of SPC = 200 steps; cosine decay over them), stopping after LIMIT seconds of
# training if not done. OUT/checkpoint (float16 parameters), OUT/metrics.json (val reconstruction errors
# against an image-blind predictor), OUT/reconstructions.png; log OUT.log. WORKERS (default 16) processes
# build the pools; EXTRA adds KEY=VALUE overrides.
#
# Expected on one H100 with 16 cores (estimated, not yet timed): pools ~1 min, compilation ~1-2 min,
# training <= 400 s (about 0.5 GFLOP per training frame), evaluation and picture < 1 min: under 10 minutes.
set -euo pipefail
OUT="${1:?usage: scripts/train_fa_gpu.sh OUT [FRAMES] [BATCH] [LIMIT]}"
FRAMES="${2:-${FRAMES:-5120000}}"
BATCH="${3:-${BATCH:-256}}"
LIMIT="${4:-${LIMIT:-400}}"
WORKERS="${WORKERS:-16}"
SPC="${SPC:-200}"
STEPS=$(( ( (FRAMES + BATCH - 1) / BATCH + SPC - 1) / SPC * SPC ))
mkdir -p "$(dirname "$OUT")"
# shellcheck disable=SC2086
python3 -m longhot_mjx.training.autoencoder --config configs/train/autoencoder.yaml --out "$OUT" \
  workers="$WORKERS" batch_size="$BATCH" num_steps="$STEPS" steps_per_call="$SPC" time_limit="$LIMIT" \
  num_episodes=1000 val_episodes=200 eval_frames=4096 eval_batch=256 ${EXTRA:-} 2>&1 | tee "$OUT.log"
python3 -m longhot_mjx.viz.reconstructions --checkpoint "$OUT/checkpoint" --out "$OUT/reconstructions.png" \
  2>&1 | tee -a "$OUT.log"
