"""`--device spacemouse` / `--device spacemouse-position`: a 3Dconnexion 3-D mouse moves the hand
on the simulated master (sim.hand_input.MouseHand), by rate (the default) or by position.

Needs the optional extra ``[devices]`` (pyspacemouse, which needs libhidapi) and a connected 3-D
mouse. A reader thread polls the mouse at `POLL_HZ` and keeps its newest deflection; the control
thread only takes that value. Axes (pyspacemouse's right-handed z-up convention: x right, y away
from the operator, z up) map onto the master's world frame: world x (toward the operator) = -y,
world y = x, world z = z. The mouse has no force feedback: the person watches the arm (or the
viewer) rather than feeling the reflection.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from common.errors import ConfigError, DeviceError
from sim.hand_input import MouseHand
from sim.scenario import master_device

EXTRA = "devices"
POLL_HZ = 200.0
# world from the mouse's (x right, y away, z up): rows
MOUSE_TO_WORLD = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


class MouseReader:
    """Polls `device.read()` in a daemon thread; `axes()` is the newest deflection, world frame."""

    def __init__(self, device: Any, poll_hz: float = POLL_HZ) -> None:
        self.device, self.period = device, 1.0 / poll_hz
        self.latest = np.zeros(3)
        self.polls = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="spacemouse", daemon=True)

    def start(self) -> MouseReader:
        self._thread.start()
        return self

    def poll(self) -> None:
        s = self.device.read()
        self.latest = MOUSE_TO_WORLD @ np.array([s.x, s.y, s.z], dtype=float)
        self.polls += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            self.poll()
            time.sleep(self.period)

    def axes(self) -> np.ndarray:
        return self.latest

    def close(self) -> None:
        self._stop.set()


def open_mouse(module: Any = None) -> Any:
    """The first 3-D mouse, through pyspacemouse (or a fake `module`); one-line errors."""
    if module is None:
        try:
            import pyspacemouse as module
        except (ImportError, OSError) as exc:  # easyhid loads libhidapi on import
            raise ConfigError(
                f"--device spacemouse needs the optional extra [{EXTRA}]: pip install "
                f"'beating-heart-teleop[{EXTRA}]' (pyspacemouse, with libhidapi) ({exc})"
            ) from None
    try:
        convention = module.AxisConvention.HID_Z_UP
        return module.open(axis_convention=convention)
    except (RuntimeError, OSError, ValueError) as exc:
        raise DeviceError(f"--device spacemouse: no 3-D mouse found ({exc})") from None


def make_device(role: str, cfg: Any, mode: str = "rate", module: Any = None):  # type: ignore[no-untyped-def]
    """The `bht.devices` factory: the simulated master of `cfg` with a 3-D mouse's hand."""
    if role != "console":
        raise ConfigError("--device spacemouse is a console device (it moves the master's hand)")
    reader = MouseReader(open_mouse(module)).start()
    s = cfg.surgeon
    hand = lambda home: MouseHand(  # noqa: E731
        reader.axes, home, cfg.dt, mode, s.hand_stiffness_n_per_m, s.hand_damping_ns_per_m
    )
    device = master_device(cfg, hand=hand)
    device.mouse = reader
    return device


def make_position_device(role: str, cfg: Any):  # type: ignore[no-untyped-def]
    """`--device spacemouse-position`: the mouse's deflection is the hand's offset from home."""
    return make_device(role, cfg, mode="position")
