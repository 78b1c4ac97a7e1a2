"""Which of the peer's decoded samples a station accepts: sequence, age and clock offset.

Pure: no clock, no I/O; the receive time comes in as an argument. One `LinkFilter` per peer stream
(a station's measured_cp or measured_cf subscription).

The filter keeps a *reference*: the sender's epoch (a random 64-bit number per run of the sender),
the last accepted seq and the windowed minimum of the delay d = t_recv - t_send over the samples
accepted in the last `window_s` of receive time. The sender's monotonic clock is not the
receiver's, so that minimum is the clock offset plus the link's best latency (no clock
synchronisation is needed), and it follows a slow drift of the offset.

A sample is judged against the reference before anything changes, in this order (the first
failing check names the reason of the `WireError`):

    replay         the epoch is one this filter retired (an earlier run of the peer)
    new_epoch      the epoch is not the reference's (until confirmed, below)
    duplicate      seq == last
    out_of_order   seq <  last
    seq_jump       seq >  last + seq_jump_max
    clock          d < min - timeout_s   (t_send too late for the offset estimate: a future stamp)
    stale          d > min + timeout_s   (the sample sat in a queue for longer than the timeout)

A rejected sample never changes the reference. It only feeds a *candidate*: a stream of rejected
samples of one epoch whose seq rises by 1..seq_jump_max per message and whose delays agree within
timeout_s. A candidate of `confirm` consecutive such samples replaces the reference (a peer
restarted with a new epoch, its clock jumped, the link came back after a long gap) and its last
sample is accepted; a replaced epoch is retired, so its messages are replays from then on. The seq
of one epoch never goes back: once the reference is established (below), a sample of its epoch
with seq <= last never feeds a candidate. Any accepted sample clears the candidate, so isolated forged or glitched messages
interleaved with the real stream never confirm one. A candidate that is only late (stale) does
not replace an established reference (one that has accepted `confirm` samples): a queue that
delays every sample is not the peer restarting. When nothing was accepted for `window_s` the time
reference lapses: the next sample of the same epoch with a higher seq starts a new one, tentatively
(until it has accepted `confirm` samples a confirmed candidate of any kind replaces it); a new
epoch still needs confirming. The very first sample (or the first after `reset()`) is taken
tentatively the same way, so one forged sample at start-up costs the real stream at most
`confirm` samples.

Without message authentication a forger who sends `confirm` consistent samples in a row (or one
inside the bounds) is indistinguishable from the peer; the bounds only stop a single message from
locking the real peer out.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from common.safety import SafetyConfig
from common.wire import WireError


@dataclass(frozen=True)
class LinkBounds:
    """Bounds of a `LinkFilter` (SafetyConfig.link_* of the receiving station)."""

    timeout_s: float = 0.05  # largest excess delay of an accepted sample; also the clock bound [s]
    window_s: float = 10.0  # receive time over which the minimum delay is taken [s]
    seq_jump_max: int = 1000  # largest seq step accepted without confirmation
    confirm: int = 3  # consecutive consistent samples that confirm a new stream

    def __post_init__(self) -> None:
        if not (self.timeout_s > 0 and self.window_s > self.timeout_s):
            raise ValueError(
                f"need 0 < timeout_s < window_s, got {self.timeout_s:g} and {self.window_s:g}"
            )
        if self.seq_jump_max < 1 or self.confirm < 2:
            raise ValueError(
                f"need seq_jump_max >= 1 and confirm >= 2, got {self.seq_jump_max}, {self.confirm}"
            )

    @classmethod
    def of(cls, safety: SafetyConfig) -> LinkBounds:
        return cls(
            safety.link_timeout_s, safety.link_window_s, safety.link_seq_jump_max,
            safety.link_confirm,
        )  # fmt: skip


class LinkFilter:
    """Accepts or rejects each sample of one peer stream (see the module docstring)."""

    RETIRED_KEPT = 64  # retired epochs remembered (replays of older runs then count as new_epoch)

    def __init__(self, bounds: LinkBounds, gaps: int = 0) -> None:
        self.bounds = bounds
        self.gaps = gaps  # messages skipped between accepted ones of one reference
        self.adopted = 0  # times a confirmed candidate replaced the reference
        self._retired: deque[int] = deque(maxlen=self.RETIRED_KEPT)
        self.reset()

    def reset(self) -> None:
        """Forget the reference and any candidate; retired epochs stay retired."""
        self.epoch = 0  # the reference's epoch (0: no reference)
        self.last = 0  # last accepted seq
        # (t_recv, delay) of accepted samples with increasing delay: front is the window minimum
        self._mins: deque[tuple[float, float]] = deque()
        self._n_ref = 0  # samples accepted since the reference was set
        self._cand: tuple[int, int, float, int] | None = None  # (epoch, last seq, min delay, n)

    @property
    def retired(self) -> tuple[int, ...]:
        """Epochs replaced by a confirmed new one: their messages are replays."""
        return tuple(self._retired)

    def offset_s(self, t_recv: float) -> float:
        """The reference's minimum delay at receive time t_recv (inf when it has lapsed) [s]."""
        for t, d in self._mins:
            if t >= t_recv - self.bounds.window_s:
                return d
        return math.inf

    def check(self, epoch: int, seq: int, t_send: float, t_recv: float) -> float:
        """Accept (returning the excess delay over the reference minimum, s) or raise WireError."""
        b, d = self.bounds, t_recv - t_send
        if epoch in self._retired:
            raise WireError("replay", f"epoch {epoch:#018x} was replaced by a newer one")
        if not self.epoch:  # no reference: this sample starts one, tentatively
            return self._take(epoch, seq, d, t_recv, new_ref=d)
        same = epoch == self.epoch
        ref = self.offset_s(t_recv)
        lapsed = ref == math.inf  # nothing accepted for window_s
        seq_why = _seq_reason(seq, self.last, b.seq_jump_max) if same else "new_epoch"
        if lapsed and seq_why == "seq_jump":
            seq_why = None  # after a long silence any step forward is plausible
        time_why = None
        if not lapsed:
            time_why = (
                "clock" if d < ref - b.timeout_s else "stale" if d > ref + b.timeout_s else None
            )
        if seq_why is None and time_why is None:
            self._cand = None
            return self._take(epoch, seq, d, t_recv, new_ref=d if lapsed else None)
        reason: str = seq_why or time_why or ""
        # the seq of an epoch never goes back, once its reference is established
        if not same or seq > self.last or self._n_ref < b.confirm:
            cand_min = self._candidate(epoch, seq, d)
            if cand_min is not None and (time_why != "stale" or self._n_ref < b.confirm):
                self.adopted += 1
                if not same:
                    self._retired.append(self.epoch)
                return self._take(epoch, seq, d, t_recv, new_ref=cand_min)
        raise WireError(reason, _detail(reason, seq, self.last, d - ref))

    def _candidate(self, epoch: int, seq: int, d: float) -> float | None:
        """Extend or restart the candidate; its minimum delay once it has `confirm` samples."""
        b, c = self.bounds, self._cand
        if (
            c is not None
            and c[0] == epoch
            and 0 < seq - c[1] <= b.seq_jump_max
            and abs(d - c[2]) <= b.timeout_s
        ):
            c = (epoch, seq, min(c[2], d), c[3] + 1)
        else:
            c = (epoch, seq, d, 1)
        self._cand = c
        return c[2] if c[3] >= b.confirm else None

    def _take(
        self, epoch: int, seq: int, d: float, t_recv: float, new_ref: float | None = None
    ) -> float:
        mins = self._mins
        if new_ref is not None:
            mins.clear()
            mins.append((t_recv, new_ref))
            self._n_ref, self._cand = 0, None
        elif self.last:
            self.gaps += seq - self.last - 1
        while mins and mins[-1][1] >= d:
            mins.pop()
        mins.append((t_recv, d))
        while mins[0][0] < t_recv - self.bounds.window_s:
            mins.popleft()
        self.epoch, self.last = epoch, seq
        self._n_ref += 1
        return d - mins[0][1]


