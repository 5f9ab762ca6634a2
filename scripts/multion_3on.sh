#!/usr/bin/env bash
# The MultiON 3-ON table (docs/task.md §9): every method on the first episodes of the test split (seed 0),
# the flat methods on 1,000 and HTP on 500, then the markdown table of their metrics.json files.
#
#   scripts/multion_3on.sh RUNS OUT
#
# RUNS holds the flat agents' run folders, trained with
#   scripts/train_all.sh RUNS 3600 "nomap_multion oraclemap_occ_multion oraclemap_occ_obj_multion projneuralmap_multion"
# (one GPU; the newest checkpoint of each run is evaluated). HTP uses the shipped checkpoints/closeness_cpu
# (F_O) and checkpoints/objectnav (object-nav policy). Results go to OUT/<method>/metrics.json and the table
# to OUT/table.md; a metrics.json already there is replaced. Set FLAT_EPISODES / HTP_EPISODES to change the
# episode counts, HTP_BATCH the worlds HTP steps together, HTP_PARTS to run each HTP evaluation as that many
# parts in parallel processes (`--range`, joined by `longhot merge`: the same records; e.g. 15 on a 16-core
# host, where one HTP process on m-ON uses about one core), CLOSENESS an F_O checkpoint for HTP, EXPLORATION
# and GCN the F_E checkpoints of HTP-CNN and HTP-GCN (default: the methods' shipped CPU ones), WEIGHT their
# htp.score_distance_weight (default 0.3, HTP-CNN's choice on the Long-HOT val episodes).
set -euo pipefail
RUNS="${1:?usage: scripts/multion_3on.sh RUNS OUT}"
OUT="${2:?usage: scripts/multion_3on.sh RUNS OUT}"
FLAT="${FLAT_EPISODES:-1000}"
HTPN="${HTP_EPISODES:-500}"
HTPB="${HTP_BATCH:-16}"
PARTS="${HTP_PARTS:-1}"
FO=(${CLOSENESS:+--closeness "$CLOSENESS"})
FE=(${EXPLORATION:+--exploration "$EXPLORATION"})
FG=(${GCN:+--exploration "$GCN"})
W=(--set "htp.score_distance_weight=${WEIGHT:-0.3}")
E=(--split test --seed 0)
run() { python3 -m longhot_mjx.cli evaluate "$@"; }
htp() {  # htp METHOD NAME [ARGS...]: HTP_PARTS parts of HTP_EPISODES episodes in parallel, merged into OUT/NAME
  local method=$1 name=$2 size=$(( (HTPN + PARTS - 1) / PARTS )) dirs=() a
  shift 2
  for (( a = 0; a < HTPN; a += size )); do
    local b=$(( a + size < HTPN ? a + size : HTPN ))
    run --method "$method" "${FO[@]}" "$@" "${E[@]}" --episodes "$HTPN" --batch "$HTPB" --range "$a:$b" \
      --out "$OUT/parts/$name/$a" > "$OUT/parts/$name.$a.log" 2>&1 &
    dirs+=("$OUT/parts/$name/$a")
  done
  wait
  python3 -m longhot_mjx.cli merge "${dirs[@]}" --out "$OUT/$name"
}
run --method scripted-multion "${E[@]}" --episodes "$FLAT" --out "$OUT/scripted"
for k in nomap oraclemap_occ oraclemap_occ_obj projneuralmap; do
  run --method "${k//_/-}-multion" --checkpoint "$RUNS/${k}_multion" "${E[@]}" --episodes "$FLAT" --out "$OUT/$k"
done
mkdir -p "$OUT/parts"
htp htp-nearest-frontier-multion htp_nf
htp htp-cnn-multion htp_cnn "${FE[@]}" "${W[@]}"
htp htp-gcn-multion htp_gcn "${FG[@]}" "${W[@]}"
FO=()  # the oracle-closeness variant has no F_O
htp htp-nearest-frontier-oracle-closeness-colour-nav-multion htp_nf_oracle_colour
python3 -m longhot_mjx.evaluation.multion \
  "Scripted (privileged)=$OUT/scripted/metrics.json" \
  "NoMap=$OUT/nomap/metrics.json" \
  "OracleMap (Occ)=$OUT/oraclemap_occ/metrics.json" \
  "OracleMap (Occ+Obj)=$OUT/oraclemap_occ_obj/metrics.json" \
  "ProjNeuralMap=$OUT/projneuralmap/metrics.json" \
  "HTP-NearestFrontier=$OUT/htp_nf/metrics.json" \
  "HTP-CNN=$OUT/htp_cnn/metrics.json" \
  "HTP-GCN=$OUT/htp_gcn/metrics.json" \
  "HTP-NearestFrontier, oracle closeness, colour object-nav (privileged)=$OUT/htp_nf_oracle_colour/metrics.json" \
  > "$OUT/table.md"
cat "$OUT/table.md"
