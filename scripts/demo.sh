#!/usr/bin/env bash
# The main job: the end-to-end demo through the server and its client, on the simulated robot.
#   scripts/demo.sh [output-folder]            (default: out/demo)
#
# 1. installs and builds; starts a local don_server (loopback, a free port, its data directory
#    in OUTPUT/server, the simulated robot) and stops it again on exit or CTRL-C;
# then, through donctl only:
# 2. the robot scans scenes of a wooden toy train (moved, bent and relit between scenes);
# 3. fusion, rendered depth and change-detection masks (a processing job per scene);
# 4. trains the cpu-default model on all scenes but the last (self-supervised: RGB, depth and
#    poses only), with a live progress line;
# 5. (an extra step with the local `don` tool, which reads the server's stored scenes and model:
#    the server has no evaluation RPC) correspondence error on the held-out scene against
#    simulator ground truth;
# 6. clicks a point on the train (the flat roof of the rear car, between its two pegs) in a frame
#    of the held-out scene and grasps that point in new deformed configurations (GraspPoint with
#    a simulated trial: the server places the train anew before each grasp and scores it with
#    ground truth).
#
# Pictures: OUTPUT/reference/ (the click, the reference's descriptors), OUTPUT/trial_N/ (per view:
# the best match, its heatmap, the descriptors; grasp.png: the planned grasp), and each scene's
# contact sheet in OUTPUT/server/scenes/ID/. The last line is `RESULT ...`.
#
# Knobs (environment): DEMO_STEPS (training steps, default 4000, ~8 minutes), DEMO_SCENES
# (scenes collected, >= 2, default 5), DEMO_TRIALS (grasp trials, default 5), DEMO_SCAN_S
# (seconds of scan per scene, default 70), DEMO_CAMERA_SCALE (simulated camera, 1 = 640x480),
# DEMO_PIXEL (the click U,V in the reference frame, default 213,219), DEMO_EVAL_PAIRS (image
# pairs evaluated, default 20; 0 skips the evaluation), DEMO_VOXEL_MM (fusion voxel, default 3),
# DEMO_BUILD_DIR (default build),
# DEMO_SKIP_SETUP=1 (use the binaries in DEMO_BUILD_DIR as they are; for tests).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-out/demo}"
STEPS="${DEMO_STEPS:-4000}"
SCENES="${DEMO_SCENES:-5}"
TRIALS="${DEMO_TRIALS:-5}"
SCAN_S="${DEMO_SCAN_S:-70}"
CAMERA_SCALE="${DEMO_CAMERA_SCALE:-1}"
PIXEL="${DEMO_PIXEL:-213,219}"
EVAL_PAIRS="${DEMO_EVAL_PAIRS:-20}"
BUILD_DIR="${DEMO_BUILD_DIR:-build}"
VOXEL_MM="${DEMO_VOXEL_MM:-3}"

fail() { echo "[demo] error: $*" >&2; exit 2; }
[[ "$SCENES" =~ ^[0-9]+$ && "$SCENES" -ge 2 ]] || fail "DEMO_SCENES=$SCENES: need >= 2 (training scenes + 1 held out)"
[[ "$TRIALS" =~ ^[0-9]+$ && "$TRIALS" -ge 1 ]] || fail "DEMO_TRIALS=$TRIALS: need >= 1"
[[ "$STEPS" =~ ^[0-9]+$ && "$STEPS" -ge 1 ]] || fail "DEMO_STEPS=$STEPS: need >= 1"
[[ "$EVAL_PAIRS" =~ ^[0-9]+$ ]] || fail "DEMO_EVAL_PAIRS=$EVAL_PAIRS: need a count (0 skips)"
[[ "$PIXEL" =~ ^[0-9]+,[0-9]+$ ]] || fail "DEMO_PIXEL=$PIXEL: need U,V"
U="${PIXEL%,*}"
V="${PIXEL#*,}"

if [ "${DEMO_SKIP_SETUP:-0}" != 1 ]; then scripts/setup.sh "$BUILD_DIR"; fi
SERVER_BIN="$BUILD_DIR/server/don_server"
DONCTL_BIN="$BUILD_DIR/client/donctl"
DON_BIN="$BUILD_DIR/don"
for bin in "$SERVER_BIN" "$DONCTL_BIN" "$DON_BIN"; do
  [ -x "$bin" ] || fail "$bin is not built (run scripts/setup.sh $BUILD_DIR)"
done

rm -rf "$OUT"
mkdir -p "$OUT"
DATA="$OUT/server"
START=$SECONDS
stage_start=$SECONDS
stage() { stage_start=$SECONDS; echo; echo "[demo] $*"; }
stage_done() { echo "[demo]   done in $((SECONDS - stage_start)) s (total $((SECONDS - START)) s)"; }

