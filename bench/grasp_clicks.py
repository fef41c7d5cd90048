#!/usr/bin/env python3
"""bench/grasp_clicks.sh's helper.

  grasp_clicks.py pick MASK_PNG N         prints N clicks "u,v u,v ..." of the mask by the rule
  grasp_clicks.py summarise OUT RUNS NAME...  reads OUT/<run>/<NAME>_<u>,<v>.log (`don grasp`
                                          output), prints the table and the RESULT line, writes
                                          OUT/summary.json

The rule: the mask (non-zero pixels) eroded by a disc of radius 8 px, the pixels of a 16 px grid
(u, v multiples of 16) inside it in (v, u) order, and N of them at evenly spaced ranks (the
first and the last included). Fewer grid pixels than N: all of them.
"""
import glob
import json
import math
import os
import re
import statistics
import sys

import cv2
import numpy as np

ERODE_PX = 8
GRID_PX = 16


def pick(mask_path, count):
    mask = cv2.imread(mask_path, cv2.IMREAD_UNCHANGED)
    if mask is None:
        sys.exit(f"error: cannot read the mask {mask_path}")
    if mask.ndim == 3:
        mask = mask[:, :, 0]
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * ERODE_PX + 1, 2 * ERODE_PX + 1))
    inside = cv2.erode((mask > 0).astype(np.uint8), disc) > 0
    grid = [(u, v) for v in range(0, inside.shape[0], GRID_PX)
            for u in range(0, inside.shape[1], GRID_PX) if inside[v, u]]
    if not grid:
        sys.exit(f"error: {mask_path}: no grid pixel {ERODE_PX} px inside the mask")
    if len(grid) > count:
        ranks = np.linspace(0, len(grid) - 1, count).round().astype(int)
        grid = [grid[r] for r in ranks]
    print(" ".join(f"{u},{v}" for u, v in grid))


TRIAL = re.compile(r"^trial \d+: (\S+); located point error (\S+) mm; grasp (\S+) mm from target"
                   r".*; (SUCCESS \(within 10 mm\)|SUCCESS|failed)", re.M)


def median(values):
    return statistics.median(values) if values else math.nan


def read_run(out, run, names):
    per_object = {}
    for name in names:
        stats = dict(clicks=0, trials=0, successes=0, successes_10mm=0, point_mm=[], grasp_mm=[])
        for path in sorted(glob.glob(os.path.join(out, run, f"{name}_*.log"))):
            if not re.fullmatch(re.escape(name) + r"_\d+,\d+\.log", os.path.basename(path)):
                continue
            text = open(path).read()
            trials = TRIAL.findall(text)
            if not trials or "RESULT " not in text:
                sys.exit(f"error: {path} holds no finished `don grasp` run")
            stats["clicks"] += 1
            for _, point, grasp, verdict in trials:
                stats["trials"] += 1
                stats["successes"] += verdict.startswith("SUCCESS")
                stats["successes_10mm"] += verdict == "SUCCESS (within 10 mm)"
                if point != "nan":
                    stats["point_mm"].append(float(point))
                if grasp != "nan":
                    stats["grasp_mm"].append(float(grasp))
        per_object[name] = stats
    return per_object


def totals(per_object):
    total = dict(trials=0, successes=0, successes_10mm=0, point_mm=[], grasp_mm=[])
    for stats in per_object.values():
        for key in total:
            total[key] += stats[key]
    return total


def summarise(out, runs, names):
    summary, result = {}, []
    for run in runs.split():
        per_object = read_run(out, run, names)
        total = totals(per_object)
        prefix = "" if run == "setting" else run + "_"
        print(f"{run}:")
        print(f"  {'object':<14}{'clicks':>7}{'trials':>7}{'@20mm':>7}{'@10mm':>7}"
              f"{'point_mm':>10}{'grasp_mm':>10}")
        for name, s in list(per_object.items()) + [("all", dict(total, clicks=sum(
                o["clicks"] for o in per_object.values())))]:
            print(f"  {name:<14}{s['clicks']:>7}{s['trials']:>7}{s['successes']:>7}"
                  f"{s['successes_10mm']:>7}{median(s['point_mm']):>10.1f}"
                  f"{median(s['grasp_mm']):>10.1f}")
        result += [f"{prefix}trials={total['trials']}", f"{prefix}successes={total['successes']}",
                   f"{prefix}successes_10mm={total['successes_10mm']}",
                   f"{prefix}median_point_error_mm={median(total['point_mm']):.1f}",
                   f"{prefix}median_grasp_distance_mm={median(total['grasp_mm']):.1f}"]
        for name, s in per_object.items():
            key = re.sub(r"[^A-Za-z0-9_]", "_", name)
            result += [f"{prefix}{key}_successes={s['successes']}",
                       f"{prefix}{key}_successes_10mm={s['successes_10mm']}",
                       f"{prefix}{key}_point_mm={median(s['point_mm']):.1f}"]
        summary[run] = dict(total=total, objects=per_object)
    if "baseline" in summary:
        base = summary["baseline"]["total"]["successes_10mm"]
        setting = summary["setting"]["total"]["successes_10mm"]
        result.append(f"successes_10mm_ratio={setting / base:.3f}" if base else
                      "successes_10mm_ratio=inf")
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    print("RESULT " + " ".join(result))


def main():
    if len(sys.argv) == 4 and sys.argv[1] == "pick":
        pick(sys.argv[2], int(sys.argv[3]))
    elif len(sys.argv) >= 5 and sys.argv[1] == "summarise":
        summarise(sys.argv[2], sys.argv[3], sys.argv[4:])
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
