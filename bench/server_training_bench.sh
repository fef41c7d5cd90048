#!/usr/bin/env bash
# Training speed inside the server against `don train` (the baseline) on the same scenes, in one
# run: a don_server with the simulated robot collects and processes SCENES toy-train scenes
# (processing runs fusion, which starts OpenMP threads on a job worker), trains the cpu-default
# preset for STEPS steps as a job (`donctl train`), then `don train` trains the same preset on the
# server's processed scene folders. Each side's steps/s is over its whole run (the job's
# TrainingProgress.steps_per_second; `don train`'s RESULT seconds_per_step).
#
#   bench/server_training_bench.sh OUT_DIR
# Environment: STEPS (default 600), SCENES (default 2), THREADS (`don train --threads`, default
# 2: the server trains with 2), BUILD_DIR (default build). Run it on a quiet machine.
set -euo pipefail
OUT="${1:?usage: bench/server_training_bench.sh OUT_DIR}"
STEPS="${STEPS:-600}"
SCENES="${SCENES:-2}"
THREADS="${THREADS:-2}"
BUILD="${BUILD_DIR:-build}"
for bin in "$BUILD/server/don_server" "$BUILD/client/donctl" "$BUILD/don"; do
  [ -x "$bin" ] || { echo "error: $bin is not built" >&2; exit 2; }
done
rm -rf "$OUT"
mkdir -p "$OUT"
"$BUILD/server/don_server" --data_dir="$OUT/server" --address=127.0.0.1:0 \
  --port_file="$OUT/server.port" --robot=sim --shutdown_grace_s=1 2>"$OUT/server.log" &
SERVER_PID=$!
trap 'kill -TERM $SERVER_PID 2>/dev/null || true; wait $SERVER_PID 2>/dev/null || true' EXIT
for _ in $(seq 1800); do
  [ -s "$OUT/server.port" ] && break
  kill -0 "$SERVER_PID" 2>/dev/null || { cat "$OUT/server.log" >&2; exit 1; }
  sleep 0.1
done
ADDRESS="127.0.0.1:$(cat "$OUT/server.port")"
donctl() { "$BUILD/client/donctl" --server="$ADDRESS" --timeout-s=3600 "$@"; }
for _ in $(seq 100); do donctl robot status >/dev/null 2>&1 && break; sleep 0.2; done

mapfile -t scenes < <(donctl scenes collect --object=toy_train --scenes="$SCENES" \
  --deformation=0.6 --seed=11 2>/dev/null)
[ "${#scenes[@]}" -eq "$SCENES" ] || { echo "error: collected ${#scenes[@]} scenes" >&2; exit 1; }
train_args=()
folders=()
for scene in "${scenes[@]}"; do
  donctl scenes process "$scene" > /dev/null 2>&1
  train_args+=("--scene=$scene")
  folders+=("$OUT/server/${scene}")
done

donctl --json train --preset=cpu-default --steps="$STEPS" "${train_args[@]}" \
  > "$OUT/server_train.json" 2>/dev/null
# The job's last steps/s, wherever donctl's JSON holds it (TrainingProgress.steps_per_second).
steps_per_second() { python3 -c '
import json, sys
def find(v):
    if isinstance(v, dict):
        if "steps_per_second" in v: return v["steps_per_second"]
        v = list(v.values())
    if isinstance(v, list):
        for x in v:
            r = find(x)
            if r is not None: return r
    return None
print(find(json.load(open(sys.argv[1]))) or "")' "$1"; }
server_sps=$(steps_per_second "$OUT/server_train.json")
if [ -z "$server_sps" ]; then
  # The model's id is its training job's.
  job=$(grep -o 'models/[0-9a-f]*' "$OUT/server_train.json" | head -1 | sed 's/^models/jobs/')
  donctl --json jobs show "$job" > "$OUT/server_job.json"
  server_sps=$(steps_per_second "$OUT/server_job.json")
fi
[ -n "$server_sps" ] || { echo "error: no steps_per_second in $OUT/server_train.json" >&2; exit 1; }

scene_list=$(IFS=,; echo "${folders[*]}")
"$BUILD/don" train --preset cpu-default --steps "$STEPS" --threads "$THREADS" \
  --scenes "$scene_list" --out "$OUT/cli_model" > "$OUT/cli_train.log" 2>&1
cli_s=$(sed -n 's/^RESULT .* seconds_per_step=\([0-9.]*\) .*/\1/p' "$OUT/cli_train.log")
[ -n "$cli_s" ] || { echo "error: no RESULT in $OUT/cli_train.log" >&2; exit 1; }
awk -v s="$server_sps" -v c="$cli_s" -v n="$STEPS" 'BEGIN {
  printf "RESULT steps=%d server_steps_per_s=%.2f cli_steps_per_s=%.2f server_over_cli=%.3f\n",
         n, s, 1 / c, s * c }'