# --- the server -------------------------------------------------------------------------------
SERVER_PID=""
stop_server() {
  [ -n "$SERVER_PID" ] || return 0
  if kill -0 "$SERVER_PID" 2>/dev/null; then
    kill -TERM "$SERVER_PID" 2>/dev/null || true
    # A graceful shutdown checkpoints a running training job; give it 30 s, then kill.
    for _ in $(seq 300); do kill -0 "$SERVER_PID" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$SERVER_PID" 2>/dev/null || true
  fi
  wait "$SERVER_PID" 2>/dev/null || true
  SERVER_PID=""
}
trap stop_server EXIT
trap 'echo "[demo] interrupted; stopping the server" >&2; exit 130' INT TERM

stage "starting don_server (simulated robot, data in $DATA, log in $OUT/server.log)"
"$SERVER_BIN" --data_dir="$DATA" --address=127.0.0.1:0 --port_file="$OUT/server.port" \
  --robot=sim --camera_scale="$CAMERA_SCALE" --shutdown_grace_s=1 2>"$OUT/server.log" &
SERVER_PID=$!
for _ in $(seq 1800); do
  [ -s "$OUT/server.port" ] && break
  kill -0 "$SERVER_PID" 2>/dev/null || { cat "$OUT/server.log" >&2; fail "don_server exited"; }
  sleep 0.1
done
[ -s "$OUT/server.port" ] || fail "don_server did not start within 180 s (see $OUT/server.log)"
ADDRESS="127.0.0.1:$(cat "$OUT/server.port")"
donctl() { "$DONCTL_BIN" --server="$ADDRESS" "$@"; }
# Serving: the robot answers (and the health service with it).
for _ in $(seq 100); do donctl robot status >/dev/null 2>&1 && break; sleep 0.2; done
donctl robot status | sed 's/^/  /'
echo "[demo]   server at $ADDRESS (pid $SERVER_PID)"

# --- 1. collect ---------------------------------------------------------------------------------
stage "1/6 the simulated robot scans $SCENES scenes of a toy train (moved, bent, relit; ${SCAN_S} s scans)"
mapfile -t SCENE_NAMES < <(donctl scenes collect --object=toy_train --scenes="$SCENES" \
  --deformation=0.6 --seed=1 --scan-duration-s="$SCAN_S")
[ "${#SCENE_NAMES[@]}" -eq "$SCENES" ] || fail "collected ${#SCENE_NAMES[@]} scenes, expected $SCENES"
printf '  %s\n' "${SCENE_NAMES[@]}"
stage_done

# --- 2. process ---------------------------------------------------------------------------------
stage "2/6 fusion, rendered depth and object masks"
for scene in "${SCENE_NAMES[@]}"; do
  donctl scenes process "$scene" --voxel-size-mm="$VOXEL_MM" | sed 's/^/  /'
done
stage_done

