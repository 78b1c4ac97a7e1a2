"""`bht operator`: send an operator command (the console's pedal and buttons, the slave's reset).

    bht operator --session S console engage|clutch|reset (--key-file F | --insecure)
                 [--zenoh-config F | --connect EP] [--wait S]
    bht operator --session S slave reset (--key-file F | --insecure) ...

The command is one kind-4 wire message put on `bht/<session>/<station>/operator`
(docs/protocol.md, Operator commands): tagged under the key of `<station>-operator` derived from
the session key file (the stations' --key-file), addressed to the station run whose authenticated
operating_state it has just received (that message's epoch and station id), with an epoch of
its own, seq 1 and the station's clock as estimated from that message. The station applies it at
the start of its next control period. A copy replayed later, for another run of the station or
after another `bht operator` run, is refused by the station. With the secure deployment only the
station's own identity may put on its operator key (deploy/secure, docs/deploy.md).

A pedal press must not vanish: the command is sent only once Zenoh reports a subscriber on the
station's operator key and a fresh operating_state of the station has arrived (the station is up
and the route to it, through a router if any, is known), with reliable, blocking delivery at
the interactive priority. If no station answers within --wait seconds nothing is sent and the
command fails (exit code 2), saying so.
"""

from __future__ import annotations

import argparse
import math
import secrets
import time
from pathlib import Path

from bht.cliutil import write_line
from bht.keys import read_key_file
from common import auth, wire
from common.errors import BhtError, ConfigError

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
        help="the stations' session key (0600): the command is tagged with a key derived from it",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="send an unauthenticated command (only a station run with --insecure takes it)",
    )
    return run


def command_keys(
    station: str, session: str, key_file: Path | None, insecure: bool
) -> tuple[auth.SenderKey | None, auth.SenderKey | None]:
    """(the key that tags `station`'s operator commands, the station's own sample key, which
    verifies its operating_state) from the key file, or (None, None) with --insecure."""
    if key_file is None:
        if not insecure:
            raise BhtError(
                "no --key-file: refusing to send an unauthenticated command (give the stations' "
                "session key file, or --insecure for stations run with --insecure)"
            )
        write_line("bht operator: WARNING: --insecure: the command is NOT authenticated")
        return None, None
    if insecure:
        raise BhtError("--key-file and --insecure exclude each other")
    session_key = read_key_file(key_file)
    return (
        auth.SenderKey(auth.sender_key(session_key, session, wire.operator_role(station))),
        auth.SenderKey(auth.sender_key(session_key, session, station)),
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
    op_key, station_key = command_keys(args.station, args.session, args.key_file, args.insecure)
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
    state = _StateWatch(args.station, station_key)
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
        got = state.wait_fresh(end)
        if got is None:
            raise BhtError(state.why_none(args.session, args.wait))
        buf, t_local = got
        msg = wire.decode_state(buf, args.station, key=station_key)
        station_id = wire.HEADER.unpack_from(buf)[3]
        t_station = msg.t_send + (time.monotonic() - t_local)  # the station's clock, now
        payload = wire.encode_operator(
            word, args.station, 1, t_station, station_id, secrets.randbits(64) or 1,
            wire.epoch_of(buf), op_key,
        )  # fmt: skip
        pub.put(payload)
        time.sleep(0.1)  # the put leaves before the session closes
        sub.undeclare()
    finally:
        session.close()
    print(f"sent {word!r} to {args.station} on {key}")
    return 0


class _StateWatch:
    """The newest operating_state of the station that verifies under its key, with its local
    receive time (Zenoh's thread writes, the main thread reads one tuple)."""

    def __init__(self, station: str, key: auth.SenderKey | None) -> None:
        self.station, self.key = station, key
        self.latest: tuple[bytes, float] | None = None
        self.bad = 0  # messages that did not decode (a wrong key, mostly)

    def callback(self, sample) -> None:
        buf, t = sample.payload.to_bytes(), time.monotonic()
        try:
            wire.decode_state(buf, self.station, key=self.key)
        except wire.WireError:
            self.bad += 1
            return
        self.latest = (buf, t)

    def wait_fresh(self, end: float) -> tuple[bytes, float] | None:
        """A state message received from now on (so its epoch is the running station's)."""
        t0 = time.monotonic()
        while time.monotonic() < end:
            got = self.latest
            if got is not None and got[1] >= t0:
                return got
            time.sleep(0.01)
        return None

    def why_none(self, session: str, wait_s: float) -> str:
        what = f"no operating_state from the {self.station} station of session {session!r}"
        if self.bad:
            return (
                f"{what} verifies under the key of --key-file ({self.bad} did not: another "
                "session key, or --insecure on one side only); nothing was sent"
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
