"""What a receive callback checks before it stores a payload, and which peer run a station
addresses (issue 27: no replay from another run, no flood before the tag check).

Pure: no threads, no clock, no I/O; the receive time comes in as an argument. A transport's
callback (runtime.transport.Mailbox, CommandQueue) runs an `Admission` on each raw payload in
Zenoh's receive thread, so only payloads that are addressed to this run of the station and carry
a valid tag are ever stored: a flood of junk, of another run's recordings or of copies of this
run's samples cannot displace the newest valid sample in a one-slot mailbox, nor fill the operator
queue. The control thread then decodes what was stored (its tag already checked) and runs the
full filters (common.linkfilter). In this order, the first failing check names the reason
(common.wire.WireError.REASONS), counted in `rejected`:

    length       not the kind's exact size (a payload above wire.MAX_SIZE is not even copied)
    magic, version
                 not this protocol, or another schema version of it (or an old ASCII command)
    peer_epoch   to_epoch (header bytes 40-47) is not this station's run: a message of another
                 run of this station (a recording of an earlier one), or of a sender that has not
                 learnt this run yet (kind 3 is checked for it last: states are how senders
                 learn it, so each verified one is remembered for the handshake first)
    seq, epoch   0 (invalid)
    replay, duplicate, out_of_order
                 what the stream's LinkFilter.admissible says of (epoch, seq), or, for the other
                 kinds, a seq not above the last verified one from that sender epoch
    mac          the tag does not verify under the sender's key (a station without keys skips it)

The cheap checks come first, the HMAC last, so that a flood costs the receive thread as little
as its payloads allow.

`PeerBinding` picks the peer run a station addresses: the epoch of the last message of the peer
that was itself addressed to this station's run (proof that it was made by a key holder during this
run), and, while none has come for LAPSE_S, each of the peer epochs whose operating_state (kind
3, verified) was seen in the last 2 * LAPSE_S in turn, one per state period: a replayed state of an
earlier run then costs the handshake at most one period per distinct replayed run, and never
binds, since it does not carry this run's epoch.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable

from common import auth, wire

SEEN_KEPT = 8  # distinct peer epochs of verified states remembered for the handshake
SENDERS_KEPT = 64  # sender epochs whose last stored seq an Admission remembers


class Admission:
    """The checks of one key's receive callback (see the module docstring).

    kind: the wire kind expected on the key; own_epoch: this station's run (None: no binding
    check, for a reader that is not a station); key: the sender's key (None: tags unchecked);
    admissible: a LinkFilter's admissible(epoch, seq), for the sample stream; seen: for kind 3,
    the dict into which each verified state's sender epoch goes with its receive time.
    """

    __slots__ = ("size", "own", "key", "admissible", "seen", "rejected", "n", "_last")

    def __init__(
        self,
        kind: int,
        own_epoch: int | None,
        key: auth.SenderKey | None,
        admissible: Callable[[int, int], str | None] | None = None,
        seen: dict[int, float] | None = None,
    ) -> None:
        self.size = wire.SIZES[kind]
        self.own = None if own_epoch is None else own_epoch.to_bytes(8, "little")
        self.key, self.admissible, self.seen = key, admissible, seen
        self.rejected: Counter[str] = Counter()  # written by the receive thread only
        self.n = 0  # payloads rejected in all (a cheap "anything new?" for the control thread)
        self._last: dict[int, int] = {}  # sender epoch -> last seq stored (kinds without a filter)

    def __call__(self, buf: bytes, t_recv: float) -> bool:
        """True if `buf` may be stored; else False, its reason counted in `rejected`."""
        why = self._why(buf, t_recv)
        if why is None:
            return True
        self.reject(why)
        return False

    def reject(self, why: str) -> None:
        """Count one payload rejected for `why` (the transport's own drops come here too)."""
        self.rejected[why] += 1
        self.n += 1

    def _why(self, buf: bytes, t_recv: float) -> str | None:
        if len(buf) != self.size:
            return wire.size_reason(buf, self.size)
        if buf[:4] != wire.MAGIC:
            return "magic"
        if buf[4] != wire.SCHEMA_VERSION:
            return "version"
        own, seen = self.own, self.seen
        if own is not None and seen is None and buf[40:48] != own:
            return "peer_epoch"
        epoch, seq = wire.epoch_of(buf), wire.seq_of(buf)
        if not seq:
            return "seq"  # 0 marks an invalid message (as the decoder says)
        if not epoch:
            return "epoch"
        # the sequence before the tag: a copy of an old message is refused for the price of a
        # compare, not an HMAC (a refusal changes nothing, so its order does not matter)
        why = self.admissible(epoch, seq) if self.admissible is not None else self._old(epoch, seq)
        if why is not None:
            return why
        key = self.key
        if key is not None and not key.verify(buf[: -auth.TAG_SIZE], buf[-auth.TAG_SIZE :]):
            return "mac"
        if seen is not None:  # kind 3: every verified state feeds the handshake ...
            _remember(seen, epoch, t_recv)
        if self.admissible is None:
            if epoch not in self._last and len(self._last) >= SENDERS_KEPT:
                del self._last[next(iter(self._last))]  # the oldest sender epoch
            self._last[epoch] = seq
        if seen is not None and own is not None and buf[40:48] != own:
            return "peer_epoch"  # ... and only those addressed to this run are stored
        return None

    def _old(self, epoch: int, seq: int) -> str | None:
        last = self._last.get(epoch, 0)
        if seq <= last:
            return "duplicate" if seq == last else "out_of_order"
        return None


def _remember(seen: dict[int, float], epoch: int, t_recv: float) -> None:
    if epoch not in seen and len(seen) >= SEEN_KEPT:
        del seen[min(seen, key=seen.__getitem__)]  # the one seen longest ago
    seen[epoch] = t_recv


class PeerBinding:
    """The peer run a station addresses (the to_epoch of what it sends): see the module
    docstring. `fresh` is told of every message of the peer that carried this run's epoch and
    passed the filters; `address` is asked once per tick, `turn` once per state period."""

    LAPSE_S = 1.0  # [s] without a fresh message the binding lapses and the handshake turns

    def __init__(self) -> None:
        self.epoch = 0  # the bound peer epoch (0: none yet)
        self._t = -math.inf  # receive time of its last fresh message
        self._turn = 0
        self._tentative = 0

    def fresh(self, epoch: int, t_recv: float) -> None:
        self.epoch, self._t = epoch, t_recv

    def bound(self, now: float) -> bool:
        return bool(self.epoch) and now - self._t <= self.LAPSE_S

    def address(self, now: float, seen: dict[int, float]) -> int:
        """The epoch to put in this tick's messages (0: no peer known)."""
        if self.bound(now):
            return self.epoch
        if not self._tentative and seen:
            self.turn(now, seen)  # the first state seen: address it at once
        return self._tentative or self.epoch

    def turn(self, now: float, seen: dict[int, float]) -> None:
        """Each state period while unbound: the next peer epoch seen lately, in turn."""
        if self.bound(now):
            return
        recent = sorted(e for e, t in seen.copy().items() if now - t <= 2 * self.LAPSE_S)
        if recent:
            self._tentative = recent[self._turn % len(recent)]
            self._turn += 1
