"""The slave station as the station loop (runtime.loop) sees it: its codec, telemetry, offsets."""

from __future__ import annotations

from typing import Any

import numpy as np

from common import wire
from runtime.loop import RoleSpec
from slave_station.station import LAYOUT


def _sink_offsets(station: Any) -> dict[str, np.ndarray]:
    """Slave positions are logged in world coordinates: the registration is added back."""
    reg = np.asarray(station.registration)
    return {"x_s": reg, "x_imp_s": reg, "kp_x_m": reg}


SLAVE = RoleSpec(
    name="slave",
    peer="console",
    layout=LAYOUT,
    encode=wire.encode_slave,
    decode=wire.decode_master,
    peer_kind=wire.Kind.MASTER,
    station_id=2,
    peer_id=1,
    sink_offsets=_sink_offsets,
)
