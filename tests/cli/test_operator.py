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

from bht.keys import read_key_file, write_key_file, write_operator_key_file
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
OLD_EPOCH = 0x0C0C_0000_0000_0003  # an earlier run's, whose recorded states are replayed
SID = 5  # its station id: the command must carry the one of the state message
CLOCK_OFFSET = 100.0  # its clock runs 100 s ahead of this process's monotonic clock [s]


class _Station:
    """A peer listening on `port` as a station's transport does: a subscriber on its operator
    key, and its operating_state every 50 ms, signed and tagged with keys from `sign_key` (a
    session key file). With `ack`, a command addressed to EPOCH with a valid tag is echoed in the
    next states (result `result`); `replayed`: the states of an earlier run (OLD_EPOCH), recorded
    and put again beside it, acknowledging nothing new."""

    def __init__(self, port: int, session: str, role: str, sign_key: Path | None, ack=True,
                 result=wire.ACK_APPLIED, replayed=False, live=True) -> None:  # fmt: skip
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
        self.got: list[bytes] = []
        self.acked = (0, 0, "", 0)
        key = signer = op_key = None
        if sign_key is not None:
            sk = read_key_file(sign_key)
            key = auth.SenderKey(auth.sender_key(sk, session, role))
            signer = auth.Signer(auth.signing_seed(sk, role), session, role)
            op_key = auth.SenderKey(auth.sender_key(sk, session, wire.operator_role(role)))

        def on_command(sample) -> None:
            buf = sample.payload.to_bytes()
            self.got.append(buf)
            try:
                cmd = wire.decode_operator(buf, role, SID, op_key)
            except wire.WireError:
                return
            if ack and cmd.target_epoch == EPOCH:
                self.acked = (cmd.epoch, cmd.seq, cmd.command, result)

        self.z = zenoh.open(conf)
        self.z.declare_subscriber(wire.key_operator(session, role), on_command)
        pub = self.z.declare_publisher(wire.key_state(session, role))
        self.stop = threading.Event()
        # an earlier run's states as recorded then (signed, with that run's acknowledgement)
        old = [wire.encode_state(k, 50.0 + k, OperatingState.ENGAGED, SID, OLD_EPOCH, key,
                                 ack=(0x77, 1, "clutch", wire.ACK_APPLIED), signer=signer)
               for k in range(1, 200)]  # fmt: skip

        def announce() -> None:
            seq = 0
            while not self.stop.wait(0.05):
                seq += 1
                t = time.monotonic() + CLOCK_OFFSET
                if live:
                    pub.put(wire.encode_state(seq, t, OperatingState.ENGAGED, SID, EPOCH, key,
                                              ack=self.acked, signer=signer))  # fmt: skip
                if replayed:
                    pub.put(old[seq % len(old)])

        self.thread = threading.Thread(target=announce, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.z.close()


def _send(
    port: int, session: str, key_file: Path, word="clutch", wait="5"
) -> subprocess.CompletedProcess:
    return _operator("console", word, "--session", session, "--connect", f"tcp/127.0.0.1:{port}",
                     "--key-file", str(key_file), "--wait", wait)  # fmt: skip


def _commands(got: list[bytes]) -> list[tuple]:
    """(seq, target epoch, code) of each command the station received."""
    return [struct.unpack_from("<16xQ8x8xQB", b) for b in got]


def test_the_command_reaches_a_listening_station_exactly_once_signed_for_its_run(tmp_path):
    (port,) = free_ports(1)
    key_file = write_key_file(tmp_path / "session.key")
    station = _Station(port, "op1", "console", key_file)
    try:
        r = _send(port, "op1", key_file)
        t_station = time.monotonic() + CLOCK_OFFSET
    finally:
        station.close()
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == (
        f"console applied 'clutch' (station run {EPOCH:#018x}, now ENGAGED)"
    )
    assert len(station.got) == 1
    # the tag verifies under the console's operator key (derived here from the file), not the
    # console's sample key
    raw = auth.sender_key(read_key_file(key_file), "op1", "console-operator")
    body, tag = station.got[0][:-16], station.got[0][-16:]
    assert tag == hmac.digest(raw, body, "sha256")[:16]
    kind, sid, seq, t_send, target, code = struct.unpack_from("<5xBH8xQdxxxxxxxxQB", body)
    assert (kind, sid, seq, target, code) == (4, SID, 1, EPOCH, 2)  # clutch is 2
    # stamped with the station's clock (within the station's freshness bound)
    assert 0.0 <= t_station - t_send <= OPERATOR_MAX_AGE_S + 2.0  # (+ the ack's wait)


def test_the_operator_key_file_of_bht_certs_does_the_same_without_the_session_key(tmp_path):
    (port,) = free_ports(1)
    key_file = write_key_file(tmp_path / "session.key")
    op_file = write_operator_key_file(tmp_path / "operator.key", read_key_file(key_file))
    station = _Station(port, "op4", "console", key_file)
    try:
        r = _send(port, "op4", op_file, word="engage")
    finally:
        station.close()
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().startswith("console applied 'engage'")


def test_no_acknowledgement_exits_non_zero_with_the_reason(tmp_path):
    """A station that announces its state but never takes the command (it stopped between, or
    hangs): nothing acknowledges it within --wait, exit 2 naming the run it was sent to."""
    (port,) = free_ports(1)
    key_file = write_key_file(tmp_path / "session.key")
    station = _Station(port, "op5", "console", key_file, ack=False)
    try:
        r = _send(port, "op5", key_file, wait="2")
    finally:
        station.close()
    assert r.returncode == 2 and r.stdout == "" and len(station.got) == 1
    line = r.stderr.strip().splitlines()[-1]
    assert "no acknowledgement of 'clutch' from the console station within 2 s" in line
    assert f"{EPOCH:#018x}" in line


def test_against_a_replayed_old_state_only_it_exits_non_zero(tmp_path):
    """Only an earlier run's states, replayed (no station runs): the command is addressed to that
    run, nothing applies it, exit 2; the old acknowledgement in those states is not taken."""
    (port,) = free_ports(1)
    key_file = write_key_file(tmp_path / "session.key")
    station = _Station(port, "op6", "console", key_file, replayed=True, live=False)
    try:
        r = _send(port, "op6", key_file, wait="2")
    finally:
        station.close()
    assert r.returncode == 2, r.stdout
    assert f"{OLD_EPOCH:#018x}" in r.stderr and "no acknowledgement" in r.stderr
    assert [c[1] for c in _commands(station.got)] == [OLD_EPOCH]


def test_beside_a_replayed_old_state_the_live_station_gets_and_acknowledges_its_command(tmp_path):
    """The live station's states and an earlier run's replayed beside them: one command goes to
    each run (seq 1 and 2 of this sender), only the live one applies its own, exit 0."""
    (port,) = free_ports(1)
    key_file = write_key_file(tmp_path / "session.key")
    station = _Station(port, "op7", "console", key_file, replayed=True)
    try:
        r = _send(port, "op7", key_file)
    finally:
        station.close()
    assert r.returncode == 0, r.stderr
    assert f"station run {EPOCH:#018x}" in r.stdout
    assert sorted(c[1] for c in _commands(station.got)) == sorted([EPOCH, OLD_EPOCH])


def test_a_refused_command_exits_1_with_the_reason(tmp_path):
    (port,) = free_ports(1)
    key_file = write_key_file(tmp_path / "session.key")
    station = _Station(port, "op8", "console", key_file, result=wire.ACK_REFUSED)
    try:
        r = _send(port, "op8", key_file, word="engage")
    finally:
        station.close()
    assert r.returncode == 1 and r.stdout == ""
    assert "console refused 'engage'" in r.stderr and "no hand on the handle" in r.stderr


def test_a_station_whose_state_does_not_verify_gets_nothing(tmp_path):
    """The operating_state is signed under another session key: the command is not sent."""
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
    assert len(lines) == 1 and "verifies under the public key of --key-file" in lines[0], lines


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
