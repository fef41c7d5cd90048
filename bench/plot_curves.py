#!/usr/bin/env python3
"""Time-to-quality plot (SVG, no dependencies) from bench/time_to_quality.sh's CSV.

usage: plot_curves.py CURVES.csv OUT.svg
CSV columns: variant,steps,minutes,median_px,pck3,pck5,pck10,median3d_mm
Two panels: median error (px, 640x480) and PCK@5 against training minutes, one line per variant.
"""
import csv
import sys

COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]


def panel(rows_by_variant, key, label, x0, y0, w, h, y_max, y_ticks):
    out = []
    x_max = max(r["minutes"] for rows in rows_by_variant.values() for r in rows) * 1.05
    sx = lambda m: x0 + w * m / x_max
    sy = lambda v: y0 + h - h * min(v, y_max) / y_max
    out.append(f'<rect x="{x0}" y="{y0}" width="{w}" height="{h}" fill="none" stroke="#444"/>')
    for t in y_ticks:
        out.append(f'<line x1="{x0}" x2="{x0 + w}" y1="{sy(t):.1f}" y2="{sy(t):.1f}" stroke="#ddd"/>')
        out.append(f'<text x="{x0 - 6}" y="{sy(t) + 4:.1f}" text-anchor="end" font-size="11">{t:g}</text>')
    step = 2 if x_max < 16 else 5
    m = 0
    while m <= x_max:
        out.append(f'<text x="{sx(m):.1f}" y="{y0 + h + 16}" text-anchor="middle" font-size="11">{m}</text>')
        m += step
    out.append(f'<text x="{x0 + w / 2}" y="{y0 + h + 34}" text-anchor="middle" font-size="12">training minutes</text>')
    out.append(f'<text x="{x0}" y="{y0 - 8}" font-size="13" font-weight="bold">{label}</text>')
    for i, (variant, rows) in enumerate(rows_by_variant.items()):
        c = COLOURS[i % len(COLOURS)]
        pts = " ".join(f"{sx(r['minutes']):.1f},{sy(r[key]):.1f}" for r in rows)
        out.append(f'<polyline points="{pts}" fill="none" stroke="{c}" stroke-width="2"/>')
        for r in rows:
            out.append(f'<circle cx="{sx(r["minutes"]):.1f}" cy="{sy(r[key]):.1f}" r="3" fill="{c}"/>')
    return out


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: plot_curves.py CURVES.csv OUT.svg")
    rows_by_variant = {}
    with open(sys.argv[1]) as f:
        for r in csv.DictReader(f):
            for k in ("steps", "minutes", "median_px", "pck3", "pck5", "pck10", "median3d_mm"):
                r[k] = float(r[k])
            rows_by_variant.setdefault(r["variant"], []).append(r)
    for rows in rows_by_variant.values():
        rows.sort(key=lambda r: r["minutes"])
    if not rows_by_variant:
        sys.exit("no rows in " + sys.argv[1])
    W, H = 860, 360
    svg = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" '
           f'font-family="sans-serif"><rect width="{W}" height="{H}" fill="white"/>']
    worst = max(r["median_px"] for rows in rows_by_variant.values() for r in rows)
    y_max = 4 * (int(worst / 4) + 1)
    svg += panel(rows_by_variant, "median_px", "median error, px at 640x480 (lower is better)",
                 60, 40, 340, 240, y_max, [t for t in range(0, y_max + 1, max(1, y_max // 6))])
    svg += panel(rows_by_variant, "pck5", "PCK@5 (higher is better)", 480, 40, 340, 240, 1.0,
                 [0, 0.2, 0.4, 0.6, 0.8, 1.0])
    for i, variant in enumerate(rows_by_variant):
        c = COLOURS[i % len(COLOURS)]
        y = 330 + 0 * i
        x = 60 + 400 * i
        svg.append(f'<line x1="{x}" x2="{x + 24}" y1="{y}" y2="{y}" stroke="{c}" stroke-width="3"/>')
        svg.append(f'<text x="{x + 30}" y="{y + 4}" font-size="12">{variant}</text>')
    svg.append("</svg>")
    with open(sys.argv[2], "w") as f:
        f.write("\n".join(svg) + "\n")


if __name__ == "__main__":
    main()
