"""The in-process transport over the link model: delay by arrival time, reordering, loss."""

from __future__ import annotations

import math

import pytest

from common.linkfilter import LinkBounds, LinkFilter
from common.linkmodel import LinkModel, LinkParams
from common.wire import WireError
from runtime.transport import InProcessTransport

DT = 0.001


def _run(params: LinkParams, n: int = 5000, seed: int = 0):
    """Publish seq 1..n, one per tick; return (tick, seq) of what each tick's mailbox holds."""
    a, b = InProcessTransport.pair("console", "slave", links=(LinkModel(params, seed),
                                   LinkModel(params, seed + 1)), dt=DT)  # fmt: skip
    got = []
    for i in range(n + 1000):
        a.deliver(i, i * DT)
        b.deliver(i, i * DT)
        if i < n:
            a._tick = i
            a.publish((i + 1).to_bytes(4, "little"))
        m = b.sample_in.take()
        if m is not None:
            got.append((i, int.from_bytes(m[0], "little")))
    return a, b, got


def test_constant_delay_arrives_after_whole_periods():
    _, _, got = _run(LinkParams(delay_ms=7.0, jitter_ms=0.0, loss=0.01), n=100)
    assert all(tick - (seq - 1) == 7 for tick, seq in got)  # sent at tick seq - 1


def test_jitter_above_the_period_reorders_and_the_filter_keeps_the_order():
    p = LinkParams(delay_ms=50.0, jitter_ms=5.0)
    a, b, got = _run(p)
    seqs = [s for _, s in got]
    assert any(y < x for x, y in zip(seqs, seqs[1:], strict=False))  # reordered at the mailbox
    lags = [tick - (seq - 1) for tick, seq in got]
    assert min(lags) >= 45 and max(lags) <= 55  # delay in [D - J, D + J], rounded up to a tick
    f = LinkFilter(LinkBounds())
    accepted, reasons = [], set()
    for tick, seq in got:
        try:
            f.check(1, seq, (seq - 1) * DT + 1.0, tick * DT + 1.0)
            accepted.append(seq)
        except WireError as e:
            reasons.add(e.reason)
    assert accepted == sorted(accepted) and len(set(accepted)) == len(accepted)
    assert reasons <= {"out_of_order", "duplicate"}
    assert len(accepted) > 0.5 * len(seqs)


def test_loss_rate_through_the_transport():
    loss, n = 0.05, 20000
    a, _, _ = _run(LinkParams(delay_ms=2.0, loss=loss), n=n)
    assert abs(a.lost / n - loss) < 5 * math.sqrt(loss * (1 - loss) / n)


def test_the_moved_key_is_named():
    from common.errors import ConfigError
    from sim.scenario import load_config

    with pytest.raises(ConfigError, match="link.delay_ms"):
        load_config("table1", ["teleop.link_delay_ms=100"])
