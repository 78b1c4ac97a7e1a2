"""runtime.zenoh_transport: configs (built-in == deploy files), the latest-value mailbox, a real two-session
exchange with liveliness, and stations' sessions through `bht router`."""

import json
import time
from pathlib import Path

import pytest
import zenoh

from common import wire
from common.errors import BhtError, ConfigError
from runtime import zenoh_transport as transport
from runtime.zenoh_transport import Mailbox, StationTransport, default_config_dict, make_config

from .conftest import REPO, assert_only_late_rejections, bht, free_ports

DEPLOY = REPO / "deploy" / "zenoh"
KEYS = ("mode", "listen/endpoints", "connect/endpoints", "scouting/multicast/enabled",
        "transport/unicast/lowlatency", "transport/unicast/qos/enabled",
        "transport/link/tx/lease", "transport/link/tx/keep_alive")  # fmt: skip


def _get(cfg: zenoh.Config, key: str):
    return json.loads(cfg.get_json(key))


@pytest.mark.parametrize("role", ["console", "slave"])
def test_builtin_default_equals_deploy_file(role):
    builtin = make_config(role)
    file = make_config(role, DEPLOY / f"peer-{role}.json5")
    for key in KEYS:
        assert _get(builtin, key) == _get(file, key), key


@pytest.mark.parametrize(
    "name", ["peer-console", "peer-slave", "router", "console-via-router", "slave-via-router"]
)
def test_deploy_files_use_the_measured_transport(name):
    """Loopback peers: lowlatency (measured ~25 % less latency). Over a network (router path):
    the queued transport with dropping puts, because a cut link blocked lowlatency puts for
    seconds in the two-host tests (tests/security/test_two_hosts.py)."""
    cfg = zenoh.Config.from_file(str(DEPLOY / f"{name}.json5"))
    networked = name in ("router", "console-via-router", "slave-via-router")
    assert _get(cfg, "transport/unicast/lowlatency") is (not networked)
    assert _get(cfg, "transport/unicast/qos/enabled") is networked
    assert _get(cfg, "scouting/multicast/enabled") is False
    mode = {"router": "router", "console-via-router": "client", "slave-via-router": "client"}
    assert _get(cfg, "mode") == mode.get(name, "peer")


def test_endpoint_overrides_and_errors(tmp_path: Path):
    cfg = make_config("slave", listen=["tcp/127.0.0.1:1"], connect=["tcp/127.0.0.1:2"])
    assert _get(cfg, "listen/endpoints") == ["tcp/127.0.0.1:1"]
    assert _get(cfg, "connect/endpoints") == ["tcp/127.0.0.1:2"]
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: 'peer', nosuchkey: 1 }")
    with pytest.raises(ConfigError):
        make_config("console", bad)
    with pytest.raises(ConfigError):
        make_config("bystander")


def test_zenoh_errors_are_one_line_naming_what_was_wrong(tmp_path: Path):
    """Zenoh's errors carry Rust source paths, nested Json5Err(...) and multi-line parse
    diagrams; what the user reads is one line naming the file or option."""
    broken = tmp_path / "broken.json5"
    broken.write_text("{ mode: \n")
    with pytest.raises(ConfigError) as e:
        make_config("console", broken)
    msg = str(e.value)
    assert msg.startswith(f"zenoh config {broken}: ") and "\n" not in msg and ".rs:" not in msg
    with pytest.raises(ConfigError) as e:
        make_config("console", connect=["garbage"])
    assert str(e.value) == (
        "connect endpoints ['garbage']: Endpoints must be of the form "
        "<protocol>/<address>[?<metadata>][#<config>]: garbage"
    )
    cfg = make_config("console", listen=["tcp/127.0.0.1:99999"])  # parses; fails on open
    with pytest.raises(BhtError) as e:
        transport.open_session(cfg, "console 's1'")
    assert str(e.value) == "console 's1': Zenoh could not open the session: invalid port value"


def test_default_ports_are_distinct():
    assert transport.DEFAULT_PORTS["console"] != transport.DEFAULT_PORTS["slave"]
    assert default_config_dict("slave")["connect"]["endpoints"] == ["tcp/127.0.0.1:7450"]


