"""The README's viewer screenshot and animation: a scripted person at `--device viewer`.

    xvfb-run -a -s "-screen 0 1280x800x24" .venv/bin/python scripts/viewer_capture.py docs

Both stations in one process (sim.lockstep, paced to real time so the viewer renders what a
person would see): the hand is grabbed at the start and dragged 70 mm toward the tissue over 3 s,
then held; the slave touches the beating tissue and the reflected force k_f f_env shows as the
arrow at the handle. Writes DIR/viewer.png (one frame in contact) and DIR/viewer.gif (480 px
wide, a frame every 0.3 s of wall time; on a loaded machine the run is slower than real time).
"""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

from PIL import Image, ImageGrab

from sim import viewer
from sim.lockstep import run
from sim.scenario import load_config
from slave_station.station import LAYOUT

DURATION_S, DRAG_M, DRAG_S = 9.0, 0.15, 3.0
FRAME_S, SHOT_AT_S, CROP = 0.15, 7.5, (0, 0, 960, 600)  # shot at simulated 7.5 s; crop: the arm


def main(out: Path) -> None:
    cfg = load_config("table1", [f"duration_s={DURATION_S}"])
    device = viewer.make_device("console", cfg)
    v = device.viewer
    v.act("grab hand")  # held from the start: wait for the window to have drawn it
    f0 = v.frames
    while v.frames < f0 + 3:
        time.sleep(0.01)
    sent = [0.0]  # the drag sent so far [m]
    frames: list[Image.Image] = []
    done, shot = threading.Event(), threading.Event()
    (out / "viewer.png").unlink(missing_ok=True)
    t0 = time.monotonic()

    def hook(i: int, console_loop, _slave_loop) -> None:
        if i == 0:
            device.attach(console_loop, lambda kind: None)
        if i == 2:  # the hand is on the handle (the first reading had none): engage, key 8
            console_loop.station.engage()
        t = i * cfg.dt
        if i == round(SHOT_AT_S / cfg.dt):
            shot.set()
        if i % 10 == 0:  # real time: the viewer shows what a person would see
            s = min(1.0, t / DRAG_S)
            x = DRAG_M * (3 * s * s - 2 * s**3)  # a smooth drag, in steps as a mouse moves
            if x > sent[0]:
                v.act(f"drag {x - sent[0]} 0 0")
                sent[0] = x
            time.sleep(max(0.0, t0 + t - time.monotonic()))

    def shoot() -> None:
        display = os.environ["DISPLAY"]
        while not done.is_set():
            frames.append(ImageGrab.grab(xdisplay=display).crop(CROP))
            if shot.is_set() and not (out / "viewer.png").exists():
                frames[-1].save(out / "viewer.png")
            time.sleep(FRAME_S)

    shooter = threading.Thread(target=shoot)
    shooter.start()
    result = run(cfg, console_device=device, tick_hook=hook)
    done.set()
    shooter.join()
    device.close()
    small = [f.resize((480, 300)) for f in frames[::2]]
    small[0].save(out / "viewer.gif", save_all=True, append_images=small[1:],
                  duration=int(2 * FRAME_S * 1000), loop=0, optimize=True)  # fmt: skip
    f_env = LAYOUT.get(result.slave, "f_env")[:, 0]
    in_contact = float((f_env > 0.2).mean())
    print(
        f"{len(frames)} frames; f_env peak {f_env.max():.2f} N, in contact {in_contact:.0%} of "
        f"the run; written to {out}"
    )


if __name__ == "__main__":
    main(Path(sys.argv[1]))
    os._exit(0)
