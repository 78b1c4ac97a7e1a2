"""`bht certs` and the secure configs: files, names, chains, refusals, templates, the ACL's shape."""

from __future__ import annotations

import datetime as dt
import json
import shutil
import stat
import subprocess
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from bht import certs
from bht.keys import public_keys, read_key_file, read_operator_keys, read_public_keys

from .conftest import PY, REPO

FILES = ["ca.pem", "session.key", "operator.key", "stations.pub"] + [
    f"{n}.{e}" for n in certs.IDENTITIES for e in ("pem", "key")
]


def bht_certs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "bht.cli", "certs", *args], cwd=REPO, capture_output=True, text=True, timeout=60
    )


def load(p: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(p.read_bytes())


def _san(c: x509.Certificate) -> tuple[set[str], set[str]]:
    san = c.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    return {str(a) for a in san.get_values_for_type(x509.IPAddress)}, set(
        san.get_values_for_type(x509.DNSName)
    )


def test_cli_writes_the_documented_files_with_names_chains_and_validity(tmp_path):
    out = tmp_path / "pki"
    r = bht_certs("--out", str(out), "--days", "30", "--ip", "192.0.2.7", "--dns", "or-3.local")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)  # no ca.key among them
    ca_dir = tmp_path / "pki-ca"  # the default CA folder, beside --out
    assert sorted(p.name for p in ca_dir.iterdir()) == ["ca.key", "ca.pem"]
    assert (ca_dir / "ca.pem").read_bytes() == (out / "ca.pem").read_bytes()
    ca = load(out / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for n in certs.IDENTITIES:
        c = load(out / f"{n}.pem")
        c.verify_directly_issued_by(ca)  # raises if the CA did not sign it
        assert c.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == n
        days = (c.not_valid_after_utc - dt.datetime.now(dt.UTC)).total_seconds() / 86400
        assert 29.9 < days <= 30.0
    assert "CN=console" in r.stdout
    # the session key of the wire authentication, 0600, read back by the stations' loader; the
    # operator key and the public keys derived from it, read back by their loaders
    session_key = read_key_file(out / "session.key")
    assert len(session_key) == 32
    assert read_operator_keys(out / "operator.key") == read_operator_keys(out / "session.key")
    assert read_public_keys(out / "stations.pub") == public_keys(session_key)


def _eku(c: x509.Certificate) -> set:
    return set(c.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value)


def test_only_the_router_certificate_can_serve_and_names_addresses(tmp_path):
    """serverAuth and network names on the router's certificate alone: the others are
    clientAuth only and name just their identity (checked with the cryptography library and
    with the openssl command line where it is installed)."""
    out = tmp_path / "pki"
    r = bht_certs("--out", str(out), "--ip", "192.0.2.7", "--dns", "router.or3.local")
    assert r.returncode == 0, r.stderr
    router = load(out / "router.pem")
    assert _eku(router) == {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}
    ips, names = _san(router)
    assert ips == {"127.0.0.1", "192.0.2.7", "10.77.1.1", "10.77.2.1"}
    assert names == {"localhost", "router", "router.or3.local"}
    for n in ("console", "slave", "viewer"):
        c = load(out / f"{n}.pem")
        assert _eku(c) == {ExtendedKeyUsageOID.CLIENT_AUTH}, n
        assert _san(c) == (set(), {n}), n
    openssl = shutil.which("openssl")
    if openssl is None:
        return
    for n, serves in (("router", True), ("console", False), ("viewer", False)):
        text = subprocess.run(
            [openssl, "x509", "-in", str(out / f"{n}.pem"), "-noout", "-text"],
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        assert ("TLS Web Server Authentication" in text) == serves, n
        assert ("IP Address:" in text) == serves, n
        assert "TLS Web Client Authentication" in text


def test_the_ca_key_lives_apart_0700_and_no_config_points_at_it(tmp_path):
    out, zdir, ca_dir = tmp_path / "pki", tmp_path / "zenoh", tmp_path / "offline" / "ca"
    r = bht_certs("--out", str(out), "--ca-dir", str(ca_dir), "--zenoh-configs", str(zdir))
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE(ca_dir.stat().st_mode) == 0o700
    assert stat.S_IMODE((ca_dir / "ca.key").stat().st_mode) == 0o600
    assert not (out / "ca.key").exists()
    for f in zdir.iterdir():
        text = f.read_text()
        assert str(ca_dir) not in text and "ca.key" not in text, f
    assert str(ca_dir) in r.stdout  # it says where the key went


@pytest.mark.parametrize("where", ["out", "inside-out", "zenoh", "holds-out"])
def test_refuses_to_put_the_ca_key_where_the_configs_point(tmp_path, where):
    out, zdir = tmp_path / "pki", tmp_path / "zenoh"
    ca_dir = {"out": out, "inside-out": out / "ca", "zenoh": zdir, "holds-out": tmp_path}[where]
    r = bht_certs("--out", str(out), "--ca-dir", str(ca_dir), "--zenoh-configs", str(zdir))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "the CA's key must not be where the configs point" in (
        r.stderr
    ), r.stderr
    assert not (out / "ca.pem").exists() and not list(tmp_path.rglob("ca.key"))


def test_refuses_to_overwrite_without_force(tmp_path):
    out = tmp_path / "pki"
    assert bht_certs("--out", str(out)).returncode == 0
    before = (out / "ca.pem").read_bytes()
    r = bht_certs("--out", str(out))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "--force" in r.stderr, r.stderr
    assert (out / "ca.pem").read_bytes() == before
    assert bht_certs("--out", str(out), "--force").returncode == 0
    assert (out / "ca.pem").read_bytes() != before


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--days", "0"], "--days must be in [1, 3650]"),
        (["--days", "many"], "invalid int value"),
        (["--ip", "10.77.1.300"], "--ip '10.77.1.300' is not an IPv4 or IPv6 address"),
        (["--session", "or/3"], "--session: key: session 'or/3' must be 1-64 characters"),
    ],
)
def test_bad_options_fail_in_one_line(tmp_path, args, words):
    r = bht_certs("--out", str(tmp_path / "x"), *args)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and words in r.stderr, r.stderr
    assert not (tmp_path / "x" / "ca.pem").exists()


