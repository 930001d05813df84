#!/usr/bin/env python3
"""The NEES of a run binned by the time since the last fused LiDAR scan: where between scans
the filter's claim and its error part. Reads RUN/sigma.tsv written at every estimate
(`swarm-eval odometry --run RUN --sigma-every 0`) and RUN/scans.tsv.

    python3 eval/nees_by_phase.py RUN
"""

import bisect
import csv
import math
import statistics
import sys


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    run = sys.argv[1]
    with open(f"{run}/sigma.tsv") as f:
        rows = [r for r in csv.DictReader(f, delimiter="\t") if r["nees"].lower() != "nan"]
    with open(f"{run}/scans.tsv") as f:
        scans = [float(r["t_s"]) for r in csv.DictReader(f, delimiter="\t") if r["fused"] == "1"]
    if len(rows) < 100 or not scans:
        sys.exit("too few estimates or no fused scan: write sigma.tsv with --sigma-every 0")
    bins = {}
    for r in rows:
        t = float(r["t_s"])
        i = bisect.bisect_right(scans, t + 1e-9) - 1
        if i < 0:
            continue
        since_ms = min(round((t - scans[i]) * 1000 / 20) * 20, 120)
        bins.setdefault(since_ms, []).append(r)
    print("since scan | n | heading error RMS deg | heading sigma RMS deg | NEES heading | position | pose")
    for since_ms in sorted(bins):
        b = bins[since_ms]
        rms = lambda key: math.sqrt(statistics.mean(float(r[key]) ** 2 for r in b))
        mean = lambda key: statistics.mean(float(r[key]) for r in b)
        label = f">= {since_ms}" if since_ms == 120 else f"{since_ms}"
        print(
            f"{label} ms | {len(b)} | {rms('error_deg'):.3f} | {rms('sigma_deg'):.3f} | "
            f"{mean('nees_heading'):.2f} | {mean('nees_position'):.2f} | {mean('nees'):.2f}"
        )
    every = [r for b in bins.values() for r in b]
    mean = lambda key: statistics.mean(float(r[key]) for r in every)
    print(f"all | {len(every)} | | | {mean('nees_heading'):.2f} | {mean('nees_position'):.2f} | {mean('nees'):.2f}")


if __name__ == "__main__":
    main()
