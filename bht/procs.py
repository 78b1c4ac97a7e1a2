"""Helpers for the commands and benchmarks that start processes: free ports, the `rerun` CLI."""

from __future__ import annotations

import shutil
import socket
import sys
from pathlib import Path

from common.errors import BhtError


def rerun_exe() -> str:
    """The `rerun` CLI of this environment (next to the Python executable), else on PATH."""
    local = Path(sys.executable).parent / "rerun"
    if local.exists():
        return str(local)
    found = shutil.which("rerun")
    if not found:
        raise BhtError("the `rerun` command was not found (install rerun-sdk)")
    return found


def free_ports(n: int) -> list[int]:
    """n distinct free TCP ports on 127.0.0.1 (bound briefly, then released)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()
