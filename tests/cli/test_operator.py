"""`bht operator` (the pedal and buttons) over a real Zenoh session between processes: the word
arrives once a station listens; with none listening nothing is sent and the error says so."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import zenoh

from common import wire
from tests.distributed.conftest import free_ports

PY = sys.executable


def _operator(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "bht.cli", "operator", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def _listening_station(port: int, key: str, got: list[bytes]) -> zenoh.Session:
    """A peer listening on `port` with a subscriber on `key`, as a station's transport has."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
    session = zenoh.open(conf)
    session.declare_subscriber(key, lambda s: got.append(bytes(s.payload.to_bytes())))
    return session


def test_the_command_reaches_a_listening_station_exactly_once():
    (port,) = free_ports(1)
    key = wire.key_operator("op1", "console")
    got: list[bytes] = []
    station = _listening_station(port, key, got)
    try:
        r = _operator("console", "clutch", "--session", "op1", "--connect", f"tcp/127.0.0.1:{port}")
        end = time.monotonic() + 2.0
        while not got and time.monotonic() < end:
            time.sleep(0.01)
    finally:
        station.close()
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"sent 'clutch' to console on {key}"
    assert got == [b"clutch"]


def test_with_no_station_listening_nothing_is_sent_and_the_error_names_the_key():
    (port,) = free_ports(1)
    key = wire.key_operator("op2", "slave")
    # the subprocess timeout (30 s) only guards against a hang; the wait itself is --wait, named
    # in the message
    r = _operator("slave", "reset", "--session", "op2", "--connect", f"tcp/127.0.0.1:{port}",
                  "--wait", "0.5")  # fmt: skip
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [
        f"bht operator: error: no slave station of session 'op2' is listening on {key} after "
        "0.5 s; nothing was sent (is it running, with this --session, and is the endpoint or "
        "config the one it uses?)"
    ]


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "601"])
def test_wait_outside_its_range_is_refused(value):
    r = _operator("console", "engage", "--wait", value, timeout=20.0)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"bht operator: error: --wait must be a number of seconds in (0, 600]; got {float(value)}"
    ]


def test_unknown_command_is_refused_before_any_network():
    r = _operator("slave", "engage", "--connect", "tcp/127.0.0.1:1", timeout=20.0)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1
    assert "unknown operator command 'engage' for slave" in r.stderr
