"""Transport benchmark (issue 6, item 3): one-way latency of the stations' Zenoh path against raw
UDP and ZeroMQ, between two processes at 1 kHz with the real messages.

Paths, each a sender process and a receiver process (``python -m bht.bench.transport --role
send|recv --path P``), all started in one invocation so the ratios compare like with like:

* ``zenoh_peer``: the stations' own transport, `runtime.zenoh_transport.StationTransport` with the built-in
  peer configs of `make_config` (lowlatency, QoS off, express puts, a callback subscriber on
  Zenoh's receive thread storing into a `Mailbox`); the sender is the console, the receiver the
  slave, on free loopback ports;
* ``zenoh_router``: the same through a real ``bht router`` process (its built-in config, and
  SCHED_FIFO like the stations), both ends clients with deploy/zenoh/console-via-router.json5
  and slave-via-router.json5 (queued transport, QoS on), as the project deploys a router
  (console -> router -> slave);
* ``udp``: a plain AF_INET datagram socket on 127.0.0.1, blocking ``recv`` on a receive thread:
  the floor for Python here;
* ``zmq``: a pyzmq PUB (sender) / SUB (receiver) pair over tcp://127.0.0.1, blocking ``recv``
  on a receive thread: what a user might pick instead.

Every message, on every path: the sender ticks at 1 kHz on absolute deadlines of
time.monotonic (`runtime.realtime.Ticker`), stamps ``t_send = time.monotonic()``, builds a
`common.messages.MasterSample` and encodes it with `common.wire.encode_master` (144 bytes), then
sends it; the receiver decodes and validates it with `common.wire.decode_master` and stamps
``t_done``. The latency is ``t_done - t_send`` (one host: CLOCK_MONOTONIC is one clock for all
processes), so each path pays the same encode and decode, whose cost alone is reported as
``encode_decode_us``. Both processes get what the stations get: `tune_process_for_realtime`
and `raise_thread_priority(10)` before their sockets' threads start.

Where the Zenoh receive time is taken: in a station the subscriber callback (`Mailbox.callback`,
on Zenoh's receive thread) stamps the payload and the control thread takes and decodes it at its
next tick; the station's latency telemetry is that callback stamp minus ``t_send``. The wait for
the next tick (0-1 ms, the phase of the control loop, not the transport) is left out: here the
station's Mailbox callback runs unchanged and the payload is taken and decoded right after it, on
the same thread, just as the UDP and ZeroMQ receivers decode right after ``recv``. So ``p50_us``
is what the station sees as latency plus the decode; ``recv_p50_us`` / ``recv_p99_us`` give the
stamp before the decode (for Zenoh: the Mailbox's own stamp, what the station reports).

One repeat sends, per path, a warm-up (discarded: Zenoh's routes and ZeroMQ's subscription
settle) then ``messages`` measured samples; the paths take turns (the order rotates each repeat)
so slow drifts of the machine's load hit all of them. A figure is the median over repeats with
its min and max (`bht.bench.stats`); a ratio to UDP is taken per repeat, then spread.

What ran is recorded with the figures: per path ``settings`` (the receiver's RT policy; for
Zenoh the session's effective `SETTING_KEYS`, its endpoints, the sample publisher's express /
congestion control / priority and the subscriber handler; for the router path also the
router's config and RT policy) and the top-level ``zenoh_version``.

Parent <-> child protocol (lines on the child's stdin / stdout): the child prints ``ready
[PORT]``; ``arm FIRST N`` -> ``armed`` (the receiver keeps seqs FIRST..FIRST+N-1); ``send FIRST N
WARM`` -> ``sent MISSES``; ``report`` -> one JSON line; ``quit`` or EOF ends the child.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from bht.bench.stats import over_runs, percentiles_us, spread
from bht.procs import free_ports
from common import wire
from common.errors import BhtError
from common.messages import MasterSample, OperatingState
from runtime.realtime import Ticker, raise_thread_priority, tune_process_for_realtime

# zenoh and zmq are imported in the functions of their own path: each child process loads only the
# library it measures, and the UDP path runs where pyzmq is missing.

PATHS = ("zenoh_peer", "zenoh_router", "udp", "zmq")
RATE_HZ = 1000
SENDER_ID = 1  # station id of the sending console
SENDER_EPOCH = 0x5EED_0000_0000_0001  # any non-zero wire epoch
RT_PRIORITY = 10  # the stations' default --rt-priority
REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy" / "zenoh"
READY_TIMEOUT_S = 40.0  # nine interpreters start at once on a small machine
REPLY_TIMEOUT_S = 10.0
GRACE_S = 0.05  # after the last send, before the receiver reports (messages in flight)


class BenchError(BhtError):
    """A benchmark process failed, exited early or did not answer in time."""


# ------------------------------------------------------------------------------------- messages


def _message(seq: int) -> bytes:
    """A MasterSample stamped now, encoded as on the console (t_send is taken before encoding)."""
    t = time.monotonic()
    x = np.array([0.01, -0.02, 0.03])  # (3,) [m]
    v = np.array([0.1, 0.0, -0.1])  # (3,) [m/s]
    a = np.array([1.0, 2.0, -3.0])  # (3,) [m/s^2]
    sample = MasterSample(seq, t, OperatingState.ENGAGED, x, v, a)
    return wire.encode_master(sample, SENDER_ID, SENDER_EPOCH)


def codec_cost_us(iterations: int) -> float:
    """Mean µs of one message's build + encode + decode + validate, in this process."""
    t0 = time.perf_counter()
    for seq in range(1, iterations + 1):
        wire.decode_master(_message(seq), SENDER_ID)
    return 1e6 * (time.perf_counter() - t0) / iterations


