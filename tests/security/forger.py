"""A third party that forges master samples against live stations, written from docs/protocol.md
alone: `struct`, `hmac` and `zenoh`, nothing imported from this project.

    python tests/security/forger.py SESSION CONSOLE_PORT SLAVE_PORT REPEAT WAIT_S [KEY_FILE]
    python tests/security/forger.py SESSION PUT.json5 WATCH.json5 REPEAT WAIT_S [KEY_FILE]

Joins the stations' peer session on loopback (the documented transport settings), or, given two
Zenoh config files, the secure deployment: it puts through a session with the first config (the
console's certificate: the router's access control lets it put on the console's keys) and
watches through one with the second (the viewer's certificate, which may read them). It watches
`slave/operating_state` until the slave announces ENGAGED, waits a second, then puts on
`console/measured_cp`, REPEAT times each, 20 ms apart and each right after a real console sample
arrived (so it sits alone between two real samples and is the newest when the slave next ticks), well-formed ENGAGED master samples of the console's station id and
of the console's own epoch, addressed to the slave's run (both copied from its stream), carrying a
forged position of 5 cm:

    seq_jump   seq = 2^63, t_send = now                  (once took over the sequence filter)
    clock      seq = last real seq + 5, t_send = 1e9 s   (once poisoned the staleness minimum)
    seq_jump   seq = 2^64 - 1, t_send = 1.0 s            (the secure-mode glitch of issue 13)
    version    a schema-1 sample (32-byte header without the epoch, 104 bytes), seq = last + 5
    mac        seq = last + 5, t_send = now, an all-zero tag (a forger without the key), and
               the same tagged with a valid key of another identity: the slave's, and the
               console's of another session (both derived from KEY_FILE if given)
    replay     a real console sample seen about 0.2 s before, byte for byte (this run: the
               slave refuses it on receipt as out_of_order)

With KEY_FILE (the session key) the first three carry a valid tag under the console's key (a
glitching console, or one whose key was stolen); without it they carry a zero tag. Then, without
the key, a stream: 10 * REPEAT consecutive ENGAGED samples at 1 kHz from seq 2^62 with the
console's epoch and a tag of zeros (counted as "stream" in the output; the slave's reason: mac).
Then operator commands on `console/operator`, REPEAT times each: a kind-4 `clutch` for the
console's current run (its epoch copied from `console/operating_state`) with a tag of zeros
("op_mac"), and the ASCII word `clutch` of the old form ("op_version"). Either, if taken, would
pause the console and so the slave.

Prints one JSON line {"engaged_seen": bool, "sent": {reason: n}, "last_real_seq": n}.
"""

from __future__ import annotations

import hmac
import json
import struct
import sys
import threading
import time
from collections import Counter, deque

import zenoh

# magic, version, kind, station id, state, reserved, seq, t_send, epoch, to_epoch
HEADER = "<4sBBHB7xQdQQ"
MASTER = HEADER + "10d"  # + x(3) v(3) a(3) E_in, then the 16-byte tag (schema 4)
TAG = 16
ENGAGED, CONSOLE_ID, KIND_MASTER, VERSION = 2, 1, 1, 4
OPERATOR = HEADER + "B7x"  # + command code (1 engage, 2 clutch, 3 reset), then the tag
STATE_SIZE = 152  # kind 3: header, acknowledgement, signature, tag
KIND_OPERATOR, CLUTCH = 4, 2
FORGED_X = (0.05, 0.05, 0.0)  # [m]


def schema_1(seq: int) -> bytes:
    fields = (b"BHTW", 1, KIND_MASTER, CONSOLE_ID, ENGAGED, seq, time.monotonic())
    return struct.pack("<4sBBHB7xQd9d", *fields, *FORGED_X, *(0.0,) * 6)


def sender_key(key_file: str, session: str, role: str) -> bytes:
    """HKDF-SHA-256 of the session key, zero salt, info "bht wire v2|<session>|<role>"."""
    ikm = bytes.fromhex(open(key_file).read().strip())
    prk = hmac.digest(bytes(32), ikm, "sha256")
    return hmac.digest(prk, f"bht wire v2|{session}|{role}".encode() + b"\x01", "sha256")


TO = {"epoch": 0}  # the slave's run, copied from the console's samples


def forged(seq: int, t_send: float, epoch: int, key: bytes | None) -> bytes:
    zeros = (0.0,) * 7  # v, a, E_in
    body = struct.pack(
        MASTER, b"BHTW", VERSION, KIND_MASTER, CONSOLE_ID, ENGAGED, seq, t_send, epoch,
        TO["epoch"], *FORGED_X, *zeros,
    )  # fmt: skip
    return body + (hmac.digest(key, body, "sha256")[:TAG] if key else bytes(TAG))


def forged_command(t_send: float, target_epoch: int) -> bytes:
    """A kind-4 clutch for the console's run `target_epoch` (the header's to_epoch), without the
    key (a zero tag)."""
    fields = (b"BHTW", VERSION, KIND_OPERATOR, CONSOLE_ID, 0, 1, t_send, 0x0F0F, target_epoch)
    return struct.pack(OPERATOR, *fields, CLUTCH) + bytes(TAG)


