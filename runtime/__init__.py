"""The one station loop (`StationLoop`) and what it is handed: transports, clock, telemetry sink.

The same loop runs in the deterministic lockstep simulation (sim.lockstep, over the in-process
transport of runtime.transport) and in the real-time station processes (bht.stations, over the
Zenoh transport of runtime.zenoh_transport, paced by runtime.realtime.Ticker). It imports common
and the libraries, never sim or bht; what differs per role is a `RoleSpec` that console/ and
slave_station/ provide.
"""
