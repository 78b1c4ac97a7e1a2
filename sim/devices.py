"""The simulated hardware as a registered device (`--device sim`, entry point group bht.devices).

The devices are the very ones the lockstep simulation builds (sim.scenario), from the same
config sections and random streams.
"""

from __future__ import annotations

from sim.scenario import ExperimentConfig, master_device, slave_device


def make_device(role: str, cfg: ExperimentConfig):  # type: ignore[no-untyped-def]
    """The simulated master (with the scripted surgeon) or slave (with heart and tissue) of `cfg`
    (its plant profile: ideal or lab)."""
    if role not in ("console", "slave"):
        raise ValueError(f"role must be console or slave, got {role!r}")
    return master_device(cfg) if role == "console" else slave_device(cfg)