def _seq_reason(seq: int, last: int, jump_max: int) -> str | None:
    if seq == last:
        return "duplicate"
    if seq < last:
        return "out_of_order"
    if seq - last > jump_max:
        return "seq_jump"
    return None


def _detail(reason: str, seq: int, last: int, excess_s: float) -> str:
    if reason == "duplicate":
        return f"seq {seq} already accepted"
    if reason == "out_of_order":
        return f"seq {seq} older than last accepted {last}"
    if reason == "seq_jump":
        return f"seq {seq} jumps {seq - last} past last accepted {last}"
    if reason == "new_epoch":
        return "a new epoch, not (yet) confirmed by consecutive consistent samples"
    if reason == "clock":
        return f"t_send {-1e3 * excess_s:.1f} ms ahead of the peer clock-offset estimate"
    return f"sample {1e3 * excess_s:.1f} ms older than the freshest path"


OPERATOR_MAX_AGE_S = 1.0  # oldest operator command a station takes (station clock) [s]
OPERATOR_CLOCK_SLACK_S = 0.05  # how far ahead of the station clock a command may be stamped [s]


class OperatorFilter:
    """Which authenticated operator commands (common.wire.OperatorCommand) a station takes.

    A command names the station run it is for (`target_epoch`, the station's wire epoch, which
    `bht operator` reads from the station's authenticated operating_state) and is stamped with the
    sender's estimate of the station's clock (that message's t_send plus the time since it
    arrived). Each `bht operator` run has its own epoch and numbers its commands from 1. Checked
    in this order, nothing changing before all pass:

        replay         target_epoch is not this station run's (a command of an earlier run), or
                       the sender epoch was retired (an earlier `bht operator` run's command)
        duplicate      same sender epoch, seq == last
        out_of_order   same sender epoch, seq <  last
        stale          t_recv - t_send > OPERATOR_MAX_AGE_S (held back, then released)
        clock          t_send more than OPERATOR_CLOCK_SLACK_S ahead of t_recv

    A command of a new sender epoch is taken at once (one press is one message) and retires the
    previous sender epoch, so a replay of any earlier command of this station run is refused
    (the last RETIRED_KEPT sender epochs are remembered; older ones are also older than
    OPERATOR_MAX_AGE_S unless the station took more than RETIRED_KEPT commands per second).
    """

    RETIRED_KEPT = 4096

    def __init__(self, station_epoch: int) -> None:
        self.station_epoch = station_epoch
        self.epoch = 0  # sender epoch of the last accepted command (0: none yet)
        self.last = 0  # its seq
        self._retired: deque[int] = deque(maxlen=self.RETIRED_KEPT)
        self._retired_set: set[int] = set()

    def check(self, epoch: int, seq: int, target_epoch: int, t_send: float, t_recv: float) -> None:
        """Accept the command (return) or raise WireError naming the reason."""
        if target_epoch != self.station_epoch:
            raise WireError(
                "replay", f"command for station run {target_epoch:#018x}, this run is "
                f"{self.station_epoch:#018x}"
            )  # fmt: skip
        if epoch in self._retired_set:
            raise WireError("replay", f"sender epoch {epoch:#018x} was replaced by a newer one")
        if epoch == self.epoch:
            why = _seq_reason(seq, self.last, 2**64)
            if why is not None:
                raise WireError(why, _detail(why, seq, self.last, 0.0))
        age = t_recv - t_send
        if age > OPERATOR_MAX_AGE_S:
            raise WireError("stale", f"command {age:.3f} s old (more than {OPERATOR_MAX_AGE_S} s)")
        if age < -OPERATOR_CLOCK_SLACK_S:
            raise WireError("clock", f"command stamped {-age:.3f} s ahead of the station clock")
        if epoch != self.epoch and self.epoch:
            if len(self._retired) == self._retired.maxlen:
                self._retired_set.discard(self._retired[0])
            self._retired.append(self.epoch)
            self._retired_set.add(self.epoch)
        self.epoch, self.last = epoch, seq
