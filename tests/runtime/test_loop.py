"""runtime.StationLoop in-process: two loops over the in-process transport, driven tick by tick
by a test clock (tick i is at i * DT), with the real stations and simulated devices of table1.

What the real-time processes do to their link (filters, liveliness, operator commands, link loss
and re-engage) is checked here without processes or Zenoh; the subprocess tests keep what only
real processes show (signals, Zenoh, Rerun).
"""

from __future__ import annotations

import numpy as np
import pytest

from common import auth, wire
from common.linkfilter import SILENCE
from common.messages import MasterSample
from common.messages import OperatingState as S
from console.role import CONSOLE
from runtime.loop import StationLoop, bind_pair
from runtime.transport import InProcessTransport
from sim.lockstep import ephemeral_keys
from sim.scenario import build_console, build_slave, load_config
from slave_station.role import SLAVE
from slave_station.station import LAYOUT as SL

DT = 1e-3
OFFSET = 1.0  # wire time = test time + 1 s (send times must be > 0 on the wire)


class Pair:
    """Console and slave loops over one in-process link, stepped like sim.lockstep."""

    def __init__(
        self, duration_s: float, overrides: tuple[str, ...] = (), keys: dict | None = None
    ) -> None:
        self.cfg = load_config("table1", [f"duration_s={duration_s}", *overrides])
        self.n = int(round(duration_s / DT))
        self.tc, self.ts = InProcessTransport.pair("console", "slave", 1)
        self.keys = ephemeral_keys() if keys is None else keys
        self.console, mdev = build_console(self.cfg)
        self.slave, sdev = build_slave(self.cfg)
        self.cl = self.console_loop(self.console, mdev)
        self.sl = StationLoop(SLAVE, self.slave, sdev, self.ts, self.n, wire_offset_s=OFFSET,
                              key=self.keys["slave"], peer_key=self.keys["console"],
                              operator_key=self.keys["slave-operator"])  # fmt: skip
        bind_pair(self.cl, self.sl)  # as sim.lockstep: the handshake has its own tests
        self.i = 0
        self.warnings: list[str] = []
        self.sl.warn = self.cl.warn = self.warnings.append

    def console_loop(self, console, mdev) -> StationLoop:
        return StationLoop(CONSOLE, console, mdev, self.tc, self.n, wire_offset_s=OFFSET,
                           key=self.keys["console"], peer_key=self.keys["slave"],
                           operator_key=self.keys["console-operator"])  # fmt: skip

    def t_wire(self, i: int | None = None) -> float:
        return (self.i if i is None else i) * DT + OFFSET

    def run_to(self, t_end: float, before_sense=None) -> None:
        """Step both loops up to (not including) t_end; before_sense(pair) after each delivery."""
        while self.i < round(t_end / DT):
            i, t = self.i, self.i * DT
            self.tc.deliver(i, t + OFFSET)
            self.ts.deliver(i, t + OFFSET)
            if before_sense is not None:
                before_sense(self)
            tau_m, tau_s = self.cl.sense(i, t), self.sl.sense(i, t)
            self.cl.actuate(tau_m)
            self.sl.actuate(tau_s)
            self.i += 1

    def slave_col(self, name: str) -> np.ndarray:
        return SL.get(self.sl.table[: self.sl.done], name)[:, 0]


def _master(seq: int, t_send: float, x=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0), a=(0.0, 0.0, 0.0),
            station: int = 1, state: int = int(S.ENGAGED), version: int = wire.SCHEMA_VERSION,
            kind: int = int(wire.Kind.MASTER), magic: bytes = wire.MAGIC, epoch: int = 0,
            key: auth.SenderKey | None = None, to_epoch: int = 0) -> bytes:  # fmt: skip
    """A master sample's wire bytes packed by hand (docs/protocol.md), any field settable, signed
    with `key` (a sender with the right key whose content is wrong: a glitch, not a forgery)."""
    body = wire.MASTER.pack(magic, version, kind, station, state, seq, t_send, epoch, to_epoch, *x,
                            *v, *a, 0.0, bytes(auth.TAG_SIZE))[: -auth.TAG_SIZE]  # fmt: skip
    return body + (key.tag(body) if key is not None else bytes(auth.TAG_SIZE))


