"""`bht operator`: send an operator command (the console's pedal and buttons, the slave's reset).

    bht operator --session S console engage|clutch|reset [--zenoh-config F | --connect EP]
    bht operator --session S slave reset

The command is one ASCII word put on `bht/<session>/<station>/operator` (docs/protocol.md); the
station applies it at the start of its next control period. With the secure deployment only the
station's own identity may put on its keys (deploy/secure, docs/deploy.md).

A pedal press must not vanish: the command is sent only once Zenoh reports a subscriber on the
station's operator key (the station is up and the route to it, through a router if any, is
known), with reliable, blocking delivery at the interactive priority. If no station listens
within --wait seconds nothing is sent and the command fails (exit code 2), saying so.
"""

from __future__ import annotations

import argparse
import math
import time

from common import wire
from common.errors import BhtError, ConfigError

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
    return run


def run(args: argparse.Namespace) -> int:
    import zenoh

    from runtime.zenoh_transport import open_session, zenoh_message

    if not (math.isfinite(args.wait) and 0.0 < args.wait <= 600.0):
        raise ConfigError(f"--wait must be a number of seconds in (0, 600]; got {args.wait}")
    try:
        word = wire.decode_operator(args.cmd.encode("ascii", "replace"), args.station)
        key = wire.key_operator(args.session, args.station)
    except wire.WireError as exc:
        raise ConfigError(str(exc)) from None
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
    try:
        pub = session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.INTERACTIVE_HIGH,
            reliability=zenoh.Reliability.RELIABLE,
            express=True,
        )
        if not _wait_matching(pub, args.wait):
            raise BhtError(
                f"no {args.station} station of session {args.session!r} is listening "
                f"on {key} after {args.wait:g} s; nothing was sent (is it running, with this "
                "--session, and is the endpoint or config the one it uses?)"
            )
        pub.put(word.encode("ascii"))
        time.sleep(0.1)  # the put leaves before the session closes
    finally:
        session.close()
    print(f"sent {word!r} to {args.station} on {key}")
    return 0


def _wait_matching(pub, timeout_s: float) -> bool:
    """True once Zenoh knows a subscriber matching the publisher's key (within timeout_s)."""
    end = time.monotonic() + timeout_s
    while True:
        if pub.matching_status.matching:
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.01)
