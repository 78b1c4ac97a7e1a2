"""Two hosts for real: console, router and slave in separate Linux network namespaces.

    with TwoHosts(impairment=Impairment(delay_ms=5, jitter_ms=1, loss_pct=1)) as net:
        router = net.popen("router", [sys.executable, "-m", "bht.cli", "router", ...])
        ...
        net.cut("slave"); ...; net.restore("slave")
        print(net.impairment_stats())

Topology (addresses are inside the namespaces only; nothing leaves this machine):

    [ns console]  c0 10.77.1.2/24 ==veth== rc 10.77.1.1/24  [ns router]  rs 10.77.2.1/24 ==veth== s0 10.77.2.2/24  [ns slave]

The router namespace does not forward IP (net.ipv4.ip_forward stays 0): the stations reach each
other only through the Zenoh router process, as on a hospital network where the router is the
only host both may talk to.

Impairment ("tc netem delay 5ms 1ms loss 1%" by default) is applied on the egress of the station
end of each link (c0 and s0), so each direction between the stations crosses exactly one impaired
hop: console -> slave and slave -> console both see delay_ms ± jitter_ms one way and loss_pct
loss (pass `impaired=("console", "router-console", ...)` to impair other ends). Two backends:

- `netem`: the kernel's qdisc (`tc qdisc replace dev c0 root netem delay 5ms 1ms loss 1%`), used
  when the kernel has sch_netem.
- `nfqueue`: for kernels built without netem (this machine's). An iptables rule in the
  station's namespace queues every packet leaving c0/s0 to NFQUEUE; `python tests/tools/netns.py
  emulate` (a small process in that namespace, speaking nfnetlink_queue directly, with no
  dependency beyond common.linkmodel) holds each packet for the delay the lockstep link's model
  draws (uniform in delay ± jitter, packets may reorder as in netem's time-sorted queue) and
  drops it as that model's loss process says (independent or bursty), by verdict.
  It counts packets, drops and the hold times it achieved.

`cut(link)` sets both veth ends of a link down (`ip link set ... down`), `restore(link)` sets them
up again. `popen` / `run` run a command inside a namespace (`ip netns exec NS ...`). Closing the
harness (every exit path: exceptions, KeyboardInterrupt, SIGTERM via the caller) stops what it
started, by pid, and deletes the namespaces (which deletes the veths). Namespace names carry the
pid of the creating process, so concurrent runs do not collide, and `cleanup_stale()` removes
namespaces left by a process that died without cleaning up.

`unavailable_reason()` says why the harness cannot run here (not root, `ip` / `tc` missing, no
netem and no iptables), for pytest.skip.
"""

from __future__ import annotations

import argparse
import contextlib
import heapq
import json
import os
import re
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from common.linkmodel import LinkModel, LinkParams

SUBNET = "10.77"
ADDR = {
    "console": f"{SUBNET}.1.2",
    "router-console": f"{SUBNET}.1.1",
    "router-slave": f"{SUBNET}.2.1",
    "slave": f"{SUBNET}.2.2",
}
# end name -> (host, interface); links: name -> (station end, router end)
ENDS = {
    "console": ("console", "c0"),
    "router-console": ("router", "rc"),
    "router-slave": ("router", "rs"),
    "slave": ("slave", "s0"),
}
LINKS = {"console": ("console", "router-console"), "slave": ("slave", "router-slave")}
HOSTS = ("console", "router", "slave")
PREFIX = "bht"


class NetnsError(RuntimeError):
    """A namespace command failed (its stderr is in the message)."""


@dataclass(frozen=True)
class Impairment:
    """One-way delay (uniform in delay ± jitter) and loss (independent, or Gilbert-Elliott bursts
    of mean burst_len packets): common.linkmodel's figures, as the lockstep link applies them."""

    delay_ms: float = 5.0
    jitter_ms: float = 1.0
    loss_pct: float = 1.0
    burst_len: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.loss_pct <= 100:
            raise ValueError(f"loss_pct must be in [0, 100], got {self.loss_pct}")
        self.params()  # the link model's checks

    def params(self) -> LinkParams:
        return LinkParams(self.delay_ms, self.jitter_ms, self.loss_pct / 100.0, self.burst_len)

    def netem_args(self) -> list[str]:
        return self.params().netem_args()


def _which(*names: str) -> dict[str, str | None]:
    return {n: shutil.which(n) for n in names}