def sessions(first: str, second: str) -> tuple:
    """(put session, watch session): one peer session on loopback to both ports, or two
    sessions from config files."""
    if first.endswith(".json5"):
        put = zenoh.open(zenoh.Config.from_file(first))
        return put, zenoh.open(zenoh.Config.from_file(second))
    conf = {
        "mode": "peer",
        "connect": {"endpoints": [f"tcp/127.0.0.1:{p}" for p in (first, second)]},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"unicast": {"lowlatency": True, "qos": {"enabled": False}}},
    }
    z = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
    return z, z


def main(session: str, first: str, second: str, repeat: int, wait_s: float, key_file=None) -> int:
    key = sender_key(key_file, session, "console") if key_file else None
    # valid keys of other identities: the slave's (another sender), another session's console
    other_role = sender_key(key_file, session, "slave") if key_file else bytes(range(32))
    other_room = sender_key(key_file, session + "x", "console") if key_file else bytes(32)
    recent: deque[bytes] = deque(maxlen=200)  # the last real samples, for the replay
    seen = {"slave_state": None, "seq": 0, "epoch": 1, "console_epoch": 0, "console_t": 0.0}
    real = threading.Event()  # set on every real console sample

    def on_state(sample) -> None:
        b = sample.payload.to_bytes()
        if len(b) == STATE_SIZE:
            seen["slave_state"] = b[8]

    def on_console_state(sample) -> None:
        b = sample.payload.to_bytes()
        if len(b) == STATE_SIZE:
            h = struct.unpack_from(HEADER, b)
            seen["console_epoch"], seen["console_t"] = h[7], h[6] - time.monotonic()

    def on_master(sample) -> None:
        b = sample.payload.to_bytes()
        if len(b) == struct.calcsize(MASTER) + TAG and struct.unpack_from("<3d", b, 48) != FORGED_X:
            h = struct.unpack_from(HEADER, b)  # a real sample
            seen["seq"], seen["epoch"], TO["epoch"] = max(seen["seq"], h[5]), h[7], h[8]
            recent.append(b)
            real.set()

    put_z, watch_z = sessions(first, second)
    sent: Counter = Counter()
    try:
        subs = [
            watch_z.declare_subscriber(f"bht/{session}/slave/operating_state", on_state),
            watch_z.declare_subscriber(f"bht/{session}/console/measured_cp", on_master),
            watch_z.declare_subscriber(f"bht/{session}/console/operating_state", on_console_state),
        ]
        pub = put_z.declare_publisher(f"bht/{session}/console/measured_cp", express=True)
        op_pub = put_z.declare_publisher(f"bht/{session}/console/operator", express=True)
        end = time.monotonic() + wait_s
        while seen["slave_state"] != ENGAGED and time.monotonic() < end:
            time.sleep(0.01)
        engaged = seen["slave_state"] == ENGAGED
        if engaged:
            time.sleep(1.0)
            for _ in range(repeat):
                for reason, make in (
                    ("seq_jump", lambda: forged(2**63, time.monotonic(), seen["epoch"], key)),
                    ("clock", lambda: forged(seen["seq"] + 5, 1e9, seen["epoch"], key)),
                    ("seq_jump", lambda: forged(2**64 - 1, 1.0, seen["epoch"], key)),
                    ("version", lambda: schema_1(seen["seq"] + 5)),
                    ("mac", lambda: forged(seen["seq"] + 5, time.monotonic(), seen["epoch"], None)),
                    ("mac", lambda: forged(seen["seq"] + 5, time.monotonic(), seen["epoch"],
                                           other_role)),
                    ("mac", lambda: forged(seen["seq"] + 5, time.monotonic(), seen["epoch"],
                                           other_room)),
                    ("replay", lambda: recent[0]),  # a real sample of ~0.2 s ago, as it was
                ):  # fmt: skip
                    time.sleep(0.02)
                    real.clear()
                    real.wait(0.1)
                    pub.put(make())
                    sent[reason] += 1
            for k in range(10 * repeat):  # a consistent stream, as the forger sent
                pub.put(forged(2**62 + k, time.monotonic(), seen["epoch"], None))
                sent["stream"] += 1
                time.sleep(0.001)
            for _ in range(repeat):  # the pedal: a forged clutch would pause the pair
                t_console = time.monotonic() + seen["console_t"]  # the console's clock, roughly
                op_pub.put(forged_command(t_console, seen["console_epoch"] or 1))
                sent["op_mac"] += 1
                op_pub.put(b"clutch")
                sent["op_version"] += 1
                time.sleep(0.02)
        for s in subs:
            s.undeclare()
        out = {"engaged_seen": engaged, "sent": dict(sent), "last_real_seq": seen["seq"]}
        print(json.dumps(out), flush=True)
    finally:
        put_z.close()
        if watch_z is not put_z:
            watch_z.close()
    return 0


if __name__ == "__main__":
    a = sys.argv[1:]
    sys.exit(main(a[0], a[1], a[2], int(a[3]), float(a[4]), *a[5:6]))
