"""The simulated hardware as a registered device (`--device sim`, entry point group bht.devices).

The devices are the very ones the lockstep simulation builds (sim.scenario), from the same
config sections and random streams.
"""

from __future__ import annotations

from sim.scenario import ExperimentConfig, build_console, build_slave


def make_device(role: str, cfg: ExperimentConfig):  # type: ignore[no-untyped-def]
    """The MuJoCo master (with the scripted surgeon) or slave (with heart and tissue) of `cfg`."""
    if role not in ("console", "slave"):
        raise ValueError(f"role must be console or slave, got {role!r}")
    return (build_console if role == "console" else build_slave)(cfg)[1]
