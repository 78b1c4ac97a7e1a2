"""Print the cost of one common.heart_rate step [µs] on this machine (mean, p99, max over 60 s of
simulated contact at 70 bpm), split into the three kinds of tick: a plain tick (accumulate), a
decimation tick (filter and buffer) and an evaluation tick (YIN). A figure, not a test.

    python scripts/heart_rate_cost.py
"""

from __future__ import annotations

import time

import numpy as np

from common.heart_rate import HeartRateEstimator
from sim.heart import HeartConfig, HeartMotion


def main() -> None:
    t = np.arange(0.0, 60.0, 1e-3)
    f = (0.9 + 100.0 * HeartMotion(HeartConfig(), 0).sample(t)[0]).tolist()
    est = HeartRateEstimator()
    s = est.initial_state()
    cost = np.empty(len(f))
    kind = np.empty(len(f), int)
    clock = time.perf_counter_ns
    for i, fi in enumerate(f):
        before = s.since_update
        t0 = clock()
        s = est.step(s, fi)
        cost[i] = (clock() - t0) * 1e-3
        kind[i] = 0 if s.ticks else (2 if s.since_update == 0 and before else 1)
    for k, name in enumerate(("plain", "decimation", "evaluation")):
        c = cost[kind == k]
        print(f"{name:10s} n={c.size:6d} mean {c.mean():6.2f} median {np.median(c):6.2f} µs  p99 {np.percentile(c, 99):6.1f}"
              f"  max {c.max():6.1f}")  # fmt: skip
    print(f"all        mean {cost.mean():.2f} µs per 1 kHz tick; estimate {s.bpm:.2f} bpm")


if __name__ == "__main__":
    main()