class Recorder:
    """Per-seq latencies of the armed window, written by a receive thread (seconds)."""

    def __init__(self) -> None:
        self.window: tuple[int, int, np.ndarray, np.ndarray] = (0, 0, np.zeros(0), np.zeros(0))
        self.rejected = 0

    def arm(self, first: int, n: int) -> None:
        # one attribute store: the receive thread sees the old window or the new one
        self.window = (first, n, np.full(n, np.nan), np.full(n, np.nan))

    def record(self, buf: bytes, t_recv: float) -> None:
        try:
            s = wire.decode_master(buf, SENDER_ID)
        except wire.WireError:
            self.rejected += 1
            return
        t_done = time.monotonic()
        first, n, done, recv = self.window
        i = s.seq - first
        if 0 <= i < n:
            done[i] = t_done - s.t_send
            recv[i] = t_recv - s.t_send

    def report(self) -> dict:
        _, n, done, recv = self.window
        ok = np.isfinite(done)
        out: dict = {"expected": n, "received": int(ok.sum()), "rejected": self.rejected}
        if ok.any():
            out["done"] = percentiles_us(done[ok])
            out["recv"] = percentiles_us(recv[ok])
            out["max_us"] = float(1e6 * done[ok].max())
        return out


# ---------------------------------------------------------------------------------------- child


def _say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _serve(handle: Callable[[list[str]], str | None]) -> None:
    """Answer the parent's commands until `quit` or EOF."""
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        if words[0] == "quit":
            return
        reply = handle(words)
        if reply is not None:
            _say(reply)


def _receiver(rec: Recorder, settings: dict | None = None) -> Callable[[list[str]], str | None]:
    """settings: what this end ran with, added to every report (JSON-serialisable)."""

    def handle(words: list[str]) -> str | None:
        if words[0] == "arm":
            rec.arm(int(words[1]), int(words[2]))
            return "armed"
        if words[0] == "report":
            return "report " + json.dumps(rec.report() | {"settings": settings or {}})
        raise BenchError(f"receiver: unknown command {words[0]!r}; valid: arm, report, quit")

    return handle


def _sender(send: Callable[[bytes], None]) -> Callable[[list[str]], str | None]:
    def handle(words: list[str]) -> str | None:
        if words[0] != "send":
            raise BenchError(f"sender: unknown command {words[0]!r}; valid: send, quit")
        first, n, warm = int(words[1]), int(words[2]), int(words[3])
        tk = Ticker(1.0 / RATE_HZ)
        tk.start()
        for seq in range(first - warm, first + n):
            tk.wait()
            send(_message(seq))
        return f"sent {tk.stats().deadline_misses}"

    return handle


