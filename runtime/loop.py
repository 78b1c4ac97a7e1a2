"""The one station loop: what a console or slave station does every control period, whatever
drives it (the lockstep simulation or a real-time process) and whatever carries its messages.

One tick (`StationLoop.tick`, or `sense` then `actuate` where a driver interleaves two loops):

    take the newest peer payload (if any; the transport's callback stored it only once it passed
    common.admission: size, addressed to this run, tag, not a copy) -> decode + validate
    (common.wire: codec, bounds) -> link filter (common.linkfilter: epoch, sequence, clock, age)
    -> peer liveliness -> operator commands (each waiting one, in order: station run, sequence,
    age) -> read the device -> station.step(now, reading, sample) -> encode and publish its own
    sample, addressed to the peer run it is bound to (common.admission.PeerBinding) -> write the
    device -> telemetry row (station row + link row) -> sink (Rerun), if any

The operating_state (every STATE_PERIOD_TICKS, and on the tick an operator command was taken)
carries the peer run this station addresses, which is how each side learns the other's run, and
the last operator command taken (its sender epoch and seq, applied or refused): `bht operator`
waits for that acknowledgement. With a `signer` it is also signed (Ed25519) for readers that hold
no HMAC key.

The loop is handed its parts: the role (`RoleSpec`, from console/ or slave_station/), the station
(the control law), the device (common.devices.Device), the transport (runtime.transport.Transport)
and optionally a clock (to time the tick's work), a telemetry sink and a 3-D scene sampler. It
keeps no wall-clock state of its own: the driver passes `now`, so a fake clock drives it in tests.

A rejected message is counted by reason (common.wire.WireError.REASONS) and logged at most once
per second per reason; it never reaches the station, which then sees no new sample this tick.
What the callbacks' admission checks reject is counted in the receive thread and merged into
these counts at the next tick (and at the end).
"""

from __future__ import annotations

import math
import secrets
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common import auth, wire
from common.admission import Admission, PeerBinding
from common.linkfilter import LinkBounds, LinkFilter, OperatorFilter
from common.messages import OperatingState
from common.telemetry import Layout
from runtime.transport import Transport

STATE_PERIOD_TICKS = 100  # operating_state is announced every 100 ticks (100 ms at 1 kHz)
HEART_PERIOD_TICKS = 250  # the slave's heart_rate every 250 ticks (the estimator's update period)
SCENE_PERIOD_TICKS = 40  # 3-D scene to the sink every 40 ticks (25 Hz at 1 kHz)
OPERATOR_PER_TICK = 4  # operator commands taken per tick at most (a flood costs a tick ~4 decodes)

# Link and loop telemetry appended to the station's own row (the station rows carry `latency`,
# the age of the latest peer sample at the tick; `link/latency_ms` is the one-way transport latency
# of the sample taken this tick: receive time minus send time, NaN when none arrived).
LINK_FIELDS = (
    ("link/up", 1),  # 1 while the peer's liveliness token exists
    ("link/latency_ms", 1),
    ("link/rejected", 1),  # cumulative count of rejected messages
    ("link/peer_state", 1),  # last operating state announced by the peer (-1: none)
    ("loop/lateness_us", 1),  # tick start minus its deadline
    ("loop/work_us", 1),  # read -> step -> publish -> write
)
LINK_LAYOUT = Layout([("t", 1), *LINK_FIELDS])


def heart_notice(msg: wire.HeartRateMessage) -> str:
    """The console's one line when the slave's band warning rises or clears."""
    now = f"{msg.bpm:.0f} bpm now" if msg.valid else "no estimate now"
    if not msg.warning:
        return f"heart rate back in the band the impedances were designed for ({now})"
    return (
        f"heart rate out of the band the impedances were designed for ({now}); "
        f"advised: bht tune --design --hr-min {msg.advised_min_bpm:g} "
        f"--hr-max {msg.advised_max_bpm:g}"
    )


