"""`bht operator` (the pedal and buttons) over a real Zenoh session between processes: the signed
command arrives once a station listens and announces its state; with none listening, or one whose
state does not verify under the key, nothing is sent and the error says so."""

from __future__ import annotations

import hmac
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from bht.keys import read_key_file, write_key_file
from common import auth, wire
from common.linkfilter import OPERATOR_MAX_AGE_S
from common.messages import OperatingState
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


EPOCH = 0x0C0C_0000_0000_0007  # the fake station's wire epoch
SID = 5  # its station id: the command must carry the one of the state message
CLOCK_OFFSET = 100.0  # its clock runs 100 s ahead of this process's monotonic clock [s]


class _Station:
    """A peer listening on `port` as a station's transport does: a subscriber on its operator
    key, and its operating_state every 50 ms, tagged with `sign_key` (a session key file)."""

    def __init__(self, port: int, session: str, role: str, sign_key: Path | None) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
        self.got: list[bytes] = []
        self.z = zenoh.open(conf)
        self.z.declare_subscriber(
            wire.key_operator(session, role), lambda s: self.got.append(s.payload.to_bytes())
        )
        key = None
        if sign_key is not None:
            key = auth.SenderKey(auth.sender_key(read_key_file(sign_key), session, role))
        pub = self.z.declare_publisher(wire.key_state(session, role))
        self.stop = threading.Event()

        def announce() -> None:
            seq = 0
            while not self.stop.wait(0.05):
                seq += 1
                t = time.monotonic() + CLOCK_OFFSET
                pub.put(wire.encode_state(seq, t, OperatingState.ENGAGED, SID, EPOCH, key))

        self.thread = threading.Thread(target=announce, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.z.close()


def test_the_command_reaches_a_listening_station_exactly_once_signed_for_its_run(tmp_path):
    (port,) = free_ports(1)
    key_file = write_key_file(tmp_path / "session.key")
    key = wire.key_operator("op1", "console")
    station = _Station(port, "op1", "console", key_file)
    try:
        r = _operator("console", "clutch", "--session", "op1", "--connect", f"tcp/127.0.0.1:{port}",
                      "--key-file", str(key_file))  # fmt: skip
        end = time.monotonic() + 2.0
        while not station.got and time.monotonic() < end:
            time.sleep(0.01)
        t_station = time.monotonic() + CLOCK_OFFSET
    finally:
        station.close()
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"sent 'clutch' to console on {key}"
    assert len(station.got) == 1
    # the tag verifies under the console's operator key (derived here from the file), not the
    # console's sample key
    raw = auth.sender_key(read_key_file(key_file), "op1", "console-operator")
    body, tag = station.got[0][:-16], station.got[0][-16:]
    assert tag == hmac.digest(raw, body, "sha256")[:16]
    kind, sid, seq, t_send, target, code = struct.unpack_from("<5xBH8xQdxxxxxxxxQB", body)
    assert (kind, sid, seq, target, code) == (4, SID, 1, EPOCH, 2)  # clutch is 2
    # stamped with the station's clock (within the station's freshness bound)
    assert 0.0 <= t_station - t_send <= OPERATOR_MAX_AGE_S


def test_a_station_whose_state_does_not_verify_gets_nothing(tmp_path):
    """The operating_state is tagged under another session key: the command is not sent."""
    (port,) = free_ports(1)
    mine = write_key_file(tmp_path / "mine.key")
    station = _Station(port, "op3", "console", write_key_file(tmp_path / "other.key"))
    try:
        r = _operator("console", "engage", "--session", "op3", "--connect", f"tcp/127.0.0.1:{port}",
                      "--key-file", str(mine), "--wait", "1")  # fmt: skip
    finally:
        station.close()
    assert r.returncode == 2 and station.got == []
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "verifies under the key of --key-file" in lines[0], lines


def test_without_a_key_file_the_command_is_refused_unless_insecure():
    r = _operator("console", "engage", "--connect", "tcp/127.0.0.1:1", timeout=20.0)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no --key-file: refusing to send" in lines[0], lines


def test_with_no_station_listening_nothing_is_sent_and_the_error_names_the_key():
    (port,) = free_ports(1)
    key = wire.key_operator("op2", "slave")
    # the subprocess timeout (30 s) only guards against a hang; the wait itself is --wait, named
    # in the message
    r = _operator("slave", "reset", "--session", "op2", "--connect", f"tcp/127.0.0.1:{port}",
                  "--wait", "0.5", "--insecure")  # fmt: skip
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines()[-1:] == [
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
