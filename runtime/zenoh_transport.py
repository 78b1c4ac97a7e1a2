"""Zenoh edge of a station: session config, publishers, latest-value subscribers, liveliness.

Defaults (docs/protocol.md gives each with its reason): peer-to-peer on loopback with multicast
scouting off and explicit endpoints (the console listens on tcp/127.0.0.1:7450, the slave listens
on :7451 and connects to the console), `transport/unicast/lowlatency: true` with QoS off,
express puts, a 1 s link lease so that a hung peer is noticed within about a second.

Zenoh's receive runtime runs one worker thread instead of two (``ZENOH_RUNTIME`` default
`ZENOH_RUNTIME_DEFAULT`, set when a station opens its session unless the environment already
sets ``ZENOH_RUNTIME``): with two, a received sample woke the idle sibling worker too, which
cost latency (the comparison is in docs/benchmarks.md); a killed peer is seen gone at once
either way.

The 1 kHz samples (measured_cp, measured_cf) are published best effort with congestion control
DROP: the newest sample supersedes a lost one, so none is worth a retransmission or a wait. With
`samples_config` they travel on a second session of their own (a datagram link through the router,
docs/deploy.md "Samples over UDP"): over TCP a lost segment holds every later sample behind it, and
at a 200 ms round trip with 1 % loss the TLS stream carried ~19 % of them, 2.5 s late.

A subscriber's callback runs on Zenoh's receive thread: it only stores the raw payload with its
receive time (`Mailbox`); the control thread takes the latest one each tick and decodes it there.
A newer sample overwrites an unread older one (latest value wins; the overwritten ones are
counted, never queued); operator commands wait in a bounded queue (`CommandQueue`), in order.
"""

from __future__ import annotations

import json
import os
import re
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import zenoh

from common import wire
from common.errors import BhtError, ConfigError
from runtime.transport import CommandQueue, EmulatedLink, Mailbox

DEFAULT_PORTS = {"console": 7450, "slave": 7451}
# Zenoh runtime threads (RON, read once per process when Zenoh first starts a runtime)
ZENOH_RUNTIME_DEFAULT = "(rx: (worker_threads: 1))"
PEER_OF = {"console": "slave", "slave": "console"}
# [s] pause before each declaration on a datagram sample session: Zenoh sends a declaration once
# and drops a frame that arrives behind a newer one, so two declarations sent within the link's
# jitter can reorder and one is lost for good (measured in the two-host harness at 100 ms ± 5 ms:
# declared back to back, no sample ever arrived; 0.5 s apart, both streams ran)
SAMPLES_SETTLE_S = 0.5


def default_config_dict(role: str, ports: dict[str, int] | None = None) -> dict:
    """The built-in peer config of a station (the same as deploy/zenoh/peer-<role>.json5)."""
    ports = ports or DEFAULT_PORTS
    listen = [f"tcp/127.0.0.1:{ports[role]}"]
    connect = [f"tcp/127.0.0.1:{ports['console']}"] if role == "slave" else []
    return {
        "mode": "peer",
        "listen": {"endpoints": listen},
        "connect": {"endpoints": connect},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
        "transport": {
            "unicast": {"lowlatency": True, "qos": {"enabled": False}},
            "link": {"tx": {"lease": 1000, "keep_alive": 4}},
        },
    }


# `bht router`'s built-in config (the same as deploy/zenoh/router.json5)
ROUTER_DEFAULT = {
    "mode": "router",
    "listen": {"endpoints": ["tcp/127.0.0.1:7447"]},
    "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
    # the same as deploy/zenoh/router.json5 and the stations' via-router configs: the queued
    # transport (lowlatency puts blocked on a cut link), puts dropped rather than blocking
    "transport": {
        "unicast": {"lowlatency": False, "qos": {"enabled": True}},
        "link": {
            "tx": {
                "lease": 1000,
                "keep_alive": 4,
                "queue": {"congestion_control": {"drop": {"wait_before_drop": 100}}},
            }
        },
    },
}


_RUST_LOCATION = re.compile(r"\s+at \S+\.rs:\d+\.?")
_JSON5_MESSAGE = re.compile(r'Message \{ msg: "(.*?)", location')


def zenoh_message(exc: BaseException) -> str:
    """A Zenoh error as one line: without the Rust source locations, whitespace collapsed."""
    text = _RUST_LOCATION.sub("", str(exc))
    inner = _JSON5_MESSAGE.search(text)  # Json5Err(Message { msg: "...", location: ... })
    if inner:
        text = inner.group(1)
    return " ".join(text.split()) or type(exc).__name__


def open_session(config: zenoh.Config, what: str) -> zenoh.Session:
    """zenoh.open with its failure (a bad or busy endpoint, say) as a one-line BhtError."""
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise BhtError(f"{what}: Zenoh could not open the session: {zenoh_message(exc)}") from None


