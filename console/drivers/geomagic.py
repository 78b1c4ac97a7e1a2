"""Geomagic Touch / PHANToM (3D Systems) through OpenHaptics, via pyOpenHaptics: `--device geomagic`.

Needs the optional extra ``[geomagic]`` (pyOpenHaptics) and the OpenHaptics SDK (libHD.so) with
the device's driver at run time. The SDK runs `servo` in its scheduler thread at its servo rate
(1 kHz): it takes the handle's position from HD_CURRENT_TRANSFORM (mm, the SDK's frame: x to the
operator's right, y up, z toward the operator, origin at the workspace centre) and the buttons,
and applies the force of `HandleMaster.force_now` (N, same frame) with HD_CURRENT_FORCE. The
velocity is the driver's own estimate from those positions (HandleConfig.velocity_cutoff_hz);
the command watchdog runs in that callback, so a station that stops writing leaves no force on
the handle within watchdog_s plus one servo period. docs/devices.md, "Geomagic Touch / PHANToM".
"""

from __future__ import annotations

import atexit
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from common.errors import ConfigError, DeviceError
from console.drivers.handle import HandleConfig, HandleMaster

EXTRA = "geomagic"
# world x = SDK z (toward the operator), world y = SDK x (right), world z = SDK y (up)
TOUCH = HandleConfig(
    R_world_device=((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    length_unit_m=1e-3,
    force_max_n=3.3,  # the Touch's nominal peak force (vendor sheet; 0.88 N continuous)
    presence_button=None,
)


class GeomagicTouch(HandleMaster):
    """The master over OpenHaptics; `hd` is the SDK's function module (pyOpenHaptics.hd, or a
    fake in the tests) offering get_transform(), get_buttons() and set_force(list)."""

    def __init__(
        self,
        hd: Any,
        cfg: HandleConfig = TOUCH,
        clock: Callable[[], float] = time.monotonic,
        force_source: Callable[[], np.ndarray] | None = None,
    ) -> None:
        super().__init__(cfg, clock, force_source)
        self.hd = hd

    def servo(self) -> None:
        """One servo tick of the SDK's scheduler (between its begin and end frame)."""
        m = self.hd.get_transform()  # 4x4, column-major: the translation is m[3][0:3]
        self.take_sample((m[3][0], m[3][1], m[3][2]), None, self.hd.get_buttons())
        self.hd.set_force([float(f) for f in self.force_now()])


def make_device(role: str, cfg: Any, device_name: str = "Default Device") -> GeomagicTouch:
    """The `bht.devices` factory: open the device, start the servo callback, wait for a sample."""
    if role != "console":
        raise ConfigError(f"--device {EXTRA} is a master (console) device, not a {role} one")
    try:
        from pyOpenHaptics import hd
        from pyOpenHaptics.hd_callback import hd_callback, hdAsyncSheduler
    except ImportError as exc:
        raise ConfigError(
            f"--device {EXTRA} needs the optional extra [{EXTRA}]: pip install "
            f"'beating-heart-teleop[{EXTRA}]' (pyOpenHaptics; {exc})"
        ) from None
    except OSError as exc:  # pyOpenHaptics loads libHD.so on import
        raise ConfigError(
            f"--device {EXTRA}: the OpenHaptics SDK (libHD.so) is not installed: {exc}"
        ) from None
    handle = hd.init_device(device_name)
    if handle is None:
        raise DeviceError(f"--device {EXTRA}: no OpenHaptics device {device_name!r} answered")
    master = GeomagicTouch(hd)
    callback = hd_callback(master.servo)
    master._callback = callback  # type: ignore[attr-defined]  # ctypes: keep it alive
    hd.enable_force()
    hd.start_scheduler()
    hdAsyncSheduler(callback)
    atexit.register(lambda: (hd.stop_scheduler(), hd.close_device(handle)))
    wait_first_sample(master, EXTRA)
    return master


def wait_first_sample(master: HandleMaster, name: str, timeout_s: float = 1.0) -> None:
    """Block until the SDK delivered a sample (else DeviceError), so the station can read."""
    t_end = time.monotonic() + timeout_s
    while master._sample is None:
        if time.monotonic() > t_end:
            raise DeviceError(f"--device {name}: no sample from the SDK within {timeout_s:g} s")
        time.sleep(0.001)
