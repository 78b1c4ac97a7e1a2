"""The UDP sample link (`bht certs --sample-link udp`): what a party without a certificate can do
through the router's UDP port, and what the stations make of it.

UDP carries no TLS, so the router cannot tell who sends on it: its access control lets UDP
transports put and receive the two sample keys of the session and nothing else, and a sample
is only believed when its tag verifies under the session key (docs/protocol.md,
Authentication). Each party is its own process (delivery inside one session skips the ACL).
"""

from __future__ import annotations

import json

import pytest

from bht import certs
from bht.keys import write_key_file

from .conftest import PY, finish, free_port, run_peer, start_peer, wait_listening

SESSION = "or5"


@pytest.fixture
def udp_router(pki, procs, tmp_path):
    port = free_port()
    router = [f"127.0.0.1:{port}"]
    files = certs.write_zenoh_configs(
        tmp_path / "z", pki["dir"], router, session=SESSION, sample_link="udp"
    )
    procs.start([PY, "-m", "bht.cli", "router", "--zenoh-config", str(files["router"])])
    wait_listening(port)
    return files


def test_the_generated_configs_put_only_the_samples_on_udp(pki):
    router = ["10.0.0.5:7447"]
    r = certs.zenoh_config("router", pki["dir"], router, SESSION, "udp")
    assert r["listen"]["endpoints"] == ["tls/10.0.0.5:7447", "udp/10.0.0.5:7448"]
    assert r["transport"]["link"]["protocols"] == ["tls", "udp"]
    assert r["transport"]["link"]["tls"]["enable_mtls"] is True  # TLS is kept for the rest
    udp_rules = [x for x in r["access_control"]["rules"] if x["id"].startswith("udp-")]
    keys = {k for x in udp_rules for k in x["key_exprs"]}
    assert keys == {f"bht/{SESSION}/console/measured_cp", f"bht/{SESSION}/slave/measured_cf"}
    assert {m for x in udp_rules for m in x["messages"]} == {"put", "delete", "declare_subscriber"}
    s = certs.samples_config("slave", router)
    assert s["connect"]["endpoints"] == ["udp/10.0.0.5:7448"]
    assert s["transport"]["link"]["protocols"] == ["udp"] and "tls" not in s["transport"]["link"]
    # the default is unchanged: TLS only, no UDP subject
    d = certs.zenoh_config("router", pki["dir"], router, SESSION)
    assert d["transport"]["link"]["protocols"] == ["tls"]
    assert all("link_protocols" not in x for x in d["access_control"]["subjects"])
    with pytest.raises(certs.ConfigError, match="sample link must be one of tls, udp"):
        certs.zenoh_config("router", pki["dir"], router, SESSION, "quic")


def test_a_udp_party_reaches_the_sample_keys_and_nothing_else(udp_router, procs):
    """Without a certificate, through the router's UDP port: its puts on measured_cp reach a
    sample subscriber (the station's tag check is what rejects them, next test); its puts on the
    console's operating_state and on the console's operator key, and the console's liveliness
    token it declares, reach no TLS station identity."""
    f, b = udp_router, f"bht/{SESSION}"
    listeners = {
        "samples": start_peer(procs, f["slave-samples"], "sub", f"{b}/console/measured_cp", "8"),
        "state": start_peer(procs, f["slave"], "sub", f"{b}/console/operating_state", "8"),
        "operator": start_peer(procs, f["console"], "sub", f"{b}/console/operator", "8"),
    }
    alive = start_peer(procs, f["slave"], "alive", f"{b}/alive/console", "8")
    n = 40
    for key in ("console/measured_cp", "console/operating_state", "console/operator"):
        out = run_peer(f["console-samples"], "pub", f"{b}/{key}", str(n), "200", "master", "0",
                       f"{b}/alive/console")  # fmt: skip
        assert out["sent"] == n, out
    got = {k: finish(p)["received"] for k, p in listeners.items()}
    # the sample link is best effort over datagrams: a few may be lost (seen: 37 of 40 on a fresh
    # clone), so the samples must arrive, not all of them; the TLS keys must get none
    assert got["state"] == 0 and got["operator"] == 0, got
    assert n // 2 <= got["samples"] <= n, got
    assert finish(alive)["tokens"] == []


@pytest.mark.slow
def test_the_slave_rejects_untagged_samples_from_the_udp_port(udp_router, procs, tmp_path):
    """The real `bht slave` with a session key, its samples on the UDP session: a party without
    the key puts 600 ENGAGED master samples there (3 s) while the slave runs; every one the slave
    takes is rejected (`mac`), it never engages and never faults."""
    key_file = write_key_file(tmp_path / "session.key")
    duration = 6.0
    slave = procs.start(
        [PY, "-m", "bht.cli", "slave", "--zenoh-config", str(udp_router["slave"]),
         "--zenoh-samples-config", str(udp_router["slave-samples"]), "--session", SESSION,
         "--duration", str(duration), "--out", str(tmp_path), "--wait-peer", "0",
         "--key-file", str(key_file)],
    )  # fmt: skip
    head = []
    for line in slave.stderr:  # its loop runs (and the sample session is declared) from here
        head.append(line)
        if ": running " in line or slave.poll() is not None:
            break
    assert any(": running " in ln for ln in head), "".join(head)[-2000:]
    sent = run_peer(udp_router["console-samples"], "pub", f"bht/{SESSION}/console/measured_cp",
                    "600", "200", "master-to-slave", "0", timeout=90)  # fmt: skip
    _, err = slave.communicate(timeout=60)
    assert slave.returncode == 0, err[-2000:]
    info = json.loads((tmp_path / "slave.json").read_text())
    link, station = info["link"], info["station"]
    print(f"\nudp forger: sent {sent['sent']}; slave received {link['messages_received']}, "
          f"rejected {link['rejected']}, accepted {link['messages_accepted']}")  # fmt: skip
    assert link["messages_received"] > 0  # they did arrive over UDP
    assert {r for r, k in link["rejected"].items() if k} == {"mac"}
    assert link["messages_accepted"] == 0
    assert "ENGAGED" not in station["state_fraction"] and "FAULT" not in station["state_fraction"]
