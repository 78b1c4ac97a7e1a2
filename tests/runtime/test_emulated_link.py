"""The transport's boxes with an emulated link on receive (live link.*, runtime.transport):
each payload lost or delivered at its receive time plus its drawn delay, as the lockstep's
in-process link delivers it."""

import heapq

from common.linkmodel import LinkModel, LinkParams, pair
from runtime.transport import EmulatedLink, Mailbox


class _Sample:
    def __init__(self, payload: bytes) -> None:
        self.payload = _Bytes(payload)


class _Bytes(bytes):
    def to_bytes(self) -> bytes:
        return bytes(self)


def test_a_delayed_payload_arrives_at_its_receive_time_plus_the_drawn_delay():
    now = [10.0]
    box = Mailbox(clock=lambda: now[0])
    p = LinkParams(delay_ms=100.0, jitter_ms=5.0, loss=0.2)
    box.link = EmulatedLink(pair(p, 7)[0])  # console -> slave, as a live slave receives
    twin = LinkModel(p, "7:console->slave")  # the same stream: the draws to expect
    want = []
    for k in range(200):
        now[0] = 10.0 + 1e-3 * k
        box.callback(_Sample(k.to_bytes(8, "little")))
        d = twin.transit()
        if d is not None:
            heapq.heappush(want, (now[0] + d, k))
    assert box.link.lost == 200 - len(want) and 20 <= box.link.lost <= 60  # ~20 % of 200
    got = []
    for k in range(200, 600):  # the control thread takes once a period
        now[0] = 10.0 + 1e-3 * k
        v = box.take()
        while want and want[0][0] <= now[0]:
            t, seq = heapq.heappop(want)
        if v is not None:
            got.append((v[1], int.from_bytes(v[0], "little")))
            assert (v[1], int.from_bytes(v[0], "little")) == (t, seq)  # the newest one due
    assert got and all(0.095 <= t - (10.0 + 1e-3 * s) <= 0.105 for t, s in got)
