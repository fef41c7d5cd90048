#!/usr/bin/env bash
# Time to quality of training presets on one object: trains each variant on 6 scans in chunks
# (an exact resume from the checkpoint after each chunk), evaluates after every chunk across the
# 2 held-out scans (unseen deformed configurations, simulator ground truth, GraspPoint's matcher:
# `don evaluate`'s default sub-pixel search), and writes a CSV, an SVG plot and a RESULT line.
#
#   bench/time_to_quality.sh OUT_DIR
# Environment: OBJECT (default toy_train), SEED (collection seed, default 11), VARIANTS
# (NAME:STEPS,STEPS,...:FLAGS;... with the cumulative steps evaluated; default the cpu-default
# preset at 2250..9000 steps against cpu-160x120, the previous default on whole 160x120 images,
# at 1250..5000), PAIRS (default 100), REFERENCE_VIEWS (`don evaluate --reference-views`, default
# 1: each query's own image; 8 averages it over its scene's views as SetReference does),
# BUILD_DIR (default build), COLLECT_FLAGS (extra `don collect` flags, e.g. `--deformation 0`
# for a rigid object), THREADS (`--threads` of every `don train` and `don evaluate`, default 2;
# 1 beside other work: two threads sharing busy cores spin in OpenMP barriers). The scans are
# collected and processed into OUT_DIR/data once.
# Minutes are each variant's own training seconds (from `don train`'s RESULT line), so run it on
# a quiet machine.
set -euo pipefail
OUT="${1:?usage: bench/time_to_quality.sh OUT_DIR}"
OBJECT="${OBJECT:-toy_train}"
SEED="${SEED:-11}"
VARIANTS="${VARIANTS:-cpu-default:2250,4500,6750,9000:--preset cpu-default;cpu-160x120:1250,2500,3750,5000:--preset cpu-160x120}"
PAIRS="${PAIRS:-100}"
REFERENCE_VIEWS="${REFERENCE_VIEWS:-1}"
THREADS="${THREADS:-2}"
read -ra collect_flags <<< "${COLLECT_FLAGS:-}"
DON="${BUILD_DIR:-build}/don"
HERE="$(cd "$(dirname "$0")" && pwd)"
[ -x "$DON" ] || { echo "error: $DON is not built" >&2; exit 2; }
mkdir -p "$OUT"
D="$OUT/data"
if [ ! -d "$D/scene_007" ]; then
  "$DON" collect --out "$D" --objects "$OBJECT" --scenes 8 --seed "$SEED" \
    "${collect_flags[@]}" > "$OUT/collect.log"
  "$DON" process --scenes-root "$D" > "$OUT/process.log"
fi
TRAIN="$D/scene_000,$D/scene_001,$D/scene_002,$D/scene_003,$D/scene_004,$D/scene_005"
CSV="$OUT/curves.csv"
echo "variant,steps,minutes,median_px,pck3,pck5,pck10,median3d_mm" > "$CSV"
result="RESULT object=$OBJECT"
IFS=';' read -ra variants <<< "$VARIANTS"
for v in "${variants[@]}"; do
  IFS=':' read -r name chunks flag_text <<< "$v"
  read -ra flags <<< "$flag_text"
  [ -n "$name" ] && [ -n "$chunks" ] || { echo "error: bad variant '$v' (NAME:STEPS,...:FLAGS)" >&2; exit 2; }
  dir="$OUT/$name"
  rm -rf "$dir"
  mkdir -p "$dir"
  seconds=0
  for steps in ${chunks//,/ }; do
    "$DON" train --threads "$THREADS" "${flags[@]}" --out "$dir/model" --steps "$steps" --scenes "$TRAIN" \
      > "$dir/train_$steps.log" 2>&1
    chunk_s=$(sed -n 's/^RESULT .*seconds=\([0-9.]*\) .*/\1/p' "$dir/train_$steps.log")
    seconds=$(awk -v a="$seconds" -v b="$chunk_s" 'BEGIN { print a + b }')
    "$DON" evaluate --scenes "$D/scene_006,$D/scene_007" --models "$dir/model/model.pt" \
      --pairs "$PAIRS" --queries 20 --seed 2 --baselines none --threads "$THREADS" \
      --reference-views "$REFERENCE_VIEWS" > "$dir/eval_$steps.log"
    line=$(grep '^RESULT' "$dir/eval_$steps.log")
    get() { echo "$line" | tr ' ' '\n' | sed -n "s/^model_$1=//p"; }
    row="$name,$steps,$(awk -v s="$seconds" 'BEGIN { printf "%.2f", s / 60 }'),$(get median_px),$(get pck3),$(get pck5),$(get pck10),$(get median3d_mm)"
    echo "$row" | tee -a "$CSV"
  done
  key=$(echo "$name" | tr -c 'a-zA-Z0-9_\n' '_')
  result+=" ${key}_minutes=$(awk -v s="$seconds" 'BEGIN { printf "%.1f", s / 60 }') ${key}_median_px=$(get median_px) ${key}_pck3=$(get pck3) ${key}_pck5=$(get pck5) ${key}_pck10=$(get pck10)"
done
python3 "$HERE/plot_curves.py" "$CSV" "$OUT/time_to_quality.svg"
echo "plot: $OUT/time_to_quality.svg"
echo "$result"
