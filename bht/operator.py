"""`bht operator`: send an operator command (the console's pedal and buttons, the slave's reset)
and wait for the station's acknowledgement.

    bht operator --session S console engage|clutch|reset (--key-file F | --insecure)
                 [--zenoh-config F | --connect EP] [--wait S]
    bht operator --session S slave reset (--key-file F | --insecure) ...

--key-file is the operator key file that `bht certs` writes (operator.key: the operator root key
and the stations' public keys, nothing that could forge a station's message) or, on a station's
own host, the session key file. The command is one kind-4 wire message put on
`bht/<session>/<station>/operator` (docs/protocol.md, Operator commands): tagged under the key of
`<station>-operator`, addressed to the station run whose signed operating_state it has just
received (that message's epoch and station id), with an epoch of its own and the station's clock
as estimated from that message. If states of more than one run arrive within one state period
of the first (a replay of an earlier run's beside the live one), one command goes to each, with
its own seq: only a running station can apply the one addressed to it. A copy replayed later, for another run of the station or after
another `bht operator` run, is refused by the station.

A pedal press must not vanish: the command is sent only once Zenoh reports a subscriber on the
station's operator key and a fresh, validly signed operating_state of the station has arrived,
with reliable, blocking delivery at the interactive priority. Then the tool waits for a signed
operating_state that acknowledges it (the station echoes the sender epoch and seq of the last
command it took, and whether it applied it): it prints the acknowledgement and exits 0; a
station that refused the command (engage with no hand on the handle) exits 1; no station within
--wait, or no acknowledgement within --wait after sending, exits 2 with the reason.
"""

from __future__ import annotations

import argparse
import math
import secrets
import time
from pathlib import Path

from bht.cliutil import write_line
from bht.keys import read_operator_keys
from common import auth, wire
from common.errors import BhtError, ConfigError
from common.messages import OperatingState

# Zenoh is imported when a command is really sent: bht/cli.py imports this module to build every
# command's parser, and `bht --help` should not start loading Zenoh.

DEFAULT_CONNECT = {"console": "tcp/127.0.0.1:7450", "slave": "tcp/127.0.0.1:7451"}


def add_arguments(p: argparse.ArgumentParser):
    p.add_argument("station", choices=("console", "slave"), help="which station")
    p.add_argument("cmd", metavar="command", help="console: engage, clutch or reset; slave: reset")
    p.add_argument("--session", default="demo", help="session name (default demo)")
    p.add_argument("--zenoh-config", help="Zenoh JSON5 config (e.g. behind a router)")
    p.add_argument("--connect", help="endpoint of the station (default: its loopback port)")
    p.add_argument(
        "--wait",
        type=float,
        default=5.0,
        metavar="S",
        help="seconds to wait for the station to be reachable before giving up (default 5)",
    )
    p.add_argument(
        "--key-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="operator.key from `bht certs` (or the session key, 0600): the command is tagged with "
        "a key derived from it and the acknowledgement checked against the station's public key",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="send an unauthenticated command (only a station run with --insecure takes it)",
    )
    return run


def command_keys(
    station: str, session: str, key_file: Path | None, insecure: bool
) -> tuple[auth.SenderKey | None, auth.Verifier | None]:
    """(the key that tags `station`'s operator commands, the verifier of the station's signed
    operating_state) from the key file, or (None, None) with --insecure."""
    if key_file is None:
        if not insecure:
            raise BhtError(
                "no --key-file: refusing to send an unauthenticated command (give operator.key "
                "from bht certs, or --insecure for stations run with --insecure)"
            )
        write_line("bht operator: WARNING: --insecure: the command is NOT authenticated")
        return None, None
    if insecure:
        raise BhtError("--key-file and --insecure exclude each other")
    keys = read_operator_keys(key_file)
    wire.validate_session(session)
    role = wire.operator_role(station)
    return (
        auth.SenderKey(auth.operator_key(keys.root, session, role)),
        auth.Verifier(keys.public[station], session, station),
    )


