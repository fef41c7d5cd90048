#!/usr/bin/env bash
# The main job: the end-to-end demo on the simulated robot.
#   scripts/demo.sh [output-folder]            (default: out/demo)
#   DEMO_STEPS=N scripts/demo.sh               (training steps, default 2500, ~8 minutes)
#
# 1. installs and builds; 2. the simulated robot scans 5 scenes of a wooden toy train (moved,
# bent and relit between scenes); 3. fusion, rendered depth and change-detection masks; 4. trains the
# CPU default model (self-supervised: RGB, depth and poses only); 5. evaluates correspondences
# on a held-out scene against simulator ground truth; 6. clicks a point on the train in a
# reference frame and grasps that point in new deformed configurations.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-out/demo}"
STEPS="${DEMO_STEPS:-2500}"
scripts/setup.sh build
rm -rf "$OUT"
mkdir -p "$OUT"
DON=build/don
echo "[demo] 1/5 collecting 5 scenes of a toy train with the simulated robot"
$DON collect --out "$OUT/scenes" --objects toy_train --scenes 5 --deformation 0.6 --seed 1
echo "[demo] 2/5 fusion, rendered depth and object masks"
$DON process --scenes-root "$OUT/scenes"
S="$OUT/scenes"
echo "[demo] 3/5 training the cpu-default model for $STEPS steps on 4 scenes"
$DON train --scenes "$S/scene_000,$S/scene_001,$S/scene_002,$S/scene_003" --out "$OUT/model" \
  --preset cpu-default --steps "$STEPS"
echo "[demo] 4/5 correspondence quality on the held-out scene (vs. trivial baselines)"
$DON evaluate --scenes "$S/scene_000,$S/scene_004" --models "$OUT/model/model.pt" --pairs 20 \
  --json "$OUT/evaluation.json"
echo "[demo] 5/5 grasping the clicked point (pixel 220,225: the roof of the rear car) in 5 new deformed configurations"
FIRST=$(ls "$S/scene_004/processed/images/" | grep -m1 _rgb.png | cut -c1-6)
$DON grasp --model "$OUT/model/model.pt" --reference-scene "$S/scene_004" \
  --reference-frame "$((10#$FIRST))" --pixel 220,225 --trials 5 --out "$OUT/grasps"
echo "[demo] pictures: $OUT/scenes/*/contact_sheet.png, $OUT/scenes/*/fusion_overview.png, $OUT/grasps/"
