#!/usr/bin/env bash
# A server training job's speed on a quiet machine and beside one busy process, with fixed
# threads (--adaptive_training_threads=false, the baseline) and with threads that give way to
# the load (the default; core/training/thread_governor.h), in one run.
#
# A don_server with the simulated robot collects and processes SCENES toy-train scenes; then,
# per mode, two cpu-default jobs (`donctl train --detach`, the server's 2 threads at nice +10):
# one on the quiet machine, one beside a shell busy loop at normal priority started with it.
# Each job's rate is the steps it made in WINDOW_S seconds after WARMUP_S (the job's
# TrainingProgress.step, polled); then it is cancelled. Prints each rate, the adaptive/fixed
# ratios and a RESULT line.
#
#   bench/training_under_load.sh OUT_DIR
# Environment: SCENES (default 2), WARMUP_S (default 20: loading, and the two 2 s windows the
# governor takes to give way), WINDOW_S (default 40), BUILD_DIR (default build). Run it on a
# quiet machine.
set -euo pipefail
OUT="${1:?usage: bench/training_under_load.sh OUT_DIR}"
SCENES="${SCENES:-2}"
WARMUP_S="${WARMUP_S:-20}"
WINDOW_S="${WINDOW_S:-40}"
BUILD="${BUILD_DIR:-build}"
for bin in "$BUILD/server/don_server" "$BUILD/client/donctl"; do
  [ -x "$bin" ] || { echo "error: $bin is not built" >&2; exit 2; }
done
rm -rf "$OUT"
mkdir -p "$OUT"
SERVER_PID=""
BUSY_PID=""
cleanup() {
  [ -n "$BUSY_PID" ] && kill "$BUSY_PID" 2>/dev/null || true
  if [ -n "$SERVER_PID" ]; then
    kill -TERM "$SERVER_PID" 2>/dev/null || true
    wait "$SERVER_PID" 2>/dev/null || true
  fi
  SERVER_PID=""
}
trap cleanup EXIT

start_server() {  # start_server ADAPTIVE
  rm -f "$OUT/server.port"
  "$BUILD/server/don_server" --data_dir="$OUT/server" --address=127.0.0.1:0 \
    --port_file="$OUT/server.port" --robot=sim --shutdown_grace_s=1 \
    --adaptive_training_threads="$1" 2>>"$OUT/server.log" &
  SERVER_PID=$!
  for _ in $(seq 1800); do
    [ -s "$OUT/server.port" ] && break
    kill -0 "$SERVER_PID" 2>/dev/null || { cat "$OUT/server.log" >&2; exit 1; }
    sleep 0.1
  done
  ADDRESS="127.0.0.1:$(cat "$OUT/server.port")"
  for _ in $(seq 100); do donctl robot status >/dev/null 2>&1 && break; sleep 0.2; done
}
donctl() { "$BUILD/client/donctl" --server="$ADDRESS" --timeout-s=3600 "$@"; }
job_step() {  # job_step JOB: the job's latest step
  donctl --json jobs get "$1" | python3 -c '
import json, sys
print(json.load(sys.stdin).get("training", {}).get("progress", {}).get("step", 0))'
}

start_server true
mapfile -t scenes < <(donctl scenes collect --object=toy_train --scenes="$SCENES" \
  --deformation=0.6 --seed=11 2>/dev/null)
[ "${#scenes[@]}" -eq "$SCENES" ] || { echo "error: collected ${#scenes[@]} scenes" >&2; exit 1; }
train_args=()
for scene in "${scenes[@]}"; do
  donctl scenes process "$scene" >/dev/null 2>&1
  train_args+=("--scene=$scene")
done
cleanup

declare -A rate
for adaptive in false true; do
  start_server "$adaptive"
  for load in quiet busy; do
    if [ "$load" = busy ]; then
      (while :; do :; done) &
      BUSY_PID=$!
    fi
    job=$(donctl --json train --preset=cpu-default --steps=1000000 "${train_args[@]}" --detach |
      python3 -c 'import json, sys; print(json.load(sys.stdin)["name"])')
    sleep "$WARMUP_S"
    s1=$(job_step "$job")
    t1=$(date +%s.%N)
    sleep "$WINDOW_S"
    s2=$(job_step "$job")
    t2=$(date +%s.%N)
    donctl jobs cancel "$job" >/dev/null
    if [ -n "$BUSY_PID" ]; then
      kill "$BUSY_PID"
      wait "$BUSY_PID" 2>/dev/null || true
      BUSY_PID=""
    fi
    rate[$adaptive,$load]=$(python3 -c "print(f'{($s2 - $s1) / ($t2 - $t1):.2f}')")
    echo "adaptive=$adaptive load=$load: steps $s1 -> $s2 in $WINDOW_S s: ${rate[$adaptive,$load]} steps/s"
    sleep 3
  done
  cleanup
done
ratio() { python3 -c "print(f'{$1 / $2:.2f}' if $2 > 0 else 'inf')"; }
busy_ratio=$(ratio "${rate[true,busy]}" "${rate[false,busy]}")
quiet_ratio=$(ratio "${rate[true,quiet]}" "${rate[false,quiet]}")
echo "beside a busy process: adaptive ${rate[true,busy]} against fixed ${rate[false,busy]} steps/s (${busy_ratio}x); quiet: ${rate[true,quiet]} against ${rate[false,quiet]} (${quiet_ratio}x)"
echo "RESULT fixed_quiet_steps_s=${rate[false,quiet]} fixed_busy_steps_s=${rate[false,busy]} adaptive_quiet_steps_s=${rate[true,quiet]} adaptive_busy_steps_s=${rate[true,busy]} busy_ratio=$busy_ratio quiet_ratio=$quiet_ratio"