def _serve_receiving(
    rec: Recorder,
    args: argparse.Namespace,
    port: int,
    loop: Callable[[threading.Event], None],
    name: str,
    wake: Callable[[], None] = lambda: None,
) -> None:
    """Run loop(stop) on a receive thread while answering the parent; then stop (and wake) it."""
    stop = threading.Event()
    th = threading.Thread(target=loop, args=(stop,), name=name, daemon=True)
    th.start()
    _say(f"ready {port}")
    try:
        _serve(_receiver(rec, {"rt_policy": args.rt_policy}))
    finally:
        stop.set()
        wake()
        th.join(2.0)


def _child_udp(role: str, args: argparse.Namespace) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        if role == "send":
            sock.connect(("127.0.0.1", args.port))
            _say("ready")
            _serve(_sender(sock.send))
            return
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        rec = Recorder()

        def loop(stop: threading.Event) -> None:
            while True:
                buf = sock.recv(256)  # blocking
                t = time.monotonic()
                if stop.is_set():
                    return
                rec.record(buf, t)

        def wake() -> None:  # unblock the recv
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as w:
                w.sendto(b"", ("127.0.0.1", port))

        _serve_receiving(rec, args, port, loop, "udp-recv", wake)
    finally:
        sock.close()


def _child_zmq(role: str, args: argparse.Namespace) -> None:
    import zmq

    ctx = zmq.Context()
    sock = ctx.socket(zmq.PUB if role == "send" else zmq.SUB)
    sock.setsockopt(zmq.LINGER, 0)
    try:
        if role == "send":
            sock.connect(f"tcp://127.0.0.1:{args.port}")
            _say("ready")
            _serve(_sender(sock.send))
            return
        sock.setsockopt(zmq.SUBSCRIBE, b"")
        sock.setsockopt(zmq.RCVTIMEO, 100)  # [ms] so the thread sees `stop`
        sock.bind("tcp://127.0.0.1:*")
        port = int(sock.getsockopt(zmq.LAST_ENDPOINT).decode().rsplit(":", 1)[1])
        rec = Recorder()

        def loop(stop: threading.Event) -> None:
            while not stop.is_set():
                try:
                    buf = sock.recv()
                except zmq.Again:
                    continue
                rec.record(buf, time.monotonic())

        _serve_receiving(rec, args, port, loop, "zmq-recv")
    finally:
        sock.close()
        ctx.term()


def _child_zenoh(role: str, args: argparse.Namespace) -> None:
    from runtime.zenoh_transport import Mailbox, StationTransport, make_config

    station = "console" if role == "send" else "slave"
    path = None if args.path == "zenoh_peer" else DEPLOY / f"{station}-via-router.json5"
    cfg = make_config(station, path, args.listen, args.connect)
    tp = StationTransport(station, args.session, cfg)
    rec = Recorder()
    if role == "recv":

        class DecodingMailbox(Mailbox):
            """The station's Mailbox; the payload is then taken and decoded on the same thread."""

            __slots__ = ()

            def callback(self, sample) -> None:
                super().callback(sample)
                got = self.take()
                if got is not None:
                    rec.record(*got)

        tp.sample_in = DecodingMailbox()
    with tp:
        if not tp.wait_for_peer(READY_TIMEOUT_S / 2):
            raise BenchError(f"{args.path} {station}: no peer within {READY_TIMEOUT_S / 2:g} s")
        _say("ready")
        if role == "send":
            _serve(_sender(tp.publish))
        else:
            _serve(_receiver(rec, zenoh_settings(tp) | {"rt_policy": args.rt_policy}))


# the Zenoh settings a report records: the ones that change latency, loss or failure detection
SETTING_KEYS = (
    "mode",
    "transport/unicast/lowlatency",
    "transport/unicast/qos/enabled",
    "transport/unicast/max_links",
    "transport/link/tx/queue/batching",
    "transport/link/tx/queue/congestion_control/drop/wait_before_drop",
    "transport/link/tx/lease",
    "transport/link/tx/keep_alive",
    "transport/shared_memory/enabled",
    "scouting/multicast/enabled",
)


def config_settings(cfg) -> dict:
    """SETTING_KEYS of a zenoh.Config as the session reads them (defaults filled in)."""
    return {k: json.loads(cfg.get_json(k)) for k in SETTING_KEYS}


