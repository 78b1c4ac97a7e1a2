"""A complete minimal master driver for beating-heart-teleop: a haptic handle held still in a
fixture, with the duties every driver has (docs/devices.md).

It stands for a real device's driver and has its shape: joint angles from the (here: fixed)
encoders, a velocity estimate from their differences, the force sensor (here: nothing touches
the handle), the hand-presence switch, and torque commands checked against the motors' limit and
watched by a command watchdog. Only the console (master) role is offered.
"""

from __future__ import annotations

import math
import time

import numpy as np

from common.devices import Reading
from common.errors import ConfigError

TAU_MAX_NM = 0.3  # [N m] per joint: the motors' continuous limit (an assumed value)
WATCHDOG_S = 0.05  # no torque command this long after a reading: the output is zeroed


class FixtureMaster:
    """A 3-joint master whose handle is clamped at `q` [rad]: it reads, and it refuses unsafe
    commands, but nothing moves."""

    def __init__(self, q: np.ndarray, clock=time.monotonic) -> None:
        self.q = np.asarray(q, dtype=float)
        self.clock = clock
        self._q_prev, self._t_prev = self.q.copy(), math.nan
        self._t_read = math.nan
        self.tau = np.zeros(3)  # what the amplifiers are commanded [N m]
        self.reads = self.writes = self.clipped = self.watchdog_trips = 0

    def read(self) -> Reading:
        """Joint angles [rad], velocity [rad/s], force on the handle [N, world], presence."""
        t = self.clock()
        if math.isfinite(self._t_read) and t - self._t_read > WATCHDOG_S:
            self.tau[:] = 0.0  # the station stopped commanding: never leave a torque applied
            self.watchdog_trips += 1
        q = self.q.copy()  # a real driver: encoder counts -> radians
        dt = t - self._t_prev
        v = (q - self._q_prev) / dt if math.isfinite(dt) and dt > 0 else np.zeros(3)
        self._q_prev, self._t_prev, self._t_read = q, t, t
        self.reads += 1
        return Reading(t, q, v, np.zeros(3), presence=True)

    def write(self, tau: np.ndarray) -> None:
        """Command joint torques [N m]: non-finite commands are refused, the rest clipped."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (3,) or not np.all(np.isfinite(tau)):
            self.tau[:] = 0.0
            raise ValueError(f"refused torque command {tau!r}: 3 finite values expected")
        self.clipped += int(np.any(np.abs(tau) > TAU_MAX_NM))
        self.tau = np.clip(tau, -TAU_MAX_NM, TAU_MAX_NM)
        self.writes += 1

    def summary(self) -> dict:
        """What the station process adds to its JSON under `device`."""
        return {"reads": self.reads, "writes": self.writes, "clipped": self.clipped,
                "watchdog_trips": self.watchdog_trips}  # fmt: skip


def make_device(role: str, cfg) -> FixtureMaster:
    """The `bht.devices` factory: (role, experiment config) -> device."""
    if role != "console":
        raise ConfigError(f"the example driver is a master (console) device, not a {role} one")
    return FixtureMaster(np.array([0.0, 0.35, 0.5]))