OP_EPOCH = 0x0BE5_0000_0000_0001  # a `bht operator` run's epoch
CODES = {"engage": 1, "clutch": 2, "reset": 3}  # docs/protocol.md, kind 4


def _command(p: Pair, word: str, seq: int, epoch: int = OP_EPOCH, key="console-operator",
             target: int | None = None, t_send: float | None = None, code: int | None = None,
             ) -> bytes:  # fmt: skip
    """An operator command for the console packed by hand (docs/protocol.md, kind 4), signed
    with p.keys[key] (None: a zero tag), for the console's run `target` (default: its own)."""
    target = p.cl.wire_epoch if target is None else target
    t_send = p.t_wire() if t_send is None else t_send
    body = wire.OPERATOR.pack(wire.MAGIC, wire.SCHEMA_VERSION, 4, 1, 0, seq, t_send, epoch, target,
                              CODES[word] if code is None else code, bytes(16))[:56]  # fmt: skip
    return body + (p.keys[key].tag(body) if key is not None else bytes(16))


def _press(p: Pair, *payloads: bytes) -> None:
    """Queue the payloads for the console and run one tick."""
    for b in payloads:
        p.tc.operator_in.put(b, p.t_wire())
    p.run_to((p.i + 1) * DT)


def _last_seq(p: Pair) -> int:
    return p.sl.filter.last


# each: reason -> payload from (the pair, the last accepted seq, wire time now); signed with the
# console's key unless the case is about the tag; seq last + 2 where the case is the content, so
# that it is newer than the genuine sample (last + 1) delivered in the same tick
def _m(p: Pair, seq: int, t: float, **kw) -> bytes:
    kw.setdefault("epoch", p.cl.wire_epoch)
    kw.setdefault("key", p.keys["console"])
    kw.setdefault("to_epoch", p.sl.wire_epoch)
    return _master(seq, t, **kw)


CASES = {
    "length": lambda p, s, t: _m(p, s + 2, t)[:-1],
    "magic": lambda p, s, t: _m(p, s + 2, t, magic=b"XXXX"),
    "version": lambda p, s, t: _m(p, s + 2, t, version=wire.SCHEMA_VERSION + 1),
    "peer_epoch": lambda p, s, t: _m(p, s + 2, t, to_epoch=p.sl.wire_epoch ^ 1),  # another run's
    "mac": lambda p, s, t: _m(p, s + 2, t, key=p.keys["slave"]),  # another sender's key
    "kind": lambda p, s, t: _m(p, s + 2, t, kind=int(wire.Kind.SLAVE)),
    "station": lambda p, s, t: _m(p, s + 2, t, station=7),
    "state": lambda p, s, t: _m(p, s + 2, t, state=9),
    "seq": lambda p, s, t: _m(p, 0, t),
    "time": lambda p, s, t: _m(p, s + 2, float("nan")),
    "epoch": lambda p, s, t: _m(p, s + 2, t, epoch=0),
    "nonfinite": lambda p, s, t: _m(p, s + 2, t, x=(float("nan"), 0.0, 0.0)),
    "position": lambda p, s, t: _m(p, s + 2, t, x=(2.0, 0.0, 0.0)),
    "velocity": lambda p, s, t: _m(p, s + 2, t, v=(0.0, 10.0, 0.0)),
    "acceleration": lambda p, s, t: _m(p, s + 2, t, a=(0.0, 0.0, 2000.0)),
    "new_epoch": lambda p, s, t: _m(p, s + 2, t, epoch=p.cl.wire_epoch ^ 1),
    "duplicate": lambda p, s, t: _m(p, s, t),
    "out_of_order": lambda p, s, t: _m(p, s - 1, t),
    "seq_jump": lambda p, s, t: _m(p, s + 10**6, t),
    "clock": lambda p, s, t: _m(p, s + 2, t + 1.0),  # stamped 1 s in the receiver's future
    "stale": lambda p, s, t: _m(p, s + 2, t - 1.0),  # sent 1 s before now: far beyond 50 ms
}


