#!/bin/bash
# Regenerate the markdown tables of results/ from their metrics.json files and the intros in results/intros/
# (python -m longhot_mjx.evaluation.report for each table; LABEL=PATH splits at the last "=", so a label
# may hold one). A row whose metrics.json is absent is left out, with a line saying so.
# Usage: bash scripts/tables.sh   (from the repository root; host only, seconds)
set -euo pipefail
cd "$(dirname "$0")/.."
table() {  # table OUT TITLE INTRO LABEL=PATH...
  local out=$1 title=$2 intro=$3; shift 3
  local rows=()
  for spec in "$@"; do
    if [ -f "${spec##*=}" ]; then rows+=("$spec"); else echo "$out: no ${spec##*=}, row '${spec%=*}' left out"; fi
  done
  python -m longhot_mjx.evaluation.report --out "$out" --title "$title" --intro "$(cat "$intro")" "${rows[@]}"
}
R=results/standard
table results/standard_long_hot.md "Standard Long-HOT (default test episodes, K = 4)" results/intros/standard_long_hot.md \
  "Scripted (privileged)=$R/scripted/metrics.json" \
  "Scripted (privileged) through OracleMap-Waypoints' bin decisions, planner and follower, first 100=$R/scripted_waypoints_0_100/metrics.json" \
  "HTP-NearestFrontier, oracle closeness, colour object-nav=$R/htp_nf_oracle_closeness_colour_nav/metrics.json" \
  "HTP-NearestFrontier, F_O (CPU, 25 min), colour object-nav=$R/htp_nf_learned_closeness_colour_nav/metrics.json" \
  "HTP-NearestFrontier, F_O (CPU, 25 min), PPO object-nav (first run) (paper 52)=$R/htp_nf/metrics.json" \
  "HTP-NearestFrontier, F_O (GPU), PPO object-nav (recipe) (paper 52)=$R/htp_nf_fo_gpu/metrics.json" \
  "HTP-NearestFrontier as above, closeness threshold 0.8, first 100=$R/htp_nf_fo_gpu_th08_0_100/metrics.json" \
  "HTP-CNN, F_E and F_O (CPU, 25 min each), PPO object-nav (first run) (paper 56)=$R/htp_cnn/metrics.json" \
  "HTP-GCN, F_E-GCN (CPU), F_A and F_O (CPU), PPO object-nav (first run) (paper 59)=$R/htp_gcn/metrics.json" \
  "HTP-CNN, F_E and F_O (GPU), PPO object-nav (recipe), first 100 (paper 56)=$R/htp_cnn_fe_gpu_0_100/metrics.json" \
  "HTP-CNN as above, random exploration scores (ablation), first 100=$R/htp_cnn_random_scores_0_100/metrics.json" \
  "HTP-CNN, F_E and F_O (GPU), PPO object-nav (recipe), score_distance_weight 0.3 (chosen on val) (paper 56)=$R/htp_cnn_fe_gpu_distance03/metrics.json" \
  "NoMap, first run (PPO, 39.8M steps, float16; replaced) (paper 43)=$R/nomap/metrics.json" \
  "NoMap (PPO recipe, 19.7M steps, float16) (paper 43)=$R/nomap_recipe/metrics.json" \
  "NoMap at 128 x 128 (PPO recipe, 12.7M steps, float16; not shipped) (paper 43 at 256 x 256)=$R/nomap_128/metrics.json" \
  "OracleMap (Occ), first run (PPO, 39.8M steps, float32; replaced) (paper 56)=$R/oraclemap_occ/metrics.json" \
  "OracleMap (Occ) (PPO recipe, 31.5M steps, float16) (paper 56)=$R/oraclemap_occ_recipe/metrics.json" \
  "OracleMap (Occ+Obj), first recipe run (23.1M steps; replaced) (paper 92)=$R/oraclemap_occ_obj/metrics.json" \
  "OracleMap (Occ+Obj) (PPO recipe, 28.3M steps, float16) (paper 92)=$R/oraclemap_occ_obj_28m/metrics.json" \
  "OracleMap-Waypoints (PPO recipe, 1.6M decisions: too short) (paper 85)=$R/oraclemap_waypoints_0_100/metrics.json" \
  "OracleMap-Waypoints (PPO recipe, 4.5M decisions, float16; not shipped) (paper 85)=$R/oraclemap_waypoints_4m/metrics.json" \
  "OracleMap-Waypoints (PPO recipe, 512 worlds x 64 decisions, 3.1M decisions, float16; not shipped) (paper 85)=$R/oraclemap_waypoints_3m_512w/metrics.json" \
  "ProjNeuralMap (PPO recipe, 7.3M steps: too short) (paper 43)=$R/projneuralmap_0_100/metrics.json" \
  "ProjNeuralMap (PPO recipe, 18.9M steps, float16) (paper 43)=$R/projneuralmap/metrics.json"
