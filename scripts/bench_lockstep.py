"""Realtime factor of the lockstep simulation (both stations, both MuJoCo plants, heart, surgeon).

Runs a scenario (default table1, 40 s at 1 kHz) a few times through sim.lockstep.run and prints
the realtime factor (simulated seconds per wall-clock second) of each run, their best and median,
and the mean wall time per 1 ms tick. Figures depend on the machine and its load: compare
before/after on the same machine in the same session.

    .venv/bin/python scripts/bench_lockstep.py [--scenario table1] [--duration 40] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time

from sim import lockstep
from sim.scenario import load_config


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="table1")
    ap.add_argument("--duration", type=float, default=40.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3, help="number of runs")
    args = ap.parse_args(argv)
    cfg = load_config(args.scenario, [f"duration_s={args.duration}"])
    rtf, cpu_rtf = [], []
    for _ in range(args.repeat):
        c0 = time.process_time()
        res = lockstep.run(cfg)
        cpu = time.process_time() - c0
        rtf.append(res.realtime_factor)
        cpu_rtf.append(cfg.duration_s / cpu if cpu > 0 else float("inf"))
    ticks = round(cfg.duration_s / cfg.dt)
    out = {
        "machine": f"{platform.machine()} {platform.processor() or ''} python {sys.version.split()[0]}",
        "scenario": args.scenario,
        "duration_s": cfg.duration_s,
        "realtime_factor": [round(r, 2) for r in rtf],
        "realtime_factor_best": round(max(rtf), 2),
        "realtime_factor_median": round(statistics.median(rtf), 2),
        "us_per_tick_best": round(1e6 * cfg.duration_s / max(rtf) / ticks, 1),
        "cpu_realtime_factor_best": round(max(cpu_rtf), 2),
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
