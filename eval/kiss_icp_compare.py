#!/usr/bin/env python3
"""KISS-ICP (the `kiss-icp` package from PyPI) on the scans of a `swarm-sim record` folder, for a
side-by-side with `swarm-eval odometry` on the same folder: the same RPE over 10 s windows (% of
the path driven, degrees per 10 m) and ATE against the recorded truth, and the median time per
scan of `register_frame` on one thread.

Settings, chosen for a small indoor space as issue 4 asks (KISS-ICP's defaults are for cars):
voxel 0.1 m, range 0.1-12 m, 20 points per voxel, initial threshold 0.3 m, minimum motion 0.01 m,
deskew on (per-point times as fractions of the revolution), one thread. Each can be changed for a
settings search: KISS_VOXEL, KISS_MAX_RANGE, KISS_POINTS_PER_VOXEL, KISS_INITIAL_THRESHOLD,
KISS_MIN_MOTION, KISS_DESKEW=0. KISS-ICP has no wheel prior: it predicts with constant velocity,
as it is designed to.

The run's messages are read from run.mcap (with the `mcap` package) or, for a recording made with
`--format jsonl`, from scans.jsonl and truth.jsonl.

Set-up:  python3 -m venv .venv-kiss && .venv-kiss/bin/pip install kiss-icp mcap
Usage:   .venv-kiss/bin/python eval/kiss_icp_compare.py RUN_DIR [--robot N]   (one JSON line)
"""
import argparse
import base64
import bisect
import json
import math
import struct
import time

import os

import numpy as np
from kiss_icp.config import KISSConfig
from kiss_icp.kiss_icp import KissICP

DESKEW = os.environ.get("KISS_DESKEW", "1") == "1"
VOXEL = float(os.environ.get("KISS_VOXEL", "0.1"))
INITIAL_THRESHOLD = float(os.environ.get("KISS_INITIAL_THRESHOLD", "0.3"))
POINTS_PER_VOXEL = int(os.environ.get("KISS_POINTS_PER_VOXEL", "20"))
MIN_MOTION = float(os.environ.get("KISS_MIN_MOTION", "0.01"))
MAX_RANGE = float(os.environ.get("KISS_MAX_RANGE", "12.0"))


def read_jsonl(path):
    with open(path) as f:
        for line in f:
            if line.strip():
                yield json.loads(line)


def read_messages(run, kind):
    """The run's messages of one kind ("scan" or "true_poses"), in recorded order."""
    mcap_path = f"{run}/run.mcap"
    if os.path.exists(mcap_path):
        from mcap.reader import make_reader

        with open(mcap_path, "rb") as f:
            for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
                if channel.metadata.get("kind") == kind:
                    yield json.loads(message.data)
        return
    name = {"scan": "scans.jsonl", "true_poses": "truth.jsonl"}[kind]
    yield from read_jsonl(f"{run}/{name}")


def scan_points(message):
    """(angle, range, offset_ns) of each return, from the packed little-endian points."""
    raw = base64.b64decode(message["points"])
    out = []
    for i in range(0, len(raw), 13):
        angle, rng, offset, _intensity = struct.unpack_from("<ffIB", raw, i)
        out.append((angle, rng, offset))
    return out


class Truth:
    def __init__(self, samples):
        self.t = [s[0] for s in samples]
        self.p = [s[1] for s in samples]
        self.path = [0.0]
        for a, b in zip(self.p, self.p[1:]):
            self.path.append(self.path[-1] + math.hypot(b[0] - a[0], b[1] - a[1]))

    def at(self, t):
        i = bisect.bisect_right(self.t, t) - 1
        if i < 0 or i + 1 >= len(self.t):
            return None
        f = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
        a, b = self.p[i], self.p[i + 1]
        dth = math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2]))
        return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * dth)

    def path_at(self, t):
        i = bisect.bisect_right(self.t, t) - 1
        p = self.at(t)
        return self.path[i] + math.hypot(p[0] - self.p[i][0], p[1] - self.p[i][1])