def zenoh_settings(tp) -> dict:
    """What an open `StationTransport` runs with: its config, its sample publisher, its handler."""
    pub = tp._pub
    return {
        "zenoh_version": _zenoh_version(),
        "config": config_settings(tp.config),
        "endpoints": {
            k: json.loads(tp.config.get_json(f"{k}/endpoints")) for k in ("listen", "connect")
        },
        "publisher": {
            "express": True,  # StationTransport.open declares it so (not readable back)
            "congestion_control": str(pub.congestion_control),
            "priority": str(pub.priority),
            "payload": "bytes",
        },
        "subscriber": "zenoh.handlers.Callback(Mailbox.callback, indirect=False)",
        "zenoh_runtime_env": os.environ.get("ZENOH_RUNTIME"),  # worker threads per runtime
    }


def _zenoh_version() -> str:
    try:
        return version("eclipse-zenoh")
    except PackageNotFoundError:  # pragma: no cover - zenoh from a source tree
        return "unknown"


def child_main(args: argparse.Namespace) -> int:
    """Process main of one benchmark end (`--role send|recv --path P`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent ends us (EOF, then SIGTERM)
    tune_process_for_realtime()
    args.rt_policy = raise_thread_priority(RT_PRIORITY)  # before the sockets' threads start
    try:
        if args.path == "udp":
            _child_udp(args.role, args)
        elif args.path == "zmq":
            _child_zmq(args.role, args)
        else:
            _child_zenoh(args.role, args)
    except Exception as exc:  # one line for the parent's error message (zenoh.ZError, OSError..)
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        return 1
    return 0


# --------------------------------------------------------------------------------------- parent


class Child:
    """One child process with line queues for its stdout and stderr and bounded waits."""

    def __init__(self, name: str, argv: list[str]) -> None:
        self.name = name
        self.proc = subprocess.Popen(
            argv,
            cwd=REPO,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        self.out: queue.Queue[str | None] = queue.Queue()
        self.err: queue.Queue[str | None] = queue.Queue()
        self.err_tail: deque[str] = deque(maxlen=5)
        self.settings: dict = {}  # what the process reported it runs with (the router's RT policy)
        for stream, q in ((self.proc.stdout, self.out), (self.proc.stderr, self.err)):
            threading.Thread(target=self._pump, args=(stream, q), daemon=True).start()

    def _pump(self, stream, q: queue.Queue) -> None:
        for line in stream:
            line = line.rstrip("\n")
            if q is self.err:
                self.err_tail.append(line)
            q.put(line)
        q.put(None)

    def tell(self, line: str) -> None:
        try:
            self.proc.stdin.write(line + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, ValueError):
            raise self._failed("closed its input") from None

    def expect(self, word: str, timeout_s: float, stream: str = "out") -> str:
        """The rest of the next line of `stream`, which must start with `word`."""
        q = self.out if stream == "out" else self.err
        end = time.monotonic() + timeout_s
        while True:
            try:
                line = q.get(timeout=max(end - time.monotonic(), 1e-3))
            except queue.Empty:
                raise self._failed(f"gave no {word!r} within {timeout_s:g} s") from None
            if line is None:
                time.sleep(0.2)  # let the stderr pump catch the last words
                raise self._failed(f"exited with code {self.proc.poll()}")
            if line.startswith(word):
                return line[len(word) :].strip()
            if stream == "out":
                raise self._failed(f"answered {line[:80]!r}, expected {word!r}")

    def _failed(self, what: str) -> BenchError:
        last = f": {self.err_tail[-1]}" if self.err_tail else ""
        return BenchError(f"transport bench: {self.name} {what}{last}")

    def close(self) -> None:
        if self.proc.stdin and not self.proc.stdin.closed:
            try:
                self.proc.stdin.close()  # EOF: the child closes its sockets and exits
            except OSError:
                pass


def _stop_all(kids: list[Child]) -> None:
    """EOF to every child, then SIGTERM, then SIGKILL; returns only when none is left."""
    for k in kids:
        if k.name == "router":
            k.proc.terminate()  # bht router closes its session on SIGTERM
        else:
            k.close()
    for sig_step in (None, "terminate", "kill"):
        end = time.monotonic() + 3.0
        for k in kids:
            if k.proc.poll() is None and sig_step:
                getattr(k.proc, sig_step)()
        for k in kids:
            try:
                k.proc.wait(max(end - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                pass
        if all(k.proc.poll() is not None for k in kids):
            return


def _child_argv(role: str, path: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "bht.bench.transport", "--role", role, "--path", path, *extra]


def _start(kids: list[Child], limit_s: float) -> dict[str, tuple[Child, Child]]:
    """Router, then every receiver and sender; returns {path: (sender, receiver)} once all ready."""
    p_send, p_recv, p_router = free_ports(3)
    ep = "tcp/127.0.0.1:{}".format
    session = f"bench{os.getpid()}"

    def spawn(name: str, argv: list[str]) -> Child:
        kids.append(Child(name, argv))
        return kids[-1]

    router = spawn(
        "router",
        [sys.executable, "-m", "bht.cli", "router", "--listen", ep(p_router),
         "--duration", f"{limit_s:.0f}"],
    )  # fmt: skip
    zid_line = router.expect("bht router: zid", READY_TIMEOUT_S, stream="err")
    router.settings = {"rt_policy": zid_line.rsplit(", ", 1)[-1]}
    peer = ("--session", session)
    zp = ("zenoh_peer", *peer)
    zr = ("zenoh_router", *peer, "--connect", ep(p_router))
    recv = {
        "udp": spawn("udp receiver", _child_argv("recv", "udp")),
        "zmq": spawn("zmq receiver", _child_argv("recv", "zmq")),
        "zenoh_peer": spawn(
            "zenoh_peer receiver",
            _child_argv("recv", *zp, "--listen", ep(p_recv), "--connect", ep(p_send)),
        ),
        "zenoh_router": spawn("zenoh_router receiver", _child_argv("recv", *zr)),
    }
    send = {
        "zenoh_peer": spawn("zenoh_peer sender", _child_argv("send", *zp, "--listen", ep(p_send))),
        "zenoh_router": spawn("zenoh_router sender", _child_argv("send", *zr)),
    }
    for p in ("udp", "zmq"):
        port = recv[p].expect("ready", READY_TIMEOUT_S)
        send[p] = spawn(f"{p} sender", _child_argv("send", p, "--port", port))
    for p in PATHS:
        for k in (send[p], recv[p]):
            if p.startswith("zenoh") or k is send[p]:
                k.expect("ready", READY_TIMEOUT_S)
    return {p: (send[p], recv[p]) for p in PATHS}


def _burst(pair: tuple[Child, Child], first: int, n: int, warm: int) -> dict:
    sender, receiver = pair
    receiver.tell(f"arm {first} {n}")
    receiver.expect("armed", REPLY_TIMEOUT_S)
    sender.tell(f"send {first} {n} {warm}")
    misses = int(sender.expect("sent", 3.0 * (n + warm) / RATE_HZ + REPLY_TIMEOUT_S))
    time.sleep(GRACE_S)
    receiver.tell("report")
    out = json.loads(receiver.expect("report", REPLY_TIMEOUT_S))
    return out | {"sender_deadline_misses": misses}


def run(
    quick: bool = False,
    progress: Callable[[str], None] | None = None,
    *,
    messages: int | None = None,
    repeats: int | None = None,
    warmup_s: float = 0.2,
) -> dict:
    """Latency p50/p99 per path (median, min, max over repeats) and the ratios to raw UDP.

    quick: 1000 messages x 3 repeats (about 20 s) instead of 5000 x 5; `messages` / `repeats`
    override either. warmup_s: messages sent before each measured burst and discarded [s].
    """
    n = (1000 if quick else 5000) if messages is None else messages
    reps = (3 if quick else 5) if repeats is None else repeats
    warm = int(round(warmup_s * RATE_HZ))
    say = progress or (lambda _msg: None)
    if n < 1 or reps < 1 or warm < 0:
        raise BenchError(
            f"messages and repeats must be >= 1, warmup_s >= 0; got {n}, {reps}, {warm}"
        )
    codec = [codec_cost_us(2000 if quick else 10000) for _ in range(reps)]
    load_before = os.getloadavg()[0]
    per_burst_s = (n + warm) / RATE_HZ + 0.2
    limit_s = 3 * len(PATHS) * reps * per_burst_s + 120  # the router's own deadline (safety net)
    kids: list[Child] = []
    runs: dict[str, list[dict]] = {p: [] for p in PATHS}
    try:
        say(f"transport: starting {2 * len(PATHS) + 1} processes")
        pairs = _start(kids, limit_s)
        router = router_settings(next(k for k in kids if k.name == "router"))
        seq = 1
        for r in range(reps):
            order = PATHS[r % len(PATHS) :] + PATHS[: r % len(PATHS)]
            for p in order:
                say(f"transport: repeat {r + 1}/{reps}, {p}, {n} messages at {RATE_HZ} Hz")
                first = seq + warm
                runs[p].append(_burst(pairs[p], first, n, warm))
                seq = first + n
                if runs[p][-1]["received"] == 0:
                    raise BenchError(f"transport bench: {p} receiver got none of {n} messages")
    finally:
        _stop_all(kids)
    return _summary(runs, n, reps, warm, codec, load_before, router)


def router_settings(router: Child) -> dict:
    """The `bht router` the bench ran: its built-in config's settings and its RT policy."""
    import zenoh

    from runtime.zenoh_transport import ROUTER_DEFAULT

    cfg = zenoh.Config.from_json5(json.dumps(ROUTER_DEFAULT))
    return {
        "config": config_settings(cfg),
        "config_source": "runtime.zenoh_transport.ROUTER_DEFAULT",
    } | (router.settings)


