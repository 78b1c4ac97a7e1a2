"""`bht bench --only viewer`: the console's 1 kHz control loop with the MuJoCo viewer open against
without it (issue 14 part 5), in one process and one run, so the ratios share the machine's load.

Each arm runs the same thing: the lab master with the viewer's perturbation hand (nobody holding
it), the console station stepped without a peer, paced by runtime.realtime.Ticker at 1/dt: read
-> step -> write is the tick's work, the hand's exchange with the viewer's shared block
included. "without" opens no viewer; "with" opens it as `--device viewer` does, its window in a
process of its own at SCHED_IDLE (sim.viewer_window); "with, normal priority" the same process
at the console's priority, to show what the priority buys; "in process" the viewer as it was
before that process existed: launch_passive in the loop's own process, a Python thread copying
the joint state and syncing at 60 Hz (no overlays), to show what the process buys. Blocks
alternate (each arm in turn, twice) so a change of the machine's load falls on all. Runs in a child process on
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
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

TICKS = {True: 2000, False: 20000}  # per arm (quick, full); split into two blocks each
MISS_TARGET = 0.005  # deadline-miss fraction the viewer may add (the loop bench's target)
WORK_RATIO_TARGET = 1.5  # tick work p99 with the viewer / without
ARMS = {"without": None, "in_process": "in-process", "with": "idle", "with_normal": "normal"}
VIEWER_ARMS = ("in_process", "with", "with_normal")
SATURATED = 0.02  # misses without the viewer above which the machine, not the viewer, is measured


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
    if priority in ("idle", "normal"):
        device = viewer.make_device("console", cfg, priority=priority)
    else:
        s = cfg.surgeon
        hand = lambda home: PerturbationHand(lambda: None, 1.0, s.hand_mass_kg)  # noqa: E731
        device = master_device(cfg, hand=hand)
        if priority == "in-process":
            device.viewer = _InProcessViewer(device.plant)
            device.close = device.viewer.close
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
        stats["viewer"] = {"viewer_frames": device.viewer.frames}
    return stats


class _InProcessViewer:
    """launch_passive in this process on a copy of the plant's data; a thread copies the joint
    state, runs mj_forward and syncs at 60 Hz (module docstring: the "in process" arm)."""

    def __init__(self, plant: Any) -> None:
        import mujoco
        import mujoco.viewer

        self.mujoco, self.model, self.data = mujoco, plant.model, plant.data
        self.view = mujoco.MjData(self.model)
        self.handle = mujoco.viewer.launch_passive(
            self.model, self.view, show_left_ui=False, show_right_ui=False
        )
        self.frames, self._stop = 0, threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set() and self.handle.is_running():
            np.copyto(self.view.qpos, self.data.qpos)
            self.mujoco.mj_forward(self.model, self.view)
            self.handle.sync()
            self.frames += 1
            self._stop.wait(1 / 60)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.handle.close()
        for t in threading.enumerate():  # launch_passive's thread
            if "_launch_internal" in t.name:
                t.join(5.0)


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


def measure(n: int, block: Callable[[str | None, int], dict[str, Any]] | None = None):  # type: ignore[no-untyped-def]
    """All arms, n ticks each, in alternating blocks (module docstring); `block(priority,
    ticks)` runs one block (default `_block`)."""
    block = block or _block
    blocks: dict[str, list[dict[str, Any]]] = {arm: [] for arm in ARMS}
    for _ in range(2):
        for arm, priority in ARMS.items():
            blocks[arm].append(block(priority, n // 2))
    res: dict[str, Any] = {"ticks_per_arm": n, **{arm: _pool(b) for arm, b in blocks.items()}}
    p99 = res["without"]["work_p99_us"]
    for arm in VIEWER_ARMS:
        a = res[arm]
        a["work_p99_ratio"] = a["work_p99_us"] / p99 if p99 else None
        a["added_miss_fraction"] = a["miss_fraction"] - res["without"]["miss_fraction"]
        frames = [b["viewer"]["viewer_frames"] for b in blocks[arm]]
        a["viewer_frames_per_s"] = sum(frames) / (n / 1000.0)
    w = res["with"]
    res["targets"] = {"added_miss_fraction": MISS_TARGET, "work_p99_ratio": WORK_RATIO_TARGET}
    res["target_met"] = (
        w["added_miss_fraction"] <= MISS_TARGET
        and w["work_p99_ratio"] is not None
        and w["work_p99_ratio"] <= WORK_RATIO_TARGET
    )
    res["judged"] = res["without"]["miss_fraction"] <= SATURATED
    res["loadavg"] = [round(x, 2) for x in os.getloadavg()]
    return res


def table_rows(vw: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """The rows of `bht bench`'s table: each figure without; with the viewer (its window's
    process at SCHED_IDLE); in brackets, that process at normal priority, and the viewer in the
    loop's own process."""
    if "skipped" in vw:
        return [("viewer open vs without", f"skipped: {vw['skipped']}", "", "")]
    if "in_process" not in vw:  # a result file of an earlier layout
        return [("viewer open vs without", "an earlier layout: rerun the bench", "", "")]
    w, wo, nm, ip = vw["with"], vw["without"], vw["with_normal"], vw["in_process"]
    ok = "met" if vw["target_met"] else "**not met**"
    if not vw.get("judged", True):
        ok = f"not judged: {100 * wo['miss_fraction']:.1f} % missed without the viewer"

    def miss(a: dict[str, Any]) -> str:
        return f"{100 * a['miss_fraction']:.2f}"

    def work(a: dict[str, Any]) -> str:
        return f"{a['work_p50_us']:.0f} / {a['work_p99_us']:.0f}"

    return [
        (
            "1 kHz console loop, deadline misses % without; with the viewer "
            "(its process at normal priority; the viewer in the loop's process)",
            f"{miss(wo)}; {miss(w)} ({miss(nm)}; {miss(ip)})",
            f"added ≤ {100 * MISS_TARGET:g} points",
            ok,
        ),
        (
            "  tick work p50 / p99 µs, the same arms",
            f"{work(wo)}; {work(w)} ({work(nm)}; {work(ip)})",
            "",
            "",
        ),  # fmt: skip
        (
            "  tick work p99 with / without the viewer, the same arms",
            f"{w['work_p99_ratio']:.2f}× ({nm['work_p99_ratio']:.2f}×; {ip['work_p99_ratio']:.2f}×)",
            f"≤ {WORK_RATIO_TARGET:g}×",
            ok,
        ),
        (
            "  viewer frames per s, the same arms",
            f"{w['viewer_frames_per_s']:.0f} ({nm['viewer_frames_per_s']:.0f}; "
            f"{ip['viewer_frames_per_s']:.0f}) of 60",
            "",
            "",
        ),
    ]


if __name__ == "__main__":  # pragma: no cover - the child process of run()
    print(json.dumps(measure(int(sys.argv[1]))))
    os._exit(0)  # results printed; skip the interpreter's teardown
