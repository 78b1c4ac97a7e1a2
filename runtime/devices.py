"""Devices chosen by name: the registry behind `bht console --device NAME` and `bht slave --device`.

A device factory is any callable ``factory(role, cfg) -> Device`` (role "console" or "slave", cfg
the run's sim.scenario.ExperimentConfig; common.devices.Device says what the device must do). It is
found by name in the Python entry points of group ``bht.devices`` (this project registers ``sim``;
a driver package registers its own in its pyproject.toml), or given directly as
``module:factory``. docs/devices.md has the protocol and a complete example driver.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from importlib import metadata
from typing import Any

from common.errors import ConfigError

GROUP = "bht.devices"
# Found even when the project runs from a source tree whose entry points are not installed.
BUILTIN = {
    "sim": "sim.devices:make_device",
    "replay": "sim.devices:make_replay",
    "geomagic": "console.drivers.geomagic:make_device",
    "forcedimension": "console.drivers.forcedimension:make_device",
    "spacemouse": "sim.spacemouse:make_device",
    "spacemouse-position": "sim.spacemouse:make_position_device",
    "viewer": "sim.viewer:make_device",
}

Factory = Callable[[str, Any], Any]


def _entry_points() -> dict[str, str]:
    return {ep.name: ep.value for ep in metadata.entry_points(group=GROUP)}


def device_names() -> list[str]:
    """Every registered device name (built-in and installed), sorted."""
    return sorted(set(BUILTIN) | set(_entry_points()))


def resolve(name: str) -> Factory:
    """The factory registered under `name`, or the one `name` spells as ``module:factory``.

    Raises ConfigError in one line: an unknown name lists the valid ones; a ``module:factory`` that
    cannot be imported, or is not callable, says which part failed.
    """
    target = name if ":" in name else {**BUILTIN, **_entry_points()}.get(name)
    if target is None:
        raise ConfigError(
            f"--device: unknown device {name!r}; valid: {', '.join(device_names())}, or "
            "module:factory"
        )
    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise ConfigError(f"--device: {target!r} must be module:factory")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"--device {name}: cannot import {module_name!r}: {exc}") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ConfigError(f"--device {name}: {module_name} has no callable {attr!r}")
    return factory
