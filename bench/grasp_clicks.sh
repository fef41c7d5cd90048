#!/usr/bin/env bash
# GraspPoint over many clicks per object, chosen by a rule before any result: the demo and the
# scenarios each grasp one clicked point, so a planner or matcher change measured there can be
# fitted to that point. Here each object's clicks are CLICKS pixels of the reference frame's
# processed mask, eroded by 8 px (no silhouette pixels), on a 16 px grid, evenly spaced in
# (v, u) order (bench/grasp_clicks.py picks them); each click runs `don grasp` for TRIALS
# trials (seeds SEED .. SEED + TRIALS - 1: every click of an object meets the same placements).
#
#   bench/grasp_clicks.sh OUT_DIR NAME=MODEL:SCENE [NAME=MODEL:SCENE ...]
#
# MODEL is a model.pt, SCENE a processed scene of the object (its frame FRAME is the reference;
# the trials place that scene's object). Environment: CLICKS (default 8), TRIALS (10), SEED
# (101), FRAME (0), DON (default build/don), FLAGS (extra `don grasp` flags), and, to compare a
# setting against a baseline in the same run, BASELINE_FLAGS and/or BASELINE_DON (another
# binary, e.g. an earlier commit's build): the baseline runs the same clicks and trials first.
# Writes OUT_DIR/<run>/<NAME>_<u>,<v>.log and OUT_DIR/summary.json; prints per object the
# successes at 20 mm and 10 mm (docs/results.md's trial rule), the located point's error and
# the grasp's distance from the true point (medians over the trials that located a point and
# that executed a grasp), and ends with
#   RESULT trials=... successes=... successes_10mm=... median_point_error_mm=...
#     median_grasp_distance_mm=... <NAME>_successes=... <NAME>_successes_10mm=... ...
# (with a baseline: the same keys prefixed baseline_, and successes_10mm_ratio = setting /
# baseline).
set -euo pipefail
OUT="${1:?usage: bench/grasp_clicks.sh OUT_DIR NAME=MODEL:SCENE ...}"
shift
[ $# -gt 0 ] || { echo "error: no NAME=MODEL:SCENE given" >&2; exit 2; }
HERE="$(cd "$(dirname "$0")" && pwd)"
PY="${PYTHON:-/usr/bin/python3}"  # Debian's, with python3-opencv and python3-numpy
DON="${DON:-$HERE/../build/don}"
BASELINE_DON="${BASELINE_DON:-}"
CLICKS="${CLICKS:-8}"
TRIALS="${TRIALS:-10}"
SEED="${SEED:-101}"
FRAME="${FRAME:-0}"
for name in CLICKS TRIALS SEED FRAME; do
  [[ "${!name}" =~ ^[0-9]+$ ]] || { echo "error: $name='${!name}' is not a whole number" >&2; exit 2; }
done
[ "$CLICKS" -gt 0 ] && [ "$TRIALS" -gt 0 ] || { echo "error: CLICKS and TRIALS must be > 0" >&2; exit 2; }
read -ra flags <<< "${FLAGS:-}"
[ -x "$DON" ] || { echo "error: no don binary at $DON (build first, or set DON)" >&2; exit 2; }
runs=(setting)
if [ -n "${BASELINE_FLAGS:-}" ] || [ -n "$BASELINE_DON" ]; then
  runs=(baseline setting)
  [ -z "$BASELINE_DON" ] || [ -x "$BASELINE_DON" ] ||
    { echo "error: no baseline don binary at $BASELINE_DON" >&2; exit 2; }
fi
mkdir -p "$OUT"
objects=()
for spec in "$@"; do
  name="${spec%%=*}"
  rest="${spec#*=}"
  model="${rest%%:*}"
  scene="${rest#*:}"
  [ "$name" != "$spec" ] && [ "$model" != "$rest" ] && [ -n "$name" ] ||
    { echo "error: '$spec' is not NAME=MODEL:SCENE" >&2; exit 2; }
  [ -f "$model" ] || { echo "error: $name: no model file $model" >&2; exit 2; }
  mask=$(printf '%s/processed/image_masks/%06d_mask.png' "$scene" "$FRAME")
  [ -f "$mask" ] || { echo "error: $name: no mask $mask (a processed scene?)" >&2; exit 2; }
  clicks=$("$PY" "$HERE/grasp_clicks.py" pick "$mask" "$CLICKS")
  echo "$name: clicks $clicks"
  objects+=("$name")
  for run in "${runs[@]}"; do
    mkdir -p "$OUT/$run"
    don="$DON"
    run_flags=("${flags[@]}")
    if [ "$run" = baseline ]; then
      don="${BASELINE_DON:-$DON}"
      read -ra run_flags <<< "${BASELINE_FLAGS:-}"
    fi
    for click in $clicks; do
      "$don" grasp --model "$model" --reference-scene "$scene" --reference-frame "$FRAME" \
        --pixel "$click" --trials "$TRIALS" --seed "$SEED" "${run_flags[@]}" \
        > "$OUT/$run/${name}_$click.log" 2>&1 ||
        { echo "error: don grasp failed, see $OUT/$run/${name}_$click.log" >&2; exit 1; }
    done
  done
done
"$PY" "$HERE/grasp_clicks.py" summarise "$OUT" "${runs[*]}" "${objects[@]}"
