#!/usr/bin/env bash
# ctest `readme_examples` (label client): every `donctl ...` example line of README.md runs, in
# README order, against a small don_server of this build (loopback, a free port, the simulated
# robot with its 640x480 camera, a fresh data directory), so that the README's examples cannot
# rot silently.
#   tests/client/readme_examples_test.sh BUILD_DIR
#
# An example line is a README line indented by four spaces that starts with `donctl `; its
# trailing `# comment` is dropped. Placeholders take the values the earlier examples produced:
# scenes/ID and scenes/ID2 (the scenes `scenes collect` printed), models/ID (what `train`
# printed), references/ID (what `grasp reference` printed), FOLDER (a copy of scene ID's folder,
# for `scenes import`). `grasp reference`'s pixel --u/--v becomes a pixel of the object in the
# frame (the mask pixel nearest to the mask's centre): where the object lies depends on the
# collected scene, and a simulated trial needs a click on it. A line passes when donctl exits 0 (a `grasp point` line also when it
# exits 5: it ran, and no grasp was found or held). Every line is accounted for: it runs, runs
# with the flags in AMEND (so that the check takes 2-3 minutes), or is in SKIP with
# its reason; a line in neither list that cannot run fails the check, and so does an AMEND or
# SKIP entry whose line is no longer in the README.
set -euo pipefail
BUILD_DIR="$(cd "$1" && pwd)"
SOURCE_DIR="$(cd "$(dirname "$0")/../.." && pwd)"
README="$SOURCE_DIR/README.md"
SERVER_BIN="$BUILD_DIR/server/don_server"
DONCTL_BIN="$BUILD_DIR/client/donctl"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/readme_examples.XXXXXX")"
SERVER_PID=""
cleanup() {
  if [ -n "$SERVER_PID" ]; then
    kill "$SERVER_PID" 2>/dev/null || true
    wait "$SERVER_PID" 2>/dev/null || true
  fi
  rm -rf "$WORK"
}
trap cleanup EXIT
fail() { echo "FAIL: $*" >&2; [ -f "$WORK/server.log" ] && tail -20 "$WORK/server.log" >&2; exit 1; }

# Example lines (placeholders as written) that cannot run against this server, and why.
declare -A SKIP=(
  ["donctl --token-file=TOKEN --tls-ca=cert.pem robot estop"]="needs a server started with TLS and a token (server/auth.h); tests/client/donctl_test runs donctl with --token-file and --tls-ca against one"
)
# Flags appended to an example line, and why (the example as written runs for minutes).
declare -A AMEND=(
  ["donctl scenes collect --object=toy_train --scenes=2"]="--scan-duration-s=2"
  ["donctl train --scene=scenes/ID --scene=scenes/ID2 --preset=cpu-default"]="--steps=20"
  ["donctl train --scene=scenes/ID --scene=scenes/ID2 --init=models/ID"]="--steps=20"
)
declare -A AMEND_REASON=(
  ["donctl scenes collect --object=toy_train --scenes=2"]="the default 70 s scan renders ~170 frames a scene (~50 s each here)"
  ["donctl train --scene=scenes/ID --scene=scenes/ID2 --preset=cpu-default"]="cpu-default's 9000 steps take ~17 minutes"
  ["donctl train --scene=scenes/ID --scene=scenes/ID2 --init=models/ID"]="cpu-default's 9000 steps take ~17 minutes"
)

[ -x "$SERVER_BIN" ] || fail "$SERVER_BIN is not built"
[ -x "$DONCTL_BIN" ] || fail "$DONCTL_BIN is not built"
mapfile -t EXAMPLES < <(sed -n 's/^    \(donctl [^#]*\).*$/\1/p' "$README" | sed 's/[[:space:]]*$//')
[ "${#EXAMPLES[@]}" -ge 10 ] || fail "found only ${#EXAMPLES[@]} donctl examples in README.md"
for key in "${!SKIP[@]}" "${!AMEND[@]}"; do
  printf '%s\n' "${EXAMPLES[@]}" | grep -qxF -- "$key" ||
    fail "the check lists an example README.md no longer has: $key"
done

DATA="$WORK/data"
"$SERVER_BIN" --data_dir="$DATA" --address=127.0.0.1:0 --port_file="$WORK/server.port" \
  --robot=sim --shutdown_grace_s=1 2>"$WORK/server.log" &
SERVER_PID=$!
for _ in $(seq 1800); do
  [ -s "$WORK/server.port" ] && break
  kill -0 "$SERVER_PID" 2>/dev/null || fail "don_server exited"
  sleep 0.1
done
[ -s "$WORK/server.port" ] || fail "don_server did not start within 180 s"
export DON_SERVER="127.0.0.1:$(cat "$WORK/server.port")"
donctl() { "$DONCTL_BIN" --server="$DON_SERVER" "$@"; }
for _ in $(seq 100); do donctl robot status >/dev/null 2>&1 && break; sleep 0.2; done