def test_concrete_configs_load_in_zenoh_with_absolute_existing_paths(tmp_path):
    out, zdir = tmp_path / "pki", tmp_path / "zenoh"
    r = bht_certs("--out", str(out), "--zenoh-configs", str(zdir), "--router", "10.77.1.1:7447")
    assert r.returncode == 0, r.stderr
    for role in certs.IDENTITIES:
        f = zdir / f"{role}.json5"
        zenoh.Config.from_file(str(f))  # parses as a Zenoh config
        cfg = json.loads("\n".join(ln for ln in f.read_text().splitlines() if ln[:2] != "//"))
        tls = cfg["transport"]["link"]["tls"]
        for k, v in tls.items():
            if k.endswith(("_key", "_certificate")):
                assert Path(v).is_absolute() and Path(v).exists(), (role, k, v)
        assert tls["enable_mtls"] is True
        assert cfg["transport"]["link"]["protocols"] == ["tls"]
        eps = cfg["listen" if role == "router" else "connect"]["endpoints"]
        assert eps == ["tls/10.77.1.1:7447"]
        assert ("access_control" in cfg) == (role == "router")


def test_deploy_secure_templates_are_the_generators_output(tmp_path):
    """deploy/secure/*.json5 must not drift from bht.certs.zenoh_config."""
    fresh = certs.write_templates(tmp_path)
    for role, f in fresh.items():
        committed = REPO / "deploy" / "secure" / f"{role}.json5"
        assert committed.read_text() == f.read_text(), (
            f'{committed} differs: run python -c "from bht import certs; '
            f"certs.write_templates('deploy/secure')\""
        )
    for role in certs.IDENTITIES:  # with the placeholders filled in, Zenoh accepts them
        text = fresh[role].read_text().replace("${BHT_CERTS}", "/etc/bht/certs")
        text = text.replace("${BHT_SESSION}", "or3")
        zenoh.Config.from_json5(text.replace("${BHT_ROUTER}", "10.0.0.1"))


def _allowed(acl: dict, subject: str, flow: str, message: str) -> list[str]:
    ids = {r for p in acl["policies"] if subject in p["subjects"] for r in p["rules"]}
    return [
        k
        for r in acl["rules"]
        if r["id"] in ids and flow in r["flows"] and message in r["messages"]
        for k in r["key_exprs"]
    ]


