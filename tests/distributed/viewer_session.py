"""A scripted person at `--device viewer` (run under xvfb-run by test_viewer.py).

    python viewer_session.py OUT PORT_CONSOLE PORT_SLAVE

Starts `bht slave` as a child process, runs the console station in this process on the viewer
device at 1 kHz over Zenoh (the loop of bht.stations: runtime.realtime.Ticker ticking
runtime.loop.StationLoop), and between ticks acts through the viewer process's script lines
(sim.viewer_window) as a mouse would: grab the hand (mjvPerturb select / localpos / refselpos /
active, what mjv_initPerturb sets on a Ctrl+right click), drag it 20 mm along +x, let go; press
the engage and clutch keys (the key callback the viewer calls). An action's event is the tick
whose period first used it on the console's side (the window's frame carries it over, so it
arrives up to a frame or so after it was sent: `latency_ticks`). Writes OUT/session.npz (the console's table, the slave
tool's position from its samples, the plant's true f_sur per tick), OUT/events.json, the
screenshots OUT/viewer.png (arm shown) and OUT/viewer_hidden.png (geom group 0 hidden).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from PIL import ImageGrab

from bht.stations import local_operator
from console.role import CONSOLE
from runtime.loop import StationLoop
from runtime.realtime import Ticker
from runtime.zenoh_transport import StationTransport, make_config
from sim import viewer
from sim.scenario import build_station, load_config

SESSION = "viewer-test"
DURATION_S = 8.0
DRAG = np.array([0.02, 0.0, 0.0])  # [m]
# seconds from the start -> action
SCRIPT = [(0.5, "grab"), (1.0, "engage"), (1.5, "drag"), (4.0, "release"), (5.0, "grab"),
          (5.5, "engage"), (6.5, "clutch"), (7.0, "screenshot")]  # fmt: skip
# this machine's load is not what the test is about: a link loss (a stall past the watchdog) would
# pause the teleoperation and the drag would not reach the slave; the watchdog has its own tests
LINK = ["master.safety.link_timeout_s=2.0", "slave.safety.link_timeout_s=2.0"]
SLAVE_SETS = [a for item in LINK for a in ("--set", item)]
SHOOTERS: list[threading.Thread] = []


def main(out: Path, port_c: int, port_s: int) -> None:
    repo = Path(__file__).resolve().parents[2]
    slave = subprocess.Popen(
        [sys.executable, "-m", "bht.cli", "slave", "--insecure", "--quiet", "--session", SESSION,
         "--duration", str(DURATION_S + 20), "--out", str(out / "slave"), *SLAVE_SETS,
         "--zenoh-listen", f"tcp/127.0.0.1:{port_s}", "--zenoh-connect", f"tcp/127.0.0.1:{port_c}"],
        cwd=repo, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        run_console(out, port_c, port_s)
    finally:
        slave.terminate()
        slave.wait(30)


def run_console(out: Path, port_c: int, port_s: int) -> None:
    cfg = load_config("table1", LINK)
    device = viewer.make_device("console", cfg)
    v, plant = device.viewer, device.plant
    station = build_station("console", cfg, device)
    n = int(DURATION_S / cfg.dt)
    zcfg = make_config("console", None, [f"tcp/127.0.0.1:{port_c}"], [f"tcp/127.0.0.1:{port_s}"])
    x_s, f_true = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    events: dict[str, int] = {}
    latency: dict[str, int] = {}
    pending: list[tuple[str, int, object]] = []  # (action, tick sent, its check)
    with StationTransport("console", SESSION, zcfg) as tp:
        if not tp.wait_for_peer(30.0):
            raise SystemExit("no slave within 30 s")
        tk = Ticker(cfg.dt)
        loop = StationLoop(CONSOLE, station, device, tp, n, clock=tk.clock)
        device.attach(loop, local_operator(tp, loop, None, tk.clock))
        script = [(round(t / cfg.dt), what) for t, what in SCRIPT]
        tk.start()
        for k in range(n):
            while script and script[0][0] == k:
                what = script.pop(0)[1]
                pending.append((what, k, act(what, v, out)))
            now = tk.wait()
            loop.tick(k, now, tk.last_lateness)
            tk.done()
            for item in [x for x in pending if x[2]()]:  # seen by this tick's period
                pending.remove(item)
                what, sent = item[:2]
                events.setdefault(what, k)
                events[f"{what}@{sent}"] = k
                latency[f"{what}@{sent}"] = k - sent
            if pending and k - pending[0][1] > 2000:
                raise SystemExit(f"the console did not see {pending[0][0]!r} within 2 s")
            f_true[k] = plant.true_force()
            last = station._last_slave
            if last is not None:
                x_s[k] = last.x
        summary = {"loop": tk.stats().to_dict(), "events": events, "latency_ticks": latency}
    for shooter in SHOOTERS:
        shooter.join()
    device.close()
    summary["viewer"] = v.summary()
    np.savez(out / "session.npz", console=loop.table, x_s=x_s, f_true=f_true)
    (out / "events.json").write_text(json.dumps(summary, indent=2))


def act(what: str, v, out: Path):  # type: ignore[no-untyped-def]
    """Send the action to the window; return the check that the console's period has it."""
    if what == "grab":  # what mjv_initPerturb sets when the hand is clicked at its centre
        v.act("grab hand")
        return lambda: v.pert[1] != 0
    if what == "drag":
        target = v.pert[5:8] + DRAG
        v.act("drag " + " ".join(map(str, DRAG)))
        return lambda: np.abs(v.pert[5:8] - target).max() < 1e-9
    if what == "release":
        v.act("release")
        return lambda: v.pert[1] == 0
    if what in ("engage", "clutch"):
        n = len(v.keys_pressed)
        v.act(f"key {ord({'engage': '8', 'clutch': '7'}[what])}")  # the viewer's key callback
        return lambda: len(v.keys_pressed) > n
    assert what == "screenshot"  # off the control thread, as a person's screen capture is
    shooter = threading.Thread(target=screenshot, args=(v, out))
    shooter.start()
    SHOOTERS.append(shooter)
    return lambda: True


def screenshot(v, out: Path) -> None:  # type: ignore[no-untyped-def]
    display = os.environ["DISPLAY"]
    for group, name in ((1, "viewer.png"), (0, "viewer_hidden.png")):
        v.act(f"geomgroup 0 {group}")
        frames = v.frames
        while v.frames < frames + 5:  # the change drawn, a few frames on
            time.sleep(0.02)
        ImageGrab.grab(xdisplay=display).save(out / name)
    v.act("geomgroup 0 1")


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]))
