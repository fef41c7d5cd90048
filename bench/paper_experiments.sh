#!/usr/bin/env bash
# The paper's experiments (issue 5), rerun on simulated scenes with the committed tools:
#   bench/paper_experiments.sh EXPERIMENT [WORKDIR]      EXPERIMENT: data | a | b | c | all
#
#  data  collects and processes the scenes (skips what exists):
#        WORKDIR/train: 8 toy-train scenes (seed 11; docs/results.md's cpu-default data);
#        WORKDIR/three/OBJ: 3 scenes each of toy_train, milk_truck and chicken (seeds 41-43).
#  a     paper Fig. 4: standard-SO, no-hard-neg, no-masking and Schmidt. The paper's presets
#        (contrastive loss, hard-negative scaling, masking as each preset says, D=3, Adam 1e-4)
#        on the CPU default's network (ResNet-18 FPN at 160x120) so that four runs fit in
#        minutes; trained on train/scene_000-005, evaluated across the unseen scenes 6 and 7.
#  b     paper Fig. 6a: with and without background randomisation on a small dataset (three
#        objects, 2 training scenes each); cpu-default against the same with
#        --background-randomization 0; evaluated per object across a training scene and the
#        held-out scene_002.
#  c     paper Fig. 5: three objects without and with the cross-object loss (specific mode,
#        50% cross-object pairs) at D=2 (scatter plots), and precision against D for the
#        cross-object models at D=2, 3 and 16.
# Knobs (environment): STEPS (training steps per run, default 1500), THREADS (default 2),
# PAIRS (evaluation pairs per object, default 30), C_DIMS (experiment c's descriptor dimensions
# with the cross-object loss, default "2 3 16"), BUILD (default build), PROCESS_THREADS (fusion
# threads, default 2; 1 is faster while other processes share the cores, whose OpenMP barriers
# otherwise wait on descheduled threads).
# Writes WORKDIR/EXPERIMENT/: models, evaluate JSON reports and plots, table.md; each experiment
# ends by printing its `RESULT experiment=...` line (also in table.md).
set -euo pipefail
cd "$(dirname "$0")/.."
EXPERIMENT="${1:?usage: bench/paper_experiments.sh data|a|b|c|all [WORKDIR]}"
W="${2:-out/experiments}"
STEPS="${STEPS:-1500}"
THREADS="${THREADS:-2}"
PAIRS="${PAIRS:-30}"
PROCESS_THREADS="${PROCESS_THREADS:-2}"
C_DIMS="${C_DIMS:-2 3 16}"
BUILD="${BUILD:-build}"
DON="$BUILD/don"
[ -x "$DON" ] || { echo "error: $DON is not built (scripts/setup.sh $BUILD)" >&2; exit 2; }
mkdir -p "$W"
THREE_OBJECTS=(toy_train milk_truck chicken)

log() { echo "[experiments $(date +%H:%M:%S)] $*"; }

collect() {  # collect OUT OBJECT SCENES SEED
  if [ -d "$1/scene_$(printf %03d $(($3 - 1)))/processed/image_masks" ]; then return; fi
  rm -rf "$1"
  "$DON" collect --out "$1" --objects "$2" --scenes "$3" --seed "$4"
  "$DON" process --scenes-root "$1" --threads "$PROCESS_THREADS"
}

data() {
  collect "$W/train" toy_train 8 11
  local seed=41
  for obj in "${THREE_OBJECTS[@]}"; do
    collect "$W/three/$obj" "$obj" 3 "$seed"
    seed=$((seed + 1))
  done
}

train() {  # train OUT [don train flags...]; skips a finished model, resumes an interrupted one
  local out="$1"; shift
  if [ -f "$out/model.pt" ]; then log "have $out"; return; fi
  log "train $out: $*"
  /usr/bin/time -f "%e" -o "$out.seconds" "$DON" train --out "$out" --steps "$STEPS" \
    --threads "$THREADS" "$@" | tail -2
}

seconds() { cat "$1.seconds" 2>/dev/null || echo "?"; }

# Evaluate models (comma list) on each object's scenes; writes DIR/OBJ.json and DIR/plots_OBJ.
evaluate_three() {  # evaluate_three DIR MODELS
  local dir="$1" models="$2"
  for obj in "${THREE_OBJECTS[@]}"; do
    "$DON" evaluate --scenes "$W/three/$obj/scene_000,$W/three/$obj/scene_002" --object "$obj" \
      --models "$models" --pairs "$PAIRS" --queries 20 --seed 2 --baselines none --subpixel \
      --json "$dir/$obj.json" --plots "$dir/plots_$obj" --heatmaps 2 --descriptor-frames 2 |
      tail -1
  done
}