def unavailable_reason() -> str | None:
    """Why the harness cannot run on this machine, or None if it can."""
    if os.geteuid() != 0:
        return "network namespaces need root (run the tests as root, e.g. in CI)"
    tools = _which("ip", "tc")
    missing = [n for n, p in tools.items() if p is None]
    if missing:
        return f"{' and '.join(missing)} missing (Debian: apt-get install iproute2)"
    if not os.path.isdir("/proc/self/ns") or not os.path.exists("/proc/self/ns/net"):
        return "the kernel has no network namespaces"
    return None


def impairment_backend() -> str | None:
    """'netem' if the kernel has sch_netem, 'nfqueue' if iptables can queue instead, else None."""
    name = f"{PREFIX}probe{os.getpid()}"
    try:
        _ip("netns", "add", name)
        _ip("-n", name, "link", "add", "p0", "type", "veth", "peer", "name", "p1")
        r = subprocess.run(
            ["ip", "netns", "exec", name, "tc", "qdisc", "add", "dev", "p0", "root", "netem",
             "delay", "1ms"],
            capture_output=True, text=True, timeout=10,
        )  # fmt: skip
        if r.returncode == 0:
            return "netem"
        if shutil.which("iptables") is None:
            return None
        r = subprocess.run(
            ["ip", "netns", "exec", name, *_queue_rule("-A", "p0", 0)],
            capture_output=True, text=True, timeout=10,
        )  # fmt: skip
        return "nfqueue" if r.returncode == 0 else None
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=10)


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)
    if check and r.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {r.stderr.strip()}")
    return r


def _queue_rule(op: str, iface: str, queue: int) -> list[str]:
    """iptables rule sending every packet that leaves `iface` to NFQUEUE `queue`.

    (iptables' NFQUEUE target, not nft's `queue` statement: kernels without NFT_QUEUE, like this
    machine's, still have the xtables target.)
    """
    return ["iptables", "-t", "mangle", op, "POSTROUTING", "-o", iface, "-j", "NFQUEUE",
            "--queue-num", str(queue)]  # fmt: skip


def cleanup_stale(prefix: str = PREFIX) -> list[str]:
    """Delete namespaces `<prefix><pid>-*` whose creating process no longer exists."""
    removed = []
    r = _ip("netns", "list", check=False)
    for line in r.stdout.splitlines():
        name = line.split()[0] if line.strip() else ""
        m = re.fullmatch(rf"{re.escape(prefix)}(?:probe)?(\d+)(-\w+)?", name)
        if m and not _pid_alive(int(m.group(1))):
            _kill_in_netns(name)
            _ip("netns", "del", name, check=False)
            removed.append(name)
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _kill_in_netns(name: str) -> None:
    r = _ip("netns", "pids", name, check=False)
    for tok in r.stdout.split():
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(tok), signal.SIGKILL)


@dataclass
class _Emulator:
    proc: subprocess.Popen
    stats_file: Path
    end: str


