"""`--device viewer`: a person operates the simulated master in MuJoCo's interactive viewer.

The master plant (ideal or lab, as configured) runs on the console's control thread as with
`--device sim`, but its hand is moved by the viewer's mouse perturbation
(sim.hand_input.PerturbationHand): double-click the hand, the stylus or an arm link to select it,
Ctrl + right-drag to pull; the drag Δ of the grabbed point becomes the hand's muscle force
F = k m_h Δ - sqrt(k) m_h v, with the perturbation stiffness set to k = k_h / m_h so that k m_h is
the scripted surgeon's arm stiffness k_h (135 N/m). The force acts on the hand body and reaches
the stylus through the grip, so the handle's force sensor reads it as f_sur. Releasing the mouse
is letting go: the presence (dead-man) switch opens and the console pauses.

Processes. The window is a process of its own (sim.viewer_window), fed through shared memory
(sim.viewer_link): the control thread never waits on rendering, and the renderer shares neither
its GIL nor, at SCHED_IDLE, its claim on a core. Once per control period the hand calls `grab`,
which writes the master's joint positions and the overlays' values (the last telemetry row's
k_f f_env and state, the f_env of the period, the slave's last sample), hands the keys pressed
since the last period to the station as operator commands (7 clutch, 8 engage, 9 reset;
bht.stations attaches the station's command queue), and reads the perturbation back: a few
stores and a copy, no lock. A window that has drawn no frame for STALE_S holds nothing: the
hand lets go and the console pauses, as when the mouse is released. `close` asks the window to close and waits for its process; the
console's process holds no GL context, so nothing of the viewer is left to tear down at exit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from common.errors import ConfigError, DeviceError
from console.station import LAYOUT
from sim.hand_input import PerturbationHand
from sim.robots import SLAVE
from sim.scenario import master_device
from sim.viewer_link import DOWN, ViewerLink
from sim.viewer_window import KEYS

_TRANSLATE = int(mujoco.mjtPertBit.mjPERT_TRANSLATE)
READY_S = 60.0  # the window's process: import, GL context, first frame (seconds on a loaded VM)
CLOSE_S = 10.0  # its exit after the stop flag, before it is terminated
STALE_S = 2.0  # a window that has drawn no frame for this long holds nothing (crashed, hung)
Spawn = Callable[[str, bytes], Any]  # (shared block's name, stdin payload) -> a Popen-like


def spawn_window(name: str, payload: bytes) -> subprocess.Popen:
    """The viewer process (sim.viewer_window) on this Python, its stdin a pipe, in a process
    group of its own: Ctrl+C stops the console, which then closes the window."""
    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    p = subprocess.Popen(
        [sys.executable, "-m", "sim.viewer_window", name],
        stdin=subprocess.PIPE, env=env, process_group=0,
    )  # fmt: skip
    assert p.stdin is not None
    p.stdin.write(payload)
    p.stdin.flush()
    return p


class MasterViewer:
    """The console's side of the viewer (module docstring): the shared block and the window's
    process, started by `spawn`."""

    def __init__(self, plant: Any, spawn: Spawn, params: dict[str, Any]) -> None:
        self.model, self.data = plant.model, plant.data
        self.link = ViewerLink(self.model.nq)
        self._f = self.link.fields.slices
        base = self._f["down_seq"].start + 1
        self._down = np.zeros(self.link.down.size - 1)
        self._at = {k: slice(self._f[k].start - base, self._f[k].stop - base) for k in DOWN}
        self.loop: Any = None  # the station loop (telemetry rows), once attached
        self.send: Callable[[str], None] | None = None  # the station's operator commands
        self.keys_pressed: list[str] = []
        self._keys_seen = self._rows_seen = 0
        self.returncode: int | None = None
        self.pert = np.zeros(8)  # the perturbation as the last period used it
        self._stale_after = round(STALE_S / plant.dt)  # periods
        self._frame_seen, self._periods_since_frame = -1.0, 0
        self.process = spawn(self.link.name, _payload(self.model, params))
        self._wait_ready()

    def _wait_ready(self) -> None:
        t_end = time.monotonic() + READY_S
        while self.link.get("ready") == 0.0 and time.monotonic() < t_end:
            if self.process.poll() is not None:
                break
            time.sleep(0.01)
        if self.link.get("ready") != 1.0:
            self.close()
            raise DeviceError(
                f"--device viewer: the viewer's window did not open (its process: rc "
                f"{self.returncode}; its error, if any, is above)"
            )

    # ---- the control thread ------------------------------------------------------------
    def grab(self) -> np.ndarray | None:
        """Once per control period (the hand's step): the exchange with the window (module
        docstring); the drag Δ (3,) [m] of the grabbed point, from the plant's own state; None
        if nothing of the master is held."""
        self._publish()
        self._take_keys()
        self.pert = pert = self.link.perturbation()  # select, active, localpos, refselpos
        sel = int(pert[0])
        if not (int(pert[1]) & _TRANSLATE) or sel <= 0 or self._stale():
            return None
        d = self.data
        point = d.xpos[sel] + d.xmat[sel].reshape(3, 3) @ pert[2:5]
        return pert[5:8] - point

    def _stale(self) -> bool:
        """No frame for STALE_S: the window's process is gone or hung, and with it the hand."""
        frames = self.link.get("frames")
        if frames != self._frame_seen:
            self._frame_seen, self._periods_since_frame = frames, 0
        else:
            self._periods_since_frame += 1
        return self._periods_since_frame > self._stale_after

    def _publish(self) -> None:
        v, at, loop = self._down, self._at, self.loop
        v[at["qpos"]] = self.data.qpos
        if loop is not None and loop.done > 0:
            done = loop.done
            rows = loop.table[self._rows_seen : done]
            for f in rows[:, self._f_env].tolist():
                self.link.push_f_env(f)
            self._rows_seen = done
            last = loop.table[done - 1]
            v[at["kf_f_env"]] = last[self._kf]
            v[at["state"]] = last[self._state]
            slave = getattr(loop.station, "_last_slave", None)
            if slave is not None:
                v[at["has_slave"]] = 1.0
                v[at["x_s"]], v[at["f_s"]] = slave.x, slave.f_env
        self.link.write(self.link.down, v)

    def _take_keys(self) -> None:
        codes, self._keys_seen = self.link.keys_since(self._keys_seen)
        for code in codes:
            kind = KEYS[code]
            self.keys_pressed.append(kind)
            if self.send is not None:
                self.send(kind)

    # ---- the station's side ------------------------------------------------------------
    def attach(self, loop: Any, send: Callable[[str], None]) -> None:
        """The station loop whose rows the overlays show, and where key presses go."""
        self.loop, self.send = loop, send
        s = LAYOUT.slices
        self._f_env, self._kf, self._state = s["f_env"].start, s["kf_f_env"], s["state"].start

    def act(self, line: str) -> None:
        """A script line for the window, as the mouse or a key would act (sim.viewer_window)."""
        assert self.process.stdin is not None
        self.process.stdin.write(line.encode() + b"\n")
        self.process.stdin.flush()

    @property
    def frames(self) -> int:
        return int(self.link.get("frames")) if self.returncode is None else self._frames

    def close(self) -> None:
        """Ask the window to close, wait for its process (terminate it after CLOSE_S), then
        remove the shared block; one line on stderr if that process did not exit with 0.
        Idempotent."""
        if self.returncode is not None:
            return
        self.link.set("stop", 1.0)
        try:
            if self.process.stdin is not None:
                self.process.stdin.close()
        except OSError:  # the process is gone
            pass
        try:
            self.returncode = self.process.wait(CLOSE_S)
        except subprocess.TimeoutExpired:
            self.process.terminate()
            self.returncode = self.process.wait(CLOSE_S)
        self._frames = int(self.link.get("frames"))
        self.link.close()
        if self.returncode != 0:
            print(f"--device viewer: the window's process exited with rc {self.returncode}",
                  file=sys.stderr)  # fmt: skip

    def summary(self) -> dict:
        return {
            "viewer_frames": self.frames,
            "viewer_returncode": self.returncode,
            "viewer_keys": list(self.keys_pressed),
        }


