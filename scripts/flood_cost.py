"""What a flood costs a station's receive thread per payload (issue 27), side by side in one run.

    python scripts/flood_cost.py [--messages N] [--repeats R]

A station's receive callback (runtime.transport.Mailbox.callback / CommandQueue.callback) runs the
admission checks of common.admission on each payload before anything is stored. Timed here, in
this process, through the callback itself (a stand-in for a zenoh.Sample whose payload is already
a zenoh.ZBytes, so what Zenoh's own thread does before the callback is left out), per payload:

    valid      the station's peer's next sample (stored: the normal path, one HMAC)
    junk       a constant 144-byte sample addressed to this run, zero tag (refused: mac, one HMAC)
    other_run  a genuine sample of an earlier run (refused: peer_epoch, no HMAC)
    copy       a genuine sample already taken (refused: out_of_order, no HMAC)
    big        a 60 KB payload on the operator key (refused: length, not even copied)

each the median over R repeats of N payloads (µs per payload, min-max in brackets), and each
one's ratio to `valid` (one run, one machine: the ratio is what to compare across machines).
At the flood rates the live tests reach (tests/security/test_integrity_live.py prints them),
rate x cost is the share of a core the receive thread spends. Nothing here is a test.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import zenoh

from common import auth, wire
from common.admission import Admission
from common.linkfilter import LinkBounds, LinkFilter
from common.messages import MasterSample, OperatingState
from runtime.transport import CommandQueue, Mailbox

OWN, PEER, OLD = 0x0A0A_0000_0000_0001, 0x0B0B_0000_0000_0002, 0x0C0C_0000_0000_0003
KEY = auth.SenderKey(auth.sender_key(bytes(range(32)), "bench", "console"))


class _Sample:
    __slots__ = ("payload",)

    def __init__(self, payload: bytes) -> None:
        self.payload = zenoh.ZBytes(payload)


def _master(seq: int, to_epoch: int) -> bytes:
    x = np.array([0.01, -0.02, 0.03])
    m = MasterSample(seq, 1.0 + seq * 1e-3, OperatingState.ENGAGED, x, x, x)
    return wire.encode_master(m, 1, PEER, KEY, to_epoch)


def _cases(n: int) -> dict:
    junk = bytearray(_master(10**9, OWN))
    junk[-16:] = bytes(16)
    return {
        "valid": [_Sample(_master(k, OWN)) for k in range(4, n + 4)],
        "junk": [_Sample(bytes(junk))] * n,
        "other_run": [_Sample(_master(10**6 + k, OLD)) for k in range(n)],
        "copy": [_Sample(_master(1, OWN))] * n,
        "big": [_Sample(b"\0" * 60_000)] * n,
    }


def _box(case: str):
    if case == "big":
        return CommandQueue(admit=Admission(wire.Kind.OPERATOR, OWN, KEY))
    f = LinkFilter(LinkBounds())
    box = Mailbox(admit=Admission(wire.Kind.MASTER, OWN, KEY, f.admissible))
    for seq in (1, 2, 3):  # the stream's reference, established: seqs 1-3 taken
        f.check(PEER, seq, 1.0 + seq * 1e-3, 1.0005 + seq * 1e-3)
    return box


def _us(case: str, samples: list) -> float:
    box = _box(case)
    cb = box.callback
    t0 = time.perf_counter()
    for s in samples:
        cb(s)
    dt = time.perf_counter() - t0
    if case == "valid":
        assert box.stored == len(samples)
    else:
        assert box.admit.n == len(samples), (case, box.admit.rejected)
    return 1e6 * dt / len(samples)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--messages", type=int, default=20_000)
    p.add_argument("--repeats", type=int, default=7)
    a = p.parse_args()
    cases = _cases(a.messages)
    runs: dict[str, list[float]] = {c: [] for c in cases}
    for _ in range(a.repeats):  # the cases take turns: a slow drift hits all of them
        for c, samples in cases.items():
            runs[c].append(_us(c, samples))
    base = statistics.median(runs["valid"])
    print(f"receive callback per payload, {a.messages} payloads x {a.repeats} repeats")
    for c, xs in runs.items():
        med = statistics.median(xs)
        print(f"  {c:10s} {med:6.2f} us [{min(xs):.2f}-{max(xs):.2f}]  {med / base:5.2f}x valid")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