L=results/large
table results/large_long_hot.md "Large Long-HOT (large-scene episodes, K = 4)" results/intros/large_long_hot.md \
  "Scripted (privileged), default=$L/scripted_default/metrics.json" \
  "Scripted (privileged), hard=$L/scripted_hard/metrics.json" \
  "Scripted (privileged), harder=$L/scripted_harder/metrics.json" \
  "HTP-NearestFrontier, F_O (CPU, 25 min), colour object-nav, default=$L/htp_nf_learned_closeness_colour_nav_default/metrics.json" \
  "HTP-NearestFrontier, F_O (CPU, 25 min), colour object-nav, hard=$L/htp_nf_learned_closeness_colour_nav_hard/metrics.json" \
  "HTP-NearestFrontier, F_O (CPU, 25 min), colour object-nav, harder=$L/htp_nf_learned_closeness_colour_nav_harder/metrics.json" \
  "HTP-NearestFrontier, F_O (CPU, 25 min), PPO object-nav (first run), default (paper 41)=$L/htp_nf_default/metrics.json" \
  "HTP-NearestFrontier, F_O (CPU, 25 min), PPO object-nav (first run), hard (paper 22)=$L/htp_nf_hard/metrics.json" \
  "HTP-NearestFrontier, F_O (CPU, 25 min), PPO object-nav (first run), harder (paper 15)=$L/htp_nf_harder/metrics.json" \
  "OracleMap (Occ+Obj), first recipe run (23.1M steps; replaced), default (paper 85)=$L/oraclemap_occ_obj_default/metrics.json" \
  "OracleMap (Occ+Obj), first recipe run (23.1M steps; replaced), hard (paper 46)=$L/oraclemap_occ_obj_hard/metrics.json" \
  "OracleMap (Occ+Obj), first recipe run (23.1M steps; replaced), harder (paper 26)=$L/oraclemap_occ_obj_harder/metrics.json" \
  "OracleMap (Occ+Obj) (PPO recipe, 28.3M steps), default (paper 85)=$L/oraclemap_occ_obj_28m_default/metrics.json" \
  "OracleMap (Occ+Obj) (PPO recipe, 28.3M steps), hard (paper 46)=$L/oraclemap_occ_obj_28m_hard/metrics.json" \
  "OracleMap (Occ+Obj) (PPO recipe, 28.3M steps), harder (paper 26)=$L/oraclemap_occ_obj_28m_harder/metrics.json" \
  "NoMap (PPO recipe, 19.7M steps), default (paper 39)=$L/nomap_default/metrics.json" \
  "NoMap (PPO recipe, 19.7M steps), hard (paper 5.2)=$L/nomap_hard/metrics.json" \
  "NoMap (PPO recipe, 19.7M steps), harder (paper 2.8)=$L/nomap_harder/metrics.json" \
  "OracleMap (Occ) (PPO recipe, 31.5M steps), default (paper 26)=$L/oraclemap_occ_default/metrics.json" \
  "OracleMap (Occ) (PPO recipe, 31.5M steps), hard (paper 3.6)=$L/oraclemap_occ_hard/metrics.json" \
  "OracleMap (Occ) (PPO recipe, 31.5M steps), harder (paper 2)=$L/oraclemap_occ_harder/metrics.json" \
  "OracleMap-Waypoints (PPO recipe, 4.5M decisions), default (paper 80)=$L/oraclemap_waypoints_4m_default/metrics.json" \
  "OracleMap-Waypoints (PPO recipe, 4.5M decisions), hard (paper 48)=$L/oraclemap_waypoints_4m_hard/metrics.json" \
  "OracleMap-Waypoints (PPO recipe, 4.5M decisions), harder (paper 31)=$L/oraclemap_waypoints_4m_harder/metrics.json" \
  "ProjNeuralMap (PPO recipe, 18.9M steps), default=$L/projneuralmap_default/metrics.json" \
  "ProjNeuralMap (PPO recipe, 18.9M steps), hard=$L/projneuralmap_hard/metrics.json" \
  "ProjNeuralMap (PPO recipe, 18.9M steps), harder=$L/projneuralmap_harder/metrics.json"
table results/standard_early_termination.md "Early termination (default test episodes, K = 4, --early-termination)" \
  results/intros/standard_early_termination.md \
  "NoMap (PPO recipe, 19.7M steps, float16; trained without the rule, with r_fpd)=$R/nomap_early_termination/metrics.json" \
  "OracleMap (Occ) (PPO recipe, 31.5M steps; trained without the rule, with r_fpd) (paper 0)=$R/oraclemap_occ_early_termination/metrics.json" \
  "OracleMap-Waypoints (trained without the rule)=$R/oraclemap_waypoints_early_termination/metrics.json" \
  "ProjNeuralMap (PPO recipe, 18.9M steps, float16; trained without the rule, with r_fpd) (paper 0.1)=$R/projneuralmap_early_termination/metrics.json" \
  "OracleMap (Occ+Obj), first recipe run (23.1M steps; replaced; trained without the rule, with r_fpd) (paper 6.4)=$R/oraclemap_occ_obj_early_termination/metrics.json" \
  "OracleMap (Occ+Obj) (PPO recipe, 28.3M steps; trained without the rule, with r_fpd) (paper 6.4)=$R/oraclemap_occ_obj_28m_early_termination/metrics.json" \
  "HTP-NearestFrontier, F_O (GPU), PPO object-nav (recipe), first 200=$R/htp_nf_fo_gpu_early_termination_0_200/metrics.json" \
  "HTP-NearestFrontier as above, closeness threshold 0.8, first 100=$R/htp_nf_fo_gpu_early_termination_th08_0_100/metrics.json" \
  "HTP-GCN, F_E-GCN (CPU), F_A and F_O (CPU), PPO object-nav (paper 54)=$R/htp_gcn_early_termination/metrics.json"
