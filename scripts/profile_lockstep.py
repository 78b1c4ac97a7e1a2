"""Where the time of one lockstep tick goes.

``--mode split`` (default) times the parts of each tick with the thread CPU clock (so time the
process spends descheduled on a loaded machine is left out) and prints microseconds per tick:
both station steps and, inside them, the impedance model and BRAIC steps; the plants' read and
write and, inside the master's write, the surgeon; the heart. ``--mode cprofile`` runs the same
scenario under cProfile and prints the functions with the most own time (the profiler inflates
small calls, so read it for ranking, not for absolute figures).

    .venv/bin/python scripts/profile_lockstep.py [--mode split|cprofile] [--duration 10]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from sim import lockstep
from sim.scenario import build_console, build_slave, load_config

_T: defaultdict[str, float] = defaultdict(float)


def _timed(obj: Any, name: str, key: str) -> None:
    """Replace obj.name by a wrapper that adds its thread CPU time to _T[key]."""
    f: Callable[..., Any] = getattr(obj, name)
    clock = time.thread_time

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = clock()
        try:
            return f(*args, **kwargs)
        finally:
            _T[key] += clock() - t0

    setattr(obj, name, wrapper)


def _console(cfg):  # type: ignore[no-untyped-def]
    station, dev = build_console(cfg)
    _timed(station, "step", "console.step")
    _timed(station.impedance, "step", "  console impedance")
    _timed(station.braic, "step", "  console braic")
    _timed(dev, "read", "master.read")
    _timed(dev, "write", "master.write")
    _timed(dev.surgeon, "step", "  surgeon")
    return station, dev


def _slave(cfg):  # type: ignore[no-untyped-def]
    station, dev = build_slave(cfg)
    _timed(station, "step", "slave.step")
    _timed(station.impedance, "step", "  slave impedance")
    _timed(station.braic, "step", "  slave braic")
    _timed(dev, "read", "slave.read")
    _timed(dev, "write", "slave.write")
    _timed(dev.heart, "state", "  heart")
    return station, dev


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="table1")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds")
    ap.add_argument("--mode", choices=("split", "cprofile"), default="split")
    ap.add_argument("--top", type=int, default=30, help="rows of the cProfile table")
    args = ap.parse_args(argv)
    cfg = load_config(args.scenario, [f"duration_s={args.duration}"])
    ticks = round(cfg.duration_s / cfg.dt)
    if args.mode == "cprofile":
        prof = cProfile.Profile()
        prof.enable()
        lockstep.run(cfg)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)
        return 0
    lockstep.build_console, lockstep.build_slave = _console, _slave  # type: ignore[assignment]
    c0 = time.thread_time()
    res = lockstep.run(cfg)
    total = time.thread_time() - c0
    print(f"{args.scenario}, {cfg.duration_s:g} s: {1e6 * total / ticks:.1f} us CPU per tick")
    print(f"(wall-clock realtime factor {res.realtime_factor:.2f}, timers included)")
    for key, sec in _T.items():
        print(f"  {key:22s} {1e6 * sec / ticks:7.1f} us/tick")
    named = sum(v for k, v in _T.items() if not k.startswith(" "))
    print(f"  {'rest of the loop':22s} {1e6 * (total - named) / ticks:7.1f} us/tick")
    return 0


if __name__ == "__main__":
    sys.exit(main())
