"""`--device viewer`: a person operates the simulated master in MuJoCo's interactive viewer.

The master plant (ideal or lab, as configured) runs on the console's control thread as with
`--device sim`, but its hand is moved by the viewer's mouse perturbation
(sim.hand_input.PerturbationHand): double-click the hand, the stylus or an arm link to select it,
Ctrl + right-drag to pull; the drag Δ of the grabbed point becomes the hand's muscle force
F = k m_h Δ - sqrt(k) m_h v, with the perturbation stiffness set to k = k_h / m_h so that k m_h is
the scripted surgeon's arm stiffness k_h (135 N/m). The force acts on the hand body and reaches
the stylus through the grip, so the handle's force sensor reads it as f_sur. Releasing the mouse
is letting go: the presence (dead-man) switch opens and the console pauses.

Threads. The viewer renders its own copy of the state (`view`, an MjData of the same model): a
render thread, at `fps`, copies the plant's joint state into it, runs mj_forward, draws the
overlays and calls `sync()`. The passive viewer's sync() rewrites xfrc_applied of the data it
shows; on the copy that touches nothing the plant uses. The control thread only reads the
perturbation's fields (`grab`, once per period) and never waits on the viewer. Overlays: the
reflected force as an arrow at the handle (-k_f f_env: what the handle pushes the hand with), the slave tool's position (from its
samples, scaled by 1/k_p) as a marker beside the master, and text: the operating state, the
heart rate estimated from the received f_env (common.heart_rate), the key help. Keys (the
viewer binds every letter): 7 clutch, 8 engage, 9 reset, sent to the station as operator
commands (bht.stations attaches the station's command queue).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from common.errors import ConfigError, DeviceError
from common.heart_rate import HeartRateEstimator, HeartRateParams
from common.messages import OperatingState
from console.station import LAYOUT
from sim.hand_input import PerturbationHand
from sim.scenario import master_device

KEYS = {ord("7"): "clutch", ord("8"): "engage", ord("9"): "reset"}
ARROW_M_PER_N = 0.02  # drawn length of the reflected force [m/N]
MIRROR_OFFSET = np.array([0.0, 0.0, -0.08])  # the slave tool's marker, below the handle [m]
_TRANSLATE = int(mujoco.mjtPertBit.mjPERT_TRANSLATE)
CAMERA = ((0.14, 0.0, 0.06), 0.6, 90.0, -15.0)  # lookat [m], distance [m], azimuth, elevation


class MasterViewer:
    """The viewer of a simulated master plant (module docstring); `launch` is
    mujoco.viewer.launch_passive (or a stand-in with its signature)."""

    def __init__(self, plant: Any, launch: Callable[..., Any], fps: float = 60.0) -> None:
        self.model, self.data = plant.model, plant.data
        self.view = mujoco.MjData(self.model)
        self._copy_state()
        self.handle = launch(
            self.model, self.view, key_callback=self._key, show_left_ui=False, show_right_ui=False
        )
        self._pert = self.handle.perturb
        self._site = self.model.site("handle").id
        self.period = 1.0 / fps
        self.send: Callable[[str], None] | None = None  # the station's operator commands
        self.loop: Any = None  # the station loop (telemetry rows), once attached
        self.keys_pressed: list[str] = []
        self.frames = 0
        self.frame_work_s: list[float] = []
        self._hr = HeartRateEstimator(HeartRateParams(dt=plant.dt))
        self._hr_state = self._hr.initial_state()
        self._seen = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="viewer", daemon=True)

    def start(self) -> MasterViewer:
        self._thread.start()
        return self

    # ---- the control thread ------------------------------------------------------------
    def grab(self) -> np.ndarray | None:
        """The drag Δ (3,) [m] of the grabbed point, from the plant's own state; None if
        nothing of the master is held."""
        p = self._pert
        sel = int(p.select)
        if not (int(p.active) & _TRANSLATE) or sel <= 0:
            return None
        d = self.data
        point = d.xpos[sel] + d.xmat[sel].reshape(3, 3) @ np.asarray(p.localpos)
        return np.asarray(p.refselpos) - point

    # ---- the viewer's threads ----------------------------------------------------------
    def _key(self, keycode: int) -> None:
        kind = KEYS.get(keycode)
        if kind is None:
            return
        self.keys_pressed.append(kind)
        if self.send is not None:
            self.send(kind)

    def _copy_state(self) -> None:
        np.copyto(self.view.qpos, self.data.qpos)
        np.copyto(self.view.qvel, self.data.qvel)
        mujoco.mj_forward(self.model, self.view)

    def _run(self) -> None:
        t_next = time.monotonic()
        while not self._stop.is_set() and self.handle.is_running():
            t0 = time.perf_counter()
            self._copy_state()
            self._draw()
            self.handle.sync()
            self.frame_work_s.append(time.perf_counter() - t0)
            self.frames += 1
            if self.frames == 2:  # once the viewer has set up its own camera
                with self.handle.lock():  # the arm from its side: the approach axis x across
                    cam = self.handle.cam
                    cam.lookat[:], cam.distance, cam.azimuth, cam.elevation = CAMERA
            t_next = max(t_next + self.period, time.monotonic())
            self._stop.wait(t_next - time.monotonic())

    def _station_view(self) -> tuple[np.ndarray, str, str, np.ndarray | None]:
        """(k_f f_env (3,) [N], state, heart rate text, slave tool offset (3,) or None)."""
        loop = self.loop
        if loop is None or loop.done == 0:
            return np.zeros(3), "waiting for the station", "heart rate --", None
        done = loop.done
        rows = loop.table[self._seen : done]
        for f in LAYOUT.get(rows, "f_env")[:, 0].tolist():
            self._hr_state = self._hr.step(self._hr_state, f)
        self._seen = done
        last = loop.table[done - 1]
        kf = LAYOUT.get(last[None, :], "kf_f_env")[0]
        state = OperatingState(int(LAYOUT.get(last[None, :], "state")[0, 0])).name
        bpm = self._hr_state.bpm
        hr = f"heart rate {bpm:.0f} bpm" if math.isfinite(bpm) else "heart rate --"
        station = loop.station
        slave = getattr(station, "_last_slave", None)
        tool = None
        if slave is not None:
            if not hasattr(self, "_x_s0"):
                self._x_s0 = np.asarray(slave.x, dtype=float).copy()
            tool = (np.asarray(slave.x, dtype=float) - self._x_s0) / station.cfg.scaling.k_p
        return kf, state, hr, tool

    def _draw(self) -> None:
        kf, state, hr, tool = self._station_view()
        at = self.view.site_xpos[self._site].copy()
        scn = self.handle.user_scn
        with self.handle.lock():
            scn.ngeom = 0
            if np.linalg.norm(kf) > 1e-3:
                _geom(scn, mujoco.mjtGeom.mjGEOM_ARROW, [0.2, 0.6, 1.0, 0.9])
                mujoco.mjv_connector(
                    scn.geoms[scn.ngeom - 1], mujoco.mjtGeom.mjGEOM_ARROW, 0.006, at,
                    at - ARROW_M_PER_N * kf,
                )  # fmt: skip
            if tool is not None:
                at_tool = self._home + MIRROR_OFFSET + tool
                _geom(scn, mujoco.mjtGeom.mjGEOM_SPHERE, [0.2, 0.9, 0.3, 0.9], 0.008, at_tool)
        self.handle.set_texts(
            [
                (
                    None,
                    None,
                    f"{state}\n{hr}",
                    "drag the hand: Ctrl+right\n7 clutch  8 engage  9 reset",
                )
            ]
        )

    # ---- the station's side ------------------------------------------------------------
    def attach(self, loop: Any, send: Callable[[str], None]) -> None:
        """The station loop whose rows the overlays show, and where key presses go."""
        self.loop, self.send = loop, send
        self._home = np.asarray(loop.station.home, dtype=float)

    def close(self) -> None:
        """Stop rendering and close the window; waits for the viewer's thread to end (a process
        that exits while it still runs may crash on the way out)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10.0)  # a frame takes up to ~0.3 s on a loaded machine
        self.handle.close()
        t_end = time.monotonic() + 2.0
        while self.handle.is_running() and time.monotonic() < t_end:
            time.sleep(0.01)
        time.sleep(0.2)

    def summary(self) -> dict:
        w = np.array(self.frame_work_s) * 1e3
        return {
            "viewer_frames": self.frames,
            "viewer_frame_work_ms_p50": float(np.median(w)) if len(w) else None,
            "viewer_keys": list(self.keys_pressed),
        }