mkdir -p "$WORK/cwd"
cd "$WORK/cwd"  # examples that write files (--out, --save-dir) write here
SCENE1="" SCENE2="" MODEL="" REFERENCE="" FOLDER=""
ran=0 skipped=0 amended=0
start=$(date +%s)
for example in "${EXAMPLES[@]}"; do
  if [ -n "${SKIP[$example]+x}" ]; then
    echo "SKIP  $example  ($(printf '%s' "${SKIP[$example]}"))"
    skipped=$((skipped + 1))
    continue
  fi
  line="$example"
  if [ -n "${AMEND[$example]+x}" ]; then
    line="$line ${AMEND[$example]}"
    amended=$((amended + 1))
  fi
  # Placeholders, longest first.
  if [[ "$line" == *"scenes/ID"* || "$line" == *FOLDER* ]] && [ -z "$SCENE1" ]; then
    fail "\"$example\" needs a scene, but no earlier example collected one"
  fi
  line="${line//scenes\/ID2/$SCENE2}"
  line="${line//scenes\/ID/$SCENE1}"
  [[ "$line" != *"models/ID"* || -n "$MODEL" ]] || fail "\"$example\" needs a model first"
  line="${line//models\/ID/$MODEL}"
  [[ "$line" != *"references/ID"* || -n "$REFERENCE" ]] || fail "\"$example\" needs a reference"
  line="${line//references\/ID/$REFERENCE}"
  if [[ "$line" == *FOLDER* ]]; then
    FOLDER="$WORK/import/scene"
    mkdir -p "$WORK/import"
    cp -r "$DATA/$SCENE1" "$FOLDER"
    line="${line//FOLDER/$FOLDER}"
  fi
  if [[ "$example" == "donctl train --"* && -n "$SCENE2" ]]; then
    # Setup, not an example: README processes only scenes/ID; training also uses scenes/ID2.
    donctl scenes process "$SCENE2" >"$WORK/setup.out" 2>&1 ||
      fail "processing $SCENE2 before \"$example\": $(tail -3 "$WORK/setup.out")"
  fi
  if [[ "$example" == "donctl grasp reference "* ]]; then
    frame="${line#*--frame=}"; frame="${frame%% *}"
    pixel=$(/usr/bin/python3 - "$DATA/${frame%/frames/*}/processed/image_masks" "${frame##*/}" <<'PY'
import sys, cv2, numpy as np
mask = cv2.imread("%s/%06d_mask.png" % (sys.argv[1], int(sys.argv[2])), cv2.IMREAD_UNCHANGED)
v, u = np.nonzero(mask)
i = np.argmin((u - u.mean()) ** 2 + (v - v.mean()) ** 2)
print(u[i], v[i])
PY
) || fail "no mask for $frame (process the scene first)"
    read -r u v <<<"$pixel"
    line=$(sed -e "s/--u=[0-9]*/--u=$u/" -e "s/--v=[0-9]*/--v=$v/" <<<"$line")
  fi
  read -r -a words <<<"${line#donctl }"
  t0=$(date +%s.%N)
  code=0
  donctl "${words[@]}" >"$WORK/out" 2>"$WORK/err" || code=$?
  seconds=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
  allowed="0"
  [[ "$example" == "donctl grasp point "* ]] && allowed="0 5"
  if [[ " $allowed " != *" $code "* ]]; then
    echo "--- stdout" >&2; tail -20 "$WORK/out" >&2
    echo "--- stderr" >&2; tail -20 "$WORK/err" >&2
    fail "\"$example\" (run as: $line) exited $code"
  fi
  echo "OK    $example  (exit $code, ${seconds} s)"
  [ "$line" = "$example" ] || [ -n "${AMEND[$example]+x}" ] || echo "        ran as: $line"
  [ -z "${AMEND[$example]+x}" ] ||
    echo "        with ${AMEND[$example]}: ${AMEND_REASON[$example]}"
  ran=$((ran + 1))
  # What later examples refer to.
  case "$example" in
    "donctl scenes collect "*)
      mapfile -t scenes < <(grep -o '^scenes/[a-z0-9]*' "$WORK/out" || true)
      [ "${#scenes[@]}" -ge 2 ] || fail "scenes collect printed ${#scenes[@]} scenes, need 2"
      SCENE1="${scenes[0]}" SCENE2="${scenes[1]}"
      # The frame numbers the examples name must exist (they are sparse, not 0, 1, 2, ...).
      for frame in $(grep -o 'scenes/ID2\?/frames/[0-9]*' "$README" | sort -u); do
        scene="$SCENE1"; [[ "$frame" == scenes/ID2/* ]] && scene="$SCENE2"
        listed=$(donctl scenes frames "$scene") || fail "donctl scenes frames $scene failed"
        grep -q "^${frame##*/} " <<<"$listed" ||
          fail "README names $frame, but $scene has no frame ${frame##*/}: $(head -6 <<<"$listed" | tr -s ' \n' ' ')"
      done
      ;;
    "donctl train --"*)
      MODEL=$(grep -o '^models/[a-z0-9]*' "$WORK/out" | head -1 || true)
      [ -n "$MODEL" ] || fail "train printed no model: $(cat "$WORK/out")"
      ;;
    "donctl grasp reference "*)
      REFERENCE=$(grep -o '^references/[a-z0-9]*' "$WORK/out" | head -1 || true)
      [ -n "$REFERENCE" ] || fail "grasp reference printed no reference: $(cat "$WORK/out")"
      ;;
  esac
done
echo "README examples: $ran ran ($amended with flags added), $skipped skipped, $(( $(date +%s) - start )) s"
