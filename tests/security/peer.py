"""A plain Zenoh session in its own process, for the security tests (never an in-process session:
delivery inside one session skips the router's access control).

    python tests/security/peer.py CONFIG.json5 open
        open the session; print {"opened": true, "zid": ...} or {"opened": false, "error": ...}
    python tests/security/peer.py CONFIG.json5 sub KEY SECONDS
        subscribe to KEY; print {"ready": true} once declared, then after SECONDS one line
        {"received": n, "per_marker": {marker: n}} (marker: x[2] of a MasterSample in µm)
    python tests/security/peer.py CONFIG.json5 watch KEY[,KEY...] SECONDS
        subscribe to each KEY and print one JSON line per sample as it arrives:
        {"t": time.monotonic(), "key": ..., "state": header byte 8 or null}
    python tests/security/peer.py CONFIG.json5 alive KEY SECONDS
        liveliness subscriber (with history) on KEY; after SECONDS print {"tokens": [keys seen]}
    python tests/security/peer.py CONFIG.json5 pub KEY COUNT RATE_HZ KIND [MARKER_UM [TOKEN]]
        put COUNT payloads at RATE_HZ. KIND "master": valid ENGAGED MasterSamples of station id 1
        with x[2] = MARKER_UM µm ("master-to-slave": the same addressed to the slave's run, read
        from its samples or state first); "garbage": the cycle GARBAGE (malformed, implausible and
        replayed samples), addressed to the slave's run (its epoch read from its
        operating_state first, as a console does). TOKEN: declare that liveliness token first.
        Prints {"sent": n, "put_errors": m, "expected": {reason: n}} (reasons the decoder
        should give).

Every exit path closes the session (a process with callback subscribers whose session is never
closed does not exit). The caller bounds the whole process with a timeout.
"""

from __future__ import annotations

import json
import struct
import sys
import threading
import time
from collections import Counter

import numpy as np
import zenoh

from common import wire
from common.messages import MasterSample, OperatingState

STATION_ID = 1  # the console's default wire id, which a forger would copy
EPOCH = 0xF0F0_0000_0000_0001  # this forger's wire epoch


TO = {"epoch": 0}  # the slave run addressed (garbage: read from its operating_state)


def master(seq: int, marker_um: float = 0.0, state=OperatingState.ENGAGED, sid=STATION_ID) -> bytes:
    z = np.zeros(3)
    x = np.array([0.0, 0.0, marker_um * 1e-6])
    m = MasterSample(seq, time.monotonic(), state, x, z, z)
    return wire.encode_master(m, sid, EPOCH, to_epoch=TO["epoch"])


def _patched(seq: int, fmt: str, offset: int, value) -> bytes:
    b = bytearray(master(seq, state=OperatingState.ENABLED))
    struct.pack_into(fmt, b, offset, value)
    return bytes(b)


class Garbage:
    """What an authorised but broken (or hostile) console could put on measured_cp.

    Each entry is (reason the decoder must give, payload). Valid samples in state ENABLED are
    mixed in (the slave accepts them but does not follow: the console is not ENGAGED) so that
    replays of an accepted seq ("duplicate") and of an older one ("out_of_order") can be sent.
    """

    # valid samples first, so that the receiver's link filter holds a timely reference before the
    # replays come: a reference taken from a late-delivered sample would make the next valid ones
    # "clock" until a run of three confirms a new one, and replays interleaved in that run keep it
    # from confirming (common/linkfilter.py), so "duplicate" and "out_of_order" went unseen (twice
    # in fresh clones). 3 s of them at 200 Hz: the slave's loop starts only once its process is up
    # (imports, kernels), about 2 s after this peer's token appears even on a quiet machine (it
    # received 1012 of 1400 puts in its 5 s), and a first burst can arrive late (a fresh clone once
    # got the first 50 ms in one); the valid samples after it confirm a timely reference in three
    WARMUP = 600

    def __init__(self) -> None:
        self.seq = 100
        self.accepted = 0  # last valid seq sent

    def next(self, i: int) -> tuple[str, bytes]:
        self.seq += 3
        if i < self.WARMUP:
            return "accepted", self._valid()
        i -= self.WARMUP
        s = self.seq
        kinds = [
            ("length", lambda: b"\x00" * 7),
            ("length", lambda: master(s) + b"\x00"),
            ("magic", lambda: _patched(s, "<4s", 0, b"EVIL")),
            ("version", lambda: _patched(s, "<B", 4, 99)),
            ("kind", lambda: _patched(s, "<B", 5, 2)),
            ("station", lambda: master(s, sid=66)),
            ("state", lambda: _patched(s, "<B", 8, 200)),
            ("seq", lambda: _patched(s, "<Q", 16, 0)),
            ("time", lambda: _patched(s, "<d", 24, -1.0)),
            ("epoch", lambda: _patched(s, "<Q", 32, 0)),
            ("nonfinite", lambda: _patched(s, "<d", 48, float("nan"))),
            ("nonfinite", lambda: _patched(s, "<d", 80, float("inf"))),
            ("position", lambda: _patched(s, "<d", 48, 3.0)),
            ("velocity", lambda: _patched(s, "<d", 72, 40.0)),
            ("acceleration", lambda: _patched(s, "<d", 96, 1e6)),
            ("accepted", self._valid),
            ("duplicate", lambda: master(self.accepted, state=OperatingState.ENABLED)),
            ("accepted", self._valid),
            ("out_of_order", lambda: master(self.accepted - 1, state=OperatingState.ENABLED)),
        ]
        reason, make = kinds[i % len(kinds)]
        return reason, make()

    def _valid(self) -> bytes:
        self.accepted = self.seq
        return master(self.seq, state=OperatingState.ENABLED)


