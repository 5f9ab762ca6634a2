#!/usr/bin/env bash
# Train HTP-GCN's exploration scores F_E (configs/train/gcn.yaml: three graph convolutions and a fully
# connected head over the node-directions of the topological graph, Q-learning with the object-finding
# reward r^e) at GPU scale in one call.
#
#   scripts/train_gcn_gpu.sh OUT [ROUNDS=20] [EPISODES=64] [UPDATES=500]
#
# ROUNDS rounds, each playing EPISODES new default-level training-split episodes with the current GCN
# (epsilon-greedy; HTP's batch step renders and encodes every frame with F_A on the device, the agents run on
# the host, in PROCESSES (default 14) worker processes beside 4 device groups) and then UPDATES jitted
# Q-learning updates. OUT/checkpoint (float16, carrying its F_A),
# OUT/metrics.json (TD loss, mean Q, what the collection saw); log OUT.log. WORKERS (default 16) processes
# sample the episodes; AUTOENCODER (default checkpoints/autoencoder_cpu) is the F_A whose latents the GCN
# reads; EXTRA adds KEY=VALUE overrides.
#
# Expected (estimated, not yet timed): collection dominates, ~64 worlds x up to 2,500 steps per round at the
# HTP loop's rate on 14 agent processes (about 1,300 agent-steps/s was measured for HTP-CNN's evaluation on
# a 16-core host), so about 1-3 minutes a round.
set -euo pipefail
OUT="${1:?usage: scripts/train_gcn_gpu.sh OUT [ROUNDS] [EPISODES] [UPDATES]}"
ROUNDS="${2:-${ROUNDS:-20}}"
EPISODES="${3:-${EPISODES:-64}}"
UPDATES="${4:-${UPDATES:-500}}"
WORKERS="${WORKERS:-16}"
PROCESSES="${PROCESSES:-14}"
AUTOENCODER="${AUTOENCODER:-checkpoints/autoencoder_cpu}"
mkdir -p "$(dirname "$OUT")"
# shellcheck disable=SC2086
python3 -m longhot_mjx.evaluation.gcn_train --config configs/train/gcn.yaml --out "$OUT" \
  rounds="$ROUNDS" episodes_per_round="$EPISODES" batch_size="$EPISODES" updates_per_round="$UPDATES" \
  workers="$WORKERS" processes="$PROCESSES" autoencoder="$AUTOENCODER" ${EXTRA:-} 2>&1 | tee "$OUT.log"
