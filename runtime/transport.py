"""What a station loop exchanges with its peer through: the `Transport` protocol, the latest-value
`Mailbox` and the bounded `CommandQueue` every transport delivers into, and the in-process
transport of the lockstep simulation.

A transport carries **bytes** (common.wire messages) both ways, so the lockstep simulation goes
through the same codec and receive filters as the real-time processes. A received sample is kept
with its receive time in a one-slot mailbox: a newer one overwrites an unread older one (latest
value wins; the overwritten ones are counted, never queued). Operator commands are different: each
press counts, so they wait in a bounded first-in-first-out queue, and what does not fit is
dropped and counted.

Both run the station's `admit` check (common.admission.Admission, installed by the station loop)
on each payload before they store it, in the receiving thread: what fails it (wrong size, not
addressed to this run, a tag that does not verify, a copy of a sample already taken) is counted
by the check and never stored, so it cannot displace a valid message or fill the queue. A
payload longer than common.wire.MAX_SIZE is dropped before it is even copied out of Zenoh.
"""

from __future__ import annotations

import heapq
import math
import threading
import time
from collections import deque
from typing import Any, Protocol

from common import wire
from common.linkmodel import LinkModel, LinkParams


class Admit(Protocol):
    """What a transport's boxes run on each payload (common.admission.Admission)."""

    def __call__(self, payload: bytes, t_recv: float) -> bool: ...  # store it?

    def reject(self, why: str) -> None: ...  # count a payload the box itself dropped


class Mailbox:
    """Latest raw payload of one key, written by Zenoh's receive thread, read by the control thread.

    The callback publishes one tuple (payload, t_recv, n) by a single attribute store (atomic
    under the GIL); the reader compares n with the last one it took. No lock, no queue. With an
    `admit` check only payloads that pass it are stored, and one of the same sender epoch as the
    unread stored one replaces it only with a higher seq (so a re-put copy cannot push a newer
    sample out).
    """

    __slots__ = ("_latest", "_taken", "received", "stored", "taken", "clock", "admit", "link",
                 "_held")  # fmt: skip

    def __init__(self, clock=time.monotonic, admit: Admit | None = None) -> None:
        self._latest: tuple[bytes, float, int] | None = None
        self._taken = 0
        self.received = 0  # messages delivered by Zenoh
        self.stored = 0  # messages that passed `admit` and were kept
        self.taken = 0  # messages handed to the control thread
        self.clock = clock
        self.admit = admit
        self.link: EmulatedLink | None = None  # an emulated link on receive (live link.*)
        self._held: list[tuple[float, int, bytes]] = []  # (arrival, n, payload) while delayed

    def callback(self, sample: Any) -> None:  # a zenoh.Sample
        p = sample.payload
        if len(p) > wire.MAX_SIZE and self.admit is not None:
            self.received += 1
            self.admit.reject("length")  # not even copied
            return
        if self.link is not None:
            self.link.hold(self._held, p.to_bytes(), self.clock())
            return
        self.put(p.to_bytes(), self.clock())

    def put(self, payload: bytes, t_recv: float) -> None:
        """Store a payload (the callback; tests and in-process transports call it directly)."""
        self.received += 1
        admit = self.admit
        if admit is not None:
            if not admit(payload, t_recv):
                return
            v = self._latest
            if (  # an unread sample of the same sender run with a seq at least as high stays
                v is not None and v[2] != self._taken and v[0][32:40] == payload[32:40]
                and wire.seq_of(v[0]) >= wire.seq_of(payload)
            ):  # fmt: skip
                admit.reject("duplicate")
                return
        n = self.stored + 1
        self.stored = n
        self._latest = (payload, t_recv, n)

    def discard(self) -> None:
        """Forget what was stored so far (it passed no `admit`: the loop installs that first)."""
        v = self._latest
        self._taken = v[2] if v is not None else 0

    def take(self) -> tuple[bytes, float] | None:
        """The newest payload and its receive time if one arrived since the last take, else None."""
        if self.link is not None:  # what the emulated link delivers by now arrives, in order
            for t_arrival, payload in self.link.due(self._held, self.clock()):
                self.put(payload, t_arrival)
        v = self._latest
        if v is None or v[2] == self._taken:
            return None
        self._taken = v[2]
        self.taken += 1
        return v[0], v[1]

    @property
    def overwritten(self) -> int:
        """Stored messages replaced by a newer one before the control thread took them."""
        return self._latest[2] - self.taken if self._latest else 0


