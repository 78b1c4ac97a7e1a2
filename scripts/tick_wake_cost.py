"""What sleeping between ticks costs a station's tick work (docs/benchmarks.md, "Stations").

One process, one station and its simulated device (no transport, no peer sample), timed over
read -> step -> write as `bht console` / `bht slave` time their `loop/work_us`, in three schedules
run alternately (twice each) so that the machine's load affects all alike:

* back-to-back: the next tick starts as soon as the last ends (as the lockstep runner does);
* 1 kHz, sleep: `runtime.realtime.Ticker` as the stations run it (sleep, then spin the last 50 µs);
* 1 kHz, spin 250 / 500 µs: the same Ticker with a wider spin window (its ``spin_s``);
* 1 kHz, spin: the same Ticker spinning the whole period (spin_s = dt, `--spin-wait`), which
  keeps the core busy.

Each schedule also reports the CPU it takes (process time per period, as a share of one core).

    python scripts/tick_wake_cost.py [console|slave] [--ticks N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from runtime.realtime import Ticker
from sim.scenario import build_console, build_slave, load_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("role", nargs="?", default="console", choices=("console", "slave"))
    ap.add_argument("--ticks", type=int, default=3000, help="ticks per schedule and repeat")
    args = ap.parse_args()
    if args.ticks < 100:
        ap.error(
            f"--ticks must be at least 100 (percentiles of fewer say little), got {args.ticks}"
        )
    cfg = load_config("table1", [])
    station, device = (build_console if args.role == "console" else build_slave)(cfg)
    t_sim = 0.0

    cpu: dict[str, float] = {}

    def work(n: int, ticker: Ticker | None, name: str = "") -> np.ndarray:
        nonlocal t_sim
        w = np.empty(n)
        c0, t_wall = time.process_time(), time.perf_counter()
        if ticker is not None:
            ticker.start()
        for k in range(n):
            if ticker is not None:
                ticker.wait()
            t0 = time.perf_counter()
            tau = station.step(t_sim, device.read(), None)[0]
            device.write(tau)
            w[k] = time.perf_counter() - t0
            t_sim += cfg.dt
        share = (time.process_time() - c0) / (time.perf_counter() - t_wall)
        cpu[name] = cpu.get(name, 0.0) + share / 2  # the mean of the two repeats
        return w * 1e6

    schedules = {
        "back-to-back": lambda: None,
        "1 kHz, sleep (stations)": lambda: Ticker(cfg.dt),
        "1 kHz, spin 250 µs": lambda: Ticker(cfg.dt, spin_s=250e-6),
        "1 kHz, spin 500 µs": lambda: Ticker(cfg.dt, spin_s=500e-6),
        "1 kHz, spin": lambda: Ticker(cfg.dt, spin_s=cfg.dt),
    }
    work(500, None)  # warm-up
    got: dict[str, list[np.ndarray]] = {name: [] for name in schedules}
    for _ in range(2):
        for name, make in schedules.items():
            got[name].append(work(args.ticks, make(), name))
    base = float(np.median(np.concatenate(got["back-to-back"])))
    print(f"{args.role} tick work (read, step, write), {2 * args.ticks} ticks per schedule:")
    for name, runs in got.items():
        w = np.concatenate(runs)
        p50, p99 = np.percentile(w, [50, 99])
        print(
            f"  {name:<24} p50 {p50:6.1f} µs  p99 {p99:6.1f} µs  p50 / back-to-back "
            f"{p50 / base:.2f}  CPU {100 * cpu[name]:3.0f} % of a core"
        )


if __name__ == "__main__":
    main()