def main(argv: list[str]) -> int:
    config, action, *rest = argv
    try:
        session = zenoh.open(zenoh.Config.from_file(config))
    except Exception as exc:  # zenoh raises ZError; anything else is reported the same way
        print(json.dumps({"opened": False, "error": str(exc)[:300]}), flush=True)
        return 0
    try:
        if action == "open":
            print(json.dumps({"opened": True, "zid": str(session.zid())}), flush=True)
        elif action == "sub":
            _sub(session, rest[0], float(rest[1]))
        elif action == "watch":
            _watch(session, rest[0], float(rest[1]))
        elif action == "alive":
            _alive(session, rest[0], float(rest[1]))
        elif action == "pub":
            marker = float(rest[4]) if len(rest) > 4 else 0.0
            _pub(session, rest[0], int(rest[1]), float(rest[2]), rest[3], marker, rest[5:])
        else:
            raise SystemExit(f"unknown action {action!r}")
    finally:
        session.close()
    return 0


def _sub(session, key: str, seconds: float) -> None:
    got: list[bytes] = []
    sub = session.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
    print(json.dumps({"ready": True}), flush=True)
    time.sleep(seconds)
    sub.undeclare()
    per = Counter(
        str(round(struct.unpack_from("<d", b, 64)[0] * 1e6))
        if len(b) == wire.MASTER.size
        else "other"
        for b in got
    )
    print(json.dumps({"received": len(got), "per_marker": dict(per)}), flush=True)


def _watch(session, keys: str, seconds: float) -> None:
    lock = threading.Lock()  # callbacks of two subscribers may run at once: one line each

    def cb(s) -> None:
        b = s.payload.to_bytes()
        state = b[8] if len(b) >= 9 else None
        line = json.dumps({"t": time.monotonic(), "key": str(s.key_expr), "state": state})
        with lock:
            print(line, flush=True)

    subs = [session.declare_subscriber(key, cb) for key in keys.split(",")]
    print(json.dumps({"ready": True}), flush=True)
    time.sleep(seconds)
    for sub in subs:
        sub.undeclare()


def _kind(sample) -> str:
    return "PUT" if sample.kind == zenoh.SampleKind.PUT else "DELETE"


def _alive(session, key: str, seconds: float) -> None:
    seen: list[str] = []
    sub = session.liveliness().declare_subscriber(
        key, lambda s: seen.append(f"{_kind(s)}:{s.key_expr}@{time.monotonic():.3f}"), history=True
    )
    print(json.dumps({"ready": True}), flush=True)
    time.sleep(seconds)
    sub.undeclare()
    print(json.dumps({"tokens": seen}), flush=True)


def _pub(session, key, count, rate, kind, marker, token) -> None:
    keep = [session.liveliness().declare_token(t) for t in token]
    pub = session.declare_publisher(key, express=True)
    time.sleep(0.3)  # let the router learn the declarations
    if kind in ("garbage", "master-to-slave"):  # address the slave's run, as a console learns
        got = threading.Event()  # it: its state (or, on the UDP link, its own samples' epoch)

        def on_slave(s) -> None:
            b = s.payload.to_bytes()
            if len(b) in (wire.STATE.size, wire.SLAVE.size):
                TO["epoch"] = wire.epoch_of(b)
                got.set()

        base = key.rsplit("/", 2)[0]  # bht/<session>
        subs = [session.declare_subscriber(f"{base}/slave/{k}", on_slave)
                for k in ("operating_state", "measured_cf")]  # fmt: skip
        if not got.wait(60):
            raise SystemExit("no slave operating_state or sample within 60 s")
        for sub in subs:
            sub.undeclare()
    sent = errors = 0
    expected: Counter = Counter()
    garbage = Garbage()
    t0 = time.monotonic()
    for i in range(count):
        if kind in ("master", "master-to-slave"):
            reason, payload = "accepted", master(i + 1, marker)
        else:
            reason, payload = garbage.next(i)
        try:
            pub.put(payload)
            sent += 1
            expected[reason] += 1
        except zenoh.ZError:
            errors += 1
        delay = t0 + (i + 1) / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    time.sleep(0.2)
    keep.clear()
    print(json.dumps({"sent": sent, "put_errors": errors, "expected": dict(expected)}), flush=True)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
