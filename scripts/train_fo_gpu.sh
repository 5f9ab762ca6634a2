#!/usr/bin/env bash
# Train HTP's object-closeness predictor F_O at GPU scale in one call, and score the shipped CPU-trained F_O
# (checkpoints/closeness_cpu) on the very same held-out frames.
#
#   scripts/train_fo_gpu.sh OUT [FRAMES=40000000] [BATCH=1024] [LIMIT=400]
#
# Frames of the 1,000 default-level training episodes (61 training scenes), rendered inside jit, labels
# max(1 - d / 5, 0) per object (configs/train/closeness.yaml); FRAMES training frames in steps of BATCH
# (num_steps = FRAMES / BATCH rounded up to whole jitted chunks of SPC = 500 steps, so that one program is
# compiled; cosine learning-rate decay over them), stopping after LIMIT seconds of
# training if not done (then the learning rate has not decayed: rerun with FRAMES = the printed frames/s x
# LIMIT). Then per-frame precision / recall / F1 at F_O^th = 0.7, MAE, per object type, on 16,384 frames of
# 300 val episodes (14 held-out scenes), for the new F_O and for checkpoints/closeness_cpu
# (OUT/metrics.json: "evaluation" and "comparison"); the checkpoint is OUT/checkpoint. Log: OUT.log.
# WORKERS (default 16) processes build the episode pools; EXTRA adds KEY=VALUE overrides (a tiny check on a
# CPU: SPC=1 EXTRA="num_episodes=4 val_episodes=4 eval_frames=64 eval_batch=32" FRAMES=32 BATCH=8).
#
# Expected on one H100 with 16 cores (estimated, not yet timed): pools ~1 min, compilation ~1 min, training
# 40M frames at >= 100K frames/s (the same 64 x 64 in-jit renderer and CNN ran NoMap's PPO at 285K env
# steps/s on an H100, results/bench.md) <= 400 s, evaluation < 1 min: 4-9 minutes in all, inside one
# 10-minute call.
set -euo pipefail
OUT="${1:?usage: scripts/train_fo_gpu.sh OUT [FRAMES] [BATCH] [LIMIT]}"
FRAMES="${2:-${FRAMES:-40000000}}"
BATCH="${3:-${BATCH:-1024}}"
LIMIT="${4:-${LIMIT:-400}}"
WORKERS="${WORKERS:-16}"
SPC="${SPC:-500}"
STEPS=$(( ( (FRAMES + BATCH - 1) / BATCH + SPC - 1) / SPC * SPC ))
mkdir -p "$(dirname "$OUT")"
# shellcheck disable=SC2086
python3 -m longhot_mjx.training.supervised --config configs/train/closeness.yaml --out "$OUT" \
  --compare checkpoints/closeness_cpu \
  workers="$WORKERS" batch_size="$BATCH" num_steps="$STEPS" steps_per_call="$SPC" time_limit="$LIMIT" \
  num_episodes=1000 val_episodes=300 eval_frames=16384 eval_batch=1024 ${EXTRA:-} 2>&1 | tee "$OUT.log"