@dataclass
class TwoHosts:
    """Three namespaces joined by two veth pairs; see the module docstring.

    impairment: None for a clean link. impaired: ends whose egress is impaired. backend: 'auto',
    'netem' or 'nfqueue'. workdir: where emulator statistics are written (a temp dir if None).
    """

    impairment: Impairment | None = field(default_factory=Impairment)
    impaired: Sequence[str] = ("console", "slave")
    backend: str = "auto"
    workdir: Path | None = None
    seed: int = 0
    prefix: str = PREFIX
    emulator_rt_priority: int = 20  # above the stations' SCHED_FIFO 10 (see emulate)
    rto_min_ms: float | None = None  # per-route TCP minimum retransmission timeout (see open)
    ns: dict[str, str] = field(init=False, default_factory=dict)
    procs: list[subprocess.Popen] = field(init=False, default_factory=list)
    cuts: list[tuple[str, str, float]] = field(init=False, default_factory=list)
    active_backend: str | None = field(init=False, default=None)
    _emus: list[_Emulator] = field(init=False, default_factory=list)
    _emus_final: dict[str, dict] = field(init=False, default_factory=dict)
    _tmp: Path | None = field(init=False, default=None)

    # ---- life cycle -------------------------------------------------------------------
    def __enter__(self) -> TwoHosts:
        try:
            self.open()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self) -> TwoHosts:
        reason = unavailable_reason()
        if reason:
            raise NetnsError(reason)
        for end in self.impaired:
            if end not in ENDS:
                raise ValueError(f"impaired end {end!r} must be one of {sorted(ENDS)}")
        cleanup_stale(self.prefix)
        if self.workdir is None:
            import tempfile

            self._tmp = Path(tempfile.mkdtemp(prefix="bht-netns-"))
            self.workdir = self._tmp
        self.workdir = Path(self.workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        pid = os.getpid()
        self.ns = {h: f"{self.prefix}{pid}-{h[0]}" for h in HOSTS}
        for name in self.ns.values():
            _ip("netns", "add", name)
            _ip("-n", name, "link", "set", "lo", "up")
        for a, b in LINKS.values():
            (ha, ia), (hb, ib) = ENDS[a], ENDS[b]
            _ip("link", "add", ia, "netns", self.ns[ha], "type", "veth",
                "peer", "name", ib, "netns", self.ns[hb])  # fmt: skip
            for end in (a, b):
                h, i = ENDS[end]
                _ip("-n", self.ns[h], "addr", "add", f"{ADDR[end]}/24", "dev", i)
                _ip("-n", self.ns[h], "link", "set", i, "up")
        self._tune_routes()
        if self.impairment is not None and self.impaired:
            self.set_impairment(self.impairment)
        return self

    def _tune_routes(self) -> None:
        """With rto_min_ms, give each link's route that TCP minimum retransmission timeout.

        Linux waits at least 200 ms before retransmitting a segment that fast retransmit did not
        recover; on a LAN with a 50 ms link timeout that alone pauses the teleoperation. A
        deployment sets the same on the surgery network's routes (docs/deploy.md). The kernel
        recreates a link's route when the link comes up, so `restore` calls this again.
        """
        if self.rto_min_ms is None:
            return
        for end, (h, i) in ENDS.items():
            net = ADDR[end].rsplit(".", 1)[0] + ".0/24"
            _ip("-n", self.ns[h], "route", "replace", net, "dev", i, "proto", "kernel",
                "scope", "link", "src", ADDR[end], "rto_min", f"{self.rto_min_ms:g}ms")  # fmt: skip

    def close(self) -> None:
        """Stop every process started here (by pid), then delete the namespaces."""
        for p in [*self.procs, *(e.proc for e in self._emus)]:
            _stop(p, grace_s=3.0)
        self.procs.clear()
        for name in self.ns.values():
            _kill_in_netns(name)  # anything a child left behind in our namespaces
            _ip("netns", "del", name, check=False)
        self.ns = {}
        self._emus_final = self._read_emulator_stats()
        self._emus.clear()
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    # ---- running things ---------------------------------------------------------------
    def argv(self, host: str, argv: Sequence[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns[host], *argv]

    def popen(self, host: str, argv: Sequence[str], **kw) -> subprocess.Popen:
        """Start argv inside `host`'s namespace; it is stopped (by pid) when the harness closes.

        `ip netns exec` execs the command, so the Popen's pid is the command's pid.
        """
        kw.setdefault("stdin", subprocess.DEVNULL)
        kw.setdefault("start_new_session", True)
        p = subprocess.Popen(self.argv(host, argv), **kw)
        self.procs.append(p)
        return p

    def run(self, host: str, argv: Sequence[str], timeout: float = 30.0, **kw):
        kw.setdefault("capture_output", True)
        kw.setdefault("text", True)
        return subprocess.run(self.argv(host, argv), timeout=timeout, **kw)

    def address(self, end: str) -> str:
        return ADDR[end]

    # ---- faults -----------------------------------------------------------------------
    def _link_set(self, link: str, state: str) -> float:
        if link not in LINKS:
            raise ValueError(f"link must be one of {sorted(LINKS)}, got {link!r}")
        t = time.monotonic()
        for end in LINKS[link]:
            h, i = ENDS[end]
            _ip("-n", self.ns[h], "link", "set", i, state)
        self.cuts.append((link, state, t))
        return t

    def cut(self, link: str) -> float:
        """Set both ends of `link` down; returns time.monotonic() just before (same clock as
        every process on this machine, namespaces included)."""
        return self._link_set(link, "down")

    def restore(self, link: str) -> float:
        """Set both ends up again (addresses and routes come back with the link)."""
        t = self._link_set(link, "up")
        self._tune_routes()
        return t

    def set_impairment(self, imp: Impairment | None) -> str:
        """Apply (or with None remove) the impairment on every impaired end; returns the backend."""
        self._clear_impairment()
        self.impairment = imp
        if imp is None:
            return "none"
        backend = self.backend if self.backend != "auto" else impairment_backend()
        if backend is None:
            raise NetnsError(
                "no impairment backend: the kernel lacks netem and iptables is missing"
            )
        self.active_backend = backend
        for k, end in enumerate(self.impaired):
            h, i = ENDS[end]
            if backend == "netem":
                r = self.run(h, ["tc", "qdisc", "replace", "dev", i, "root", "netem",
                                 *imp.netem_args()])  # fmt: skip
                if r.returncode != 0:
                    raise NetnsError(f"tc netem on {end}: {r.stderr.strip()}")
                continue
            queue = k
            stats = self.workdir / f"emulator-{end}.json"
            stats.unlink(missing_ok=True)
            cmd = [sys.executable, str(Path(__file__).resolve()), "emulate", "--queue",
                   str(queue), "--delay-ms", str(imp.delay_ms), "--jitter-ms",
                   str(imp.jitter_ms), "--loss-pct", str(imp.loss_pct), "--burst-len",
                   str(imp.burst_len), "--seed",
                   str(self.seed + k), "--stats", str(stats), "--rt-priority",
                   str(self.emulator_rt_priority)]  # fmt: skip
            proc = subprocess.Popen(
                self.argv(h, cmd), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=subprocess.PIPE, text=True, start_new_session=True,
            )  # fmt: skip
            line = proc.stdout.readline() if proc.stdout else ""
            if not line.startswith("ready"):
                _stop(proc, 1.0)
                err = proc.stderr.read() if proc.stderr else ""
                raise NetnsError(f"emulator on {end} did not start: {line.strip()} {err[-500:]}")
            self._emus.append(_Emulator(proc, stats, end))
            r = self.run(h, _queue_rule("-A", i, queue))
            if r.returncode != 0:
                raise NetnsError(f"iptables on {end}: {r.stderr.strip()}")
        return backend

    def _clear_impairment(self) -> None:
        for end in self.impaired:
            h, i = ENDS[end]
            if h not in self.ns:
                continue
            self.run(h, ["tc", "qdisc", "del", "dev", i, "root"])
            if shutil.which("iptables"):
                self.run(h, ["iptables", "-t", "mangle", "-F", "POSTROUTING"])
        for e in self._emus:
            _stop(e.proc, 2.0)
        self._emus_final = self._read_emulator_stats()
        self._emus.clear()

    def impairment_stats(self) -> dict[str, dict]:
        """Per impaired end: packets seen and dropped (and hold times for nfqueue).

        netem: parsed from `tc -s qdisc`; nfqueue: the emulator writes its counters every second,
        on SIGUSR1 (sent here) and when it stops.
        """
        out: dict[str, dict] = {}
        if self.active_backend == "netem":
            for end in self.impaired:
                h, i = ENDS[end]
                r = self.run(h, ["tc", "-s", "qdisc", "show", "dev", i])
                m = re.search(r"Sent (\d+) bytes (\d+) pkt \(dropped (\d+)", r.stdout)
                if m:
                    out[end] = {"packets": int(m.group(2)) + int(m.group(3)),
                                "dropped": int(m.group(3))}  # fmt: skip
            return out
        asked = []
        for e in self._emus:
            if e.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    e.proc.send_signal(signal.SIGUSR1)
                    asked.append(e)
        if asked:
            time.sleep(0.2)  # the emulator's loop wakes at least every 50 ms
        for e in self._emus:
            with contextlib.suppress(FileNotFoundError, json.JSONDecodeError):
                out[e.end] = json.loads(e.stats_file.read_text())
        return out or dict(self._emus_final)

    def _read_emulator_stats(self) -> dict[str, dict]:
        out = {}
        for e in self._emus:
            with contextlib.suppress(FileNotFoundError, json.JSONDecodeError):
                out[e.end] = json.loads(e.stats_file.read_text())
        return out or dict(self._emus_final)


def _stop(p: subprocess.Popen, grace_s: float) -> None:
    """SIGTERM, wait, SIGKILL: by this process's pid only."""
    if p.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        p.send_signal(signal.SIGTERM)
    try:
        p.wait(grace_s)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            p.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(5.0)


# ===================================================================== the NFQUEUE emulator
#
# nfnetlink_queue over a raw netlink socket (linux/netfilter/nfnetlink_queue.h): bind a queue,
# ask for metadata only (the verdict needs the packet id, not the bytes), then answer each
# packet with NF_ACCEPT after its delay or NF_DROP at once.

NETLINK_NETFILTER = 12
SOL_NETLINK = 270
NETLINK_NO_ENOBUFS = 5
NFNL_SUBSYS_QUEUE = 3
NFQNL_MSG_PACKET, NFQNL_MSG_VERDICT, NFQNL_MSG_CONFIG = 0, 1, 2
NFQA_CFG_CMD, NFQA_CFG_PARAMS, NFQA_CFG_QUEUE_MAXLEN = 1, 2, 3
NFQNL_CFG_CMD_BIND, NFQNL_CFG_CMD_UNBIND = 1, 2
NFQNL_COPY_META = 1
NFQA_PACKET_HDR, NFQA_VERDICT_HDR = 1, 2
NF_DROP, NF_ACCEPT = 0, 1
NLM_F_REQUEST, NLM_F_ACK = 1, 4
NLMSG_ERROR, NLMSG_DONE = 2, 3
NLMSG = struct.Struct("=IHHII")
NFGEN = struct.Struct("=BBH")  # family, version, res_id (big-endian, packed by hand)


def _attr(kind: int, payload: bytes) -> bytes:
    n = 4 + len(payload)
    return struct.pack("=HH", n, kind) + payload + b"\0" * ((4 - n % 4) % 4)


def _msg(msg_type: int, queue: int, attrs: bytes, seq: int, flags: int = NLM_F_REQUEST) -> bytes:
    body = struct.pack("=BB", socket.AF_UNSPEC, 0) + struct.pack(">H", queue) + attrs
    return (
        NLMSG.pack(NLMSG.size + len(body), (NFNL_SUBSYS_QUEUE << 8) | msg_type, flags, seq, 0)
        + body
    )


class NfQueue:
    """One bound NFQUEUE: packet ids in, verdicts out."""

    def __init__(self, queue: int, maxlen: int = 4096) -> None:
        self.queue = queue
        s = self.sock = socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, NETLINK_NETFILTER)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        with contextlib.suppress(OSError):
            s.setsockopt(SOL_NETLINK, NETLINK_NO_ENOBUFS, 1)
        s.bind((0, 0))
        self.seq = 0
        self._config(_attr(NFQA_CFG_CMD, struct.pack("=BxH", NFQNL_CFG_CMD_BIND, 0)))
        self._config(_attr(NFQA_CFG_PARAMS, struct.pack(">IB", 0, NFQNL_COPY_META)))
        self._config(_attr(NFQA_CFG_QUEUE_MAXLEN, struct.pack(">I", maxlen)))
        s.setblocking(False)

    def _config(self, attrs: bytes) -> None:
        self.seq += 1
        self.sock.send(
            _msg(NFQNL_MSG_CONFIG, self.queue, attrs, self.seq, NLM_F_REQUEST | NLM_F_ACK)
        )
        data = self.sock.recv(65536)
        _, t, _, _, _ = NLMSG.unpack_from(data, 0)
        if t == NLMSG_ERROR:
            (err,) = struct.unpack_from("=i", data, NLMSG.size)
            if err != 0:
                raise OSError(-err, f"nfqueue config: {os.strerror(-err)}")

    def packets(self) -> list[int]:
        """Ids of the packets queued since the last call (non-blocking)."""
        ids: list[int] = []
        while True:
            try:
                data = self.sock.recv(1 << 16)
            except BlockingIOError:
                return ids
            off = 0
            while off + NLMSG.size <= len(data):
                n, t, _, _, _ = NLMSG.unpack_from(data, off)
                if n < NLMSG.size:
                    break
                if t == (NFNL_SUBSYS_QUEUE << 8) | NFQNL_MSG_PACKET:
                    pid = self._packet_id(data[off + NLMSG.size + NFGEN.size : off + n])
                    if pid is not None:
                        ids.append(pid)
                off += (n + 3) & ~3

    @staticmethod
    def _packet_id(attrs: bytes) -> int | None:
        off = 0
        while off + 4 <= len(attrs):
            n, kind = struct.unpack_from("=HH", attrs, off)
            if n < 4:
                return None
            if kind & 0x3FFF == NFQA_PACKET_HDR:
                return struct.unpack_from(">I", attrs, off + 4)[0]
            off += (n + 3) & ~3
        return None

    def verdict(self, packet_id: int, verdict: int) -> None:
        self.seq += 1
        attrs = _attr(NFQA_VERDICT_HDR, struct.pack(">II", verdict, packet_id))
        self.sock.send(_msg(NFQNL_MSG_VERDICT, self.queue, attrs, self.seq))

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.setblocking(True)
            self._config(_attr(NFQA_CFG_CMD, struct.pack("=BxH", NFQNL_CFG_CMD_UNBIND, 0)))
        self.sock.close()


def emulate(
    queue: int, imp: Impairment, seed: int, stats_path: Path | None, rt_priority: int = 0
) -> int:
    """Hold or drop each queued packet as common.linkmodel.LinkModel says (the lockstep link's
    model: U(delay ± jitter), independent or bursty loss), until SIGTERM.

    rt_priority > 0: run under SCHED_FIFO at that priority (best effort). On one machine the
    emulated wire shares the CPUs with the stations, whose control threads are SCHED_FIFO 10:
    below them the emulator was starved (packets held up to 950 ms instead of 5 ms, measured
    with two stations and a router on 2 cores), which is CPU contention, not a network.
    """
    if rt_priority > 0:
        with contextlib.suppress(AttributeError, PermissionError, OSError):
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
    link = LinkModel(imp.params(), seed)
    q = NfQueue(queue)
    stop: list[int] = []
    dump_now: list[int] = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda s, f: stop.append(s))
    signal.signal(signal.SIGUSR1, lambda s, f: dump_now.append(s))  # counters, now
    heap: list[tuple[float, int, float]] = []  # (release time, packet id, arrival time)
    holds: list[float] = []
    counts = {"packets": 0, "dropped": 0, "accepted": 0}
    next_dump = time.monotonic() + 1.0
    print("ready", flush=True)

    def dump() -> None:
        if stats_path is None:
            return
        h = sorted(holds)
        pick = (lambda f: round(1e3 * h[min(len(h) - 1, int(f * len(h)))], 3)) if h else None
        out = dict(counts, queue=queue, delay_ms=imp.delay_ms, jitter_ms=imp.jitter_ms,
                   loss_pct=imp.loss_pct, backend="nfqueue",
                   hold_ms_p50=pick(0.5) if h else None, hold_ms_p99=pick(0.99) if h else None,
                   hold_ms_max=round(1e3 * h[-1], 3) if h else None,
                   loss_measured_pct=round(100 * counts["dropped"] / counts["packets"], 3)
                   if counts["packets"] else None)  # fmt: skip
        tmp = stats_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(out))
        tmp.replace(stats_path)

    try:
        while not stop:
            now = time.monotonic()
            timeout = min(0.05, max(0.0, heap[0][0] - now)) if heap else 0.05
            try:
                ready, _, _ = select.select([q.sock], [], [], timeout)
            except InterruptedError:
                continue
            now = time.monotonic()
            if ready:
                for pid in q.packets():
                    counts["packets"] += 1
                    d = link.transit()
                    if d is None:
                        q.verdict(pid, NF_DROP)
                        counts["dropped"] += 1
                    else:
                        heapq.heappush(heap, (now + d, pid, now))
            now = time.monotonic()
            while heap and heap[0][0] <= now:
                _, pid, t_in = heapq.heappop(heap)
                q.verdict(pid, NF_ACCEPT)
                counts["accepted"] += 1
                if len(holds) < 2_000_000:
                    holds.append(now - t_in)
            if now >= next_dump or dump_now:
                dump()
                dump_now.clear()
                next_dump = now + 1.0
    finally:
        for _, pid, _ in heap:  # release what is held rather than strand it
            with contextlib.suppress(OSError):
                q.verdict(pid, NF_ACCEPT)
        q.close()
        dump()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="tests/tools/netns.py", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("emulate", help="delay/loss emulator on an NFQUEUE (run inside a netns)")
    e.add_argument("--queue", type=int, default=0)
    e.add_argument("--delay-ms", type=float, default=5.0)
    e.add_argument("--jitter-ms", type=float, default=1.0)
    e.add_argument("--loss-pct", type=float, default=1.0)
    e.add_argument("--burst-len", type=float, default=0.0, help="0: independent loss")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--stats", type=Path, default=None)
    e.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority (0: off)")
    sub.add_parser("check", help="say whether the harness can run here, and with which backend")
    sub.add_parser("cleanup", help="delete namespaces left by dead processes")
    a = p.parse_args(argv)
    if a.cmd == "emulate":
        imp = Impairment(a.delay_ms, a.jitter_ms, a.loss_pct, a.burst_len)
        return emulate(a.queue, imp, a.seed, a.stats, a.rt_priority)
    if a.cmd == "cleanup":
        print("\n".join(cleanup_stale()) or "nothing to clean")
        return 0
    reason = unavailable_reason()
    print(reason or f"ok: impairment backend {impairment_backend()}")
    return 1 if reason else 0


if __name__ == "__main__":
    sys.exit(main())
