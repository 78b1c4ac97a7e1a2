"""The viewer process of `--device viewer`: MuJoCo's passive viewer of the master, fed through
shared memory (sim.viewer_link) by the console's control thread, in a process of its own.

    python -m sim.viewer_window SHM_NAME
    stdin: one JSON line (Params), the master's model as MJB bytes, then script lines (below)

Why a process: the software renderer (Mesa llvmpipe under Xvfb, about 8 ms of CPU a frame here)
and the viewer's threads in the console's process took the CPU and the GIL from the 1 kHz
control thread (docs/benchmarks.md). Here they share neither, and with `priority` "idle" the
process runs under SCHED_IDLE, so the kernel gives a core to the control thread whenever it
wakes; a loaded machine drops frames, not control periods.

A frame (`fps`): copy the master's joint positions from the down block into the viewer's own
MjData, mj_forward, draw the overlays, sync(), then write the mouse perturbation to the up block
(sync() rewrites xfrc_applied of this copy only; the plant is in the console's process).
Overlays: the reflected force -k_f f_env as an arrow at the handle (what the handle pushes the
hand with); the slave tool and its tissue mirrored below the master (`slave_mirror`); text: the
operating state, the heart rate from the received f_env (common.heart_rate), the key help.
Keys (the viewer binds every letter): 7 clutch, 8 engage, 9 reset go into the key ring.

Script lines act as the mouse and keyboard would (the tests' person): ``grab BODY`` (what
mjv_initPerturb sets on a Ctrl+right click at the body's centre), ``drag DX DY DZ`` (move the
grabbed point's target by that many metres), ``release``, ``key CODE``, ``geomgroup I ON``.
End of stdin (the console closed it, or died) closes the window.
"""

from __future__ import annotations

import json
import math
import os
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO, Any

import mujoco
import numpy as np

from common.heart_rate import HeartRateEstimator, HeartRateParams
from common.messages import OperatingState
from sim.viewer_link import ViewerLink

KEYS = {ord("7"): "clutch", ord("8"): "engage", ord("9"): "reset"}
ARROW_M_PER_N = 0.02  # drawn length of the reflected force [m/N]
MIRROR_OFFSET = np.array([0.0, 0.0, -0.08])  # the slave's mirror, below the master's home [m]
TISSUE_HALF_M = 0.03  # half the drawn side of the tissue patch, slave scale [m]
CONTACT_N = 0.05  # f_env x above which the tool counts as touching the tissue [N]
CAMERA = ((0.14, 0.0, 0.06), 0.6, 90.0, -15.0)  # lookat [m], distance [m], azimuth, elevation
_TRANSLATE = int(mujoco.mjtPertBit.mjPERT_TRANSLATE)


@dataclass(frozen=True)
class Params:
    """What the window needs besides the model (sent by sim.viewer as one JSON line)."""

    dt: float  # the control period [s] (the f_env ring's sample time)
    fps: float
    home: tuple[float, float, float]  # the master handle's home, world [m]
    k_p: float  # position scaling (Eq. 8): the mirror draws slave motion / k_p
    tissue_k: float  # the tissue's stiffness [N/m] (sim.scenario.Tissue)
    tissue_offset_m: float  # its rest surface ahead of the slave home along x [m]
    tip_r: float  # the slave tool tip's radius [m]
    priority: str = "idle"  # "idle": SCHED_IDLE; "normal": as the console (the bench's arm)


def slave_mirror(
    x_s: np.ndarray, f_x: float, x_s0: np.ndarray, p: Params
) -> tuple[np.ndarray, float, bool]:
    """Where the mirror draws the slave: (tool point (3,), tissue surface x, in contact), in the
    master's scene: a slave point y maps to home + MIRROR_OFFSET + (y - x_s0) / k_p, x_s0 the
    slave's first sample (its home).

    The surface is the tissue's undeformed surface along x. In contact (f_x > CONTACT_N) the
    tip (radius tip_r) is f_x / k_t deep in it, by the tissue law f = k_t depth (its damping
    term left out: c_t / k_t = 10 ms times the relative speed), so it lies at
    x_s + tip_r - f_x / k_t; out of contact the console does not see the heart, and the mirror
    shows the rest surface x_s0 + offset."""
    contact = f_x > CONTACT_N
    surface = x_s[0] + p.tip_r - f_x / p.tissue_k if contact else x_s0[0] + p.tissue_offset_m
    base = np.asarray(p.home) + MIRROR_OFFSET
    tool = base + (np.asarray(x_s, dtype=float) - x_s0) / p.k_p
    return tool, float(base[0] + (surface - x_s0[0]) / p.k_p), contact