def _payload(model: Any, params: dict[str, Any]) -> bytes:
    """The window's stdin: the JSON line of sim.viewer_window.Params, then the model as MJB."""
    buf = np.empty(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return json.dumps({**params, "mjb_bytes": buf.size}).encode() + b"\n" + buf.tobytes()


def _tip_radius() -> float:
    return float(mujoco.MjSpec.from_file(str(SLAVE.mjcf)).geom("tip").size[0])


def make_device(  # type: ignore[no-untyped-def]
    role: str, cfg: Any, spawn: Spawn | None = None, fps: float = 60.0, priority: str = "idle"
):
    """The `bht.devices` factory: the simulated master of `cfg` in the viewer. `priority`:
    the window process's, "idle" (SCHED_IDLE) or "normal" (the benchmark's comparison)."""
    if role != "console":
        raise ConfigError("--device viewer is a console device (the master in the viewer)")
    if spawn is None:
        if not os.environ.get("DISPLAY"):
            raise DeviceError("--device viewer needs a display: set DISPLAY, or run under xvfb-run")
        spawn = spawn_window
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
    home = plant.data.site("handle").xpos
    params = dict(
        dt=cfg.dt, fps=fps, home=[float(x) for x in home], k_p=cfg.scaling.k_p,
        tissue_k=cfg.tissue.stiffness, tissue_offset_m=cfg.tissue.surface_offset_m,
        tip_r=_tip_radius(), priority=priority,
    )  # fmt: skip
    viewer = MasterViewer(plant, spawn, params)
    holder["viewer"] = viewer
    device.viewer = viewer
    device.attach, device.close, device.summary = viewer.attach, viewer.close, viewer.summary
    return device
