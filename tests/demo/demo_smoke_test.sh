#!/usr/bin/env bash
# ctest `demo_smoke`: the README's main job (scripts/demo.sh) at tiny settings, against the
# binaries of this build, so that the demo cannot rot silently.
#   tests/demo/demo_smoke_test.sh BUILD_DIR
# 1. the demo runs to the end (2 scenes of short scans at 160x120, 20 training steps, 1 grasp
#    trial, 2 evaluation pairs), exits 0 and ends with its RESULT line;
# 2. it wrote its pictures (valid PNGs of the camera's size) and the evaluation report;
# 3. its don_server is gone afterwards;
# 4. a demo stopped while its robot scans (SIGTERM to its process group, as CTRL-C sends SIGINT
#    to it) exits non-zero and leaves no don_server behind.
set -euo pipefail
BUILD_DIR="$(cd "$1" && pwd)"
SOURCE_DIR="$(cd "$(dirname "$0")/../.." && pwd)"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/demo_smoke.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT

fail() { echo "FAIL: $*" >&2; [ -f "$WORK/log" ] && tail -60 "$WORK/log" >&2; exit 1; }
tiny() {
  env DEMO_SKIP_SETUP=1 DEMO_BUILD_DIR="$BUILD_DIR" DEMO_SCENES=2 DEMO_TRIALS=1 DEMO_SCAN_S=2 \
    DEMO_CAMERA_SCALE=0.25 DEMO_VOXEL_MM=6 DEMO_PIXEL="${DEMO_SMOKE_PIXEL:-80,60}" DEMO_EVAL_PAIRS=2 \
    "$@"
}
server_pid() { sed -n 's/.*server at .* (pid \([0-9]*\)).*/\1/p' "$1" | head -1; }

# 1-3: a full tiny run.
tiny DEMO_STEPS=20 "$SOURCE_DIR/scripts/demo.sh" "$WORK/out" >"$WORK/log" 2>&1 ||
  fail "scripts/demo.sh exited $?"
last=$(tail -1 "$WORK/log")
[[ "$last" =~ ^RESULT\ trials=1\ successes=[01]\ success_rate=[0-9.]+\ successes_10mm=[01]\ success_rate_10mm=[0-9.]+\ median_point_error_mm= ]] ||
  fail "the last line is not the RESULT line: $last"
[[ "$last" == *model_median_px=* ]] || fail "RESULT carries no evaluation: $last"
# RESULT counts the trial's own verdict: successes and successes_10mm against the server's
# "grasp X mm from it: SUCCESS" (held, within 20 mm) and X <= 10 of trial_1/result.txt.
verdict=$(grep -E 'grasp [0-9.]+ mm from it' "$WORK/out/trial_1/result.txt" || true)
want=0 want_10mm=0
if [[ "$verdict" =~ grasp\ ([0-9.]+)\ mm\ from\ it:\ SUCCESS ]]; then
  want=1
  awk -v e="${BASH_REMATCH[1]}" 'BEGIN { exit !(e <= 10) }' && want_10mm=1
fi
[[ "$last" == *" successes=$want "* && "$last" == *" successes_10mm=$want_10mm "* ]] ||
  fail "RESULT ($last) disagrees with the trial's verdict: ${verdict:-no grasp}"
for picture in reference/reference.png reference/reference_rgb.png \
               reference/reference_descriptors.png trial_1/view_00.png \
               trial_1/view_00_heatmap.png trial_1/view_00_descriptors.png trial_1/grasp.png; do
  file="$WORK/out/$picture"
  [ -s "$file" ] || fail "$picture was not written"
  # A PNG of the 160x120 camera: signature, then the IHDR width and height.
  [ "$(head -c 8 "$file" | od -An -tx1 | tr -d ' \n')" = 89504e470d0a1a0a ] || fail "$picture is not a PNG"
  size=$(od -An -tu1 -j16 -N8 "$file" | awk '{ printf "%dx%d", $3 * 256 + $4, $7 * 256 + $8 }')
  [ "$size" = 160x120 ] || fail "$picture is $size, not the camera's 160x120"
done
[ -s "$WORK/out/evaluation.json" ] || fail "evaluation.json was not written"
grep -q 'simulated trial (seed 101): toy_train' "$WORK/log" || fail "no simulated trial reported"
pid=$(server_pid "$WORK/log")
[ -n "$pid" ] || fail "the demo did not report its server's pid"
! kill -0 "$pid" 2>/dev/null || fail "don_server (pid $pid) still runs after the demo ended"

# 4: stopped while scanning.
rm -f "$WORK/log"
# (tiny's settings, then these: env takes the last assignment of a name)
setsid bash -c "$(declare -f tiny); BUILD_DIR='$BUILD_DIR'; tiny DEMO_STEPS=20 DEMO_SCAN_S=60 \
  '$SOURCE_DIR/scripts/demo.sh' '$WORK/out2'" >"$WORK/log" 2>&1 &
demo=$!
for _ in $(seq 600); do grep -q 'frame [0-9]' "$WORK/log" 2>/dev/null && break; sleep 0.2; done
grep -q 'frame [0-9]' "$WORK/log" || fail "the second demo never started scanning"
pid=$(server_pid "$WORK/log")
[ -n "$pid" ] || fail "the second demo did not report its server's pid"
kill -TERM -- "-$demo"
code=0
wait "$demo" || code=$?
[ "$code" -ne 0 ] || fail "an interrupted demo exited 0"
for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
! kill -0 "$pid" 2>/dev/null || fail "don_server (pid $pid) outlived the interrupted demo"
echo "demo smoke test passed: $last"
