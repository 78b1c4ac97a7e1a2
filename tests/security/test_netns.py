"""tests/tools/netns.py: isolation, impairment, link cuts and cleanup of the two-host harness."""

from __future__ import annotations

import json
import subprocess

import pytest

from tests.tools import netns
from tests.tools.netns import ADDR, Impairment, TwoHosts

from .conftest import PY

REASON = netns.unavailable_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=f"two-host harness: {REASON}")

# A TCP echo server and a client measuring round trips (stdlib only, inside the namespaces).
ECHO = """
import socket, sys
s = socket.socket(); s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind((sys.argv[1], 9000)); s.listen(1); print("ready", flush=True)
c, _ = s.accept(); c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
while (d := c.recv(64)):
    c.sendall(d)
"""
PING = """
import json, socket, sys, time
c = socket.create_connection((sys.argv[1], 9000), timeout=5)
c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
r = []
for _ in range(int(sys.argv[2])):
    t = time.monotonic(); c.sendall(b"x" * 32); c.recv(64); r.append(1e3 * (time.monotonic() - t))
    time.sleep(0.002)
r.sort(); print(json.dumps({"p50": r[len(r) // 2], "p99": r[int(0.99 * len(r))], "n": len(r)}))
"""
BLAST = """
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
for _ in range(int(sys.argv[2])):
    s.sendto(b"x" * 32, (sys.argv[1], 9)); time.sleep(0.001)
"""
CONNECT = """
import socket, sys
try:
    socket.create_connection((sys.argv[1], int(sys.argv[2])), timeout=1).close(); print("open")
except OSError as e:
    print(type(e).__name__, e.errno)
"""


def _connect(net: TwoHosts, host: str, addr: str, port: int = 9) -> str:
    return net.run(host, [PY, "-c", CONNECT, addr, str(port)], timeout=20).stdout.strip()


def _ns_list() -> str:
    return subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout


def test_topology_router_reachable_stations_isolated_and_all_removed():
    with TwoHosts(impairment=None) as net:
        names = dict(net.ns)
        assert all(n in _ns_list() for n in names.values())
        # the router is reachable from each station (nothing listens on port 9: refused) ...
        assert _connect(net, "console", ADDR["router-console"]).startswith("ConnectionRefused")
        assert _connect(net, "slave", ADDR["router-slave"]).startswith("ConnectionRefused")
        # ... but a station cannot reach the other one: no route, the router does not forward
        assert _connect(net, "console", ADDR["slave"]).split()[-1] in ("101", "113")  # unreachable
        assert _connect(net, "slave", ADDR["console"]).split()[-1] in ("101", "113")
        # the test host's own interfaces are not in the namespaces
        links = net.run("console", ["ip", "-o", "link"]).stdout
        assert "c0" in links and "eth0" not in links
    left = _ns_list()
    assert not any(n in left for n in names.values()), left


def test_cleanup_on_an_exception_stops_processes_and_deletes_namespaces():
    with pytest.raises(RuntimeError, match="boom"), TwoHosts(impairment=None) as net:
        names = dict(net.ns)
        p = net.popen("router", [PY, "-c", "import time; time.sleep(60)"])
        raise RuntimeError("boom")
    assert p.poll() is not None  # stopped by pid
    left = _ns_list()
    assert not any(n in left for n in names.values())


def test_delay_and_loss_are_applied_on_the_station_egress():
    """One impaired hop per direction: the console -> router round trip carries delay_ms once."""
    imp = Impairment(delay_ms=5.0, jitter_ms=1.0, loss_pct=0.0)
    with TwoHosts(impairment=imp) as net:
        srv = net.popen("router", [PY, "-c", ECHO, ADDR["router-console"]],
                        stdout=subprocess.PIPE, text=True)  # fmt: skip
        assert srv.stdout.readline().strip() == "ready"
        r = net.run("console", [PY, "-c", PING, ADDR["router-console"], "200"], timeout=30)
        rtt = json.loads(r.stdout)
        backend = net.active_backend
        # with loss: the emulator (or netem) counts drops close to the configured rate (UDP
        # datagrams from the slave, so no retransmission waits)
        net.set_impairment(Impairment(delay_ms=1.0, jitter_ms=0.0, loss_pct=20.0))
        net.run("slave", [PY, "-c", BLAST, ADDR["router-slave"], "500"], timeout=30)
        stats = net.impairment_stats()["slave"]
    print(f"\nbackend {backend}: RTT p50 {rtt['p50']:.2f} ms, p99 {rtt['p99']:.2f} ms; {stats}")
    # 5 ms ± 1 ms one way, the way back unimpaired: never below the emulator's minimum (how much
    # this machine adds on top is printed above, not asserted)
    assert rtt["p50"] >= imp.delay_ms - imp.jitter_ms, rtt
    assert stats["packets"] >= 500
    assert 0.14 <= stats["dropped"] / stats["packets"] <= 0.28, stats


def test_cut_and_restore_a_link():
    with TwoHosts(impairment=None) as net:
        t_cut = net.cut("slave")
        assert _connect(net, "slave", ADDR["router-slave"]).split()[-1] in ("101", "113")
        assert "state DOWN" in net.run("router", ["ip", "link", "show", "rs"]).stdout
        # the console's link is untouched
        assert _connect(net, "console", ADDR["router-console"]).startswith("ConnectionRefused")
        t_up = net.restore("slave")
        assert _connect(net, "slave", ADDR["router-slave"]).startswith("ConnectionRefused")
        assert t_up > t_cut and [c[:2] for c in net.cuts] == [("slave", "down"), ("slave", "up")]