# rejected by the receive callback (common.admission) before it is stored: the genuine sample of
# the same tick stays in the mailbox and reaches the slave
ON_RECEIPT = {"length", "magic", "version", "peer_epoch", "mac", "seq", "epoch", "duplicate",
              "out_of_order"}  # fmt: skip


@pytest.mark.parametrize("reason", list(CASES))
def test_a_bad_master_sample_is_rejected_by_its_reason_and_never_reaches_the_slave(reason):
    p = Pair(1.0)
    p.run_to(0.5)
    before = p.sl.counters.rejected_total
    k = p.i

    def inject(pp: Pair) -> None:
        if pp.i == k:  # replaces the genuine sample delivered this tick (latest value wins)
            pp.ts.sample_in.put(CASES[reason](pp, _last_seq(pp), pp.t_wire()), pp.t_wire())

    p.run_to(0.5 + 3 * DT, inject)
    assert p.sl.counters.rejected[reason] == 1
    assert p.sl.counters.rejected_total == before + 1
    age = p.slave_col("master_age")
    if reason in ON_RECEIPT:  # it never displaced the genuine sample delivered before it
        assert age[k - 1] == 0.0 and age[k] == 0.0
    else:  # it replaced it (latest value wins) and was rejected: no new sample at tick k
        assert age[k - 1] == 0.0 and age[k] == pytest.approx(DT)
    assert p.warnings and f"({reason})" in p.warnings[-1]


def test_a_bad_slave_force_is_rejected_by_the_console():
    p = Pair(1.0)
    p.run_to(0.5)
    k = p.i

    def inject(pp: Pair) -> None:
        if pp.i == k:
            s = pp.cl.filter.last + 2  # newer than the genuine sample delivered this tick
            body = wire.SLAVE.pack(wire.MAGIC, wire.SCHEMA_VERSION, int(wire.Kind.SLAVE), 2,
                                   int(S.ENGAGED), s, pp.t_wire(), pp.sl.wire_epoch,
                                   pp.cl.wire_epoch, 100.0,
                                   *[0.0] * 9, bytes(auth.TAG_SIZE))[: -auth.TAG_SIZE]  # fmt: skip
            pp.tc.sample_in.put(body + pp.keys["slave"].tag(body), pp.t_wire())

    p.run_to(0.5 + 2 * DT, inject)
    assert p.cl.counters.rejected["force"] == 1


def test_the_wire_codec_round_trips_the_stations_samples():
    """What the loop publishes decodes to the station's own sample (offset on the wire only)."""
    p = Pair(0.2)
    p.run_to(0.1)
    got = p.ts.sample_in._latest
    assert got is not None
    m = wire.decode_master(got[0], 1, key=p.keys["console"])  # the tag verifies
    assert wire.epoch_of(got[0]) == p.cl.wire_epoch
    assert m.t_send == pytest.approx((p.i - 2) * DT + OFFSET, abs=1e-12)  # sent a tick before
    assert isinstance(m, MasterSample) and m.state == S.ENGAGED


def test_an_unknown_operator_command_is_rejected_and_a_known_one_acts():
    p = Pair(1.0)
    p.run_to(0.5)
    _press(p, _command(p, "engage", 1, code=9))
    assert p.cl.counters.rejected["operator"] == 1 and p.console.state == S.ENGAGED
    _press(p, _command(p, "clutch", 2))
    assert p.console.state == S.PAUSED and p.cl.commands == ["clutch"]


