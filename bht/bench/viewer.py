"""`bht bench --only viewer`: the console's 1 kHz control loop with the MuJoCo viewer open against
without it (issue 14 part 5), in one process and one run, so the ratios share the machine's load.

Each arm runs the same thing: the lab master with the viewer's perturbation hand (nobody holding
it), the console station stepped without a peer, paced by runtime.realtime.Ticker at 1/dt: read
-> step -> write is the tick's work, the hand's exchange with the viewer's shared block
included. "without" opens no viewer; "with" opens it as `--device viewer` does, its window in a
process of its own at SCHED_IDLE (sim.viewer_window); "with, normal priority" the same process
at the console's priority, to show what the priority buys. Blocks alternate (without, with,
normal, twice) so a change of the machine's load falls on all. Runs in a child process on
$DISPLAY, or under xvfb-run when there is none (software GL: the renderer's CPU counts against
the loop, as it would on a machine without a GPU).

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
MISS_TARGET = 0.005  # deadline-miss fraction the viewer may add (the loop bench's target)
WORK_RATIO_TARGET = 1.5  # tick work p99 with the viewer / without
ARMS = {"without": None, "with": "idle", "with_normal": "normal"}  # -> the window's priority


def run(quick: bool, progress: Callable[[str], None]) -> dict[str, Any]:
    """The figures, or {"skipped": why} when there is no display and no xvfb-run."""
    n = TICKS[quick]
    cmd = [sys.executable, "-m", "bht.bench.viewer", str(n)]
    if not os.environ.get("DISPLAY"):
        if shutil.which("xvfb-run") is None:
            return {"skipped": "no display and no xvfb-run (make sysdeps)"}
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 1280x800x24", *cmd]
    progress(f"viewer: {n} ticks per arm ({', '.join(ARMS)}), alternating")
    r = subprocess.run(
        cmd, capture_output=True, text=True, timeout=180 + 6 * n / 1000, stdin=subprocess.DEVNULL
    )
    if r.returncode != 0:
        return {"skipped": f"the viewer run failed: {r.stderr.strip().splitlines()[-1:]}"}
    return json.loads(r.stdout.strip().splitlines()[-1])


def _block(priority: str | None, n: int) -> dict[str, Any]:
    from runtime.realtime import Ticker
    from sim import viewer
    from sim.hand_input import PerturbationHand
    from sim.scenario import build_station, load_config, master_device

    cfg = load_config("table1", [])
    if priority is not None:
        device = viewer.make_device("console", cfg, priority=priority)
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
    if priority is not None:
        device.close()
        stats["viewer"] = device.viewer.summary()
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
    """All arms, n ticks each, in alternating blocks (module docstring)."""
    blocks: dict[str, list[dict[str, Any]]] = {arm: [] for arm in ARMS}
    for _ in range(2):
        for arm, priority in ARMS.items():
            blocks[arm].append(_block(priority, n // 2))
    res: dict[str, Any] = {"ticks_per_arm": n, **{arm: _pool(b) for arm, b in blocks.items()}}
    p99 = res["without"]["work_p99_us"]
    for arm in ("with", "with_normal"):
        a = res[arm]
        a["work_p99_ratio"] = a["work_p99_us"] / p99 if p99 else None
        a["added_miss_fraction"] = a["miss_fraction"] - res["without"]["miss_fraction"]
        frames = [b["viewer"]["viewer_frames"] for b in blocks[arm]]
        a["viewer_frames_per_s"] = sum(frames) / (n / 1000.0)
        a["viewer_returncodes"] = [b["viewer"]["viewer_returncode"] for b in blocks[arm]]
    w = res["with"]
    res["targets"] = {"added_miss_fraction": MISS_TARGET, "work_p99_ratio": WORK_RATIO_TARGET}
    res["target_met"] = (
        w["added_miss_fraction"] <= MISS_TARGET
        and w["work_p99_ratio"] is not None
        and w["work_p99_ratio"] <= WORK_RATIO_TARGET
    )
    res["loadavg"] = [round(x, 2) for x in os.getloadavg()]
    return res


def table_rows(vw: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """The rows of `bht bench`'s table."""
    if "skipped" in vw:
        return [("viewer open vs without", f"skipped: {vw['skipped']}", "", "")]
    if "with_normal" not in vw:  # a result file of the in-process viewer
        return [("viewer open vs without", "an earlier layout: rerun the bench", "", "")]
    w, wo, nm = vw["with"], vw["without"], vw["with_normal"]
    ok = "met" if vw["target_met"] else "**not met**"
    return [
        (
            "1 kHz console loop, deadline misses % without / with the viewer (normal priority)",
            f"{100 * wo['miss_fraction']:.2f} / {100 * w['miss_fraction']:.2f} "
            f"({100 * nm['miss_fraction']:.2f})",
            f"added ≤ {100 * MISS_TARGET:g} points",
            ok,
        ),
        (
            "  tick work p50 / p99 µs without; with (normal priority)",
            f"{wo['work_p50_us']:.0f} / {wo['work_p99_us']:.0f}; "
            f"{w['work_p50_us']:.0f} / {w['work_p99_us']:.0f} "
            f"({nm['work_p50_us']:.0f} / {nm['work_p99_us']:.0f})",
            "",
            "",
        ),
        (
            "  tick work p99 with / without the viewer (normal priority)",
            f"{w['work_p99_ratio']:.2f}× ({nm['work_p99_ratio']:.2f}×)",
            f"≤ {WORK_RATIO_TARGET:g}×",
            ok,
        ),
        (
            "  viewer frames per s (normal priority)",
            f"{w['viewer_frames_per_s']:.0f} ({nm['viewer_frames_per_s']:.0f}) of 60",
            "",
            "",
        ),
    ]


if __name__ == "__main__":  # pragma: no cover - the child process of run()
    print(json.dumps(measure(int(sys.argv[1]))))
    os._exit(0)  # results printed; skip the interpreter's teardown
