"""The attacks of issue 27 against live stations, one process each, on the stations' peer session
on loopback (it connects to both ports, as a process of the same host can).

    python tests/security/attacker.py record CONSOLE_PORT SLAVE_PORT SESSION SECONDS FILE
        record every console sample and operating_state (raw bytes, receive times) for SECONDS
        into FILE (JSON lines), as an eavesdropper of an earlier run would
    python tests/security/attacker.py replay CONSOLE_PORT SLAVE_PORT SESSION SECONDS FILE
        declare the console's liveliness token (peer mode lets anyone), then put the recording
        again at its own pace, looping, for SECONDS: no key needed, every tag valid
    python tests/security/attacker.py flood CONSOLE_PORT SLAVE_PORT SESSION SECONDS KIND
        once the slave is ENGAGED, put as fast as one process can for SECONDS:
        KIND "junk": one constant 144-byte master sample with a zero tag, addressed to the
        slave's run (copied from the console's stream, so each costs the slave an HMAC);
        "copies": this run's authentic console samples of the last 0.2 s, re-put in a loop;
        "operator": a constant 72-byte clutch with a zero tag on console/operator, addressed to
        the console's run; "big": 60 KB payloads on console/operator at 1 kHz
    python tests/security/attacker.py burst CONSOLE_PORT SLAVE_PORT SESSION KEY_FILE N REPEAT
        a key holder: once the slave is ENGAGED, REPEAT times 0.5 s apart, N tagged master
        samples with the console's epoch and a seq 10^6 past its stream, put back to back
    python tests/security/attacker.py engaged CONSOLE_PORT SLAVE_PORT SESSION
        return once the slave announces ENGAGED (a test's clock for its next step)
    python tests/security/attacker.py presses CONSOLE_PORT SLAVE_PORT SESSION OP_KEY_FILE N
        the surgeon's pedal: N signed commands (clutch, engage, ...) to the console, each a new
        sender epoch as `bht operator` sends it, 150 ms apart, each waiting (1 s at most) for the
        console's signed acknowledgement

A port given as "-" is left out (a slave alone). Each prints one JSON line of what it did ({"sent": n, "rate_hz": r, ...}); the caller bounds the
process with a timeout. Every exit path closes the session.
"""

from __future__ import annotations

import json
import secrets
import sys
import threading
import time
from collections import deque

import zenoh

from bht.keys import read_key_file, read_operator_keys
from common import auth, wire
from common.messages import OperatingState


def _session(ports: tuple[str, str]) -> zenoh.Session:
    conf = {
        "mode": "peer",
        "connect": {"endpoints": [f"tcp/127.0.0.1:{p}" for p in ports if p != "-"]},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"unicast": {"lowlatency": True, "qos": {"enabled": False}}},
    }
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