def test_two_commands_in_one_tick_are_both_applied_in_order():
    """A latest-value mailbox kept only the second of two presses within one control period."""
    p = Pair(1.0)
    p.run_to(0.5)
    _press(p, _command(p, "clutch", 1), _command(p, "engage", 2))
    assert p.cl.commands == ["clutch", "engage"] and p.console.state == S.ENGAGED
    _press(p, _command(p, "engage", 3), _command(p, "clutch", 4))  # the other order: paused
    assert p.cl.commands[2:] == ["engage", "clutch"] and p.console.state == S.PAUSED
    assert p.cl.counters.rejected_total == 0


def test_a_replayed_or_out_of_order_or_late_command_is_rejected():
    p = Pair(1.0)
    p.run_to(0.5)
    clutch, engage, clutch2 = (_command(p, w, k) for k, w in enumerate(["clutch", "engage",
                                                                         "clutch"], 1))  # fmt: skip
    _press(p, clutch, engage, clutch2)
    assert p.cl.commands == ["clutch", "engage", "clutch"] and p.console.state == S.PAUSED
    _press(p, engage)  # the same bytes again: seq 2 after seq 3
    _press(p, clutch2)  # seq 3 again
    assert p.cl.counters.rejected["out_of_order"] == 1
    assert p.cl.counters.rejected["duplicate"] == 1
    # a later `bht operator` run (new epoch) is taken; then the earlier run's engage is a replay
    _press(p, _command(p, "reset", 1, epoch=OP_EPOCH + 1))
    _press(p, _command(p, "engage", 4))
    assert p.cl.counters.rejected["replay"] == 1
    # an engage for an earlier run of the console (refused on receipt: not addressed to this run),
    # and one held back 1.2 s before its release
    _press(p, _command(p, "engage", 2, epoch=OP_EPOCH + 1, target=p.cl.wire_epoch ^ 1))
    _press(p, _command(p, "engage", 3, epoch=OP_EPOCH + 1, t_send=p.t_wire() - 1.2))
    assert p.cl.counters.rejected["peer_epoch"] == 1, p.cl.counters.rejected
    assert p.cl.counters.rejected["stale"] == 1, p.cl.counters.rejected
    assert p.cl.commands == ["clutch", "engage", "clutch", "reset"]
    assert p.console.state == S.PAUSED  # no replayed or late engage acted
    _press(p, _command(p, "engage", 4, epoch=OP_EPOCH + 1))  # the real next press does
    assert p.console.state == S.ENGAGED


def test_an_unsigned_or_wrongly_signed_command_is_rejected():
    p = Pair(1.0)
    p.run_to(0.5)
    _press(p, _command(p, "clutch", 1, key=None))  # no key: a zero tag
    _press(p, _command(p, "clutch", 2, key="console"))  # the console's sample key
    _press(p, _command(p, "clutch", 3, key="slave-operator"))  # the slave's operator key
    _press(p, b"clutch")  # the old unauthenticated form
    assert p.cl.counters.rejected["mac"] == 3 and p.cl.counters.rejected["version"] == 1
    assert p.cl.commands == [] and p.console.state == S.ENGAGED
    # the slave does not take a command signed for the console either
    p.ts.operator_in.put(_command(p, "reset", 1), p.t_wire())
    p.run_to((p.i + 1) * DT)
    assert p.sl.counters.rejected_total == 1 and p.sl.commands == []


def test_a_full_operator_queue_drops_the_newest_and_counts_them():
    """bound + 5 commands of as many `bht operator` runs in one tick: the newest 5 dropped."""
    p = Pair(1.0)
    p.run_to(0.5)
    bound = p.tc.operator_in.bound
    words = ["clutch", "engage"] * bound
    _press(p, *(_command(p, w, 1, epoch=OP_EPOCH + k) for k, w in enumerate(words[: bound + 5])))
    assert p.cl.counters.rejected["overflow"] == 5
    p.run_to(p.i * DT + bound * DT)  # at most OPERATOR_PER_TICK taken per tick
    assert p.cl.commands == words[:bound]  # the first `bound` of them, in order
    # (each later sender epoch retires the one before: the order is the arrival order)
    assert p.cl.counters.rejected_total == 5