three_scenes() {  # the training scenes of the three objects, and their labels
  local scenes=() obj
  for obj in "${THREE_OBJECTS[@]}"; do scenes+=("$W/three/$obj/scene_000" "$W/three/$obj/scene_001"); done
  (IFS=,; echo "${scenes[*]}")
}

experiment_a() {
  local dir="$W/a" d="$W/train" models=()
  mkdir -p "$dir"
  local scenes="$d/scene_000,$d/scene_001,$d/scene_002,$d/scene_003,$d/scene_004,$d/scene_005"
  for preset in standard-so no-hard-neg no-masking schmidt; do
    train "$dir/$preset" --preset "$preset" --backbone resnet18 --decoder fpn --width 160 \
      --scenes "$scenes"
    models+=("$dir/$preset/model.pt")
  done
  "$DON" evaluate --scenes "$d/scene_006,$d/scene_007" --models "$(IFS=,; echo "${models[*]}")" \
    --pairs "$PAIRS" --queries 20 --seed 2 --baselines none --subpixel --json "$dir/toy_train.json" \
    --plots "$dir/plots" --heatmaps 2 --descriptor-frames 2 | tail -1
  {
    for preset in standard-so no-hard-neg no-masking schmidt; do
      echo "- $preset: $(seconds "$dir/$preset") s training"
    done
    echo
    /usr/bin/python3 bench/experiment_table.py a "$dir/toy_train.json"
  } | tee "$dir/table.md"
}

experiment_b() {
  local dir="$W/b" scenes
  mkdir -p "$dir"
  scenes="$(three_scenes)"
  train "$dir/with-DR" --preset cpu-default --scenes "$scenes"
  train "$dir/without-DR" --preset cpu-default --background-randomization 0 --scenes "$scenes"
  evaluate_three "$dir" "$dir/with-DR/model.pt,$dir/without-DR/model.pt"
  {
    for m in with-DR without-DR; do echo "- $m: $(seconds "$dir/$m") s training"; done
    echo
    /usr/bin/python3 bench/experiment_table.py b "$dir"/{toy_train,milk_truck,chicken}.json
  } | tee "$dir/table.md"
}

experiment_c() {
  local dir="$W/c" scenes models=()
  mkdir -p "$dir"
  scenes="$(three_scenes)"
  train "$dir/no-cross-object-D2" --preset consistent --dim 2 --scenes "$scenes"
  for dim in $C_DIMS; do
    train "$dir/cross-object-D$dim" --preset specific --dim "$dim" --scenes "$scenes"
    models+=("$dir/cross-object-D$dim/model.pt")
  done
  local held_out=() obj
  for obj in "${THREE_OBJECTS[@]}"; do held_out+=("$W/three/$obj/scene_002"); done
  for m in no-cross-object-D2 cross-object-D2 cross-object-D16; do
    "$DON" scatter --model "$dir/$m/model.pt" --scenes "$(IFS=,; echo "${held_out[*]}")" \
      --pixels 3000 --out "$dir/scatter_$m.png" --json "$dir/scatter_$m.json" | tail -1 |
      tee "$dir/scatter_$m.result"
  done
  evaluate_three "$dir" "$dir/no-cross-object-D2/model.pt,$(IFS=,; echo "${models[*]}")"
  {
    for m in no-cross-object-D2 $(for dim in $C_DIMS; do echo cross-object-D$dim; done); do
      echo "- $m: $(seconds "$dir/$m") s training"
    done
    for m in no-cross-object-D2 cross-object-D2 cross-object-D16; do
      echo "- scatter: $(cat "$dir/scatter_$m.result")"
    done
    echo
    /usr/bin/python3 bench/experiment_table.py c "$dir"/{toy_train,milk_truck,chicken}.json
  } | tee "$dir/table.md"
}

case "$EXPERIMENT" in
  data) data ;;
  a) data; experiment_a ;;
  b) data; experiment_b ;;
  c) data; experiment_c ;;
  all) data; experiment_a; experiment_b; experiment_c ;;
  *) echo "error: unknown experiment '$EXPERIMENT' (data, a, b, c, all)" >&2; exit 2 ;;
esac
