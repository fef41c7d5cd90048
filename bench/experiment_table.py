#!/usr/bin/python3
"""Summarises `don evaluate --json` reports of the paper experiments (bench/paper_experiments.sh).

  bench/experiment_table.py NAME REPORT.json [REPORT.json ...]

Each report holds the same methods (models and baselines) on one object. Prints a markdown
table with one row per method: every report's median pixel error, the queries of all reports
pooled (median, PCK@10, fraction under 13% of the diagonal, mean over the reports of closer %), then one line
`RESULT experiment=NAME <method>_median_px=... ...`.
"""
import json
import statistics
import sys


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    name, paths = sys.argv[1], sys.argv[2:]
    reports = []
    for path in paths:
        with open(path) as f:
            reports.append((path, json.load(f)))
    methods = [m["method"] for m in reports[0][1]["methods"]]
    objects = [r.get("object", p.rsplit("/", 1)[-1].replace(".json", "")) for p, r in reports]
    header = ["method"] + [f"{o} median px" for o in objects] + [
        "pooled median px", "PCK@10", "< 13% diagonal", "closer %"]
    print("| " + " | ".join(header) + " |")
    print("|" + " --- |" * len(header))
    result = [f"RESULT experiment={name}"]
    for method in methods:
        row, pooled, closer = [method], [], []
        diagonal = reports[0][1]["image_diagonal_px"]
        for _, report in reports:
            entry = next((m for m in report["methods"] if m["method"] == method), None)
            if entry is None:
                row.append("-")
                continue
            row.append(f"{entry['median_px']:.1f}")
            pooled += entry["errors_px"]
            if entry.get("mean_fraction_closer") is not None:
                closer.append(entry["mean_fraction_closer"])
        median = statistics.median(pooled)
        pck10 = sum(e <= 10 for e in pooled) / len(pooled)
        below = sum(e <= 0.13 * diagonal for e in pooled) / len(pooled)
        row += [f"{median:.1f}", f"{pck10:.3f}", f"{below:.3f}",
                f"{100 * statistics.mean(closer):.2f}" if closer else "-"]
        print("| " + " | ".join(row) + " |")
        key = "".join(c if c.isalnum() else "_" for c in method)
        result.append(f"{key}_median_px={median:.2f} {key}_pck10={pck10:.3f}")
    print(" ".join(result))


if __name__ == "__main__":
    main()