def test_one_sender_holds_at_most_per_sender_places_in_the_operator_queue():
    """A key holder's burst of one sender epoch cannot crowd out the other senders' commands."""
    p = Pair(1.0)
    p.run_to(0.5)
    per = p.tc.operator_in.per_sender
    burst = [_command(p, w, k) for k, w in enumerate(["clutch", "engage"] * 20, 1)]
    _press(p, *burst, _command(p, "clutch", 1, epoch=OP_EPOCH + 1))
    p.run_to(p.i * DT + 3 * DT)  # at most OPERATOR_PER_TICK taken per tick
    assert p.cl.counters.rejected["overflow"] == len(burst) - per
    assert p.cl.commands == ["clutch", "engage", "clutch", "engage"][:per] + ["clutch"]


def test_link_loss_pauses_the_slave_at_the_timeout_and_only_an_explicit_reengage_resumes():
    p = Pair(4.0)
    p.run_to(1.0)
    timeout = p.slave.safety.link_timeout_s
    p.tc.cut = True  # console -> slave dropped
    p.run_to(1.5)
    p.tc.cut = False
    p.run_to(2.0)
    state, age = p.slave_col("state"), p.slave_col("master_age")
    first_paused = int(np.argmax(state == S.PAUSED))
    # PAUSED exactly at the first tick whose newest sample is older than the timeout
    assert age[first_paused] > timeout and age[first_paused - 1] <= timeout
    assert np.all(state[first_paused:] == S.PAUSED)  # samples back, console still ENGAGED: held
    assert p.slave.link_losses == 1
    # the surgeon re-engages at the console: clutch, then engage
    p.tc.operator_in.put(_command(p, "clutch", 1), p.t_wire())
    p.run_to(2.2)
    k_engage = p.i
    p.tc.operator_in.put(_command(p, "engage", 2), p.t_wire())
    p.run_to(2.6)
    state = p.slave_col("state")
    assert p.cl.commands == ["clutch", "engage"]
    assert np.all(state[first_paused:k_engage] == S.PAUSED) and state[-1] == S.ENGAGED
    target = SL.get(p.sl.table[: p.sl.done], "kp_x_m")
    assert np.abs(np.diff(target, axis=0)).max() < 1e-3  # no reference step above 1 mm


def test_liveliness_loss_pauses_at_once_and_a_restarted_console_is_taken_once_confirmed():
    p = Pair(4.0)
    p.run_to(1.0)
    p.ts.peer_alive = False  # the console was killed: its token went, nothing more arrives
    p.tc.cut = True
    k = p.i
    p.run_to(1.0 + DT)
    # PAUSED on that very tick, though a sample sent before the kill arrived in it
    assert p.slave_col("state")[k] == S.PAUSED and p.sl.peer_losses == 1
    # a new console process on the same link: its own station, device and wire epoch, seq from 1
    p.console, mdev = build_console(p.cfg)
    p.cl = p.console_loop(p.console, mdev)
    p.tc.cut = False
    p.ts.peer_alive = True  # its token appears
    p.run_to(1.5)
    confirm, timeout = p.slave.safety.link_confirm, p.slave.safety.link_timeout_s
    # its first samples are a new stream: refused until `confirm` consecutive ones agree and the
    # old stream has been silent for SILENCE * link_timeout_s (a live stream is never replaced)
    n_silent = round(SILENCE * timeout / DT)
    assert max(confirm, n_silent) - 2 <= p.sl.counters.rejected["new_epoch"] <= n_silent
    assert p.sl.filter.adopted == 1 and p.sl.filter.epoch == p.cl.wire_epoch
    assert p.slave_col("master_age")[-1] == 0.0  # following the new console's samples
    assert p.slave.state == S.PAUSED  # but it needs an explicit re-engage


