"""Reading and writing config files (TOML) and applying dotted overrides; the only place files are read."""

from __future__ import annotations

import argparse
import math
import tomllib
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from common.config import Bilateral, describe_validation_error
from common.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


def add_override_argument(p: argparse.ArgumentParser) -> None:
    """`--set dotted.key=value` (repeatable) into args.overrides, as every command takes it."""
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. --set heart.rate_bpm=90 (repeatable)",
    )


def check_duration(seconds: float, option: str = "--duration") -> float:
    """A run length given on the command line: finite and > 0 s."""
    if not (seconds > 0 and math.isfinite(seconds)):
        raise ConfigError(f"{option} must be a finite number of seconds > 0, got {seconds}")
    return seconds


def read_toml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {str(p)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(p)!r} is not valid TOML: {exc}") from None


def validate(model: type[M], data: dict[str, Any], source: str = "config") -> M:
    """model(**data) with a one-line ConfigError naming the key on failure."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{source}: {describe_validation_error(exc)}") from None


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ConfigError(f"cannot write non-finite value {v} to TOML")
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        if len(v) == 1:
            return _fmt(v[0])
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    raise ConfigError(f"cannot write {type(v).__name__} to TOML")


def to_toml(data: dict[str, Any], header: str = "") -> str:
    """A small TOML writer for nested dicts of scalars and lists (what our configs hold)."""
    lines: list[str] = [f"# {h}" for h in header.splitlines()] if header else []

    def emit(table: dict[str, Any], prefix: str) -> None:
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in table.items() if isinstance(v, dict)}
        if scalars and prefix:
            lines.append(f"\n[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {_fmt(v)}")
        for k, v in subs.items():
            emit(v, f"{prefix}.{k}" if prefix else k)

    emit(data, "")
    return "\n".join(lines).lstrip("\n") + "\n"


def bilateral_to_toml(cfg: Bilateral, header: str = "") -> str:
    """The impedance part of a config: master/slave impedances, scaling and heart band."""
    d = cfg.model_dump(
        include={
            "master": {"impedance"},
            "slave": {"impedance"},
            "scaling": True,
            "heart_band": True,
        }
    )
    return to_toml(d, header)
