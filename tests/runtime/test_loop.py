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
from common.messages import MasterSample
from common.messages import OperatingState as S
from console.role import CONSOLE
from runtime.loop import StationLoop
from runtime.transport import InProcessTransport
from sim.lockstep import ephemeral_keys
from sim.scenario import build_console, build_slave, load_config
from slave_station.role import SLAVE
from slave_station.station import LAYOUT as SL

DT = 1e-3
OFFSET = 1.0  # wire time = test time + 1 s (send times must be > 0 on the wire)


class Pair:
    """Console and slave loops over one in-process link, stepped like sim.lockstep."""

    def __init__(self, duration_s: float, overrides: tuple[str, ...] = ()) -> None:
        self.cfg = load_config("table1", [f"duration_s={duration_s}", *overrides])
        self.n = int(round(duration_s / DT))
        self.tc, self.ts = InProcessTransport.pair("console", "slave", 1)
        self.keys = ephemeral_keys()
        self.console, mdev = build_console(self.cfg)
        self.slave, sdev = build_slave(self.cfg)
        self.cl = self.console_loop(self.console, mdev)
        self.sl = StationLoop(SLAVE, self.slave, sdev, self.ts, self.n, wire_offset_s=OFFSET,
                              key=self.keys["slave"], peer_key=self.keys["console"],
                              operator_key=self.keys["slave-operator"])  # fmt: skip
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
            key: auth.SenderKey | None = None) -> bytes:  # fmt: skip
    """A master sample's wire bytes packed by hand (docs/protocol.md), any field settable, signed
    with `key` (a sender with the right key whose content is wrong: a glitch, not a forgery)."""
    body = wire.MASTER.pack(magic, version, kind, station, state, seq, t_send, epoch, *x, *v, *a, 0.0,
                            bytes(auth.TAG_SIZE))[: -auth.TAG_SIZE]  # fmt: skip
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
# console's key unless the case is about the tag
def _m(p: Pair, seq: int, t: float, **kw) -> bytes:
    kw.setdefault("epoch", p.cl.wire_epoch)
    kw.setdefault("key", p.keys["console"])
    return _master(seq, t, **kw)


CASES = {
    "length": lambda p, s, t: _m(p, s + 1, t)[:-1],
    "magic": lambda p, s, t: _m(p, s + 1, t, magic=b"XXXX"),
    "version": lambda p, s, t: _m(p, s + 1, t, version=wire.SCHEMA_VERSION + 1),
    "mac": lambda p, s, t: _m(p, s + 1, t, key=p.keys["slave"]),  # another sender's key
    "kind": lambda p, s, t: _m(p, s + 1, t, kind=int(wire.Kind.SLAVE)),
    "station": lambda p, s, t: _m(p, s + 1, t, station=7),
    "state": lambda p, s, t: _m(p, s + 1, t, state=9),
    "seq": lambda p, s, t: _m(p, 0, t),
    "time": lambda p, s, t: _m(p, s + 1, float("nan")),
    "epoch": lambda p, s, t: _m(p, s + 1, t, epoch=0),
    "nonfinite": lambda p, s, t: _m(p, s + 1, t, x=(float("nan"), 0.0, 0.0)),
    "position": lambda p, s, t: _m(p, s + 1, t, x=(2.0, 0.0, 0.0)),
    "velocity": lambda p, s, t: _m(p, s + 1, t, v=(0.0, 10.0, 0.0)),
    "acceleration": lambda p, s, t: _m(p, s + 1, t, a=(0.0, 0.0, 2000.0)),
    "new_epoch": lambda p, s, t: _m(p, s + 1, t, epoch=p.cl.wire_epoch ^ 1),
    "duplicate": lambda p, s, t: _m(p, s, t),
    "out_of_order": lambda p, s, t: _m(p, s - 1, t),
    "seq_jump": lambda p, s, t: _m(p, s + 10**6, t),
    "clock": lambda p, s, t: _m(p, s + 1, t + 1.0),  # stamped 1 s in the receiver's future
    "stale": lambda p, s, t: _m(p, s + 1, t - 1.0),  # sent 1 s before now: far beyond 50 ms
}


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
    # the station saw no new sample at tick k: its newest is one period old, not fresh
    assert age[k - 1] == 0.0 and age[k] == pytest.approx(DT)
    assert p.warnings and f"({reason})" in p.warnings[-1]


def test_a_bad_slave_force_is_rejected_by_the_console():
    p = Pair(1.0)
    p.run_to(0.5)
    k = p.i

    def inject(pp: Pair) -> None:
        if pp.i == k:
            s = pp.cl.filter.last + 1
            body = wire.SLAVE.pack(wire.MAGIC, wire.SCHEMA_VERSION, int(wire.Kind.SLAVE), 2,
                                   int(S.ENGAGED), s, pp.t_wire(), pp.sl.wire_epoch, 100.0,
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
    # an engage for an earlier run of the console, and one held back 1.2 s before its release
    _press(p, _command(p, "engage", 2, epoch=OP_EPOCH + 1, target=p.cl.wire_epoch ^ 1))
    _press(p, _command(p, "engage", 3, epoch=OP_EPOCH + 1, t_send=p.t_wire() - 1.2))
    assert p.cl.counters.rejected["replay"] == 2, p.cl.counters.rejected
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
    p = Pair(1.0)
    p.run_to(0.5)
    bound = p.tc.operator_in.bound
    words = ["clutch", "engage"] * bound
    _press(p, *(_command(p, w, k) for k, w in enumerate(words[: bound + 5], 1)))
    assert p.cl.counters.rejected["overflow"] == 5
    p.run_to(p.i * DT + bound * DT)  # at most OPERATOR_PER_TICK taken per tick
    assert p.cl.commands == words[:bound]  # the first `bound` of them, in order
    assert p.cl.counters.rejected_total == 5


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
    confirm = p.slave.safety.link_confirm
    # its first samples are a new stream: refused until `confirm` consecutive ones agree, then taken
    assert p.sl.counters.rejected["new_epoch"] == confirm - 1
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
    msg = wire.HeartRateMessage(1, p.t_wire(), 70.0, True, False, 0.0, 0.0, 60.0, 100.0)
    p.tc.heart_in.put(wire.encode_heart(msg, S.ENGAGED, 2, p.sl.wire_epoch), p.t_wire())
    p.run_to(0.6 + DT)
    assert p.cl.counters.rejected["mac"] == 1
