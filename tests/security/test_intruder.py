"""Intruders against the secure router (deploy/secure: mutual TLS, access control, default deny).

Every party is its own process (tests/security/peer.py, or the real `bht slave`): delivery inside
one Zenoh session skips the access control, so an in-process check would prove nothing.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from bht import certs
from bht.keys import write_key_file

from .conftest import (
    PY,
    client_config,
    finish,
    free_port,
    run_peer,
    start_peer,
    wait_listening,
    write_config,
)

CONSOLE_MARK, INTRUDER_MARK, SLAVE_MARK, VIEWER_MARK = "0", "111", "222", "333"


@pytest.fixture(scope="module")
def cfgs(pki, secure_router, tmp_path_factory):
    d = tmp_path_factory.mktemp("clients")
    r = secure_router["router"]
    plain = client_config(pki, "console", r)
    plain["connect"]["endpoints"] = [
        e.replace("tls/", "tcp/") for e in plain["connect"]["endpoints"]
    ]
    plain["transport"]["link"]["protocols"] = ["tcp"]
    made = {
        "console": client_config(pki, "console", r),
        "slave": client_config(pki, "slave", r),
        "viewer": client_config(pki, "viewer", r),
        "intruder": client_config(pki, "console", r, cert="intruder"),
        "nocert": client_config(pki, "console", r, cert=""),
        "forged": client_config(pki, "console", r, cert="console", key_dir=pki["root"] / "foreign"),
        "plain": plain,
    }
    return {k: write_config(d / f"{k}.json5", v) for k, v in made.items()}


@pytest.mark.parametrize("who", ["nocert", "forged", "plain"])
def test_no_valid_certificate_no_session(cfgs, who):
    """Without a certificate, with CN=console signed by another CA, or over plain TCP: the
    router refuses the link, so zenoh.open fails (a client that cannot reach a router)."""
    out = run_peer(cfgs[who], "open")
    assert out["opened"] is False, out
    assert "Unable to connect" in out["error"]


def test_the_legitimate_identities_open_sessions(cfgs):
    for who in ("console", "slave", "viewer", "intruder"):
        assert run_peer(cfgs[who], "open")["opened"] is True, who


def test_wrong_cn_puts_are_dropped_while_the_console_gets_through(cfgs, procs):
    """A CA-signed certificate with CN=intruder (and the slave's and viewer's own certificates)
    put forged ENGAGED master samples with the console's station id on measured_cp; the router's
    ACL drops them. The same slave-identity subscriber, listening all along, receives every
    sample of the real console identity."""
    key = "bht/intr1/console/measured_cp"
    sub = start_peer(procs, cfgs["slave"], "sub", key, "9")
    n = 150
    forgers = [("intruder", INTRUDER_MARK), ("slave", SLAVE_MARK), ("viewer", VIEWER_MARK)]
    sent = {}
    for who, mark in [*forgers, ("console", CONSOLE_MARK)]:
        sent[who] = run_peer(cfgs[who], "pub", key, str(n), "300", "master", mark)
        assert sent[who]["sent"] == n, (who, sent[who])  # the put itself does not fail
    got = finish(sub)
    assert got["per_marker"] == {CONSOLE_MARK: n}, got
    assert got["received"] == n


def test_viewer_receives_but_cannot_publish(cfgs, procs):
    key = "bht/intr2/console/measured_cp"
    viewer = start_peer(procs, cfgs["viewer"], "sub", key, "4")
    slave = start_peer(procs, cfgs["slave"], "sub", "bht/intr2/slave/measured_cf", "4")
    run_peer(cfgs["console"], "pub", key, "50", "300", "master", CONSOLE_MARK)
    run_peer(cfgs["viewer"], "pub", "bht/intr2/slave/measured_cf", "50", "300", "master", "9")
    assert finish(viewer)["received"] == 50
    assert finish(slave)["received"] == 0  # the viewer's puts never reach the slave


def test_only_the_console_can_announce_the_console(cfgs, procs):
    """The slave station starts its loop when the console's liveliness token appears: an
    intruder (or the slave's own identity) declaring that token is not seen by the slave."""
    key = "bht/intr3/alive/console"
    watch = start_peer(procs, cfgs["slave"], "alive", key, "9")
    for who in ("intruder", "slave", "viewer"):
        run_peer(cfgs[who], "pub", "bht/intr3/console/measured_cp", "1", "10", "master", "0", key)
    run_peer(cfgs["console"], "pub", "bht/intr3/console/measured_cp", "1", "10", "master", "0", key)
    tokens = [t.split("@")[0] for t in finish(watch)["tokens"]]
    assert tokens == [f"PUT:{key}", f"DELETE:{key}"], tokens  # the console's, once


@pytest.mark.slow
def test_authorised_garbage_is_rejected_by_reason_and_the_slave_keeps_running(
    cfgs, secure_router, pki, procs, tmp_path
):
    """The real slave station behind the secure router; a session holding the console's
    certificate announces the console and then puts malformed, implausible and replayed samples
    on measured_cp at 200 Hz. The slave's decoder (common.wire) rejects each, counted by reason
    in slave.json; valid samples in state ENABLED are accepted but never followed; the slave
    runs its full duration, never engages and never faults."""
    session, duration = "garb", 5.0
    slave_cfg = write_config(
        tmp_path / "slave.json5", certs.zenoh_config("slave", pki["dir"], secure_router["router"])
    )
    slave = procs.start(
        [PY, "-m", "bht.cli", "slave", "--zenoh-config", str(slave_cfg), "--session", session,
         "--duration", str(duration), "--out", str(tmp_path), "--wait-peer", "40", "--quiet",
         "--insecure"],  # the decoder's reasons are under test, not the authentication
    )  # fmt: skip
    key = f"bht/{session}/console/measured_cp"
    token = f"bht/{session}/alive/console"
    # 9 s of puts, 3 s of them valid (peer.Garbage.WARMUP): the slave's loop starts about 2 s
    # after the token, inside the valid ones, and they outlast its run
    sent = run_peer(cfgs["console"], "pub", key, "1800", "200", "garbage", "0", token, timeout=60)
    _, err = slave.communicate(timeout=60)
    assert slave.returncode == 0, err[-2000:]
    info = json.loads((tmp_path / "slave.json").read_text())
    link, station = info["link"], info["station"]
    assert info["stopped_by"] == "duration" and info["loop"]["cycles"] == int(duration * 1000)
    expected = {r for r in sent["expected"] if r != "accepted"}
    # "clock" is no kind of the garbage: it marks valid samples that arrived more than timeout_s
    # sooner after their stamp than the reference sample did, which happens only when that first
    # accepted sample was itself delivered late (seen once on a fresh clone: 9 such rejections
    # while the filter re-confirmed its reference); it is this machine's timing, so it is allowed
    # and printed, not asserted
    got = set(link["rejected"])
    assert expected <= got <= expected | {"clock"}, (link["rejected"], sent["expected"])
    assert all(link["rejected"][r] >= 5 for r in expected), link["rejected"]
    # each sample the slave took was either rejected (by reason) or accepted; a few are
    # overwritten in the mailbox by the next one before the control tick takes them
    taken = link["messages_received"] - link["messages_overwritten"]
    assert link["rejected_total"] + link["messages_accepted"] == taken
    assert link["messages_accepted"] >= 20
    assert station["final_state"] == "ENABLED"
    assert set(station["state_fraction"]) == {"ENABLED"}  # never ENGAGED, never FAULT
    # every reason is logged, at most once per second each (not once per message)
    logged = [ln for ln in err.splitlines() if "rejected" in ln and "message(s)" in ln]
    assert {r for r in expected if any(f"({r})" in ln for ln in logged)} == expected
    assert len(logged) <= len(got) * (duration + 1) < link["rejected_total"]
    print(
        f"\ngarbage: sent {sent['sent']} ({sent['expected']}); slave received "
        f"{link['messages_received']}, rejected {link['rejected']}, accepted "
        f"{link['messages_accepted']}, overwritten {link['messages_overwritten']}"
    )


@pytest.mark.slow
def test_ca_rotation_with_a_bundle_accepts_old_and_new_certificates(tmp_path, procs):
    """During a CA rotation every host trusts both CAs (ca.pem holds the two certificates): a
    console still on the old CA and a slave and router already on the new one talk through the
    ACL; a certificate from a third CA is still refused."""
    old, new, other, mix = (tmp_path / n for n in ("old", "new", "other", "mix"))
    for d in (old, new, other):
        certs.issue(d)
    mix.mkdir()
    (mix / "ca.pem").write_bytes((old / "ca.pem").read_bytes() + (new / "ca.pem").read_bytes())
    for src, names in ((new, ("router", "slave")), (old, ("console",)), (other, ("viewer",))):
        for n in names:
            for ext in ("pem", "key"):
                (mix / f"{n}.{ext}").write_bytes((src / f"{n}.{ext}").read_bytes())
    port = free_port()
    router = [f"127.0.0.1:{port}"]
    files = certs.write_zenoh_configs(tmp_path / "z", mix, router)
    procs.start([PY, "-m", "bht.cli", "router", "--zenoh-config", str(files["router"])])
    wait_listening(port)
    key = "bht/rot/console/measured_cp"
    sub = start_peer(procs, files["slave"], "sub", key, "4")
    assert run_peer(files["console"], "pub", key, "40", "200", "master", "0")["sent"] == 40
    assert finish(sub)["received"] == 40
    assert run_peer(files["viewer"], "open")["opened"] is False  # the third CA's viewer


def _start_router(procs, config: Path, port: int):
    p = procs.start([PY, "-m", "bht.cli", "router", "--zenoh-config", str(config)])
    wait_listening(port)
    return p


def test_the_acl_of_one_session_lets_through_its_exact_keys_only(pki, procs, tmp_path):
    """A router whose access control is for session or3 (`bht certs --session or3`): the
    console's samples on bht/or3/console/measured_cp reach the slave identity; its puts on a
    sub-key and on another session's measured_cp reach nobody, not even a subscriber on that
    exact key, and wildcard subscriptions (the slave on console/**, the viewer on bht/or3/**)
    are sent nothing. Under a `console/**`, any-session ACL all of these were delivered."""
    port = free_port()
    router = [f"127.0.0.1:{port}"]
    files = certs.write_zenoh_configs(tmp_path / "z", pki["dir"], router, session="or3")
    _start_router(procs, files["router"], port)
    exact, sub_key = "bht/or3/console/measured_cp", "bht/or3/console/measured_cp/x/y"
    other = "bht/or4/console/measured_cp"
    listeners = {
        "exact": start_peer(procs, files["slave"], "sub", exact, "8"),
        "sub_key": start_peer(procs, files["slave"], "sub", sub_key, "8"),
        "other": start_peer(procs, files["slave"], "sub", other, "8"),
        "wildcard": start_peer(procs, files["slave"], "sub", "bht/or3/console/**", "8"),
        "viewer": start_peer(procs, files["viewer"], "sub", "bht/or3/**", "8"),
    }
    n = 40
    for key in (exact, sub_key, other):
        assert run_peer(files["console"], "pub", key, str(n), "200", "master", "0")["sent"] == n
    got = {k: finish(p)["received"] for k, p in listeners.items()}
    assert got == {"exact": n, "sub_key": 0, "other": 0, "wildcard": 0, "viewer": 0}, got


@pytest.mark.parametrize("cert", ["slave", "viewer", "console"])
def test_no_station_connects_to_a_router_started_with_another_identitys_certificate(
    pki, procs, tmp_path, cert
):
    """A rogue `bht router` listening with a station's or the viewer's certificate (signed by the
    real CA, so it passes mutual TLS itself): the console, slave and viewer client configs, the
    ones the stations load, refuse it (the certificate is not for serverAuth and names no
    address), so no session opens. A slave client opens one with a router that has the router's
    own certificate (control)."""
    port = free_port()
    router = [f"127.0.0.1:{port}"]
    rogue = certs.zenoh_config("router", pki["dir"], router)
    tls = rogue["transport"]["link"]["tls"]
    for k in ("listen", "connect"):
        tls[f"{k}_private_key"] = str(pki["dir"] / f"{cert}.key")
        tls[f"{k}_certificate"] = str(pki["dir"] / f"{cert}.pem")
    r = _start_router(procs, write_config(tmp_path / "rogue.json5", rogue), port)
    clients = {
        role: write_config(tmp_path / f"{role}.json5", certs.zenoh_config(role, pki["dir"], router))
        for role in ("console", "slave", "viewer")
    }
    for role, cfg in clients.items():
        out = run_peer(cfg, "open")
        assert out["opened"] is False, (role, out)
    r.terminate()
    r.wait(10)
    port = free_port()
    router = [f"127.0.0.1:{port}"]
    genuine = certs.write_zenoh_configs(tmp_path / "genuine", pki["dir"], router)
    _start_router(procs, genuine["router"], port)
    assert run_peer(genuine["slave"], "open")["opened"] is True


@pytest.mark.slow
def test_the_pedal_works_through_the_router_with_the_consoles_identity_only(pki, procs, tmp_path):
    """The real console and slave behind a router with this session's ACL: `bht operator` with
    the console's certificate reaches the console (it may read the console's state and put on
    its operator key); with the slave's certificate it sees no console to address and sends
    nothing."""
    session, port = "pedal", free_port()
    files = certs.write_zenoh_configs(tmp_path / "z", pki["dir"], [f"127.0.0.1:{port}"],
                                      session=session)  # fmt: skip
    _start_router(procs, files["router"], port)
    key = tmp_path / "session.key"
    write_key_file(key)
    common = ["--session", session, "--duration", "12", "--wait-peer", "60", "--quiet",
              "--key-file", str(key), "--out", str(tmp_path)]  # fmt: skip
    stations = [
        procs.start([PY, "-m", "bht.cli", role, "--zenoh-config", str(files[role]), *common])
        for role in ("console", "slave")
    ]

    def operator(identity: str, wait_s: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [PY, "-m", "bht.cli", "operator", "console", "clutch", "--session", session,
             "--zenoh-config", str(files[identity]), "--key-file", str(key), "--wait", wait_s],
            capture_output=True, text=True, timeout=90, stdin=subprocess.DEVNULL,
        )  # fmt: skip

    pedal = operator("console", "40")
    rogue = operator("slave", "2")
    for p in stations:
        _, err = p.communicate(timeout=90)
        assert p.returncode == 0, err[-2000:]
    assert pedal.returncode == 0, pedal.stderr
    assert rogue.returncode == 2 and "nothing was sent" in rogue.stderr, rogue.stderr
    link = json.loads((tmp_path / "console.json").read_text())["link"]
    assert link["operator_commands"] == ["clutch"]