def compose(a, b):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


def inverse(a):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2])


def relative_error(estimate, truth, window=10.0, min_path=0.05):
    pct, deg = [], []
    times = [e[0] for e in estimate]
    for i, (t0, e0) in enumerate(estimate):
        j = bisect.bisect_left(times, t0 + window)
        if j >= len(estimate):
            break
        t1, e1 = estimate[j]
        g0, g1 = truth.at(t0), truth.at(t1)
        if g0 is None or g1 is None:
            continue
        path = truth.path_at(t1) - truth.path_at(t0)
        if path < min_path:
            continue
        err = compose(inverse(compose(inverse(g0), g1)), compose(inverse(e0), e1))
        pct.append(100.0 * math.hypot(err[0], err[1]) / path)
        deg.append(abs(math.degrees(math.atan2(math.sin(err[2]), math.cos(err[2])))) * 10.0 / path)
    if not pct:
        return None, None
    return sum(pct) / len(pct), sum(deg) / len(deg)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--robot", type=int)
    args = parser.parse_args()
    meta = json.load(open(f"{args.run}/run.json"))
    robot = args.robot or meta["robot"]
    truth = Truth(
        [
            (m["stamp"] * 1e-9, (r["pose"]["x"], r["pose"]["y"], r["pose"]["theta"]))
            for m in read_messages(args.run, "true_poses")
            for r in m["robots"]
            if r["robot_id"] == robot
        ]
    )

    config = KISSConfig()
    config.data.max_range = MAX_RANGE
    config.data.min_range = 0.1
    config.data.deskew = DESKEW
    config.mapping.voxel_size = VOXEL
    config.mapping.max_points_per_voxel = POINTS_PER_VOXEL
    config.adaptive_threshold.initial_threshold = INITIAL_THRESHOLD
    config.adaptive_threshold.min_motion_th = MIN_MOTION
    config.registration.max_num_threads = 1
    odometry = KissICP(config)

    estimate, times = [], []
    start = None
    for message in read_messages(args.run, "scan"):
        if message["robot_id"] != robot:
            continue
        points = [p for p in scan_points(message) if p[1] > 0.0]
        period = max(p[2] for p in points) or 1
        frame = np.array([[r * math.cos(a), r * math.sin(a), 0.0] for a, r, _ in points])
        stamps = np.array([o / period for _, _, o in points])
        began = time.perf_counter()
        odometry.register_frame(frame, stamps)
        times.append((time.perf_counter() - began) * 1e3)
        pose = odometry.last_pose
        # KISS-ICP deskews to the middle of the revolution: its pose is that moment's.
        t = message["stamp"] * 1e-9 + 0.5 * period * 1e-9
        local = (pose[0, 3], pose[1, 3], math.atan2(pose[1, 0], pose[0, 0]))
        if start is None:
            start = truth.at(t) or truth.p[0]
        estimate.append((t, compose(start, local)))

    pct, deg = relative_error(estimate, truth)
    errors = [
        math.hypot(p[0] - g[0], p[1] - g[1]) for t, p in estimate if (g := truth.at(t)) is not None
    ]
    print(
        json.dumps(
            {
                "run": args.run,
                "robot": robot,
                "tool": "kiss-icp",
                "rpe_10s_pct": pct,
                "rpe_deg_per_10m": deg,
                "ate_rmse_m": math.sqrt(sum(e * e for e in errors) / len(errors)),
                "ms_per_scan_median": float(np.median(times)),
                "scans": len(times),
                "settings": {
                    "voxel_m": VOXEL,
                    "range_m": [0.1, MAX_RANGE],
                    "max_points_per_voxel": POINTS_PER_VOXEL,
                    "initial_threshold_m": INITIAL_THRESHOLD,
                    "min_motion_m": MIN_MOTION,
                    "deskew": DESKEW,
                    "threads": 1,
                },
            }
        )
    )


if __name__ == "__main__":
    main()