class ViewerWindow:
    """The passive viewer of the master on its own MjData, fed by `link`; `launch` is
    mujoco.viewer.launch_passive (or a stand-in with its signature)."""

    def __init__(self, model: Any, link: ViewerLink, params: Params, launch: Callable[..., Any]):
        self.model, self.link, self.p = model, link, params
        self.view = mujoco.MjData(model)
        mujoco.mj_forward(model, self.view)
        self.handle = launch(
            model, self.view, key_callback=self._key, show_left_ui=False, show_right_ui=False
        )
        self._site = model.site("handle").id
        self._down = np.empty(link.down.size)
        self._hr = HeartRateEstimator(HeartRateParams(dt=params.dt))
        self._hr_state = self._hr.initial_state()
        self._seen = 0
        self._x_s0: np.ndarray | None = None
        self._key_lock = threading.Lock()  # the GUI thread's keys and the script's
        self.script: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.frames = 0

    def _key(self, keycode: int) -> None:
        if keycode in KEYS:
            with self._key_lock:
                self.link.push_key(keycode)

    # ---- a frame ------------------------------------------------------------------------
    def frame(self) -> None:
        while not self.script.empty():
            self._act(self.script.get().split())
        link = self.link
        link.read(link.down, self._down)
        np.copyto(self.view.qpos, link.field(self._down, "qpos"))
        mujoco.mj_forward(self.model, self.view)
        self._draw()
        self.handle.sync()
        with self.handle.lock():
            p = self.handle.perturb
            up = [p.select, p.active, *p.localpos, *p.refselpos]
        link.write(link.up, np.array(up, dtype=float))
        self.frames += 1
        link.set("frames", self.frames)
        if self.frames == 2:  # once the viewer has set up its own camera
            with self.handle.lock():  # the arm from its side: the approach axis x across
                cam = self.handle.cam
                cam.lookat[:], cam.distance, cam.azimuth, cam.elevation = CAMERA

    def run(self) -> None:
        """Frames at fps until the console asks to stop or the window is closed; then nobody
        holds the handle, and the window is closed and its thread waited for."""
        period, t_next = 1.0 / self.p.fps, time.monotonic()
        while self.link.get("stop") == 0.0 and self.handle.is_running():
            self.frame()
            t_next = max(t_next + period, time.monotonic())
            time.sleep(max(0.0, t_next - time.monotonic()))
        self.link.write(self.link.up, np.zeros(self.link.up.size - 1))
        self.handle.close()
        t_end = time.monotonic() + 5.0
        while self.handle.is_running() and time.monotonic() < t_end:
            time.sleep(0.01)
        for t in threading.enumerate():  # launch_passive's thread: it owns the GL context
            if "_launch_internal" in t.name:
                t.join(max(0.1, t_end - time.monotonic()))

    def read_script(self, stream: IO[bytes]) -> None:
        """Script lines into the frame's queue; end of the stream asks to stop."""
        for line in stream:
            if line.strip():
                self.script.put(line.decode())
        self.link.set("stop", 1.0)

    def _act(self, words: list[str]) -> None:
        what, args = words[0], words[1:]
        h, v = self.handle, self.view
        with h.lock():
            p = h.perturb
            if what == "grab":
                body = self.model.body(args[0]).id
                p.select, p.localpos[:], p.refselpos[:] = body, 0.0, v.xpos[body]
                p.active = _TRANSLATE
            elif what == "drag":
                p.refselpos[:] = np.asarray(p.refselpos) + np.array(args, dtype=float)
            elif what == "release":
                p.active = 0
            elif what == "geomgroup":
                h.opt.geomgroup[int(args[0])] = int(args[1])
        if what == "key":
            self._key(int(args[0]))

    # ---- the overlays -------------------------------------------------------------------
    def _draw(self) -> None:
        d, link = self._down, self.link
        f, self._seen = link.f_env_since(self._seen)
        for fx in f.tolist():
            self._hr_state = self._hr.step(self._hr_state, fx)
        scn = self.handle.user_scn
        with self.handle.lock():
            scn.ngeom = 0
            kf = link.field(d, "kf_f_env")
            if np.linalg.norm(kf) > 1e-3:
                at = self.view.site_xpos[self._site]
                _geom(scn, mujoco.mjtGeom.mjGEOM_ARROW, [0.2, 0.6, 1.0, 0.9])
                mujoco.mjv_connector(
                    scn.geoms[scn.ngeom - 1], mujoco.mjtGeom.mjGEOM_ARROW, 0.006, at,
                    at - ARROW_M_PER_N * kf,
                )  # fmt: skip
            if link.field(d, "has_slave")[0] > 0:
                self._draw_slave(scn, link.field(d, "x_s"), float(link.field(d, "f_s")[0]))
        self.handle.set_texts([(None, None, *self.texts())])

    def _draw_slave(self, scn: Any, x_s: np.ndarray, f_x: float) -> None:
        if self._x_s0 is None:
            self._x_s0 = x_s.copy()
        tool, surface, contact = slave_mirror(x_s, f_x, self._x_s0, self.p)
        _geom(scn, mujoco.mjtGeom.mjGEOM_SPHERE, [0.2, 0.9, 0.3, 0.9], self.p.tip_r / self.p.k_p,
              tool)  # fmt: skip
        half = TISSUE_HALF_M / self.p.k_p
        rgba = [0.85, 0.3, 0.3, 0.8 if contact else 0.35]  # faint: the rest surface
        centre = (surface + 0.001, tool[1], np.asarray(self.p.home)[2] + MIRROR_OFFSET[2])
        _geom(scn, mujoco.mjtGeom.mjGEOM_BOX, rgba, (0.001, half, half), centre)

    def texts(self) -> tuple[str, str]:
        """The left and right text columns: state and heart rate; the key help."""
        if self.link.get("ring_n") == 0:
            left = "waiting for the station\nheart rate --"
        else:
            state = OperatingState(int(self.link.field(self._down, "state")[0])).name
            bpm = self._hr_state.bpm
            rate = f"{bpm:.0f} bpm" if math.isfinite(bpm) else "--"
            left = f"{state}\nheart rate {rate}"
        return left, "drag the hand: Ctrl+right\n7 clutch  8 engage  9 reset"


