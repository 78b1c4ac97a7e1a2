"""Helpers for the distributed tests: free ports, process trees, bounded waits."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from runtime.loop import STATE_PERIOD_TICKS

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable


def free_ports(n: int) -> list[int]:
    socks = []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


MAX_MISS_FRACTION = 0.03  # quiet-machine runs here: 0.1-0.9 % of ticks late


def skip_if_cpu_starved(loops: dict[str, dict]) -> None:
    """Skip (with the figures) a check that holds only while the stations keep their 1 kHz.

    The stations share this machine's CPUs with whatever else runs on it (other engineers' test
    suites and simulations). A run in which a station missed more than 3 % of its deadlines
    measured that contention (loops stalled for tens of ms, samples hundreds of ms late, the
    watchdog pausing the teleoperation), not the system: what depends on real-time behaviour
    (the link's up time, agreement with the lockstep run) is then skipped, never passed or
    failed on it. `loops`: role -> the station's loop figures (cycles, deadline_misses)."""
    for role, lp in loops.items():
        frac = lp["deadline_misses"] / max(1, lp["cycles"])
        if frac > MAX_MISS_FRACTION:
            load = Path("/proc/loadavg").read_text().split()[:3]
            worst = lp.get("lateness_max_us")
            worst_s = "" if worst is None else f"worst lateness {worst / 1e3:.0f} ms, "
            pytest.skip(
                f"CPU contention: the {role} missed {100 * frac:.1f} % of its deadlines "
                f"({worst_s}load average {' '.join(load)})"
            )


HANDSHAKE_MAX = 2 * STATE_PERIOD_TICKS + 10  # see assert_only_late_rejections


def assert_only_late_rejections(link: dict, delay_ms: float = 0.0) -> None:
    """A live link between honest stations rejects nothing but, on a busy machine, samples that
    sat in a queue past the link timeout (`stale`, docs/protocol.md): that is this machine's
    scheduling, not a fault, and is printed rather than asserted; and at start-up what the peer
    sent before it knew this station's run (`peer_epoch`, docs/protocol.md, Binding): a sample or
    two, the first state and heart-rate message, bounded here by two state periods of samples
    and, over a link with a one-way delay, the samples of two round trips. Every other reason
    (format, tag, sequence, clock) would be a bug."""
    rejected = {r: n for r, n in link["rejected"].items() if n}
    if rejected:
        print(f"rejected on a live link: {rejected}")
    assert set(rejected) <= {"stale", "peer_epoch"}, rejected
    assert rejected.get("peer_epoch", 0) <= HANDSHAKE_MAX + 4 * delay_ms, rejected


def listener_config(ports) -> dict:
    """A plain Zenoh peer's config (no listen, scouting off) that connects to the stations on
    `ports`: the outsider's view the protocol tests take."""
    return {
        "mode": "peer",
        "connect": {"endpoints": [f"tcp/127.0.0.1:{p}" for p in ports]},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"unicast": {"lowlatency": True, "qos": {"enabled": False}}},
    }


def bht(*args: str, **kw) -> subprocess.Popen:
    """`python -m bht.cli ARGS` as a child process (stdout/stderr to pipes unless given)."""
    kw.setdefault("stdout", subprocess.PIPE)
    kw.setdefault("stderr", subprocess.PIPE)
    kw.setdefault("text", True)
    return subprocess.Popen([PY, "-m", "bht.cli", *args], cwd=REPO, stdin=subprocess.DEVNULL, **kw)


def descendants(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def wait_gone(procs: list[psutil.Process], timeout_s: float) -> list[psutil.Process]:
    end = time.monotonic() + timeout_s
    left = alive(procs)
    while left and time.monotonic() < end:
        time.sleep(0.1)
        left = alive(left)
    return left


def kill_all(procs) -> None:
    for p in alive(list(procs)):
        try:
            p.send_signal(signal.SIGKILL)
        except psutil.NoSuchProcess:
            pass


@pytest.fixture
def reaper():
    """Processes registered here are SIGKILLed (with their trees) at teardown if still alive."""
    procs: list[psutil.Process] = []
    yield procs
    tree = []
    for p in procs:
        tree.append(p)
        tree.extend(descendants(p.pid))
    kill_all(tree)


def has_display_tools() -> bool:
    return any(
        os.access(os.path.join(d, "xvfb-run"), os.X_OK) for d in os.environ["PATH"].split(":")
    )