# --- 3. train -------------------------------------------------------------------------------------
TRAIN_SCENES=("${SCENE_NAMES[@]:0:$((SCENES - 1))}")
HELD_OUT="${SCENE_NAMES[$((SCENES - 1))]}"
stage "3/6 training the cpu-default model for $STEPS steps on ${#TRAIN_SCENES[@]} scenes (held out: $HELD_OUT)"
train_args=()
for scene in "${TRAIN_SCENES[@]}"; do train_args+=("--scene=$scene"); done
TRAINED=$(donctl train --preset=cpu-default --steps="$STEPS" "${train_args[@]}")
echo "  $TRAINED"
MODEL="${TRAINED%% *}"
[[ "$MODEL" == models/* ]] || fail "training printed no model: $TRAINED"
donctl models show "$MODEL" | sed 's/^/  /'
stage_done

# --- 4. evaluate (extra: the local tool on the server's files) -----------------------------------
EVAL_RESULT=""
if [ "$EVAL_PAIRS" -gt 0 ]; then
  stage "4/6 extra step, with the local \`don\` tool on the server's stored scenes and model (the server has no evaluation RPC): correspondence error across ${SCENE_NAMES[0]} and the held-out $HELD_OUT, vs. simulator ground truth"
  "$DON_BIN" evaluate --scenes "$DATA/${SCENE_NAMES[0]},$DATA/$HELD_OUT" \
    --models "$DATA/$MODEL/model.pt" --pairs "$EVAL_PAIRS" --json "$OUT/evaluation.json" \
    | tee "$OUT/evaluation.txt" | sed 's/^RESULT /  evaluation: /; t; s/^/  /'
  # `don evaluate` names a model's numbers after its folder (the model id).
  EVAL_RESULT=$(sed -n 's/^RESULT //p' "$OUT/evaluation.txt" | tr ' ' '\n' |
    sed "s/^${MODEL#models/}_/model_/" |
    grep -E '^(pairs|model_median_px|model_pck3|model_pck5|model_pck10|model_auc|baseline_mask_centre_median_px)=' |
    sed 's/^pairs=/eval_pairs=/' | tr '\n' ' ')
  stage_done
else
  echo "[demo] 4/6 evaluation skipped (DEMO_EVAL_PAIRS=0)"
fi

# --- 5. the click -----------------------------------------------------------------------------------
FRAME="$HELD_OUT/frames/0"
stage "5/6 the click: pixel ($U, $V) of $FRAME, the roof of the rear car between its pegs"
REFERENCE_OUT=$(donctl grasp reference --model="$MODEL" --frame="$FRAME" --u="$U" --v="$V" \
  --name="roof of the rear car" --save-dir="$OUT/reference")
echo "$REFERENCE_OUT" | sed 's/^/  /'
REFERENCE=$(echo "$REFERENCE_OUT" | head -1 | cut -d' ' -f1)
[[ "$REFERENCE" == references/* ]] || fail "no reference: $REFERENCE_OUT"
stage_done

# --- 6. grasp it in new configurations ---------------------------------------------------------------
stage "6/6 grasping the clicked point in $TRIALS new configurations (the server places the train anew, bent and relit, before each; GraspPoint's default match threshold, 1.5x the model's; success: held, with the true point within 20 mm of the grasp, and within 10 mm)"
successes=0
successes_10mm=0
errors_mm=()
for trial in $(seq 1 "$TRIALS"); do
  dir="$OUT/trial_$trial"
  mkdir -p "$dir"
  echo "[demo] trial $trial/$TRIALS"
  set +e
  donctl grasp point "$REFERENCE" --execute --sim-trial \
    --sim-seed=$((100 + trial)) --sim-deformation=0.6 --save-dir="$dir" \
    --reference-image="$OUT/reference/reference_rgb.png" >"$dir/result.txt"
  code=$?
  set -e
  sed 's/^/  /' "$dir/result.txt"
  # 0: held; 5: no grasp found or not held (still a result); anything else is an error.
  [ "$code" -eq 0 ] || [ "$code" -eq 5 ] || fail "donctl grasp point exited $code"
  grep -q ': SUCCESS' "$dir/result.txt" && successes=$((successes + 1))
  # The server's verdicts (donctl prints "SUCCESS (held, within 20 mm and 10 mm)" for both).
  grep -Eq ': SUCCESS \(held, within [0-9]+ mm and 10 mm\)' "$dir/result.txt" &&
    successes_10mm=$((successes_10mm + 1))
  error=$(sed -n 's/.*located \([0-9.]*\) mm from it.*/\1/p' "$dir/result.txt")
  if [[ "$(head -1 "$dir/result.txt")" == MATCH_FOUND* && -n "$error" ]]; then errors_mm+=("$error"); fi
done
MEDIAN_MM=$(printf '%s\n' "${errors_mm[@]}" | awk 'NF' | sort -n |
  awk '{ v[NR - 1] = $1 } END { if (NR == 0) print "nan"; else printf "%.1f", v[int(NR / 2)] }')
stage_done

echo
echo "[demo] pictures:"
echo "  $OUT/reference/reference.png             the click"
echo "  $OUT/reference/reference_descriptors.png the reference's descriptors (PCA as RGB)"
echo "  $OUT/trial_N/view_NN.png                 each view's best match"
echo "  $OUT/trial_N/view_NN_heatmap.png         match heatmaps"
echo "  $OUT/trial_N/view_NN_descriptors.png     the views' descriptors, coloured like the reference's"
echo "  $OUT/trial_N/grasp.png                   the planned grasp in the best view"
echo "  $DATA/scenes/*/contact_sheet.png         the scans"
echo "[demo] finished in $((SECONDS - START)) s"
RATE=$(awk -v s="$successes" -v n="$TRIALS" 'BEGIN { printf "%.3f", s / n }')
RATE_10=$(awk -v s="$successes_10mm" -v n="$TRIALS" 'BEGIN { printf "%.3f", s / n }')
echo "RESULT trials=$TRIALS successes=$successes success_rate=$RATE successes_10mm=$successes_10mm success_rate_10mm=$RATE_10 median_point_error_mm=$MEDIAN_MM ${EVAL_RESULT}steps=$STEPS seconds=$((SECONDS - START))"