def _geom(
    scn: Any, kind: Any, rgba: list[float], size: Any = 0.01, pos: Any = (0.0, 0.0, 0.0)
) -> Any:
    g = scn.geoms[scn.ngeom]
    mujoco.mjv_initGeom(
        g, kind, np.broadcast_to(np.asarray(size, dtype=float), (3,)).copy(),
        np.asarray(pos, dtype=float), np.eye(3).ravel(), np.array(rgba, dtype=np.float32),
    )  # fmt: skip
    scn.ngeom += 1
    return g


def _lower_priority(priority: str) -> None:
    """SCHED_IDLE for every thread of this process (some, e.g. a BLAS pool, start at import)
    and so for those it starts later (the renderer's), best effort."""
    if priority != "idle" or not hasattr(os, "SCHED_IDLE"):
        return
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setscheduler(int(tid), os.SCHED_IDLE, os.sched_param(0))
        except OSError:
            os.setpriority(os.PRIO_PROCESS, int(tid), 19)


def read_start(stdin: IO[bytes]) -> tuple[Params, Any]:
    """The Params line and the model (MJB) at the start of the window's stdin."""
    header = json.loads(stdin.readline())
    mjb = stdin.read(header.pop("mjb_bytes"))
    params = Params(**{**header, "home": tuple(header["home"])})
    return params, mujoco.MjModel.from_binary_path("master.mjb", {"master.mjb": mjb})


def main(name: str, stdin: IO[bytes]) -> int:
    params, model = read_start(stdin)
    _lower_priority(params.priority)
    link = ViewerLink(name=name)
    link.untrack()
    try:
        import mujoco.viewer

        window = ViewerWindow(model, link, params, mujoco.viewer.launch_passive)
    except Exception as exc:  # no display, no GL
        print(f"--device viewer: the viewer did not open ({exc})", file=sys.stderr)
        link.set("ready", -1.0)
        link.close()
        return 1
    threading.Thread(target=window.read_script, args=(stdin,), daemon=True).start()
    link.set("ready", 1.0)
    window.run()
    link.close()
    return 0


if __name__ == "__main__":  # pragma: no cover - the process sim.viewer starts
    rc = main(sys.argv[1], sys.stdin.buffer)
    sys.stderr.flush()
    os._exit(rc)  # the window and its GL context are gone (run); skip interpreter teardown
