"""What the two stations tell each other (CRTK-style content; the binary layout is in common.wire).

Console -> slave (`measured_cp`/`measured_cv` of the master): master position, velocity and an
acceleration estimate in the master's task frame relative to its home [m, m/s, m/s^2], and the
console's operating state. Slave -> console (`measured_cf` of the slave): f_env, the force the slave
applies to the tissue [N], the slave tip position and velocity in world coordinates, and the slave's
operating state. Times are the sender's monotonic clock [s]; seq counts messages from 1.
The samples are NamedTuples: immutable, and built every control period at a third of the cost
of a frozen dataclass.
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple

import numpy as np


class OperatingState(IntEnum):
    """CRTK-style operating states (issue: safety)."""

    DISABLED = 0
    ENABLED = 1
    ENGAGED = 2
    PAUSED = 3
    FAULT = 4


class MasterSample(NamedTuple):
    seq: int
    t_send: float  # [s] sender's monotonic clock
    state: OperatingState
    x: np.ndarray  # (3,) master handle position re home [m]
    v: np.ndarray  # (3,) [m/s]
    a: np.ndarray  # (3,) acceleration estimate [m/s^2]
    e_in: float = 0.0  # energy into the link at the master port [J] (common.passivity; 0: off)


class SlaveSample(NamedTuple):
    seq: int
    t_send: float  # [s]
    state: OperatingState
    f_env: np.ndarray  # (3,) force the slave applies to the tissue, world frame [N]
    x: np.ndarray  # (3,) slave tip position, world frame [m]
    v: np.ndarray  # (3,) [m/s]
    e_in: float = 0.0  # energy into the link at the slave port [J] (common.passivity; 0: off)
