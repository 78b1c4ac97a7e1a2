"""A Cartesian haptic device as the console's master: the part every vendor driver shares.

The console's controllers use the master model of sim/models/master_phantom.xml (PHANToM Premium
1.5-like: yaw q1, shoulder q2, elbow q3 relative to the upper arm; handle at (l1, 0, 0) m at
q = 0, world x toward the operator, z up). A vendor device reports its handle's position (and
perhaps velocity) in its own frame and units and takes a force command at the handle; this module
makes it look like that model ("a virtual Premium 1.5" at the handle):

    p_world = p_home + R_wd (s_len p_dev) + offset      (R_wd: world from device, s_len: unit -> m)
    q       = IK(p_world)                                 (closed form, elbow-down branch)
    v       = J(q)^-1 R_wd (s_len v_dev)                  (joint velocity of the model)
    F_world = J(q)^-T tau,  |F_world| <= force_max_n      (norm clipped, direction kept)
    F_dev   = R_wd^T F_world / s_force                    (N -> the SDK's force unit)

The mapping is exact for the handle's position, velocity and force (what the impedance models
(8)-(9) and the reflected force use); the model's joint-space inertia is not the device's, which
BRAIC's adaptation (Eqs. 22, 24) absorbs as it does the plant's parameter error.

Safety (docs/devices.md, "A driver's safety duties"):
- a non-finite torque command zeroes the force and raises DeviceError;
- the command watchdog: a force command older than ``watchdog_s`` is not applied (zero force);
  where the SDK calls back at its servo rate the callback applies it, else the driver's read;
- the vendor's samples: a reading whose newest sample is older than ``sample_timeout_s`` (the
  servo callback stopped: USB unplugged, amplifier fault, scheduler stopped) zeroes the command
  and raises DeviceError.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from pydantic import Field

from common.config import Frozen
from common.devices import Reading
from common.errors import DeviceError

# The master model's geometry (sim/models/master_phantom.xml; tests/console/test_drivers.py checks
# these against Pinocchio's kinematics of that file).
L1, L2, SHOULDER_Z = 0.215, 0.170, 0.170  # [m] upper arm, forearm, shoulder height
HOME = np.array([L1, 0.0, 0.0])  # (3,) [m] the handle at q = 0


class HandleConfig(Frozen):
    """How a vendor's handle maps onto the master model, and the driver's safety bounds."""

    R_world_device: tuple[tuple[float, float, float], ...] = Field(
        description="rotation from the SDK's frame to the model's world frame (rows) [-]"
    )
    length_unit_m: float = Field(gt=0.0, description="the SDK's length unit in m (mm: 0.001)")
    force_unit_n: float = Field(1.0, gt=0.0, description="the SDK's force unit in N")
    offset_m: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="world position of the SDK's origin relative to HOME [m]"
    )
    force_max_n: float = Field(gt=0.0, le=50.0, description="force command norm limit [N]")
    watchdog_s: float = Field(
        0.01, gt=0.0, le=1.0, description="a force command older than this is not applied [s]"
    )
    sample_timeout_s: float = Field(
        0.02, gt=0.0, le=1.0, description="a reading with no SDK sample this recent raises [s]"
    )
    velocity_cutoff_hz: float = Field(
        100.0, gt=0.0, le=5000.0, description="low-pass of the driver's own velocity estimate"
    )
    presence_button: int | None = Field(
        None, ge=0, le=31, description="button index held as the dead-man switch; None: no switch"
    )


def forward(q: np.ndarray) -> np.ndarray:
    """Handle position (3,) [m, world] of the master model at joint angles q (3,) [rad]."""
    q1, q2, q3 = (float(a) for a in q)
    q3p = q2 + q3  # the parallelogram's absolute angle
    r = L1 * math.cos(q2) + L2 * math.sin(q3p)
    return np.array(
        [math.cos(q1) * r, math.sin(q1) * r, SHOULDER_Z + L1 * math.sin(q2) - L2 * math.cos(q3p)]
    )


def jacobian(q: np.ndarray) -> np.ndarray:
    """d forward / dq (3, 3) [m/rad]."""
    q1, q2, q3 = (float(a) for a in q)
    q3p = q2 + q3
    c1, s1 = math.cos(q1), math.sin(q1)
    r = L1 * math.cos(q2) + L2 * math.sin(q3p)
    dr2, dr3 = -L1 * math.sin(q2) + L2 * math.cos(q3p), L2 * math.cos(q3p)
    dz2, dz3 = L1 * math.cos(q2) + L2 * math.sin(q3p), L2 * math.sin(q3p)
    return np.array([[-s1 * r, c1 * dr2, c1 * dr3], [c1 * r, s1 * dr2, s1 * dr3], [0.0, dz2, dz3]])


def inverse(p: np.ndarray) -> tuple[np.ndarray, bool]:
    """Joint angles (3,) [rad] of the model whose handle is at p (3,) [m, world], on the branch
    of the home pose (elbow below the line shoulder-handle), and whether p was within reach (if
    not, the nearest reachable point along the same ray is used)."""
    x, y, z = (float(a) for a in p)
    q1 = math.atan2(y, x)
    r, h = math.hypot(x, y), z - SHOULDER_Z
    c = (r * r + h * h - L1 * L1 - L2 * L2) / (2.0 * L1 * L2)
    reach = -1.0 <= c <= 1.0
    alpha = -math.acos(min(1.0, max(-1.0, c)))  # link 2 relative to link 1, in (-pi, 0)
    q2 = math.atan2(h, r) - math.atan2(L2 * math.sin(alpha), L1 + L2 * math.cos(alpha))
    return np.array([q1, q2, alpha + math.pi / 2]), reach


class Sample(NamedTuple):
    """The SDK's newest handle state, in the model's world frame and SI units."""

    t: float  # [s] the driver's clock when it was taken
    p: np.ndarray  # (3,) [m]
    v: np.ndarray  # (3,) [m/s]
    buttons: int  # bit mask


class HandleMaster:
    """The Device protocol over a vendor's handle (module docstring). A vendor adaptor calls
    `take_sample` with each SDK sample and applies `force_now()` (in the SDK's frame and units).

    force_source: the handle's force sensor, if the lab has one: a callable giving the force the
    hand applies, (3,) [N] in the SDK's frame. Neither the Touch nor the omega has one; without
    it the reading's force is zero (docs/devices.md says what that means for the console).
    """

    def __init__(
        self,
        cfg: HandleConfig,
        clock: Callable[[], float] = time.monotonic,
        force_source: Callable[[], np.ndarray] | None = None,
    ) -> None:
        self.cfg, self.clock, self.force_source = cfg, clock, force_source
        self.R = np.array(cfg.R_world_device, dtype=float)
        if self.R.shape != (3, 3) or not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-9):
            raise DeviceError(f"R_world_device must be a 3x3 rotation, got {cfg.R_world_device}")
        self._origin = HOME + np.array(cfg.offset_m)
        self.home = self._origin.copy()  # the task-space zero: the SDK's origin (3,) [m, world]
        self._q = np.zeros(3)  # the model's angles at the last reading
        self._sample: Sample | None = None
        self._cmd: tuple[float, np.ndarray] = (-math.inf, np.zeros(3))  # (t, F_dev) [s, SDK]
        self._zero = np.zeros(3)
        self.reads = self.writes = self.clipped = self.watchdog_trips = self.out_of_reach = 0
        self._stale = False

    # ---- the SDK's side -------------------------------------------------------------------
    def take_sample(self, p_dev, v_dev=None, buttons: int = 0) -> None:  # type: ignore[no-untyped-def]
        """One SDK sample: handle position in the SDK's frame and unit, its velocity (None: the
        driver estimates it from the positions, first-order low-pass at velocity_cutoff_hz)."""
        t = self.clock()
        s = self.cfg.length_unit_m
        p = self._origin + self.R @ (s * np.asarray(p_dev, dtype=float))
        last = self._sample
        if v_dev is not None:
            v = self.R @ (s * np.asarray(v_dev, dtype=float))
        elif last is None or t <= last.t:
            v = np.zeros(3) if last is None else last.v
        else:
            dt = t - last.t
            a = 1.0 - math.exp(-2.0 * math.pi * self.cfg.velocity_cutoff_hz * dt)
            v = last.v + a * ((p - last.p) / dt - last.v)
        self._sample = Sample(t, p, v, int(buttons))

    def force_now(self) -> np.ndarray:
        """The force (3,) to command now, SDK frame and unit: zero once the station's last
        command is older than watchdog_s."""
        t_cmd, f = self._cmd
        if self.clock() - t_cmd > self.cfg.watchdog_s:
            if not self._stale and math.isfinite(t_cmd):
                self.watchdog_trips += 1
            self._stale = True
            return self._zero
        self._stale = False
        return f

    # ---- the station's side ----------------------------------------------------------------
    def read(self) -> Reading:
        """The model's joint state, the hand's force [N, world] and the dead-man switch."""
        s = self._sample
        now = self.clock()
        if s is None or now - s.t > self.cfg.sample_timeout_s:
            self._cmd = (-math.inf, self._zero)
            age = "none yet" if s is None else f"the last {1e3 * (now - s.t):.1f} ms ago"
            raise DeviceError(
                f"the device's SDK stopped sending samples ({age}; bound "
                f"{1e3 * self.cfg.sample_timeout_s:g} ms): force command zeroed"
            )
        q, reach = inverse(s.p)
        self.out_of_reach += not reach
        v = np.linalg.solve(jacobian(q), s.v)
        force = np.zeros(3)
        if self.force_source is not None:
            force = self.R @ (self.cfg.force_unit_n * np.asarray(self.force_source(), dtype=float))
        button = self.cfg.presence_button
        presence = None if button is None else bool(s.buttons >> button & 1)
        self.reads += 1
        self._q = q
        return Reading(s.t, q, v, force, presence)

    def write(self, tau: np.ndarray) -> None:
        """Joint torques (3,) [N m] of the model -> the handle force, limited, in the SDK's frame."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (3,) or not np.all(np.isfinite(tau)):
            self._cmd = (-math.inf, self._zero)
            raise DeviceError(f"refused torque command {tau!r}: 3 finite values expected")
        f_world = np.linalg.solve(jacobian(self._q).T, tau)
        norm = float(np.linalg.norm(f_world))
        if norm > self.cfg.force_max_n:
            f_world *= self.cfg.force_max_n / norm
            self.clipped += 1
        self._cmd = (self.clock(), self.R.T @ f_world / self.cfg.force_unit_n)
        self.writes += 1

    def summary(self) -> dict:
        """Counts for the station's JSON (under `device`)."""
        return {
            "reads": self.reads,
            "writes": self.writes,
            "force_clipped": self.clipped,
            "watchdog_trips": self.watchdog_trips,
            "out_of_reach": self.out_of_reach,
            "force_sensor": self.force_source is not None,
        }