def _summary(
    runs: dict, n: int, reps: int, warm: int, codec: list, load_before: float, router: dict
) -> dict:
    paths = {}
    for p, rs in runs.items():
        recv = [{f"recv_{k}": v for k, v in r["recv"].items()} for r in rs]
        received = sum(r["received"] for r in rs)
        paths[p] = {
            **over_runs([r["done"] for r in rs]),
            **over_runs(recv),
            "max_us": spread(r["max_us"] for r in rs),
            "sent": n * reps,
            "received": received,
            "lost": n * reps - received,
            "rejected": max(r["rejected"] for r in rs),
            "sender_deadline_misses": sum(r["sender_deadline_misses"] for r in rs),
            "settings": rs[-1]["settings"],  # the receiver's; the sender's differs in endpoints
        }
    paths["zenoh_router"]["settings"]["router"] = router
    udp = [r["done"]["p50_us"] for r in runs["udp"]]
    ratio = {
        p: spread((r["done"]["p50_us"] / u for r, u in zip(runs[p], udp, strict=True)), 3)
        for p in PATHS
        if p != "udp"
    }
    return {
        "messages": n,
        "rate_hz": RATE_HZ,
        "payload_bytes": wire.MASTER.size,
        "repeats": reps,
        "warmup_messages": warm,
        "encode_decode_us": spread(codec, 3),
        "paths": paths,
        "ratio_to_udp_p50": ratio,
        "target_zenoh_p50_le_2x_udp": bool(ratio["zenoh_peer"]["median"] <= 2.0),
        "zenoh_version": paths["zenoh_peer"]["settings"].get("zenoh_version"),
        "load_avg_1m": {"before": load_before, "after": os.getloadavg()[0]},
        "cpus": os.cpu_count(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bht.bench.transport", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--quick", action="store_true", help="1000 messages x 3 repeats (~20 s)")
    ap.add_argument("--messages", type=int, default=None, help="measured messages per repeat")
    ap.add_argument("--repeats", type=int, default=None, help="repeats per path")
    ap.add_argument("--role", choices=("send", "recv"), default=None, help=argparse.SUPPRESS)
    ap.add_argument("--path", choices=PATHS, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--session", default="bench", help=argparse.SUPPRESS)
    ap.add_argument("--listen", action="append", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--connect", action="append", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role is not None:
        return child_main(args)
    try:
        res = run(args.quick, lambda m: print(m, file=sys.stderr, flush=True),
                  messages=args.messages, repeats=args.repeats)  # fmt: skip
    except BhtError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("transport bench: interrupted (all its processes stopped)", file=sys.stderr)
        return 130
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