class EmulatedLink:
    """The link model of `link.*` (common.linkmodel) applied on receive by a live station, as the
    lockstep simulation applies it in its in-process transport: each payload Zenoh delivers is
    lost, or held until its receive time plus its drawn delay and handed to the mailbox (with
    that arrival time as its receive time) when the control thread next takes; a payload that
    arrives behind a newer one is reordered as over a real link. One model per direction, seeded
    as the lockstep's (common.linkmodel.pair), shared by the mailboxes of that direction."""

    def __init__(self, model: LinkModel) -> None:
        self.params: LinkParams = model.params
        self.model = model
        self.lost = 0  # payloads the model dropped
        self._lock = threading.Lock()  # two receive threads (a UDP sample session) may draw
        self._n = 0

    def hold(self, held: list[tuple[float, int, bytes]], payload: bytes, t_recv: float) -> None:
        with self._lock:
            d = self.model.transit()
            if d is None:
                self.lost += 1
                return
            self._n += 1
            heapq.heappush(held, (t_recv + d, self._n, payload))

    def due(self, held: list[tuple[float, int, bytes]], now: float) -> list[tuple[float, bytes]]:
        out = []
        with self._lock:
            while held and held[0][0] <= now:
                t, _, payload = heapq.heappop(held)
                out.append((t, payload))
        return out


class CommandQueue:
    """Operator commands of one key in arrival order, at most `bound` waiting and at most
    `per_sender` of one sender epoch (more are dropped and counted in `dropped`), each having
    passed `admit` first. Written by Zenoh's receive thread, read by the control thread, under a
    lock (commands are rare; a flood fails `admit` before it)."""

    __slots__ = ("_q", "bound", "per_sender", "received", "dropped", "clock", "admit", "_lock",
                 "_waiting")  # fmt: skip

    def __init__(
        self, bound: int = 64, clock=time.monotonic, admit: Admit | None = None,
        per_sender: int = 4,
    ) -> None:  # fmt: skip
        if bound < 1 or per_sender < 1:
            raise ValueError(
                f"a command queue holds at least 1 command (of each sender), got bound {bound}, "
                f"per_sender {per_sender}"
            )
        self._q: deque[tuple[bytes, float]] = deque()
        self.bound, self.per_sender = bound, per_sender
        self.received = 0  # payloads delivered
        self.dropped = 0  # admitted payloads dropped: `bound` (or `per_sender`) were waiting
        self.clock = clock
        self.admit = admit
        self._lock = threading.Lock()
        self._waiting: dict[bytes, int] = {}  # sender epoch (header bytes 32-39) -> waiting

    def callback(self, sample: Any) -> None:  # a zenoh.Sample
        p = sample.payload
        if len(p) > wire.MAX_SIZE and self.admit is not None:
            self.received += 1
            self.admit.reject("length")  # not even copied (a 60 KB flood costs a length check)
            return
        self.put(p.to_bytes(), self.clock())

    def put(self, payload: bytes, t_recv: float) -> None:
        """Queue a payload (the callback; tests and in-process transports call it directly);
        dropped if it fails `admit` (counted there) or the queue is full (counted here)."""
        self.received += 1
        if self.admit is not None and not self.admit(payload, t_recv):
            return
        sender = payload[32:40]
        with self._lock:
            n = self._waiting.get(sender, 0)
            if len(self._q) >= self.bound or n >= self.per_sender:
                self.dropped += 1
                return
            self._waiting[sender] = n + 1
            self._q.append((payload, t_recv))

    def discard(self) -> None:
        """Forget what is waiting (it passed no `admit`: the loop installs that first)."""
        with self._lock:
            self._q.clear()
            self._waiting.clear()

    def take(self) -> tuple[bytes, float] | None:
        """The oldest waiting payload and its receive time, or None."""
        if not self._q:
            return None
        with self._lock:
            got = self._q.popleft()
            sender = got[0][32:40]
            n = self._waiting.pop(sender, 1) - 1
            if n > 0:
                self._waiting[sender] = n
            return got

    def __len__(self) -> int:
        return len(self._q)


