"""The console as the station loop (runtime.loop) sees it: its codec, telemetry and summary."""

from __future__ import annotations

from typing import Any

from common import wire
from console.station import LAYOUT
from runtime.loop import RoleSpec


def _summary_extras(station: Any, device: Any) -> dict[str, Any]:
    """The scripted surgeon's hold window, when the device has one (the simulated master)."""
    hw = getattr(device, "hold_window", None)
    return {"hold_window": None if hw is None else [float(hw[0]), float(hw[1])]}


CONSOLE = RoleSpec(
    name="console",
    peer="slave",
    layout=LAYOUT,
    encode=wire.encode_master,
    decode=wire.decode_slave,
    peer_kind=wire.Kind.SLAVE,
    station_id=1,
    peer_id=2,
    send_blueprint=True,  # one blueprint per recording: the console's
    summary_extras=_summary_extras,
)
