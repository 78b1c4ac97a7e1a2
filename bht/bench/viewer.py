"""`bht bench --only viewer`: the console's 1 kHz control loop with the MuJoCo viewer open against
without it (issue 14 part 5), in one process and one run, so the ratio shares the machine's load.

Both arms run the same thing: the lab master with the viewer's perturbation hand (nobody holding
it), the console station stepped without a peer, paced by runtime.realtime.Ticker at 1/dt: read
-> step -> write is the tick's work. "with" opens the viewer (sim.viewer: its render thread at
60 Hz, its GUI thread); "without" does not. Blocks alternate (without, with, without, with) so a
change of the machine's load falls on both. Runs in a child process on $DISPLAY, or under
xvfb-run when there is none (software GL: the renderer's CPU counts against the loop, as it
would on a machine without a GPU).

    python -m bht.bench.viewer TICKS     (the child: prints one JSON line)
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

TICKS = {True: 4000, False: 20000}  # per arm (quick, full); split into two blocks each
MISS_TARGET = 0.005  # the loop bench's target for the miss fraction
WORK_RATIO_TARGET = 1.5  # tick work p99 with the viewer / without


def run(quick: bool, progress: Callable[[str], None]) -> dict[str, Any]:
    """The figures, or {"skipped": why} when there is no display and no xvfb-run."""
    n = TICKS[quick]
    cmd = [sys.executable, "-m", "bht.bench.viewer", str(n)]
    if not os.environ.get("DISPLAY"):
        if shutil.which("xvfb-run") is None:
            return {"skipped": "no display and no xvfb-run (make sysdeps)"}
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 1280x800x24", *cmd]
    progress(f"viewer: {n} ticks with and {n} without, alternating")
    r = subprocess.run(
        cmd, capture_output=True, text=True, timeout=120 + 4 * n / 1000, stdin=subprocess.DEVNULL
    )
    if r.returncode != 0:
        return {"skipped": f"the viewer run failed: {r.stderr.strip().splitlines()[-1:]}"}
    return json.loads(r.stdout.strip().splitlines()[-1])


def _block(with_viewer: bool, n: int) -> dict[str, Any]:
    from runtime.realtime import Ticker
    from sim import viewer
    from sim.hand_input import PerturbationHand
    from sim.scenario import build_station, load_config, master_device

    cfg = load_config("table1", [])
    if with_viewer:
        device = viewer.make_device("console", cfg)
    else:
        s = cfg.surgeon
        hand = lambda home: PerturbationHand(lambda: None, 1.0, s.hand_mass_kg)  # noqa: E731
        device = master_device(cfg, hand=hand)
    station = build_station("console", cfg, device)
    tk = Ticker(cfg.dt)
    tk.start()
    for _ in range(n):
        now = tk.wait()
        tau, _, _ = station.step(now, device.read(), None)
        device.write(tau)
        tk.done()
    stats = tk.stats().to_dict()
    if with_viewer:
        stats["viewer"] = device.viewer.summary()
        device.close()
    return stats


def _pool(blocks: list[dict[str, Any]]) -> dict[str, Any]:
    cycles = sum(b["cycles"] for b in blocks)
    misses = sum(b["deadline_misses"] for b in blocks)
    return {
        "cycles": cycles,
        "deadline_misses": misses,
        "miss_fraction": misses / cycles if cycles else 0.0,
        "work_p50_us": float(np.median([b["work_p50_us"] for b in blocks])),
        "work_p99_us": float(np.median([b["work_p99_us"] for b in blocks])),
    }


def measure(n: int) -> dict[str, Any]:
    """Both arms, n ticks each, in alternating blocks (module docstring)."""
    blocks: dict[bool, list[dict[str, Any]]] = {False: [], True: []}
    for with_viewer in (False, True, False, True):
        blocks[with_viewer].append(_block(with_viewer, n // 2))
    without, with_ = _pool(blocks[False]), _pool(blocks[True])
    ratio = with_["work_p99_us"] / without["work_p99_us"] if without["work_p99_us"] else None
    frames = [b["viewer"]["viewer_frames"] for b in blocks[True]]
    return {
        "ticks_per_arm": n,
        "without": without,
        "with": with_,
        "work_p50_ratio": with_["work_p50_us"] / without["work_p50_us"],
        "work_p99_ratio": ratio,
        "viewer_frames_per_s": sum(frames) / (n / 1000.0),
        "targets": {"miss_fraction": MISS_TARGET, "work_p99_ratio": WORK_RATIO_TARGET},
        "target_met": with_["miss_fraction"] <= MISS_TARGET
        and ratio is not None
        and ratio <= WORK_RATIO_TARGET,
        "loadavg": [round(x, 2) for x in os.getloadavg()],
    }


def table_rows(vw: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """The rows of `bht bench`'s table."""
    if "skipped" in vw:
        return [("viewer open vs without", f"skipped: {vw['skipped']}", "", "")]
    w, wo = vw["with"], vw["without"]
    ok = "met" if vw["target_met"] else "**not met**"
    return [
        (
            "1 kHz console loop, deadline misses % without / with the viewer",
            f"{100 * wo['miss_fraction']:.2f} / {100 * w['miss_fraction']:.2f}",
            f"with ≤ {100 * MISS_TARGET:g} %",
            ok,
        ),
        (
            "  tick work p50 / p99 µs without; with",
            f"{wo['work_p50_us']:.0f} / {wo['work_p99_us']:.0f}; "
            f"{w['work_p50_us']:.0f} / {w['work_p99_us']:.0f}",
            "",
            "",
        ),
        (
            "  tick work p99 with / without the viewer",
            f"{vw['work_p99_ratio']:.2f}×",
            f"≤ {WORK_RATIO_TARGET:g}×",
            ok,
        ),
        ("  viewer frames per s", f"{vw['viewer_frames_per_s']:.0f}", "", ""),
    ]


if __name__ == "__main__":  # pragma: no cover - the child process of run()
    print(json.dumps(measure(int(sys.argv[1]))))
    os._exit(0)  # the viewer's GL threads are gone (closed); skip interpreter teardown
