"""The simulated hardware as registered devices (entry point group bht.devices): `--device sim`,
and `--device replay`, the simulated master driven by a recorded surgeon input (sim.replay).

The devices are the very ones the lockstep simulation builds (sim.scenario), from the same
config sections and random streams.
"""

from __future__ import annotations

from common.errors import ConfigError
from sim.scenario import ExperimentConfig, master_device, slave_device


def make_device(role: str, cfg: ExperimentConfig):  # type: ignore[no-untyped-def]
    """The simulated master (with the scripted surgeon) or slave (with heart and tissue) of `cfg`
    (its plant profile: ideal or lab)."""
    if role not in ("console", "slave"):
        raise ValueError(f"role must be console or slave, got {role!r}")
    return master_device(cfg) if role == "console" else slave_device(cfg)


def make_replay(role: str, cfg: ExperimentConfig):  # type: ignore[no-untyped-def]
    """The simulated master of `cfg` with its surgeon replayed from ``cfg.surgeon.replay``
    (`bht console --device replay --input FILE` sets it)."""
    if role != "console":
        raise ConfigError("--device replay is a console device (the surgeon's input)")
    if cfg.surgeon.replay is None:
        raise ConfigError("--device replay needs --input FILE (or --set surgeon.replay=FILE)")
    return master_device(cfg)