def test_mailbox_latest_value_wins():
    box = Mailbox()
    assert box.take() is None
    box.put(b"a", 1.0)
    box.put(b"b", 2.0)
    assert box.take() == (b"b", 2.0)  # "a" was overwritten, never queued
    assert box.take() is None  # nothing new
    box.put(b"c", 3.0)
    assert box.take() == (b"c", 3.0)
    assert (box.received, box.taken, box.overwritten) == (3, 2, 1)


def _pair(session: str):
    pc, ps = free_ports(2)
    c = StationTransport("console", session, make_config("console", listen=[f"tcp/127.0.0.1:{pc}"]))
    s = StationTransport(
        "slave", session,
        make_config("slave", listen=[f"tcp/127.0.0.1:{ps}"], connect=[f"tcp/127.0.0.1:{pc}"]),
    )  # fmt: skip
    return c, s


def _wait(pred, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while not pred() and time.monotonic() < end:
        time.sleep(0.01)
    return pred()


def test_two_sessions_exchange_samples_and_liveliness():
    c, s = _pair("ttest")
    with c, s:
        assert c.wait_for_peer(10.0) and s.wait_for_peer(10.0)
        assert c.watch.alive and s.watch.alive
        for seq in range(1, 4):
            s.publish(_slave_bytes(seq))
        assert _wait(lambda: c.sample_in.received >= 3)
        buf, t_recv = c.sample_in.take()
        assert wire.decode_slave(buf, 2).seq == 3  # the newest one
        c.publish_state(wire.encode_state(1, 1.0, wire.OperatingState.ENGAGED, 1, 7))
        assert _wait(lambda: s.state_in.received >= 1)
        assert wire.decode_state(s.state_in.take()[0], "console", 1).state == 2
        heart = wire.HeartRateMessage(1, 2.0, 72.0, True, False, 0.0, 0.0, 60.0, 100.0)
        s.publish_heart(wire.encode_heart(heart, wire.OperatingState.ENGAGED, 2, 7))
        assert _wait(lambda: c.heart_in.received >= 1)  # on bht/<session>/slave/heart_rate
        assert wire.decode_heart(c.heart_in.take()[0], 2) == heart
        c.publish_heart(b"not sent")  # the console publishes none
        assert c.sent == 0 and s.sent == 3
        s.close()  # the slave leaves: the console's liveliness subscriber gets DELETE
        assert _wait(lambda: not c.watch.alive, 5.0)
        assert c.watch.changes == 2


def _slave_bytes(seq: int) -> bytes:
    import numpy as np

    from common.messages import OperatingState, SlaveSample

    z = np.zeros(3)
    sample = SlaveSample(seq, 1.0 + seq, OperatingState.ENGAGED, z, z, z)
    return wire.encode_slave(sample, 2, 7)  # any non-zero epoch


def test_close_is_idempotent():
    c, _ = _pair("tclose")
    c.open()
    c.close()
    c.close()


@pytest.mark.slow
def test_stations_through_bht_router(tmp_path: Path, reaper):
    import psutil

    (port,) = free_ports(1)
    ep = f"tcp/127.0.0.1:{port}"
    router = bht("router", "--listen", ep)
    reaper.append(psutil.Process(router.pid))
    time.sleep(1.0)
    common = ["--duration", "2", "--session", "viarouter", "--zenoh-connect", ep,
              "--out", str(tmp_path), "--quiet", "--insecure"]  # fmt: skip
    slave = bht("slave", "--zenoh-config", str(DEPLOY / "slave-via-router.json5"), *common)
    console = bht("console", "--zenoh-config", str(DEPLOY / "console-via-router.json5"), *common)
    reaper.extend(psutil.Process(p.pid) for p in (slave, console))
    assert console.wait(60) == 0, console.stderr.read()
    assert slave.wait(60) == 0, slave.stderr.read()
    router.send_signal(2)
    assert router.wait(10) == 130
    for role in ("console", "slave"):
        info = json.loads((tmp_path / f"{role}.json").read_text())
        assert info["link"]["messages_received"] > 1000, role
        assert_only_late_rejections(info["link"])