def run(args: argparse.Namespace) -> int:
    import zenoh

    from runtime.zenoh_transport import open_session, zenoh_message

    if not (math.isfinite(args.wait) and 0.0 < args.wait <= 600.0):
        raise ConfigError(f"--wait must be a number of seconds in (0, 600]; got {args.wait}")
    word = args.cmd.strip().lower()
    try:
        wire.operator_code(word, args.station)
        key = wire.key_operator(args.session, args.station)
    except wire.WireError as exc:
        raise ConfigError(str(exc)) from None
    op_key, verifier = command_keys(args.station, args.session, args.key_file, args.insecure)
    if args.zenoh_config:
        try:
            conf = zenoh.Config.from_file(args.zenoh_config)
        except Exception as exc:  # zenoh raises its own error type
            raise ConfigError(
                f"--zenoh-config {args.zenoh_config!r}: {zenoh_message(exc)}"
            ) from None
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("listen/endpoints", "[]")
        ep = args.connect or DEFAULT_CONNECT[args.station]
        conf.insert_json5("connect/endpoints", f'["{ep}"]')
    session = open_session(conf, "operator")
    state = StateWatch(args.station, verifier)
    try:
        pub = session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.INTERACTIVE_HIGH,
            reliability=zenoh.Reliability.RELIABLE,
            express=True,
        )
        sub = session.declare_subscriber(wire.key_state(args.session, args.station), state.callback)
        end = time.monotonic() + args.wait
        if not _wait_matching(pub, end):
            raise BhtError(
                f"no {args.station} station of session {args.session!r} is listening "
                f"on {key} after {args.wait:g} s; nothing was sent (is it running, with this "
                "--session, and is the endpoint or config the one it uses?)"
            )
        t0 = time.monotonic()
        if not state.wait_fresh(t0, end):
            raise BhtError(state.why_none(args.session, args.wait))
        time.sleep(RUNS_SETTLE_S)  # every run announcing itself: a live one, a replayed one
        epoch = secrets.randbits(64) or 1
        sent = send_commands(pub, word, args.station, epoch, op_key, state.runs(t0))
        ack = state.wait_ack(epoch, sent, max(end, time.monotonic() + ACK_WAIT_MIN_S))
        sub.undeclare()
    finally:
        session.close()
    if ack is None:
        runs = ", ".join(f"{e:#018x}" for e in sent)
        raise BhtError(
            f"no acknowledgement of {word!r} from the {args.station} station within "
            f"{args.wait:g} s: it was sent to the station run(s) {runs} whose operating_state "
            "arrived, and none took it (the station stopped, or that state was a replay of an "
            "earlier run); check the station and send it again"
        )
    how = "applied" if ack.ack_result == wire.ACK_APPLIED else "refused"
    line = (
        f"{args.station} {how} {word!r} (station run {ack.epoch:#018x}, now "
        f"{OperatingState(int(ack.state)).name})"
    )
    if how == "refused":
        reason = ": no hand on the handle (the hand-presence sensor)" if word == "engage" else ""
        write_line(f"bht operator: {line}{reason}")
        return 1
    print(line)
    return 0


ACK_WAIT_MIN_S = 1.0  # [s] the acknowledgement is waited for at least this long after sending
# [s] after the first fresh state, how long states of other runs are collected: a station states
# every 100 ms, so a live station beside a replayed run's states is seen within this
RUNS_SETTLE_S = 0.12
RUNS_MAX = 8  # station runs addressed at most by one press


def send_commands(pub, word: str, station: str, epoch: int, key, runs) -> dict[int, int]:  # type: ignore[no-untyped-def]
    """One command to each station run (newest state first), seq 1, 2, ... of sender `epoch`:
    {station epoch: seq}."""
    sent: dict[int, int] = {}
    for seq, (target, (msg, sid, t_local)) in enumerate(runs[:RUNS_MAX], 1):
        t_station = msg.t_send + (time.monotonic() - t_local)  # that station's clock, now
        pub.put(wire.encode_operator(word, station, seq, t_station, sid, epoch, target, key))
        sent[target] = seq
    return sent


class StateWatch:
    """The station's operating_state messages that verify under its public key (any with
    --insecure), newest per station run, with their local receive times (Zenoh's thread writes
    one dict entry per message, the main thread copies the dict)."""

    def __init__(self, station: str, verifier: auth.Verifier | None) -> None:
        self.station, self.verifier = station, verifier
        self.latest: dict[int, tuple[wire.StateMessage, int, float]] = {}  # epoch -> (msg, sid, t)
        self.bad = 0  # messages that did not decode (a wrong key, mostly)

    def callback(self, sample) -> None:
        buf, t = sample.payload.to_bytes(), time.monotonic()
        try:
            msg = wire.decode_state(buf, self.station, verifier=self.verifier)
        except wire.WireError:
            self.bad += 1
            return
        if len(self.latest) >= 64 and msg.epoch not in self.latest:
            return  # (a flood of made-up runs: the ones seen first are kept)
        self.latest[msg.epoch] = (msg, wire.HEADER.unpack_from(buf)[3], t)

    def runs(self, since: float) -> list[tuple[int, tuple[wire.StateMessage, int, float]]]:
        """The station runs whose state arrived after `since`, newest first."""
        got = [(e, v) for e, v in self.latest.copy().items() if v[2] >= since]
        return sorted(got, key=lambda ev: -ev[1][2])

    def wait_fresh(self, since: float, end: float) -> bool:
        """Whether a state message arrives after `since` (so its epoch is a running station's)."""
        while time.monotonic() < end:
            if self.runs(since):
                return True
            time.sleep(0.01)
        return False

    def wait_ack(self, epoch: int, sent: dict[int, int], end: float) -> wire.StateMessage | None:
        """The first state of an addressed run that acknowledges its command, or None by `end`."""
        while time.monotonic() < end:
            for target, seq in sent.items():
                got = self.latest.get(target)
                if got is not None and (got[0].ack_epoch, got[0].ack_seq) == (epoch, seq):
                    return got[0]
            time.sleep(0.01)
        return None

    def why_none(self, session: str, wait_s: float) -> str:
        what = f"no operating_state from the {self.station} station of session {session!r}"
        if self.bad:
            return (
                f"{what} verifies under the public key of --key-file ({self.bad} did not: "
                "another session key, or --insecure on one side only); nothing was sent"
            )
        return f"{what} within {wait_s:g} s; nothing was sent"


def _wait_matching(pub, end: float) -> bool:
    """True once Zenoh knows a subscriber matching the publisher's key (before `end`)."""
    while True:
        if pub.matching_status.matching:
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.01)