@dataclass(frozen=True)
class RoleSpec:
    """What differs between the console and the slave for the loop and the process around it.

    Each station package defines its own (console.role.CONSOLE, slave_station.role.SLAVE), next to
    its station class and its telemetry layout.
    """

    name: str  # "console" or "slave"
    peer: str
    layout: Layout  # the station's telemetry row
    # (own sample, station id, epoch, key, the peer run addressed) -> wire bytes
    encode: Callable[[Any, int, int, auth.SenderKey | None, int], bytes]
    # (peer's bytes, peer id, key=...) -> sample; raises WireError
    decode: Callable[..., Any]
    peer_kind: int  # the wire kind of the peer's samples (common.wire.Kind)
    station_id: int  # default station id on the wire
    peer_id: int  # default id expected of the peer
    send_blueprint: bool = False  # this station's Rerun sink sends the viewer layout
    # (station) -> per-field offsets added before logging (e.g. the slave's registration)
    sink_offsets: Callable[[Any], dict[str, np.ndarray]] = lambda station: {}
    # (station, device) -> extra entries of the station process's summary JSON
    summary_extras: Callable[[Any, Any], dict[str, Any]] = lambda station, device: {}


@dataclass
class LinkCounters:
    rejected: Counter = field(default_factory=Counter)
    accepted: int = 0
    peer_state: int = -1

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


def _quiet(msg: str) -> None:
    pass