def test_a_replay_of_the_previous_console_after_a_restart_is_rejected():
    p = Pair(3.0)
    p.run_to(1.0)
    old = p.ts.sample_in._latest[0]  # a genuine sample of the first console
    p.console, mdev = build_console(p.cfg)
    p.cl = p.console_loop(p.console, mdev)  # restarted: new epoch
    p.run_to(1.2)
    assert p.sl.filter.epoch == p.cl.wire_epoch
    before = p.sl.counters.accepted
    k = p.i

    def replay(pp: Pair) -> None:
        if pp.i == k:  # in place of the genuine sample of tick k
            pp.ts.sample_in.put(old, pp.t_wire())

    p.run_to(1.2 + 2 * DT, replay)
    assert p.sl.counters.rejected["replay"] == 1
    assert p.sl.counters.accepted == before + 1  # only the genuine sample of the next tick
    assert p.slave_col("master_age")[k] == pytest.approx(DT)


def test_the_slave_band_warning_reaches_the_console_and_is_printed_once():
    """The slave's heart_rate message (kind 5, every 250 ticks, signed with its key): a warning
    set on the slave's band monitor shows in the console's row one tick after the next send, and
    the console prints one line naming the advised band (the slave's advised_design band); an
    unsigned one is rejected."""
    p = Pair(1.0)
    notices: list[str] = []
    p.cl.info = notices.append
    p.run_to(0.3)
    p.slave.band_state = p.slave.band_state._replace(warning=True, worst_bpm=150.0)
    p.run_to(0.6)
    warn = p.console.layout.get(p.cl.table[: p.cl.done], "hr_band_warning")[:, 0]
    assert not warn[:501].any() and warn[501:].all()  # sent at tick 500, seen at 501
    assert notices == [
        "heart rate out of the band the impedances were designed for (no estimate now); advised: "
        "bht tune --design --hr-min 60 --hr-max 160"
    ]
    assert p.slave.advised_design().heart_band.hr_max_bpm == 160.0
    msg = wire.HeartRateMessage(10**6, p.t_wire(), 70.0, True, False, 0.0, 0.0, 60.0, 100.0)
    p.tc.heart_in.put(wire.encode_heart(msg, S.ENGAGED, 2, p.sl.wire_epoch,
                                        to_epoch=p.cl.wire_epoch), p.t_wire())  # fmt: skip
    p.run_to(0.6 + DT)
    assert p.cl.counters.rejected["mac"] == 1


# ------------------------------------------------------------ binding to the receiver's run


class Unbound(Pair):
    """A Pair whose loops learn each other's run over the link, as two processes do."""

    def __init__(
        self, duration_s: float, overrides: tuple[str, ...] = (), keys: dict | None = None
    ) -> None:
        super().__init__(duration_s, overrides, keys)
        for loop in (self.cl, self.sl):
            loop.binding = type(loop.binding)()  # forget what bind_pair told them


def test_two_loops_bind_to_each_others_run_within_a_few_ticks():
    p = Unbound(0.3)
    p.run_to(0.3)
    assert p.sl.binding.epoch == p.cl.wire_epoch and p.cl.binding.epoch == p.sl.wire_epoch
    # only the first sample (sent before the peer's first state arrived), the peer's first state
    # (sent before it knew this station) and, to the console, the slave's first heart-rate
    # message (tick 0) were not addressed to this run
    assert p.sl.counters.rejected == {"peer_epoch": 2}
    assert p.cl.counters.rejected == {"peer_epoch": 3}
    assert p.slave.state == S.ENGAGED


