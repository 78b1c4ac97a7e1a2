"""Force Dimension omega / sigma / delta through forcedimension-core: `--device forcedimension`.

Needs the optional extra ``[forcedimension]`` (forcedimension-core) and the Force Dimension SDK
(libdhd, >= 3.16) with the device's USB rules at run time. The SDK has no callback: the driver
polls it from the station's control thread, once per period. read(): dhdGetPosition (m, the
SDK's frame: x toward the operator, y right, z up, origin at the workspace centre), the SDK's own
windowed velocity estimate dhdGetLinearVelocity (m/s, window `velocity_window_ms`) and the button
mask; a failing call (device unplugged, USB error) zeroes the force and raises. write(): the
force of `HandleMaster.force_now` (N) with dhdSetForce. Watchdogs: the device firmware disables
the forces when no command arrives within watchdog_s (dhdSetWatchdog, in 125 us steps, at most
255 steps = 31.9 ms), and a read finding the station's last command older than watchdog_s
commands zero force. docs/devices.md, "Force Dimension".
"""

from __future__ import annotations

import atexit
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from common.devices import Reading
from common.errors import ConfigError, DeviceError
from console.drivers.handle import HandleConfig, HandleMaster

EXTRA = "forcedimension"
WATCHDOG_STEP_S = 125e-6  # dhdSetWatchdog's unit
OMEGA = HandleConfig(
    R_world_device=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    length_unit_m=1.0,
    force_max_n=12.0,  # omega.3's continuous force (vendor sheet)
)


def watchdog_steps(watchdog_s: float) -> int:
    """dhdSetWatchdog's duration for watchdog_s: the longest whole 125 us steps within it."""
    return max(1, min(255, math.floor(watchdog_s / WATCHDOG_STEP_S + 1e-9)))


class ForceDimension(HandleMaster):
    """The master over the Force Dimension SDK; `dhd` is forcedimension_core.dhd (or a fake),
    with its `expert` submodule for the firmware watchdog."""

    def __init__(
        self,
        dhd: Any,
        cfg: HandleConfig = OMEGA,
        clock: Callable[[], float] = time.monotonic,
        force_source: Callable[[], np.ndarray] | None = None,
        device_id: int = -1,
        velocity_window_ms: int = 5,
    ) -> None:
        super().__init__(cfg, clock, force_source)
        self.dhd, self.id = dhd, device_id
        self._p, self._v = [0.0] * 3, [0.0] * 3
        self._check(
            dhd.configLinearVelocity(velocity_window_ms, ID=device_id), "configLinearVelocity"
        )
        steps = watchdog_steps(cfg.watchdog_s)
        self._check(dhd.expert.setWatchdog(steps, ID=device_id), "setWatchdog")
        self.firmware_watchdog_s = steps * WATCHDOG_STEP_S

    def _check(self, code: int, call: str) -> None:
        if code == -1:
            self._cmd = (-math.inf, self._zero)
            self.dhd.setForce([0.0, 0.0, 0.0], ID=self.id)
            raise DeviceError(
                f"Force Dimension SDK: dhd{call[0].upper()}{call[1:]} failed: "
                f"{self.dhd.errorGetLastStr()} (force zeroed)"
            )

    def read(self) -> Reading:
        d = self.dhd
        self._check(d.getPosition(out=self._p, ID=self.id), "getPosition")
        self._check(d.getLinearVelocity(out=self._v, ID=self.id), "getLinearVelocity")
        self.take_sample(self._p, self._v, d.getButtonMask(ID=self.id))
        self._send()  # the watchdog: zero once the last command is stale
        return super().read()

    def write(self, tau: np.ndarray) -> None:
        try:
            super().write(tau)
        finally:
            self._send()

    def _send(self) -> None:
        self._check(self.dhd.setForce([float(f) for f in self.force_now()], ID=self.id), "setForce")


def make_device(role: str, cfg: Any) -> ForceDimension:
    """The `bht.devices` factory: open the first Force Dimension device, forces on."""
    if role != "console":
        raise ConfigError(f"--device {EXTRA} is a master (console) device, not a {role} one")
    try:
        from forcedimension_core import dhd
        from forcedimension_core.dhd import expert  # noqa: F401  (dhd.expert)
    except ImportError as exc:  # also raised when libdhd is not found
        raise ConfigError(
            f"--device {EXTRA} needs the optional extra [{EXTRA}]: pip install "
            f"'beating-heart-teleop[{EXTRA}]' and the Force Dimension SDK (libdhd) ({exc})"
        ) from None
    device_id = dhd.open()
    if device_id == -1:
        raise DeviceError(f"--device {EXTRA}: no Force Dimension device: {dhd.errorGetLastStr()}")
    atexit.register(lambda: (dhd.stop(ID=device_id), dhd.close(ID=device_id)))
    master = ForceDimension(dhd, device_id=device_id)
    if dhd.enableForce(True, ID=device_id) == -1:
        raise DeviceError(f"--device {EXTRA}: cannot enable forces: {dhd.errorGetLastStr()}")
    return master