def test_acl_default_deny_and_what_each_identity_may_do():
    acl = certs.access_control("or3")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert all(r["permission"] == "allow" for r in acl["rules"])
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {"console": ["console"], "slave": ["slave"], "viewer": ["viewer"]}
    b = "bht/or3"
    assert _allowed(acl, "console", "ingress", "put") == [
        f"{b}/console/measured_cp", f"{b}/console/operating_state", f"{b}/console/operator"
    ]  # fmt: skip
    assert _allowed(acl, "slave", "ingress", "put") == [
        f"{b}/slave/measured_cf", f"{b}/slave/operating_state", f"{b}/slave/operator",
        f"{b}/slave/heart_rate",
    ]  # fmt: skip
    # the console (and the viewer, below) are sent the slave's heart rate: issue 27 found the
    # console's estimate silently off behind the router
    assert f"{b}/slave/heart_rate" in _allowed(acl, "console", "egress", "put")
    assert f"{b}/slave/heart_rate" in _allowed(acl, "console", "ingress", "declare_subscriber")
    # the slave is sent the console's sample and state, its own operator key and state, and
    # never the console's operator key
    sent_to_slave = set(_allowed(acl, "slave", "egress", "put"))
    assert sent_to_slave == {
        f"{b}/console/measured_cp", f"{b}/console/operating_state", f"{b}/slave/operator",
        f"{b}/slave/operating_state",
    }  # fmt: skip
    assert set(_allowed(acl, "slave", "ingress", "declare_subscriber")) == sent_to_slave
    assert f"{b}/console/operator" not in sent_to_slave
    assert f"{b}/slave/operator" not in _allowed(acl, "console", "egress", "put")
    assert _allowed(acl, "viewer", "ingress", "put") == []
    assert _allowed(acl, "viewer", "ingress", "delete") == []
    assert _allowed(acl, "viewer", "ingress", "liveliness_token") == []
    assert set(_allowed(acl, "viewer", "ingress", "declare_subscriber")) == {
        f"{b}/console/measured_cp", f"{b}/console/operating_state", f"{b}/slave/measured_cf",
        f"{b}/slave/operating_state", f"{b}/slave/heart_rate",
    }  # fmt: skip
    assert _allowed(acl, "console", "ingress", "liveliness_token") == [f"{b}/alive/console"]
    assert _allowed(acl, "slave", "ingress", "liveliness_token") == [f"{b}/alive/slave"]
    # exact keys: no wildcard anywhere once a session is named
    assert not [k for r in acl["rules"] for k in r["key_exprs"] if "*" in k or "$" in k]
    # without a session, the session segment alone is a (one-chunk) wildcard
    loose = certs.access_control()
    assert {k.split("/", 2)[1] for r in loose["rules"] for k in r["key_exprs"]} == {"*"}
    assert not [k for r in loose["rules"] for k in r["key_exprs"] if "**" in k]
    # nobody may declare queryables or query (no such traffic in this system)
    for who in ("console", "slave", "viewer"):
        for m in ("declare_queryable", "query", "reply"):
            assert _allowed(acl, who, "ingress", m) == []


def test_session_reaches_the_written_router_config(tmp_path):
    zdir = tmp_path / "zenoh"
    r = bht_certs("--out", str(tmp_path / "pki"), "--zenoh-configs", str(zdir), "--session", "or3")
    assert r.returncode == 0, r.stderr
    text = (zdir / "router.json5").read_text()
    cfg = json.loads("\n".join(ln for ln in text.splitlines() if ln[:2] != "//"))
    assert cfg["access_control"] == certs.access_control("or3")


def test_rotation_reuses_the_ca_for_one_identity(tmp_path):
    """`--ca DIR --names console`: a new console certificate signed by the existing CA (the
    other hosts keep their files); the CA's key is not copied."""
    old, new = tmp_path / "old", tmp_path / "new"
    assert bht_certs("--out", str(old)).returncode == 0
    r = bht_certs("--out", str(new), "--ca", str(tmp_path / "old-ca"), "--names", "console",
                  "--days", "7")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in new.iterdir()) == [
        "ca.pem",
        "console.key",
        "console.pem",
        "operator.key",
        "session.key",
        "stations.pub",
    ]
    fresh, before = load(new / "console.pem"), load(old / "console.pem")
    fresh.verify_directly_issued_by(load(old / "ca.pem"))
    assert fresh.serial_number != before.serial_number
    r = bht_certs("--out", str(tmp_path / "x"), "--ca", str(tmp_path / "nothing"))
    assert r.returncode == 2 and "not found" in r.stderr and r.stderr.count("\n") == 1
