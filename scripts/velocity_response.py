#!/usr/bin/env python3
"""Fits the deployed vehicles' velocity response from `lab swarm` output.

Usage: python3 scripts/velocity_response.py SWARM_OUT/sitl-episode.json [...]

For every decision step it takes the velocity at the end of the step before (v0) and of this
step (v1) from the episode's `motion` records and fits `v1 - s = r (v0 - s)`, where `s` is the
step's velocity setpoint and `r` the fraction of the velocity error left after one decision
period. The setpoint is not recorded; the script takes the one of the four axis moves at full
speed (the default discrete policy's moves, `[task.action] max_speed_m_s`, default 5 m/s) that
fits best, so it applies to runs of that policy only. Steps whose error was under 3 m/s are
skipped (too small to fit). A first-order velocity loop of gain k (1/s) leaves r = exp(-k T);
the script prints the median r and that k, which is what `[world.kinematics]
velocity_gain_per_s` of the lab's kinematic model stands for.
"""

import json
import math
import statistics
import sys


def fit(path, speed=5.0, min_error=3.0):
    with open(path) as f:
        episode = json.load(f)
    period = float(episode.get("decision_period_s", 1.0))
    moves = [(speed, 0.0), (0.0, speed), (-speed, 0.0), (0.0, -speed)]
    kept, residuals = [], []
    for vehicle in episode["motion"]:
        velocities = [m["velocity_ne_m_s"] for m in vehicle]
        for v0, v1 in zip(velocities, velocities[1:]):
            best = None
            for s in moves:
                e0 = (v0[0] - s[0], v0[1] - s[1])
                e1 = (v1[0] - s[0], v1[1] - s[1])
                n0 = e0[0] ** 2 + e0[1] ** 2
                r = (e0[0] * e1[0] + e0[1] * e1[1]) / n0 if n0 > 1e-9 else 0.0
                r = min(max(r, 0.0), 1.0)
                miss = math.hypot(e1[0] - r * e0[0], e1[1] - r * e0[1])
                if best is None or miss < best[0]:
                    best = (miss, r, math.sqrt(n0))
            if best[2] >= min_error:
                kept.append(best[1])
                residuals.append(best[0])
    return period, kept, residuals


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    everything = []
    for path in sys.argv[1:]:
        period, kept, residuals = fit(path)
        if not kept:
            print(f"{path}: no step with a large enough velocity error")
            continue
        r = statistics.median(kept)
        everything.extend(kept)
        print(
            f"{path}: {len(kept)} steps, error left after a step r = {r:.3f} "
            f"(quartiles {statistics.quantiles(kept, n=4)[0]:.3f}..{statistics.quantiles(kept, n=4)[2]:.3f}), "
            f"gain -ln(r)/T = {-math.log(r) / period:.2f} 1/s, "
            f"median fit residual {statistics.median(residuals):.3f} m/s"
        )
    if len(sys.argv) > 2 and everything:
        r = statistics.median(everything)
        print(f"all: {len(everything)} steps, r = {r:.3f}, gain {-math.log(r) / period:.2f} 1/s")


if __name__ == "__main__":
    main()
