#!/usr/bin/env python3
"""Identifies the wheels' slip process from a recorded run: how the wheel odometry's heading
error grows with the span it is summed over, fitted as white noise plus a first-order
Gauss-Markov process (the model the fusion's slip states carry).

Reads RUN/wheel-only.traj and RUN/truth.traj (written by `swarm-eval odometry --run RUN`);
uses the steps where the base drives straight (|omega| < 0.25 rad/s, speed > 0.2 m/s), where
the heading error comes from the wheels' slip alone. Prints, per correlation time tried, the
white part per step, the turn-rate sigma of the Gauss-Markov part per unit of speed (rad/m),
the per-wheel slip fraction that gives it on a four-wheel X omni base of centre-to-wheel
distance L, and how well the model fits each span; the best fit last.

    python3 eval/wheel_slip_fit.py RUN [--centre-to-wheel-m 0.075]
"""

import argparse
import bisect
import math
import sys

import numpy as np


def load(path):
    rows = []
    with open(path) as f:
        for line in f:
            if line.strip() and not line.startswith("#"):
                t, x, y, th = map(float, line.split()[:4])
                rows.append((t, x, y, th))
    return rows


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run")
    ap.add_argument("--centre-to-wheel-m", type=float, default=0.075)
    args = ap.parse_args()
    wheel = load(f"{args.run}/wheel-only.traj")
    truth = load(f"{args.run}/truth.traj")
    if len(wheel) < 100 or len(truth) < 100:
        sys.exit("too few samples in the run's trajectories")
    times = [r[0] for r in truth]

    def at(t):
        i = bisect.bisect_left(times, t)
        if i == 0 or i >= len(truth):
            return None
        a, b = truth[i - 1], truth[i]
        u = (t - a[0]) / (b[0] - a[0])
        return (a[1] + u * (b[1] - a[1]), a[2] + u * (b[2] - a[2]), a[3] + u * wrap(b[3] - a[3]))

    errors, straight, speeds, steps = [], [], [], []
    for (t0, *_, h0), (t1, *_, h1) in zip(wheel, wheel[1:]):
        a, b = at(t0), at(t1)
        if a is None or b is None or t1 <= t0:
            continue
        dt = t1 - t0
        true_turn = wrap(b[2] - a[2])
        speed = math.hypot(b[0] - a[0], b[1] - a[1]) / dt
        errors.append(wrap(h1 - h0) - true_turn)
        straight.append(abs(true_turn / dt) < 0.25 and speed > 0.2)
        speeds.append(speed)
        steps.append(dt)
    errors = np.array(errors)
    dt = float(np.median(steps))
    spans = [1, 2, 3, 5, 10, 25, 50]
    measured = []
    for n in spans:
        sums = [errors[k : k + n].sum() for k in range(len(errors) - n) if all(straight[k : k + n])]
        if len(sums) < 20:
            sys.exit(f"too few straight stretches of {n} steps")
        measured.append(float(np.mean(np.square(sums))))
    measured = np.array(measured)
    speed = float(np.median([s for s, k in zip(speeds, straight) if k]))
    print(f"straight steps: {sum(straight)} of {len(errors)}, step {dt * 1e3:.1f} ms, median speed {speed:.3f} m/s")
    best = None
    for tau in [0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 2.0]:
        design = np.array([[n, 2 * tau * tau * (n * dt / tau - 1 + math.exp(-n * dt / tau))] for n in spans])
        weight = 1.0 / measured
        solution, *_ = np.linalg.lstsq(design * weight[:, None], measured * weight, rcond=None)
        white, gm = max(solution[0], 0.0), max(solution[1], 0.0)
        ratio = design @ np.array([white, gm]) / measured
        misfit = float(np.sqrt(np.mean(np.square(np.log(ratio)))))
        per_metre = math.sqrt(gm) / speed
        # Straight along x on a four-wheel X base: omega's error is sigma * v / (2 sqrt 2 L).
        fraction = per_metre * 2 * math.sqrt(2) * args.centre_to_wheel_m
        print(
            f"tau {tau:.1f} s: white {math.degrees(math.sqrt(white)):.4f} deg/step, "
            f"turn-rate sigma {math.sqrt(gm):.4f} rad/s ({per_metre:.4f} rad/m), "
            f"per-wheel slip {fraction * 100:.2f} %, model/measured {' '.join(f'{r:.2f}' for r in ratio)}"
        )
        if best is None or misfit < best[0]:
            best = (misfit, tau, fraction)
    print(f"best: tau {best[1]:.1f} s, per-wheel slip {best[2] * 100:.2f} % (log misfit {best[0]:.3f})")


if __name__ == "__main__":
    main()