class Transport(Protocol):
    """What StationLoop needs of a link to its peer (runtime.zenoh_transport.StationTransport and
    InProcessTransport implement it)."""

    peer: str  # the peer's role
    sample_in: Mailbox  # the peer's samples
    state_in: Mailbox  # the peer's operating_state announcements
    operator_in: CommandQueue  # operator commands (pedal, buttons) for this station, in order
    heart_in: Mailbox  # the slave's heart-rate messages (console side; unused on the slave)
    sent: int  # samples published

    @property
    def peer_alive(self) -> bool:
        """True while the peer's liveliness is seen."""
        ...

    def publish(self, payload: bytes) -> None: ...

    def publish_state(self, payload: bytes) -> None: ...

    def publish_heart(self, payload: bytes) -> None: ...


class InProcessTransport:
    """One end of an in-process link: what it publishes reaches the other end `delay_ticks`
    control periods later (at least one: a sample published at tick i is first seen at tick
    i + 1, as over a real link). `deliver(tick, t_recv)` moves what is due into the mailboxes.

    With a `link` (common.linkmodel.LinkModel, this end's outgoing direction) each message draws
    its own delay and may be lost: a message published at tick i with delay d arrives at tick
    i + max(1, ceil(d / dt)); messages arrive in the order of their arrival times, so jitter
    larger than the period reorders them (the newest to arrive in a tick is the one the mailbox
    keeps, as with a real subscriber). `delay_ticks` is then unused.

    `cut` (a flag the caller may set) drops everything this end publishes while it is True, and
    `peer_alive` can be set to stand for the peer's liveliness token; both are for fault injection.
    """

    def __init__(
        self, role: str, peer: str, delay_ticks: int = 1, link: LinkModel | None = None,
        dt: float = 0.001,
    ) -> None:  # fmt: skip
        self.role, self.peer = role, peer
        self.delay = max(1, int(delay_ticks))
        self.link, self.dt = link, dt
        self.sample_in, self.state_in, self.operator_in = Mailbox(), Mailbox(), CommandQueue()
        self.heart_in = Mailbox()
        self.sent = 0
        self.lost = 0  # messages the link model dropped
        self.cut = False
        self.peer_alive = True
        self.other: InProcessTransport | None = None
        self._tick = 0
        self._n = 0  # messages queued (heap tie-break: arrival order within one instant)
        self._samples: list[tuple[int, float, int, bytes]] = []  # heaps (tick, t_arr, n, msg)
        self._states: list[tuple[int, float, int, bytes]] = []
        self._hearts: list[tuple[int, float, int, bytes]] = []

    @classmethod
    def pair(
        cls, a: str, b: str, delay_ticks: int = 1,
        links: tuple[LinkModel, LinkModel] | None = None, dt: float = 0.001,
    ) -> tuple[InProcessTransport, InProcessTransport]:  # fmt: skip
        """Two connected ends, for roles `a` and `b`; links: the a -> b and b -> a models."""
        la, lb = links if links is not None else (None, None)
        ta, tb = cls(a, b, delay_ticks, la, dt), cls(b, a, delay_ticks, lb, dt)
        ta.other, tb.other = tb, ta
        return ta, tb

    def publish(self, payload: bytes) -> None:
        self.sent += 1
        if not self.cut and self.other is not None:
            self._send(self.other._samples, payload)

    def publish_state(self, payload: bytes) -> None:
        if not self.cut and self.other is not None:
            self._send(self.other._states, payload)

    def _send(self, heap: list[tuple[int, float, int, bytes]], payload: bytes) -> None:
        self._n += 1
        if self.link is None:
            heapq.heappush(heap, (self._tick + self.delay, self._tick * self.dt, self._n, payload))
            return
        d = self.link.transit()
        if d is None:
            self.lost += 1
            return
        ticks = max(1, math.ceil(d / self.dt - 1e-9))  # first tick at or after the arrival
        heapq.heappush(heap, (self._tick + ticks, self._tick * self.dt + d, self._n, payload))

    def publish_heart(self, payload: bytes) -> None:
        if not self.cut and self.other is not None:
            self._send(self.other._hearts, payload)

    def deliver(self, tick: int, t_recv: float) -> None:
        """Start tick `tick` at this end: what is due by now arrives, stamped `t_recv`."""
        self._tick = tick
        for heap, box in (
            (self._samples, self.sample_in),
            (self._states, self.state_in),
            (self._hearts, self.heart_in),
        ):
            while heap and heap[0][0] <= tick:
                box.put(heapq.heappop(heap)[3], t_recv)
