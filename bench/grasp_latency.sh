#!/usr/bin/env bash
# GraspPoint latency (issue 6): `don grasp` runs the same trials (same --seed: same placements and
# sensor noise) twice in one go, with a setting and with its baseline, and compares the stages
# it prints per trial: planning (cloud fusion + PlanGrasp) and matching + triangulation +
# planning, median, 90th percentile and max. Run it on a quiet machine: the two runs are
# sequential, so the same load affects both.
#
#   bench/grasp_latency.sh [BASELINE_FLAGS] -- DON_GRASP_ARGS...
#
# BASELINE_FLAGS default to `--crop-cloud 0` (fuse the whole scene for the planner, as before
# the planner's cloud was cropped). BASELINE_DON=PATH runs the baseline with another `don`
# binary, e.g. an earlier commit's build (then without flags unless given). Example, scenario
# (iii) of docs/results.md:
#
#   cd /tmp/mo6 && /work/main/bench/grasp_latency.sh -- --model m_specific320/model.pt \
#     --reference-scene sneakers_single/scene_002 --reference-frame 240 --trials 30 \
#     --pixel 222,128 --distractors bootie_single,mocassin_single --seed 100
#
# Ends with: RESULT trials=N baseline_mtp_median_ms=... mtp_median_ms=... baseline_mtp_p90_ms=...
#   mtp_p90_ms=... baseline_mtp_max_ms=... mtp_max_ms=... planning_median_ratio=...
#   mtp_median_ratio=... (baseline / setting) and same_outcomes=K (trials whose whole outcome
#   line is the same both ways).
set -euo pipefail
DON="${DON:-$(cd "$(dirname "$0")/.." && pwd)/build/don}"
BASELINE_DON="${BASELINE_DON:-$DON}"  # e.g. an earlier commit's build
baseline=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do baseline+=("$1"); shift; done
[ $# -gt 0 ] || { echo "usage: bench/grasp_latency.sh [BASELINE_FLAGS] -- DON_GRASP_ARGS..." >&2; exit 2; }
shift
[ $# -gt 0 ] || { echo "no don grasp arguments after --" >&2; exit 2; }
if [ ${#baseline[@]} -eq 0 ] && [ "$BASELINE_DON" = "$DON" ]; then baseline=(--crop-cloud 0); fi
[ -x "$BASELINE_DON" ] || { echo "no baseline don binary at $BASELINE_DON" >&2; exit 2; }
[ -x "$DON" ] || { echo "no don binary at $DON (build first, or set DON)" >&2; exit 2; }
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$BASELINE_DON" grasp "$@" "${baseline[@]}" > "$tmp/baseline.log"
"$DON" grasp "$@" > "$tmp/setting.log"
python3 - "$tmp/baseline.log" "$tmp/setting.log" "${baseline[*]}" <<'EOF'
import re, sys

def read(path):
    planning, mtp, outcomes = [], [], []
    for line in open(path):
        m = re.search(r"planning (\d+) \(matching \+ triangulation \+ planning (\d+)\)", line)
        if m:
            planning.append(int(m.group(1)))
            mtp.append(int(m.group(2)))
        if re.match(r"trial \d+( \([^)]*\))?: ", line):
            outcomes.append(line.rstrip())
    return planning, mtp, outcomes

def q(values, f):
    values = sorted(values)
    return values[min(len(values) - 1, int(f * len(values)))] if values else float("nan")

b_plan, b_mtp, b_out = read(sys.argv[1])
s_plan, s_mtp, s_out = read(sys.argv[2])
if not b_mtp or len(b_mtp) != len(s_mtp):
    sys.exit(f"latency lines: baseline {len(b_mtp)}, setting {len(s_mtp)} (need the same, > 0)")
print(f"baseline ({sys.argv[3] or 'BASELINE_DON'}) against the setting, {len(s_mtp)} trials, ms:")
for name, b, s in (("planning", b_plan, s_plan), ("matching+triangulation+planning", b_mtp, s_mtp)):
    print(f"  {name:32s} median {q(b, .5):5d} -> {q(s, .5):5d}   p90 {q(b, .9):5d} -> {q(s, .9):5d}"
          f"   max {max(b):5d} -> {max(s):5d}")
if len(b_out) != len(s_mtp) or len(s_out) != len(s_mtp):
    sys.exit(f"outcome lines: baseline {len(b_out)}, setting {len(s_out)}, trials {len(s_mtp)}")
same = sum(1 for a, b in zip(b_out, s_out) if a == b)
print(f"RESULT trials={len(s_mtp)} baseline_mtp_median_ms={q(b_mtp, .5)} mtp_median_ms={q(s_mtp, .5)} "
      f"baseline_mtp_p90_ms={q(b_mtp, .9)} mtp_p90_ms={q(s_mtp, .9)} "
      f"baseline_mtp_max_ms={max(b_mtp)} mtp_max_ms={max(s_mtp)} "
      f"planning_median_ratio={q(b_plan, .5) / max(q(s_plan, .5), 1):.2f} "
      f"mtp_median_ratio={q(b_mtp, .5) / max(q(s_mtp, .5), 1):.2f} same_outcomes={same}")
EOF
