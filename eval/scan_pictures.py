#!/usr/bin/env python3
"""A PNG per scan from the `scan-K.json` files `swarm-eval carmen --worst-out DIR` writes: the map
the scan met (grey), the scan at the estimated pose (red) and at the pose the reference's motion
gives (green), and the correspondences at the estimate (blue lines), titled with what the
registration did and the scan's flags. Also writes DIR/index.tsv, one line per scan, worst first.

Set-up:  python3 -m venv .venv && .venv/bin/pip install matplotlib
Usage:   .venv/bin/python eval/scan_pictures.py DIR [--first N] [--half-width-m W]
"""
import argparse
import glob
import json
import math
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402


def arrow(ax, pose, color):
    x, y, theta = pose
    ax.arrow(x, y, 0.4 * math.cos(theta), 0.4 * math.sin(theta), color=color, width=0.03, length_includes_head=True)


def picture(snapshot, path, half_width_m):
    d = snapshot["diagnosis"]
    fig, ax = plt.subplots(figsize=(8, 8), dpi=100)
    x0, y0 = snapshot["pose"][0], snapshot["pose"][1]
    near = lambda p: abs(p[0] - x0) <= half_width_m and abs(p[1] - y0) <= half_width_m
    m = [p for p in snapshot["map"] if near(p)]
    if m:
        ax.scatter([p[0] for p in m], [p[1] for p in m], s=1, c="0.6", label="map before the scan")
    for key, color, label in (("source_at_reference", "tab:green", "scan at the reference"), ("source", "tab:red", "scan at the estimate")):
        pts = snapshot[key]
        ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=3, c=color, label=label)
    ax.add_collection(LineCollection(snapshot["matches"], colors="tab:blue", linewidths=0.5, label="correspondences"))
    arrow(ax, snapshot["reference_pose"], "tab:green")
    arrow(ax, snapshot["pose"], "tab:red")
    ax.set_xlim(x0 - half_width_m, x0 + half_width_m)
    ax.set_ylim(y0 - half_width_m, y0 + half_width_m)
    ax.set_aspect("equal")
    ax.legend(loc="lower right", fontsize=7)
    ax.set_title(
        f"scan {snapshot['scan']} (rank {snapshot['rank']}): error {d['error_m'] * 100:.1f} cm {d['error_deg']:.2f} deg; "
        f"dt {d['dt_s']:.2f} s, prior turn {d['prior'][2]:.1f} deg\n"
        f"{d['correspondences']}/{d['points']} pairs, residual {d['residual_rms_m'] * 100:.1f} cm, "
        f"{d['iterations']} it, correction {d['correction_m'] * 100:.1f} cm {d['correction_deg']:.2f} deg; "
        f"{' '.join(snapshot['flags']) or 'no flag'}",
        fontsize=8,
    )
    fig.savefig(path)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dir")
    parser.add_argument("--first", type=int, default=100, help="pictures of the N worst")
    parser.add_argument("--half-width-m", type=float, default=8.0)
    args = parser.parse_args()
    snapshots = [json.load(open(p)) for p in glob.glob(os.path.join(args.dir, "scan-*.json"))]
    snapshots.sort(key=lambda s: s["rank"])
    with open(os.path.join(args.dir, "index.tsv"), "w") as index:
        index.write("rank\tscan\terror_m\terror_deg\tdt_s\tprior_turn_deg\tpairs\tpoints\tresidual_m\tcorrection_m\tflags\n")
        for s in snapshots:
            d = s["diagnosis"]
            index.write(
                f"{s['rank']}\t{s['scan']}\t{d['error_m']:.4f}\t{d['error_deg']:.3f}\t{d['dt_s']:.2f}\t{d['prior'][2]:.2f}\t"
                f"{d['correspondences']}\t{d['points']}\t{d['residual_rms_m']:.4f}\t{d['correction_m']:.4f}\t{','.join(s['flags'])}\n"
            )
    for s in snapshots[: args.first]:
        picture(s, os.path.join(args.dir, f"rank-{s['rank']:03}-scan-{s['scan']}.png"), args.half_width_m)


if __name__ == "__main__":
    main()
