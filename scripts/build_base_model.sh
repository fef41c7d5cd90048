#!/usr/bin/env bash
# Builds the pretrained base that cpu-default fine-tunes from (issue 29; docs/results.md,
# "A pretrained base"): one scan of each of 32 objects of the simulator's library (collection
# seeds 21..52, deformed and relit as `don collect` does), fused and masked by `don process`,
# then `don train --preset cpu-base` (cpu-default's network, 14,000 steps) on all 32 scenes.
# Measured on 2 CPU cores with other work beside it: 13.5 minutes of scanning and processing,
# 40.6 of training (about 32 alone on the cores); peak RSS of the training 5.1 GB (the 32
# scenes' decoded frames); 9 GB of scans.
#
# The six objects the project's figures are measured on (toy_train, sneakers and its
# sneakers_single copy, mug, sugar_box, cap, teddy_bear) are left out, so that those figures
# measure objects the base never saw; the library's pattern variants of the same meshes are left
# out too. Then, for each new object:
#
#     don train --preset cpu-default --init OUT/model/model.pt --scenes ... --out MODEL
#
# or through the server: train the base there (`donctl train --preset=cpu-base
# --model-name=base ...`) and `donctl train --init=models/base ...`.
#
# usage: scripts/build_base_model.sh [OUT]      (default out/base_model)
# BUILD_DIR (default build): where `don` is built (scripts/setup.sh BUILD_DIR builds it).
# BASE_THREADS (default 2): training threads. Rerunning skips the scenes already processed and
# resumes the training from its checkpoint.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-out/base_model}"
DON="${BUILD_DIR:-build}/don"
[ -x "$DON" ] || { echo "error: $DON is not built (run scripts/setup.sh ${BUILD_DIR:-build})" >&2; exit 2; }
OBJECTS=(slippers bootie woman_shoes mocassin helmet hat cup coffee_mug coffee_cup
         coffee_cup_tall doll rabbit wood_toy cat chicken basketball toy_car rubiks_cube duck
         spider milk_truck bread hamburger cupcake milk_carton pottery teapot creamer apples glove
         camera joystick)
mkdir -p "$OUT/data" "$OUT/logs"
scenes=()
i=0
for object in "${OBJECTS[@]}"; do
  i=$((i + 1))
  dir="$OUT/data/$object"
  if [ ! -f "$dir/done" ]; then
    rm -rf "$dir"
    echo "scanning and processing $object ($i of ${#OBJECTS[@]})"
    "$DON" collect --out "$dir" --objects "$object" --scenes 1 --seed $((20 + i)) \
      > "$OUT/logs/collect_$object.log" 2>&1 ||
      { echo "error: don collect $object failed, see $OUT/logs/collect_$object.log" >&2; exit 1; }
    "$DON" process --scenes-root "$dir" > "$OUT/logs/process_$object.log" 2>&1 ||
      { echo "error: don process $object failed, see $OUT/logs/process_$object.log" >&2; exit 1; }
    touch "$dir/done"
  fi
  scenes+=("$dir/scene_000")
done
# In the byte order of their paths (the order the measured base was trained in).
list=$(printf '%s\n' "${scenes[@]}" | LC_ALL=C sort | paste -sd, -)
echo "training the base on ${#scenes[@]} scenes (about 35 minutes on 2 cores)"
"$DON" train --preset cpu-base --scenes "$list" --threads "${BASE_THREADS:-2}" --seed 1 \
  --out "$OUT/model" | tee "$OUT/logs/train.log"
echo "base model: $OUT/model/model.pt"
