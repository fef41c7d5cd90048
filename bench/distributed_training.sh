#!/usr/bin/env bash
# Data-parallel `don train` on one machine over loopback Gloo: throughput of 1 rank against
# 2 ranks (1 thread each, so 2 ranks use 2 cores), and each rank's all-reduce time per step
# beside its step time. Also 1 rank with 2 threads, the other way to use 2 cores.
#
#   bench/distributed_training.sh SCENES OUT_DIR      (SCENES: comma-separated scene folders)
# Environment: STEPS (default 40), PRESET (default cpu-default), PAIRS (pairs per step per rank,
# default the preset's), BUILD_DIR (default build), PORT (default 29517), EXTRA (more
# `don train` flags).
# Each run starts fresh in OUT_DIR/<run>. Wall-clock numbers come from `don train`'s RESULT
# lines (its own training seconds); cpu_s_per_pair is the processes' user+system CPU time
# (GNU time), which a machine shared with other work disturbs less.
set -euo pipefail
SCENES="${1:?usage: bench/distributed_training.sh SCENES OUT_DIR}"
OUT="${2:?usage: bench/distributed_training.sh SCENES OUT_DIR}"
STEPS="${STEPS:-40}"
PRESET="${PRESET:-cpu-default}"
PORT="${PORT:-29517}"
DON="${BUILD_DIR:-build}/don"
read -ra extra <<< "${EXTRA:-}"
[ -x "$DON" ] || { echo "error: $DON is not built" >&2; exit 2; }
mkdir -p "$OUT"
pairs_flag=()
[ -n "${PAIRS:-}" ] && pairs_flag=(--pairs-per-step "$PAIRS")

# field NAME LOG: the value of NAME= in LOG's RESULT line.
field() { grep '^RESULT' "$2" | tail -1 | tr ' ' '\n' | sed -n "s/^$1=//p"; }
# cpu LOG: user+system seconds GNU time wrote at the end of LOG.
cpu() { tail -1 "$1" | awk '{print $1 + $2}'; }

train() {  # train RUN RANK WORLD THREADS
  local run="$1" rank="$2" world="$3" threads="$4"
  /usr/bin/time -f "%U %S" "$DON" train --scenes "$SCENES" --out "$OUT/$run" --preset "$PRESET" \
    --steps "$STEPS" --threads "$threads" --checkpoint-every 1000000 --world-size "$world" \
    --rank "$rank" --rendezvous "127.0.0.1:$PORT" "${pairs_flag[@]}" "${extra[@]}" \
    > "$OUT/$run.rank$rank.log" 2>&1
}

rm -rf "$OUT/one" "$OUT/two" "$OUT/one2"
train one 0 1 1
train two 0 2 1 &
rank0=$!
train two 1 2 1 &
rank1=$!
wait "$rank0"
wait "$rank1"
train one2 0 1 2

pairs_one=$(field pairs_per_second "$OUT/one.rank0.log")
pairs_two=$(field pairs_per_second "$OUT/two.rank0.log")
pairs_one2=$(field pairs_per_second "$OUT/one2.rank0.log")
step_one=$(field seconds_per_step "$OUT/one.rank0.log")
step_two=$(field seconds_per_step "$OUT/two.rank0.log")
allreduce0=$(field allreduce_seconds_per_step "$OUT/two.rank0.log")
allreduce1=$(field allreduce_seconds_per_step "$OUT/two.rank1.log")
bytes=$(field allreduce_bytes "$OUT/two.rank0.log")
pairs_per_step=$(field pairs_per_second "$OUT/one.rank0.log" | awk -v s="$step_one" '{printf "%.0f", $1 * s}')
cpu_one=$(cpu "$OUT/one.rank0.log")
cpu_two=$(awk -v a="$(cpu "$OUT/two.rank0.log")" -v b="$(cpu "$OUT/two.rank1.log")" 'BEGIN{print a + b}')
total_pairs_one=$((STEPS * pairs_per_step))
total_pairs_two=$((2 * STEPS * pairs_per_step))
awk -v p1="$pairs_one" -v p2="$pairs_two" -v p12="$pairs_one2" -v s1="$step_one" \
    -v s2="$step_two" -v a0="$allreduce0" -v a1="$allreduce1" -v b="$bytes" \
    -v c1="$cpu_one" -v c2="$cpu_two" -v n1="$total_pairs_one" -v n2="$total_pairs_two" \
    -v steps="$STEPS" -v preset="$PRESET" -v pps="$pairs_per_step" 'BEGIN {
  printf "RESULT preset=%s steps=%d pairs_per_step_per_rank=%d one_rank_pairs_per_s=%.3f " \
         "two_ranks_pairs_per_s=%.3f speedup=%.2f one_rank_two_threads_pairs_per_s=%.3f " \
         "step_s_one_rank=%.3f step_s_two_ranks=%.3f allreduce_s_per_step_rank0=%.4f " \
         "allreduce_s_per_step_rank1=%.4f allreduce_fraction_of_step=%.3f allreduce_bytes=%d " \
         "cpu_s_per_pair_one_rank=%.3f cpu_s_per_pair_two_ranks=%.3f\n",
         preset, steps, pps, p1, p2, p2 / p1, p12, s1, s2, a0, a1, (a0 < a1 ? a0 : a1) / s2, b,
         c1 / n1, c2 / n2
}'
