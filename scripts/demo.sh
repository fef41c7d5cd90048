#!/usr/bin/env bash
# The main job: the end-to-end demo on the simulated robot.
#   scripts/demo.sh [output-folder]     (default: out/demo)
#
# Today it runs the stages that exist: it installs and builds, then the simulated robot scans
# scenes of a deformable object (moved, deformed and relit between scenes) into DON scene logs
# with contact sheets. Fusion, training and grasping join this script as they land.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-out/demo}"
scripts/setup.sh build
rm -rf "$OUT"
mkdir -p "$OUT"
echo "[demo] collecting 4 scenes of a plush toy with the simulated robot into $OUT/scenes"
build/don collect --out "$OUT/scenes" --objects teddy_bear --scenes 4 --deformation 0.6 --seed 1
echo "[demo] contact sheets:"
ls "$OUT"/scenes/*/contact_sheet.png