def _geom(scn: Any, kind: Any, rgba: list[float], size: float = 0.01, pos=(0.0, 0.0, 0.0)) -> Any:  # type: ignore[no-untyped-def]
    g = scn.geoms[scn.ngeom]
    mujoco.mjv_initGeom(
        g, kind, np.array([size, size, size]), np.asarray(pos, dtype=float), np.eye(3).ravel(),
        np.array(rgba, dtype=np.float32),
    )  # fmt: skip
    scn.ngeom += 1
    return g


def make_device(role: str, cfg: Any, launch: Callable[..., Any] | None = None, fps: float = 60.0):  # type: ignore[no-untyped-def]
    """The `bht.devices` factory: the simulated master of `cfg` in the viewer."""
    if role != "console":
        raise ConfigError("--device viewer is a console device (the master in the viewer)")
    if launch is None:
        if not os.environ.get("DISPLAY"):
            raise DeviceError("--device viewer needs a display: set DISPLAY, or run under xvfb-run")
        try:
            import mujoco.viewer
        except ImportError as exc:
            raise ConfigError(
                f"--device viewer: mujoco.viewer cannot be imported ({exc})"
            ) from None
        launch = mujoco.viewer.launch_passive
    s = cfg.surgeon
    holder: dict[str, MasterViewer] = {}
    hand = lambda home: PerturbationHand(  # noqa: E731
        lambda: holder["viewer"].grab(), s.hand_stiffness_n_per_m / s.hand_mass_kg, s.hand_mass_kg
    )
    device = master_device(cfg, hand=hand)
    plant = getattr(device, "plant", device)
    vis = plant.model.vis  # display settings only: the plant's physics does not read them
    vis.map.stiffness = s.hand_stiffness_n_per_m / s.hand_mass_kg
    vis.headlight.ambient[:], vis.headlight.diffuse[:] = (0.35,) * 3, (0.7,) * 3
    try:
        viewer = MasterViewer(plant, launch, fps)
    except Exception as exc:  # no display, no GL
        raise DeviceError(f"--device viewer: the viewer did not open ({exc})") from None
    holder["viewer"] = viewer
    device.viewer = viewer.start()
    device.attach, device.close, device.summary = viewer.attach, viewer.close, viewer.summary
    return device