class Watch:
    """What an eavesdropper sees: the console's samples and states, the slave's state."""

    def __init__(self, z: zenoh.Session, session: str) -> None:
        self.recent: deque[bytes] = deque(maxlen=200)
        self.slave_state = -1
        self.console_state: tuple[bytes, float] | None = None
        self.console_epoch = self.slave_epoch = self.seq = 0
        self.lock = threading.Lock()
        self.acks: dict[int, wire.StateMessage] = {}
        self.verifier: auth.Verifier | None = None
        self.subs = [
            z.declare_subscriber(wire.key_master(session), self._cp),
            z.declare_subscriber(wire.key_state(session, "slave"), self._slave),
            z.declare_subscriber(wire.key_state(session, "console"), self._console),
        ]

    def _cp(self, s) -> None:
        b = s.payload.to_bytes()
        if len(b) == wire.MASTER.size:
            self.recent.append(b)
            self.console_epoch, self.seq = wire.epoch_of(b), max(self.seq, wire.seq_of(b))
            self.slave_epoch = wire.to_epoch_of(b) or self.slave_epoch

    def _slave(self, s) -> None:
        b = s.payload.to_bytes()
        if len(b) == wire.STATE.size:
            self.slave_state = b[8]

    def _console(self, s) -> None:
        b = s.payload.to_bytes()
        if len(b) != wire.STATE.size:
            return
        self.console_state = (b, time.monotonic())
        if self.verifier is not None:
            try:
                m = wire.decode_state(b, "console", verifier=self.verifier)
            except wire.WireError:
                return
            self.acks[m.ack_epoch] = m

    def wait_engaged(self, timeout_s: float = 90.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.slave_state == OperatingState.ENGAGED and self.slave_epoch:
                return True
            time.sleep(0.01)
        return False


def record(z, session: str, seconds: float, path: str) -> dict:
    lines: list[str] = []
    t0 = time.monotonic()

    def cb(s) -> None:
        lines.append(
            json.dumps([time.monotonic() - t0, str(s.key_expr), s.payload.to_bytes().hex()])
        )

    subs = [z.declare_subscriber(k, cb) for k in (wire.key_master(session),
                                                   wire.key_state(session, "console"))]  # fmt: skip
    time.sleep(seconds)
    for sub in subs:
        sub.undeclare()
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return {"recorded": len(lines)}


def replay(z, session: str, seconds: float, path: str) -> dict:
    with open(path) as f:
        rec = [json.loads(ln) for ln in f if ln.strip()]
    token = z.liveliness().declare_token(wire.key_alive(session, "console"))
    pubs = {k: z.declare_publisher(k, express=True) for k in {r[1] for r in rec}}
    sent, t0 = 0, time.monotonic()
    span = rec[-1][0] + 0.001
    while time.monotonic() - t0 < seconds:
        loop_t0 = time.monotonic()
        for t, key, hexed in rec:
            delay = loop_t0 + t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if time.monotonic() - t0 >= seconds:
                break
            pubs[key].put(bytes.fromhex(hexed))
            sent += 1
        while time.monotonic() < loop_t0 + span:
            time.sleep(0.001)
    token.undeclare()
    return {"sent": sent, "recorded": len(rec)}


def flood(z, session: str, seconds: float, kind: str) -> dict:
    w = Watch(z, session)
    if not w.wait_engaged():
        return {"engaged_seen": False}
    time.sleep(1.0)
    key = wire.key_operator(session, "console") if kind in ("operator", "big") else None
    pub = z.declare_publisher(
        key or wire.key_master(session),
        express=True,
        congestion_control=zenoh.CongestionControl.DROP,
        reliability=zenoh.Reliability.BEST_EFFORT,
    )  # fmt: skip (never held back by the receiver: the highest rate this process reaches)
    if kind == "junk":
        body = bytearray(w.recent[-1])
        body[16:24] = (w.seq + 10**6).to_bytes(8, "little")  # ahead: only the tag can refuse it
        body[48:56] = bytes(8)  # a forged x: the tag (zeros below) cannot match it
        payloads = [bytes(body[: -auth.TAG_SIZE]) + bytes(auth.TAG_SIZE)]
    elif kind == "copies":
        payloads = list(w.recent)
    elif kind == "operator":
        b, _ = w.console_state or (b"", 0.0)
        target = wire.epoch_of(b) if b else 1
        payloads = [wire.encode_operator("clutch", "console", 1, 1.0, 1, 0x0F0F, target)]
    else:
        payloads = [b"\x00" * 60_000]
    sent, t0 = 0, time.monotonic()
    end = t0 + seconds
    n = len(payloads)
    while time.monotonic() < end:
        for _ in range(100):
            pub.put(payloads[sent % n])
            sent += 1
        if kind == "big":
            time.sleep(max(0.0, t0 + sent / 1000.0 - time.monotonic()))
    wall = time.monotonic() - t0
    return {"engaged_seen": True, "sent": sent, "rate_hz": sent / wall, "kind": kind}


def burst(z, session: str, key_file: str, n: int, repeat: int) -> dict:
    key = auth.SenderKey(auth.sender_key(read_key_file(key_file), session, "console"))
    w = Watch(z, session)
    if not w.wait_engaged():
        return {"engaged_seen": False}
    time.sleep(1.0)
    pub = z.declare_publisher(wire.key_master(session), express=True)
    sent = 0
    for r in range(repeat):
        last = wire.decode_master(w.recent[-1])
        start = w.seq + 10**6 * (r + 1)
        bufs = [
            wire.encode_master(
                last._replace(seq=start + k, t_send=last.t_send + 1e-4 * k, x=last.x + 0.05),
                1,
                w.console_epoch,
                key,
                w.slave_epoch,
            )  # fmt: skip
            for k in range(n)
        ]
        for b in bufs:
            pub.put(b)
            sent += 1
        time.sleep(0.5)
    return {"engaged_seen": True, "sent": sent}


def presses(z, session: str, op_key_file: str, n: int) -> dict:
    keys = read_operator_keys(op_key_file)
    op_key = auth.SenderKey(auth.operator_key(keys.root, session, "console-operator"))
    w = Watch(z, session)
    w.verifier = auth.Verifier(keys.public["console"], session, "console")
    if not w.wait_engaged():
        return {"engaged_seen": False}
    time.sleep(1.5)  # a flood started beside it begins 1 s after the slave engaged
    pub = z.declare_publisher(
        wire.key_operator(session, "console"), express=True,
        congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE,
        priority=zenoh.Priority.INTERACTIVE_HIGH,
    )  # fmt: skip
    acked, words = 0, []
    for k in range(n):
        word = ("clutch", "engage")[k % 2]
        b, t_local = w.console_state  # type: ignore[misc]
        msg = wire.decode_state(b, "console")
        epoch = secrets.randbits(64) or 1
        t_station = msg.t_send + (time.monotonic() - t_local)
        pub.put(wire.encode_operator(word, "console", 1, t_station, 1, epoch, msg.epoch, op_key))
        words.append(word)
        end = time.monotonic() + 1.0
        while time.monotonic() < end and epoch not in w.acks:
            time.sleep(0.005)
        acked += epoch in w.acks
        time.sleep(0.15)
    return {"engaged_seen": True, "sent": n, "acked": acked, "words": words}


def main(argv: list[str]) -> int:
    action, pc, ps, session, *rest = argv
    z = _session((pc, ps))
    try:
        if action == "record":
            out = record(z, session, float(rest[0]), rest[1])
        elif action == "replay":
            out = replay(z, session, float(rest[0]), rest[1])
        elif action == "flood":
            out = flood(z, session, float(rest[0]), rest[1])
        elif action == "burst":
            out = burst(z, session, rest[0], int(rest[1]), int(rest[2]))
        elif action == "engaged":
            out = {"engaged_seen": Watch(z, session).wait_engaged()}
        elif action == "presses":
            out = presses(z, session, rest[0], int(rest[1]))
        else:
            raise SystemExit(f"unknown action {action!r}")
        print(json.dumps(out), flush=True)
    finally:
        z.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
