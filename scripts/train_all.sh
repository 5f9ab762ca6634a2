#!/usr/bin/env bash
# Train the four PPO policies (NoMap, OracleMap Occ, OracleMap Occ+Obj, HTP's object-nav) on one GPU, one
# after the other, each in its own run folder under OUT, stopping (with a checkpoint) after TIME_LIMIT seconds
# or at the end of its config's 40M steps. Run again with RESUME=1 to continue every run from its last
# checkpoint.
#
#   scripts/train_all.sh OUT [TIME_LIMIT=420] [AGENTS="nomap oraclemap_occ oraclemap_occ_obj objectnav"]
#
# PARALLEL=1 runs them side by side instead (GPU memory grows on demand instead of being preallocated): on one
# H200 three recipe runs side by side trained at about 148K env steps/s together, where one NoMap run alone
# (16 minibatches) trained at 285-306K (results/bench.md), so one after the other is the default. Each builds its episode pool with WORKERS
# processes. Logs: OUT/<agent>.log.
set -euo pipefail
OUT="${1:?usage: scripts/train_all.sh OUT [TIME_LIMIT] [AGENTS]}"
LIMIT="${2:-420}"
AGENTS="${3:-nomap oraclemap_occ oraclemap_occ_obj objectnav}"
WORKERS="${WORKERS:-4}"
export XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p "$OUT"
pids=()
rc=0
for a in $AGENTS; do
  if [ "${RESUME:-0}" = 1 ]; then
    args=(--resume)
  else
    args=(--config "configs/train/$a.yaml")
  fi
  cmd=(python3 -m longhot_mjx.cli train "${args[@]}" --out "$OUT/$a" --no-tensorboard --workers "$WORKERS"
    --time-limit "$LIMIT" --checkpoint-every 10 --keep 1 --log-every 5)
  if [ "${PARALLEL:-0}" = 1 ]; then
    "${cmd[@]}" > "$OUT/$a.log" 2>&1 &
    pids+=($!)
  else
    "${cmd[@]}" > "$OUT/$a.log" 2>&1 || rc=1
  fi
done
for p in "${pids[@]}"; do wait "$p" || rc=1; done
tail -n 3 "$OUT"/*.log
exit $rc
