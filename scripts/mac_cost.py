"""Cost of the wire authentication (common.auth) per message and per station tick.

    python scripts/mac_cost.py [--messages N] [--repeats R]

A station's tick encodes its own sample and decodes the peer's: the tick's extra cost is one
tag computed (encode) plus one verified (decode). Measured here as the difference between the
codec with and without a key, in this process, for a MasterSample: encode alone, decode alone, and
the pair, each the median over R repeats of N messages (µs per message, min-max in brackets),
and the difference of the fastest repeats (on a loaded machine the least disturbed figure).
Figures go to docs/benchmarks.md; nothing here is a test.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from common import auth, wire
from common.messages import MasterSample, OperatingState

EPOCH = 0x0123456789ABCDEF
RAW = auth.sender_key(bytes(range(32)), "bench", "console")
KEY = auth.SenderKey(RAW)


def _sample(seq: int) -> MasterSample:
    x = np.array([0.01, -0.02, 0.03])
    return MasterSample(seq, 1.0 + seq * 1e-3, OperatingState.ENGAGED, x, x, x)


def _us(fn, n: int) -> float:
    t0 = time.perf_counter()
    for seq in range(1, n + 1):
        fn(seq)
    return 1e6 * (time.perf_counter() - t0) / n


def measure(n: int, repeats: int) -> dict[str, list[float]]:
    samples = [_sample(s) for s in range(1, n + 1)]
    plain = [wire.encode_master(m, 1, EPOCH) for m in samples]
    signed = [wire.encode_master(m, 1, EPOCH, KEY) for m in samples]
    cases = {
        "encode": lambda s: wire.encode_master(samples[s - 1], 1, EPOCH),
        "encode+tag": lambda s: wire.encode_master(samples[s - 1], 1, EPOCH, KEY),
        "decode": lambda s: wire.decode_master(plain[s - 1], 1),
        "decode+verify": lambda s: wire.decode_master(signed[s - 1], 1, key=KEY),
        "tag alone": lambda s: KEY.tag(plain[s - 1][:112]),
        "hmac.digest": lambda s: auth.reference_tag(RAW, plain[s - 1][:112]),
    }
    out: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(repeats):
        for name, fn in cases.items():  # interleaved, so drifts of the machine hit all alike
            out[name].append(_us(fn, n))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--messages", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    r = measure(a.messages, a.repeats)

    def fmt(v: list[float]) -> str:
        return f"{statistics.median(v):.2f} [{min(v):.2f}-{max(v):.2f}]"

    for name, v in r.items():
        print(f"{name:>14}: {fmt(v)} us/message")
    enc = [b - a_ for a_, b in zip(r["encode"], r["encode+tag"], strict=True)]
    dec = [b - a_ for a_, b in zip(r["decode"], r["decode+verify"], strict=True)]
    tick = [e + d for e, d in zip(enc, dec, strict=True)]
    print(f"{'tag cost':>14}: {fmt(enc)} us (encode), {fmt(dec)} us (decode)")
    print(f"{'per tick':>14}: {fmt(tick)} us (one tag computed + one verified)")
    # on a loaded machine the fastest repeat of each is the least disturbed one
    e_min = min(r["encode+tag"]) - min(r["encode"])
    d_min = min(r["decode+verify"]) - min(r["decode"])
    print(
        f"{'fastest':>14}: {e_min:.2f} us (encode) + {d_min:.2f} us (decode) = "
        f"{e_min + d_min:.2f} us per tick (difference of the fastest repeats)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
