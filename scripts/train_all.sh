#!/usr/bin/env bash
# Train the four PPO policies (NoMap, OracleMap Occ, OracleMap Occ+Obj, HTP's object-nav) side by side on one
# GPU, each in its own run folder under OUT, stopping (with a checkpoint) after TIME_LIMIT seconds or at the
# end of its config's 40M steps. Run again with RESUME=1 to continue every run from its last checkpoint.
#
#   scripts/train_all.sh OUT [TIME_LIMIT=420] [AGENTS="nomap oraclemap_occ oraclemap_occ_obj objectnav"]
#
# The processes share the GPU (memory grows on demand instead of being preallocated) and the host's cores
# (each builds its episode pool with WORKERS processes). On one 80 GB H100, NoMap and object-nav ran side by
# side (~290K env steps/s each); all four at once ran out of memory, so pass AGENTS to train a subset (e.g.
# the two OracleMap agents after the other two). Logs: OUT/<agent>.log.
set -euo pipefail
OUT="${1:?usage: scripts/train_all.sh OUT [TIME_LIMIT] [AGENTS]}"
LIMIT="${2:-420}"
AGENTS="${3:-nomap oraclemap_occ oraclemap_occ_obj objectnav}"
WORKERS="${WORKERS:-4}"
export XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p "$OUT"
pids=()
for a in $AGENTS; do
  if [ "${RESUME:-0}" = 1 ]; then
    args=(--resume)
  else
    args=(--config "configs/train/$a.yaml")
  fi
  python3 -m longhot_mjx.cli train "${args[@]}" --out "$OUT/$a" --no-tensorboard --workers "$WORKERS" \
    --time-limit "$LIMIT" --checkpoint-every 10 --keep 1 --log-every 5 > "$OUT/$a.log" 2>&1 &
  pids+=($!)
done
rc=0
for p in "${pids[@]}"; do wait "$p" || rc=1; done
tail -n 3 "$OUT"/*.log
exit $rc
