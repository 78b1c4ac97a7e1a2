"""Where the time of one lockstep tick goes.

``--mode split`` (default) prints the thread-CPU microseconds per tick of each part (the station
steps and, inside them, the impedance model and BRAIC; the plants' reads and writes and, inside
them, the surgeon and the heart): the same split `bht bench` reports (bht.bench.compute).
``--mode cprofile`` runs the scenario under cProfile and prints the functions with the most own
time (the profiler inflates small calls: read it for ranking, not for absolute figures).

    .venv/bin/python scripts/profile_lockstep.py [--mode split|cprofile] [--duration 10]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys

from bht.bench.compute import lockstep_split
from sim import lockstep
from sim.scenario import load_config


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="table1")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds")
    ap.add_argument("--mode", choices=("split", "cprofile"), default="split")
    ap.add_argument("--top", type=int, default=30, help="rows of the cProfile table")
    args = ap.parse_args(argv)
    cfg = load_config(args.scenario, [f"duration_s={args.duration}"])
    if args.mode == "cprofile":
        prof = cProfile.Profile()
        prof.enable()
        lockstep.run(cfg)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)
        return 0
    print(f"{args.scenario}, {cfg.duration_s:g} s, thread-CPU us per tick:")
    for key, us in lockstep_split(cfg).items():
        print(f"  {key:26s} {us:7.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