class StationLoop:
    """One station's control loop over an injected transport, device and (optional) sink.

    n_ticks: rows preallocated for the telemetry tables (`table`, `link`, filled by tick index).
    wire_offset_s: added to the station's time on the wire (a simulation whose clock starts at
      t = 0 uses it, since a zero send time is invalid on the wire) and taken off again from the
      peer's samples before the station sees them.
    key, peer_key: common.auth sender keys of this station and of its peer; with None the tags
      are all zeros and not checked (--insecure).
    operator_key: the sender key of this station's operator commands (common.wire.operator_role);
      with None their tags are not checked (--insecure).
    wire_epoch: this run's epoch on the wire (default: random), so that the peer rejects the
      messages of an earlier run of this station as replays.
    signer: common.auth.Signer of this station: its operating_state is signed (None: not).
    warn: where rejections are reported (one line each, rate-limited); info: other notices.
    """

    def __init__(
        self,
        role: RoleSpec,
        station: Any,
        device: Any,
        transport: Transport,
        n_ticks: int,
        *,
        station_id: int | None = None,
        peer_id: int | None = None,
        clock: Callable[[], float] | None = None,
        sink: Any = None,
        scene: Callable[[], np.ndarray | None] | None = None,
        wire_offset_s: float = 0.0,
        key: auth.SenderKey | None = None,
        peer_key: auth.SenderKey | None = None,
        operator_key: auth.SenderKey | None = None,
        wire_epoch: int | None = None,
        signer: auth.Signer | None = None,
        warn: Callable[[str], None] = _quiet,
        info: Callable[[str], None] = _quiet,
    ) -> None:
        self.role, self.station, self.device, self.tp = role, station, device, transport
        self.station_id = role.station_id if station_id is None else station_id
        self.peer_id = role.peer_id if peer_id is None else peer_id
        self.clock, self.sink, self.scene = clock, sink, scene
        self.wire_offset_s = wire_offset_s
        self.key, self.peer_key, self.operator_key = key, peer_key, operator_key
        self.wire_epoch = (secrets.randbits(64) or 1) if wire_epoch is None else wire_epoch
        self.warn, self.info = warn, info
        self.signer = signer
        self.filter = LinkFilter(LinkBounds.of(station.safety))
        self.operator_filter = OperatorFilter(self.wire_epoch)
        self.binding = PeerBinding()
        self._seen: dict[int, float] = {}  # peer epochs of verified states (the handshake)
        own, tp = self.wire_epoch, transport
        self._admissions = (
            Admission(role.peer_kind, own, peer_key, self.filter.admissible),
            Admission(wire.Kind.STATE, own, peer_key, seen=self._seen),
            Admission(wire.Kind.OPERATOR, own, operator_key),
            Admission(wire.Kind.HEART, own, peer_key),
        )
        self._boxes = (tp.sample_in, tp.state_in, tp.operator_in, tp.heart_in)
        for box, adm in zip(self._boxes, self._admissions, strict=True):
            box.admit = adm
            box.discard()  # what arrived before the loop was built was checked by nobody
        self._merged: Counter = Counter()  # the callbacks' counts already in self.counters
        self._merged_n = 0
        self.ack: tuple[int, int, str, int] = (0, 0, "", 0)  # the last operator command taken
        self._ack_new = False  # announce the state this tick (a command was taken)
        self._operator_dropped = 0  # queue overflows already counted
        self.counters = LinkCounters()
        self.n_station = role.layout.width
        self.table = np.full((n_ticks, self.n_station), np.nan)
        self.link = np.full((n_ticks, LINK_LAYOUT.width), np.nan)
        self.row = np.empty(self.n_station + len(LINK_FIELDS))  # station row + link row (sink)
        self.done = 0  # ticks whose rows are written
        self.state_seq = 0
        self.heart_seq = 0
        self._heart_out = getattr(station, "heart_message", None)  # the slave sends kind 5 ...
        self._heart_in = getattr(station, "peer_heart", None)  # ... and the console takes it
        self.peer_losses = 0
        self.commands: list[str] = []
        self._peer_alive = False
        self._logged: dict[str, float] = {}  # reason -> last log time [s]
        self._logged_count: dict[str, int] = {}
        self._tau: np.ndarray | None = None

    # ------------------------------------------------------------------------------ one tick
    def tick(self, k: int, now: float, lateness_s: float = math.nan) -> None:
        """Tick k at time `now` [s]: sense, step and publish, then actuate and record."""
        tau = self.sense(k, now)
        self.actuate(tau)
        lr = self.link[k]
        lr[5] = lateness_s * 1e6
        lr[6] = (self.clock() - now) * 1e6 if self.clock is not None else math.nan
        if self.sink is not None:
            row, nst = self.row, self.n_station
            row[:nst] = self.table[k]
            row[nst:] = lr[1:]
            scene = self.scene() if self.scene is not None and k % SCENE_PERIOD_TICKS == 0 else None
            self.sink.push(now, row, scene)

    def sense(self, k: int, now: float) -> np.ndarray:
        """Everything of tick k up to the device write: returns the joint torques to apply."""
        t_wire = now + self.wire_offset_s
        sample, lat = self._receive(t_wire)
        if self._supervise_peer():
            sample, lat = None, math.nan  # it predates the loss: the station must not refresh on it
        reading = self.device.read()
        tau, out, srow = self.station.step(now, reading, sample)
        period = k % STATE_PERIOD_TICKS == 0
        if period:
            self.binding.turn(t_wire, self._seen)
        to = self.binding.address(t_wire, self._seen)
        if self.wire_offset_s:
            out = _with_t_send(out, out.t_send + self.wire_offset_s)
        self.tp.publish(self.role.encode(out, self.station_id, self.wire_epoch, self.key, to))
        if period or self._ack_new:
            self._ack_new = False
            self.state_seq += 1
            self.tp.publish_state(
                wire.encode_state(
                    self.state_seq, t_wire, out.state, self.station_id, self.wire_epoch, self.key,
                    to_epoch=to, ack=self.ack, signer=self.signer,
                )
            )  # fmt: skip
        heart = self._heart_out
        if heart is not None and k % HEART_PERIOD_TICKS == 0:
            self.heart_seq += 1
            msg = heart(self.heart_seq, t_wire)
            self.tp.publish_heart(
                wire.encode_heart(msg, out.state, self.station_id, self.wire_epoch, self.key, to)
            )
        self.table[k] = srow
        lr = self.link[k]
        lr[0] = now
        lr[1] = 1.0 if self.tp.peer_alive else 0.0
        lr[2] = lat * 1e3
        lr[3] = self.counters.rejected_total
        lr[4] = self.counters.peer_state
        self.done = k + 1
        return tau

    def actuate(self, tau: np.ndarray) -> None:
        """The device write of the tick (a simulated device advances its physics here)."""
        self.device.write(tau)

    # ------------------------------------------------------------------------------ receive
    def _receive(self, t_wire: float) -> tuple[Any, float]:
        a = self._admissions
        if a[0].n + a[1].n + a[2].n + a[3].n != self._merged_n:
            self._merge_admissions(t_wire)
        got = self.tp.sample_in.take()
        self._receive_state()
        self._receive_heart()
        if got is None:
            return None, math.nan
        buf, t_recv = got
        try:  # the tag was checked on receipt (common.admission)
            sample = self.role.decode(buf, self.peer_id)
            epoch = wire.epoch_of(buf)
            self.filter.check(epoch, sample.seq, sample.t_send, t_recv)
        except wire.WireError as exc:
            self._reject(exc, t_recv)
            return None, math.nan
        self.binding.fresh(epoch, t_recv)
        self.counters.accepted += 1
        lat = t_recv - sample.t_send
        if self.wire_offset_s:
            sample = _with_t_send(sample, sample.t_send - self.wire_offset_s)
        return sample, lat

    def _reject(self, exc: wire.WireError, now: float, n: int = 1) -> None:
        """Count n rejected messages by reason; report at most once per second per reason."""
        c = self.counters
        c.rejected[exc.reason] += n
        if now - self._logged.get(exc.reason, -math.inf) >= 1.0:
            n = c.rejected[exc.reason] - self._logged_count.get(exc.reason, 0)
            self._logged[exc.reason], self._logged_count[exc.reason] = now, c.rejected[exc.reason]
            self.warn(f"bht {self.role.name}: rejected {n} message(s) ({exc.reason}): {exc}")

    def _supervise_peer(self) -> bool:
        """Liveliness loss (peer killed) -> the station treats the link as lost at once (a
        restarted peer's new epoch is taken by the link filter once its samples confirm it);
        operator commands (pedal / buttons) -> engage, clutch, reset. True on the tick the peer
        was lost."""
        alive = self.tp.peer_alive
        lost = self._peer_alive and not alive
        if lost:
            self.station.peer_lost()
            self.peer_losses += 1
        self._peer_alive = alive
        self._operator_commands()
        return lost

    def _operator_commands(self) -> None:
        """Apply the waiting operator commands in arrival order (at most OPERATOR_PER_TICK)."""
        q = self.tp.operator_in
        if q.dropped != self._operator_dropped:
            n, self._operator_dropped = q.dropped - self._operator_dropped, q.dropped
            exc = wire.WireError("overflow", f"the operator queue was full ({q.bound} waiting)")
            self._reject(exc, q.clock(), n)
        for _ in range(OPERATOR_PER_TICK):
            got = q.take()
            if got is None:
                return
            buf, t_recv = got  # t_recv on the wire's time base, as the command's t_send
            try:  # the tag was checked on receipt (common.admission)
                cmd = wire.decode_operator(buf, self.role.name, self.station_id)
                self.operator_filter.check(cmd.epoch, cmd.seq, cmd.target_epoch, cmd.t_send, t_recv)
            except wire.WireError as exc:
                self._reject(exc, t_recv)
                continue
            getattr(self.station, cmd.command)()
            self.commands.append(cmd.command)
            result = wire.ACK_APPLIED
            if cmd.command == "engage" and getattr(self.station, "presence", None) is False:
                result = wire.ACK_REFUSED
                self.info("engage refused: the hand-presence sensor reports no hand on the handle")
            else:
                self.info(f"operator command {cmd.command!r} applied (sender {cmd.epoch:#018x})")
            self.ack, self._ack_new = (cmd.epoch, cmd.seq, cmd.command, result), True

    def _receive_heart(self) -> None:
        """The slave's heart-rate message -> the console (``peer_heart``); a change of the band
        warning is reported on the console's terminal (info)."""
        take = self._heart_in
        if take is None:
            return
        got = self.tp.heart_in.take()
        if got is None:
            return
        buf, t_recv = got
        try:  # tag, run and seq were checked on receipt (common.admission)
            if wire.epoch_of(buf) != self.binding.epoch:
                raise wire.WireError("new_epoch", "heart rate of a slave run this console is not "
                                     "bound to")  # fmt: skip
            msg = wire.decode_heart(buf, self.peer_id)
            before = take(msg)
        except wire.WireError as exc:
            self._reject(exc, t_recv)
            return
        except Exception as exc:  # the peer-heart path never kills the loop: the message is ignored
            self._reject(
                wire.WireError("heart", f"not taken ({type(exc).__name__}: {exc})"), t_recv
            )
            return
        if msg.warning != before:
            self.info(heart_notice(msg))

    def _receive_state(self) -> None:
        got = self.tp.state_in.take()
        if got is None:
            return
        try:  # stored only if addressed to this run, with a valid tag (common.admission)
            msg = wire.decode_state(got[0], self.tp.peer, self.peer_id)
        except wire.WireError as exc:
            self._reject(exc, got[1])
            return
        self.binding.fresh(msg.epoch, got[1])
        self.counters.peer_state = int(msg.state)

    def bind(self, peer_epoch: int) -> None:
        """Address the peer run `peer_epoch` from the first tick on, for a driver that knows it
        (the lockstep simulation: both loops are its own), as a pair over Zenoh does once their
        states have met."""
        self.binding.fresh(peer_epoch, math.inf)

    def _merge_admissions(self, now: float) -> None:
        """Move what the receive callbacks rejected since the last call into the counts (and the
        rate-limited log), by reason."""
        self._merged_n = sum(a.n for a in self._admissions)  # (more may come while we copy)
        total: Counter = Counter()
        for adm in self._admissions:
            total.update(adm.rejected.copy())
        for reason, n in total.items():
            new = n - self._merged[reason]
            if new > 0:
                self._merged[reason] = n
                self._reject(wire.WireError(reason, "rejected on receipt"), now, new)

    # ------------------------------------------------------------------------------ results
    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        """The station and link rows of the ticks done."""
        return self.table[: self.done], self.link[: self.done]

    def link_summary(self) -> dict[str, Any]:
        """Link figures of the run: latency percentiles, message counts, rejections by reason."""
        self._merge_admissions(math.inf)
        link = self.link[: self.done]
        lat = link[:, 2] if link.size else np.zeros(0)
        lat = lat[np.isfinite(lat)] * 1e3  # [us]
        pct = (lambda q: float(np.percentile(lat, q))) if lat.size else (lambda q: math.nan)
        c, tp = self.counters, self.tp
        return {
            "latency_p50_us": pct(50),
            "latency_p99_us": pct(99),
            "latency_max_us": float(lat.max()) if lat.size else math.nan,
            "messages_sent": tp.sent,
            "messages_received": tp.sample_in.received,
            "messages_accepted": c.accepted,
            "messages_overwritten": tp.sample_in.overwritten,
            "seq_gaps": self.filter.gaps,
            "streams_adopted": self.filter.adopted,
            "streams_reverted": self.filter.reverted,
            "peer_epoch": f"{self.binding.epoch:#018x}",
            "rejected_total": c.rejected_total,
            "rejected": dict(c.rejected),
            "peer_alive_at_end": tp.peer_alive,
            "peer_losses": self.peer_losses,
            "operator_commands": list(self.commands),
            "link_up_fraction": float(np.mean(link[:, 1])) if link.size else 0.0,
        }

    def station_summary(self) -> dict[str, Any]:
        """Safety counters of the station and the share of ticks spent in each operating state."""
        st, table = self.station, self.table[: self.done]
        out = {k: getattr(st, k) for k in ("link_losses", "alarm_events") if hasattr(st, k)}
        out["final_state"] = OperatingState(int(st.state)).name
        if "state" in st.layout.slices and len(table):
            states = st.layout.get(table, "state")[:, 0]
            out["state_fraction"] = {
                OperatingState(int(v)).name: float(np.mean(states == v)) for v in np.unique(states)
            }
        return out


def bind_pair(a: StationLoop, b: StationLoop) -> None:
    """Two loops of one process (the lockstep simulation) address each other's run from tick 0."""
    a.bind(b.wire_epoch)
    b.bind(a.wire_epoch)


def _with_t_send(msg: Any, t_send: float) -> Any:
    """``msg._replace(t_send=t_send)`` for the samples (seq, t_send, ...), without _replace's
    keyword machinery (a third of its cost, twice per tick and station)."""
    return type(msg)(msg[0], t_send, *msg[2:])
