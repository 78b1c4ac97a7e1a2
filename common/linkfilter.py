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
sample is accepted, but only once the reference has been *silent*, nothing accepted for
timeout_s / 2 (SILENCE): a reference that is still delivering is never replaced by a newcomer,
whatever it holds (the key holder's burst of issue 27, a second stream of a glitching peer).
The seq of one epoch never goes back: once the reference is established (below), a sample of its
epoch with seq <= last never feeds a candidate. Any accepted sample clears the candidate, so
isolated forged or glitched messages interleaved with the real stream never confirm one. A
candidate that is only late (stale) does not replace an established reference (one that has
accepted `confirm` samples): a queue that delays every sample is not the peer restarting.

The reference a confirmed candidate replaced is kept as the *previous* one for window_s: if its
stream resumes (samples of its epoch with seq above its last, timely against its own delay
minimum) and `confirm` of them arrive with nothing accepted in between, the replacement is undone
(a seq jump or a stream adopted in error, once it falls silent, costs the real stream `confirm`
samples) and the replacement's epoch is retired. Only after window_s without a sample of its own
is the previous epoch retired: its messages are replays from then on (the last RETIRED_KEPT are
remembered).

When nothing was accepted for `window_s` the time reference lapses: the next sample of the same
epoch with a higher seq starts a new one, tentatively (until it has accepted `confirm` samples a
confirmed candidate of any kind replaces it at once, and its epoch is retired); a new epoch still
needs confirming. The very first sample (or the first after `reset()`) is taken tentatively the
same way, so one forged sample at start-up costs the real stream at most `confirm` samples.

`admissible(epoch, seq)` is the part of these checks a receive callback can make before it stores
a payload (retired epochs, and seqs an established reference can never take again), so that
copies of genuine samples cannot displace the newest valid one in a one-slot mailbox.

Without message authentication a forger who sends `confirm` consistent samples in a row (or one
inside the bounds) is indistinguishable from the peer; the bounds only stop a single message from
locking the real peer out. Against replays from another run of the *receiver* the filter needs no
help: such messages are addressed to that run (the header's to_epoch) and never reach it.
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
        self.reverted = 0  # times a replacement was undone (the previous stream resumed)
        self._retired: deque[int] = deque(maxlen=self.RETIRED_KEPT)
        self.reset()

    def reset(self) -> None:
        """Forget the reference, the previous one and any candidate; retired epochs stay."""
        self.epoch = 0  # the reference's epoch (0: no reference)
        self.last = 0  # last accepted seq
        # (t_recv, delay) of accepted samples with increasing delay: front is the window minimum
        self._mins: deque[tuple[float, float]] = deque()
        self._n_ref = 0  # samples accepted since the reference was set
        self._t_last = -math.inf  # receive time of the last accepted sample
        self._cand: tuple[int, int, float, int] | None = None  # (epoch, last seq, min delay, n)
        # the replaced reference (epoch, last, mins, t_last) and its resuming run's length
        self._prev: tuple[int, int, deque[tuple[float, float]], float] | None = None
        self._prev_run = (0, 0)  # (last seq, n) of consecutive resuming samples

    @property
    def retired(self) -> tuple[int, ...]:
        """Epochs replaced for good: their messages are replays."""
        return tuple(self._retired)

    @property
    def previous(self) -> int:
        """The epoch of the replaced reference still kept for a revert (0: none)."""
        return self._prev[0] if self._prev is not None else 0

    def offset_s(self, t_recv: float) -> float:
        """The reference's minimum delay at receive time t_recv (inf when it has lapsed) [s]."""
        return _window_min(self._mins, t_recv - self.bounds.window_s)

    def admissible(self, epoch: int, seq: int) -> str | None:
        """None if (epoch, seq) could still be accepted or feed a candidate, else the reason
        check() would give: cheap, for a receive callback (reads the filter's state only)."""
        if epoch in self._retired:
            return "replay"
        if epoch == self.epoch and seq <= self.last and self._n_ref >= self.bounds.confirm:
            p = self._prev
            if p is None or p[0] != epoch or seq <= p[1]:
                return "duplicate" if seq == self.last else "out_of_order"
        return None

    def check(self, epoch: int, seq: int, t_send: float, t_recv: float) -> float:
        """Accept (returning the excess delay over the reference minimum, s) or raise WireError."""
        b, d = self.bounds, t_recv - t_send
        p = self._prev
        if p is not None and t_recv - p[3] > b.window_s:  # the previous stream stayed away
            if p[0] != self.epoch:
                self._retire(p[0])
            p = self._prev = None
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
            self._cand, self._prev_run = None, (0, 0)
            return self._take(epoch, seq, d, t_recv, new_ref=d if lapsed else None)
        reason: str = seq_why or time_why or ""
        if p is not None and epoch == p[0] and seq > p[1] and self._resumes(seq, d, t_recv, p):
            return self._revert(epoch, seq, d, t_recv)
        established = self._n_ref >= b.confirm
        # the seq of an epoch never goes back, once its reference is established
        if not same or seq > self.last or not established:
            cand_min = self._candidate(epoch, seq, d)
            silent = t_recv - self._t_last >= b.timeout_s * SILENCE
            if (
                cand_min is not None
                and (time_why != "stale" or not established)
                and (silent or not established)
            ):
                self.adopted += 1
                self._replace(established, same, t_recv)
                return self._take(epoch, seq, d, t_recv, new_ref=cand_min)
        if p is not None and epoch == p[0] and not same:
            reason = "replay"  # the replaced stream, late or behind: not (yet) resuming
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

    def _replace(self, established: bool, same: bool, t_recv: float) -> None:
        """A confirmed candidate replaces the reference: an established one is kept as the
        previous reference (a tentative one, and an older previous, are retired)."""
        old = self._prev
        if established:
            if old is not None and old[0] != self.epoch:
                self._retire(old[0])
            self._prev = (self.epoch, self.last, deque(self._mins), self._t_last)
        elif not same:
            self._retire(self.epoch)
        self._prev_run = (0, 0)

    def _resumes(self, seq: int, d: float, t_recv: float, p) -> bool:
        """Whether a sample of the previous reference continues it (timely against its own
        minimum, seq rising within the jump bound) for `confirm` in a row."""
        b = self.bounds
        ref = _window_min(p[2], t_recv - b.window_s)
        if not (ref - b.timeout_s <= d <= ref + b.timeout_s):
            self._prev_run = (0, 0)
            return False
        last, n = self._prev_run
        n = n + 1 if n and 0 < seq - last <= b.seq_jump_max else 1
        self._prev_run = (seq, n)
        return n >= b.confirm

    def _revert(self, epoch: int, seq: int, d: float, t_recv: float) -> float:
        """Undo the last replacement: the previous reference is restored and takes `seq`."""
        assert self._prev is not None
        p_epoch, p_last, mins, t_last = self._prev
        if p_epoch != self.epoch:
            self._retire(self.epoch)
        self.reverted += 1
        self._prev, self._cand, self._prev_run = None, None, (0, 0)
        self.epoch, self.last, self._mins, self._t_last = p_epoch, p_last, mins, t_last
        self._n_ref = self.bounds.confirm
        return self._take(epoch, seq, d, t_recv)

    def _retire(self, epoch: int) -> None:
        if epoch and epoch not in self._retired:
            self._retired.append(epoch)

    def _take(
        self, epoch: int, seq: int, d: float, t_recv: float, new_ref: float | None = None
    ) -> float:
        mins = self._mins
        if new_ref is not None:
            mins = self._mins = deque()
            mins.append((t_recv, new_ref))
            self._n_ref, self._cand = 0, None
        elif self.last:
            self.gaps += seq - self.last - 1
        while mins and mins[-1][1] >= d:
            mins.pop()
        mins.append((t_recv, d))
        while mins[0][0] < t_recv - self.bounds.window_s:
            mins.popleft()
        self.epoch, self.last, self._t_last = epoch, seq, t_recv
        self._n_ref += 1
        return d - mins[0][1]


SILENCE = 0.5  # a reference is replaced only after timeout_s * SILENCE without an accepted sample


def _window_min(mins: deque[tuple[float, float]], t_from: float) -> float:
    for t, d in mins:
        if t >= t_from:
            return d
    return math.inf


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
