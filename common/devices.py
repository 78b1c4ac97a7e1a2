"""The interfaces a device driver implements, simulated (sim/) or real.

A station reads its device once per control period, computes torques and writes them back. A
simulated device also advances its physics in `write`, so the same station code runs against MuJoCo
in lockstep and against hardware in real time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Reading:
    """One sample of a robot: joint state and the measured interaction force on the task axes.

    For the master, force is f_sur (the force the surgeon applies to the handle, world frame);
    for the slave, force is f_env (the force the tool applies to the tissue, world frame).
    """

    t: float  # [s] device time
    q: np.ndarray  # (n,) [rad]
    v: np.ndarray  # (n,) [rad/s]
    force: np.ndarray  # (k,) [N]
    # Master only: the hand-presence (dead-man) sensor, True while the operator holds the handle;
    # None for a device without one. The console stops following when it reads False.
    presence: bool | None = None


class Device(Protocol):
    def read(self) -> Reading: ...

    def write(self, tau: np.ndarray) -> None:
        """Command joint torques (n,) [N m] for the next control period."""
        ...