def make_config(
    role: str,
    path: Path | str | None = None,
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
) -> zenoh.Config:
    """A station's Zenoh config: a JSON5 file if given, else the built-in peer default.

    `listen` / `connect` replace the file's endpoint lists (used by `bht demo` to pick free ports).
    """
    if role not in PEER_OF and role != "router":
        raise ConfigError(f"role must be one of console, slave, router; got {role!r}")
    try:
        if path is not None:
            cfg = zenoh.Config.from_file(str(path))
        else:
            cfg = zenoh.Config.from_json5(json.dumps(default_config_dict(role)))
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh config {path or '(built-in)'}: {zenoh_message(exc)}") from None
    for key, endpoints in (("listen", listen), ("connect", connect)):
        if endpoints is not None:
            try:
                cfg.insert_json5(f"{key}/endpoints", json.dumps(list(endpoints)))
            except zenoh.ZError as exc:
                raise ConfigError(
                    f"{key} endpoints {list(endpoints)}: {zenoh_message(exc)}"
                ) from None
    return cfg


class PeerWatch:
    """Liveliness of the peer station: alive while its token exists (Zenoh sends DELETE on loss)."""

    def __init__(self, clock=time.monotonic) -> None:
        self.alive = False
        self.seen = threading.Event()
        self.changes = 0  # alive <-> lost transitions
        self.t_change = float("nan")
        self.clock = clock

    def callback(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        if alive != self.alive:
            self.changes += 1
            self.t_change = self.clock()
        self.alive = alive
        if alive:
            self.seen.set()


class StationTransport:
    """Zenoh session of one station: its publishers, the peer's mailboxes, liveliness both ways.

    Use as a context manager: the session is closed on every exit path (a process with callback
    subscribers whose session is never closed does not exit).
    """

    def __init__(
        self,
        role: str,
        session: str,
        config: zenoh.Config,
        samples_config: zenoh.Config | None = None,
    ) -> None:
        """samples_config: a second session for the sample keys only (None: the one session)."""
        if role not in PEER_OF:
            raise ConfigError(f"role must be 'console' or 'slave', got {role!r}")
        self.role, self.peer, self.name = role, PEER_OF[role], wire.validate_session(session)
        self.config, self.samples_config = config, samples_config
        self.sample_in = Mailbox()
        self.state_in = Mailbox()
        self.operator_in = CommandQueue()
        self.heart_in = Mailbox()
        self.watch = PeerWatch()
        self.sent = 0
        self._session: zenoh.Session | None = None
        self._samples: zenoh.Session | None = None
        self._keep: list = []

    def open(self) -> StationTransport:
        os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME_DEFAULT)  # before Zenoh's runtimes
        what = f"{self.role} {self.name!r}"
        s = self._session = open_session(self.config, what)
        d = s
        if self.samples_config is not None:
            d = self._samples = open_session(self.samples_config, f"{what} samples")
        own, peer = self.role, self.peer
        sample_key = {"console": wire.key_master, "slave": wire.key_slave}
        settle = SAMPLES_SETTLE_S if d is not s else 0.0
        time.sleep(settle)
        sub = d.declare_subscriber(
            sample_key[peer](self.name),
            zenoh.handlers.Callback(self.sample_in.callback, indirect=False),
        )
        time.sleep(settle)
        self._pub = d.declare_publisher(
            sample_key[own](self.name), express=True, reliability=zenoh.Reliability.BEST_EFFORT,
            congestion_control=zenoh.CongestionControl.DROP,
        )  # fmt: skip
        self._state_pub = s.declare_publisher(wire.key_state(self.name, own), express=True)
        self._heart_pub = s.declare_publisher(wire.key_heart(self.name)) if own == "slave" else None
        cb = zenoh.handlers.Callback
        self._keep = [
            sub,
            s.declare_subscriber(
                wire.key_state(self.name, peer), cb(self.state_in.callback, indirect=False)
            ),
            s.declare_subscriber(
                wire.key_operator(self.name, own), cb(self.operator_in.callback, indirect=False)
            ),
            *([s.declare_subscriber(wire.key_heart(self.name),
                                    cb(self.heart_in.callback, indirect=False))]
              if own == "console" else []),
            s.liveliness().declare_token(wire.key_alive(self.name, own)),
            s.liveliness().declare_subscriber(
                wire.key_alive(self.name, peer), cb(self.watch.callback, indirect=False),
                history=True,
            ),
        ]  # fmt: skip
        return self

    def emulate_link(self, link: EmulatedLink) -> None:
        """Apply `link` (config link.*) to what arrives from the peer: samples, states, heart
        rate (operator commands are local: not delayed)."""
        for box in (self.sample_in, self.state_in, self.heart_in):
            box.link = link

    @property
    def peer_alive(self) -> bool:
        """True while the peer's liveliness token exists."""
        return self.watch.alive

    def publish(self, payload: bytes) -> None:
        """Put this station's sample (measured_cp or measured_cf)."""
        self._pub.put(payload)
        self.sent += 1

    def publish_state(self, payload: bytes) -> None:
        self._state_pub.put(payload)

    def publish_heart(self, payload: bytes) -> None:
        """Put the slave's heart-rate message (the console publishes none)."""
        if self._heart_pub is not None:
            self._heart_pub.put(payload)

    def wait_for_peer(self, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Block until the peer's liveliness token is seen, the timeout passes or `stop` is set."""
        end = time.monotonic() + timeout_s
        while not self.watch.seen.wait(0.05):
            if (stop is not None and stop.is_set()) or time.monotonic() >= end:
                return False
        return True

    def close(self) -> None:
        self._keep.clear()
        for attr in ("_samples", "_session"):
            s = getattr(self, attr)
            setattr(self, attr, None)
            if s is not None and not s.is_closed():
                s.close()

    def __enter__(self) -> StationTransport:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()
