"""`bht operator`: send an operator command (the console's pedal and buttons, the slave's reset).

    bht operator --session S console engage|clutch|reset [--zenoh-config F | --connect EP]
    bht operator --session S slave reset

The command is one ASCII word put on `bht/<session>/<station>/operator` (docs/protocol.md); the
station applies it at the start of its next control period. With the secure deployment only the
station's own identity may put on its keys (deploy/secure, docs/deploy.md).
"""

from __future__ import annotations

import argparse
import time

from common import wire
from common.errors import ConfigError

DEFAULT_CONNECT = {"console": "tcp/127.0.0.1:7450", "slave": "tcp/127.0.0.1:7451"}


def add_arguments(p: argparse.ArgumentParser):
    p.add_argument("station", choices=("console", "slave"), help="which station")
    p.add_argument("cmd", metavar="command", help="console: engage, clutch or reset; slave: reset")
    p.add_argument("--session", default="demo", help="session name (default demo)")
    p.add_argument("--zenoh-config", help="Zenoh JSON5 config (e.g. behind a router)")
    p.add_argument("--connect", help="endpoint of the station (default: its loopback port)")
    return run


def run(args: argparse.Namespace) -> int:
    import zenoh

    from bht.transport import open_session, zenoh_message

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
        time.sleep(0.3)  # let the session reach the station before the put
        session.put(key, word.encode("ascii"))
        time.sleep(0.1)
    finally:
        session.close()
    print(f"sent {word!r} to {args.station} on {key}")
    return 0