def test_a_recording_of_an_earlier_run_neither_binds_nor_drives_the_slave():
    """Everything the console of an earlier run sent (its samples and states, recorded with the
    same session key) is put beside a new console's, every tick, from the slave's start: the slave
    binds to the new console only, takes none of the old samples (each refused on receipt as
    addressed to another slave run) and follows the new console."""
    old = Pair(0.5)
    recorded: list[tuple[bytes, bytes | None]] = []

    def record(pp: Pair) -> None:
        sample = pp.ts.sample_in._latest
        state = pp.ts.state_in._latest
        recorded.append((sample[0] if sample else b"", state[0] if state else None))

    old.run_to(0.5, record)
    p = Unbound(0.6, keys=old.keys)  # the same session key: the old messages' tags verify
    k = [0]

    def replay(pp: Pair) -> None:
        sample, state = recorded[k[0] % len(recorded)]
        k[0] += 1
        if sample:
            pp.ts.sample_in.put(sample, pp.t_wire())
        if state is not None:
            pp.ts.state_in.put(state, pp.t_wire())

    p.run_to(0.6, replay)
    assert p.sl.binding.epoch == p.cl.wire_epoch  # never the old console's
    assert old.cl.wire_epoch not in p.sl.filter.retired and p.sl.filter.epoch == p.cl.wire_epoch
    assert p.sl.counters.rejected["peer_epoch"] >= 500  # every old sample, refused on receipt
    assert p.sl.filter.adopted == 0 and p.slave.state == S.ENGAGED
    age = p.slave_col("master_age")
    assert age[10:].max() <= DT  # the new console's samples were never displaced


def test_a_heart_rate_band_out_of_range_is_refused_and_the_console_keeps_running():
    """A signed kind-5 message of the bound slave with a designed band below any HeartBand's, and
    one the console's station fails on (its re-design raises): each counted as `heart`, nothing
    else changes, and the console's loop goes on (heart_band.schedule on, as in issue 27)."""
    p = Pair(0.5, ("heart_band.schedule=true",))
    p.run_to(0.2)
    bad = wire.HeartRateMessage(10**6, p.t_wire(), 70.0, True, False, 0.0, 0.0, 5.0, 500.0)
    with pytest.raises(wire.WireError) as e:  # no encoder check: the decoder is the guard
        wire.decode_heart(wire.encode_heart(bad, S.ENGAGED, 2, 1))
    assert e.value.reason == "heart"
    p.tc.heart_in.put(wire.encode_heart(bad, S.ENGAGED, 2, p.sl.wire_epoch, p.keys["slave"],
                                        p.cl.wire_epoch), p.t_wire())  # fmt: skip
    p.run_to(0.2 + 2 * DT)
    assert p.cl.counters.rejected["heart"] == 1

    def fails(msg):
        raise ValueError("the re-design refuses this band")

    p.console.peer_heart = fails
    p.cl._heart_in = fails
    ok = wire.HeartRateMessage(10**6 + 1, p.t_wire(), 70.0, True, False, 0.0, 0.0, 120.0, 180.0)
    p.tc.heart_in.put(wire.encode_heart(ok, S.ENGAGED, 2, p.sl.wire_epoch, p.keys["slave"],
                                        p.cl.wire_epoch), p.t_wire())  # fmt: skip
    p.run_to(0.5)
    assert p.cl.counters.rejected["heart"] == 2
    assert p.cl.done == p.n and p.console.state == S.ENGAGED  # the loop went on to the end


def test_an_applied_command_is_acknowledged_in_the_next_state():
    """The console's state on the tick it took a command echoes its sender epoch and seq."""
    p = Pair(1.0)
    notices: list[str] = []
    p.cl.info = notices.append  # the station's terminal (bht console prints these lines)
    p.run_to(0.5)
    _press(p, _command(p, "clutch", 7))
    assert notices == [f"operator command 'clutch' applied (sender {OP_EPOCH:#018x})"]
    p.run_to((p.i + 1) * DT)  # the state published on that tick arrives at the next
    got = wire.decode_state(p.ts.state_in._latest[0], "console", 1, p.keys["console"])
    assert (got.ack_epoch, got.ack_seq, got.ack_command, got.ack_result) == (
        OP_EPOCH, 7, "clutch", wire.ACK_APPLIED,
    )  # fmt: skip
    assert got.to_epoch == p.sl.wire_epoch and got.epoch == p.cl.wire_epoch
