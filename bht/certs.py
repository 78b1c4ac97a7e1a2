"""`bht certs`: a development CA, per-identity certificates, and the secure Zenoh configs.

    bht certs --out DIR [--ca-dir CA_DIR] [--days N] [--ip ADDR ...] [--dns NAME ...] [--force]
              [--ca CA_DIR] [--names console,slave,...]
              [--zenoh-configs DIR2 [--router HOST:PORT ...] [--session NAME]]

Writes into DIR (mode 0700; file names are part of the deployment contract, docs/deploy.md):

    ca.pem                the development CA certificate (give it to every host)
    <identity>.pem        the identity's certificate, CN = the identity name
    <identity>.key        its private key, PKCS#8 PEM, mode 0600
    session.key           the session key of the wire authentication, mode 0600 (stations)
    operator.key          the operator root key and the stations' public keys, mode 0600 (the
                          hosts of `bht operator`: no key in it can forge a station's message)
    stations.pub          the stations' Ed25519 public keys, mode 0644 (readers that are no
                          station: they check the signed operating_state, bht.keys)

for the identities console, slave, router and viewer, and into CA_DIR (default DIR-ca, mode
0700, never referenced by a generated config; `bht certs` refuses a CA_DIR that is, holds or
lies in DIR or DIR2) the CA's private key `ca.key` and a copy of `ca.pem`: keep that folder off
the surgery network. Keys are ECDSA P-256; certificates are signed by the CA and valid for
--days (default 365). Each has one role: only the router's certificate carries the extended key
usage serverAuth and network names (the subject alternative names localhost, router,
127.0.0.1, the netns router addresses ROUTER_NETNS_ADDRESSES and any --ip / --dns given), so a
client that verifies its router (`verify_name_on_connect`) refuses a router started with any
other certificate. Station and viewer certificates are clientAuth only and name nothing but
their identity (a DNS name equal to the CN). The Zenoh router's access control
(`cert_common_names`) matches the CN, so the CN is the identity: a certificate is the permission.

`zenoh_config(role, ...)` builds the secure Zenoh config of one role (router with mutual TLS and a
default-deny access control list of exact keys, for one session if one is given; console, slave
and viewer as TLS clients of it) as a dict; `write_zenoh_configs` writes the four as JSON5 files
with absolute certificate paths. The templates in deploy/secure/*.json5 are the same function's
output with the placeholders `${BHT_CERTS}`, `${BHT_ROUTER}` and `${BHT_SESSION}`
(tests/security checks they do not drift): substitute them by hand or with `envsubst`, or let
`bht certs --zenoh-configs` write concrete ones.

`sample_link="udp"` (`bht certs --sample-link udp`) adds a datagram path for the 1 kHz samples
only: the router also listens on UDP (the router's port + 1) and the stations get a second,
UDP-only config (`samples_config`, `--zenoh-samples-config`) for their sample session. UDP has no
TLS: its transports carry no certificate, so the access control allows them (`link_protocols`
udp) the two sample keys of the session and nothing else, and the samples' own tag
(docs/protocol.md, Authentication) is what authenticates them (docs/deploy.md, Samples over UDP).
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from bht.keys import (
    read_key_file,
    write_key_file,
    write_operator_key_file,
    write_public_key_file,
)
from bht.paths import check_output_dir, output_dir, write_with_mode
from common import wire
from common.errors import BhtError, ConfigError

# cryptography is imported by the functions that make or read certificates: bht/cli.py imports
# this module to build every command's parser, and `bht --help` should not load it.

IDENTITIES = ("console", "slave", "router", "viewer")
ROUTER = "router"  # the one identity that serves TLS (serverAuth, network names)
# Router addresses of the two-host harness (tests/tools/netns.py): console link 10.77.1.0/24,
# slave link 10.77.2.0/24, the router is .1 on both.
ROUTER_NETNS_ADDRESSES = ("10.77.1.1", "10.77.2.1")
DEFAULT_DAYS = 365
ROUTER_PORT = 7447
CA_NAME = "bht development CA"
# TCP send buffer of TLS links [bytes]: a cut link holds at most ~0.1 s of 1 kHz samples
# there (the kernel's autotuned buffer held seconds, delivered stale when the link came back)
SNDBUF = 16384
SAMPLE_LINKS = ("tls", "udp")  # how the 1 kHz samples travel (bht certs --sample-link)
UDP_PORT_OFFSET = 1  # the router's UDP sample port: its TLS port + 1
PLACEHOLDER_CERTS = "${BHT_CERTS}"
PLACEHOLDER_ROUTER = "${BHT_ROUTER}"
PLACEHOLDER_SESSION = "${BHT_SESSION}"

_PUB = ["put", "delete"]  # Zenoh 1.x access-control message kinds that carry samples
_SAMPLE_KEY = {"console": "measured_cp", "slave": "measured_cf"}
_PEER = {"console": "slave", "slave": "console"}


class CertError(BhtError):
    """Certificates cannot be written (existing files, bad option values)."""


# ----------------------------------------------------------------------------- certificates


@dataclass(frozen=True)
class Issued:
    """Paths of what `issue` wrote."""

    ca_cert: Path
    ca_key: Path
    certs: dict[str, Path]
    keys: dict[str, Path]


def default_ca_dir(out: Path) -> Path:
    """Where the CA's key goes unless told: the folder `<out>-ca` beside `out`."""
    out = Path(out)
    return out.with_name(out.name + "-ca")


def cert_paths(out: Path, names: Sequence[str] = IDENTITIES, ca_dir: Path | None = None) -> Issued:
    """The file names `issue` writes into `out` and `ca_dir` (see the module docstring)."""
    out = Path(out)
    ca_dir = default_ca_dir(out) if ca_dir is None else Path(ca_dir)
    return Issued(
        out / "ca.pem",
        ca_dir / "ca.key",
        {n: out / f"{n}.pem" for n in names},
        {n: out / f"{n}.key" for n in names},
    )


def check_ca_dir(ca_dir: Path, pointed: dict[str, Path]) -> None:
    """Refuse a CA folder that is, holds or lies in a folder the configs point at (`pointed`:
    option name -> folder)."""
    c = Path(ca_dir).resolve()
    for option, folder in pointed.items():
        f = Path(folder).resolve()
        if c == f or c.is_relative_to(f) or f.is_relative_to(c):
            raise CertError(
                f"--ca-dir {ca_dir}: the CA's key must not be where the configs point ({option} "
                f"{folder}); give a folder outside it (default: {default_ca_dir(Path(folder))})"
            )


def _private_dir(path: Path) -> None:
    """Create `path` if needed and make it 0700 (it holds private keys)."""
    path.mkdir(parents=True, exist_ok=True)
    os.chmod(path, 0o700)


def issue(
    out: Path,
    days: int = DEFAULT_DAYS,
    names: Sequence[str] = IDENTITIES,
    ips: Sequence[str] = (),
    dns: Sequence[str] = (),
    force: bool = False,
    ca: tuple[Path, Path] | None = None,
    ca_dir: Path | None = None,
) -> Issued:
    """Write a CA (or reuse `ca` = (cert, key)) and one certificate + key per name into `out`;
    a new CA's key (and a copy of its certificate) into `ca_dir` (default `<out>-ca`).

    Refuses to overwrite an existing file unless `force`, and a `ca_dir` that overlaps `out`.
    `names` may hold names other than the four identities (tests issue wrong-CN certificates
    from the same CA); every name but "router" gets a client certificate.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    if not 1 <= int(days) <= 3650:
        raise CertError(f"--days must be in [1, 3650], got {days}")
    for n in names:
        if not n or not all(c.isalnum() or c in "-_." for c in n):
            raise CertError(f"identity name {n!r} must be letters, digits, '-', '_' or '.'")
    extra_ips = [_ip(a) for a in ips]
    paths = cert_paths(out, names, ca_dir)
    if ca is None:
        check_ca_dir(paths.ca_key.parent, {"--out": Path(out)})
    wanted = [*paths.certs.values(), *paths.keys.values()]
    if ca is None:
        wanted += [paths.ca_cert, paths.ca_key, paths.ca_key.with_name("ca.pem")]
    elif Path(ca[0]).resolve() != paths.ca_cert.resolve():
        wanted.append(paths.ca_cert)
    existing = [p for p in wanted if p.exists()]
    if existing and not force:
        raise CertError(
            f"{existing[0]} exists ({len(existing)} of the files do); pass --force to overwrite"
        )
    out = Path(out)
    _private_dir(out)
    now = dt.datetime.now(dt.UTC) - dt.timedelta(minutes=5)  # tolerate small clock skew
    until = now + dt.timedelta(days=int(days))

    if ca is None:
        ca_key = ec.generate_private_key(ec.SECP256R1())
        ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, CA_NAME)])
        ca_cert = (
            x509.CertificateBuilder()
            .subject_name(ca_name)
            .issuer_name(ca_name)
            .public_key(ca_key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now)
            .not_valid_after(until)
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(_key_usage(x509, cert_sign=True), critical=True)
            .add_extension(
                x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False
            )
            .sign(ca_key, hashes.SHA256())
        )
        _private_dir(paths.ca_key.parent)
        _write_key(paths.ca_key, ca_key, serialization)
        ca_pem = ca_cert.public_bytes(serialization.Encoding.PEM)
        paths.ca_cert.write_bytes(ca_pem)
        paths.ca_key.with_name("ca.pem").write_bytes(ca_pem)  # `--ca CA_DIR` signs with both
    else:
        ca_pem = Path(ca[0]).read_bytes()
        ca_cert = x509.load_pem_x509_certificate(ca_pem)
        ca_key = serialization.load_pem_private_key(Path(ca[1]).read_bytes(), password=None)
        if Path(ca[0]).resolve() != paths.ca_cert.resolve():
            paths.ca_cert.write_bytes(ca_pem)  # the hosts need the CA certificate, never its key
        paths = Issued(paths.ca_cert, Path(ca[1]), paths.certs, paths.keys)

    for n in names:
        key = ec.generate_private_key(ec.SECP256R1())
        if n == ROUTER:  # the one server: serverAuth and the names clients dial
            san = [x509.DNSName("localhost"), x509.DNSName(n), *(x509.DNSName(d) for d in dns)]
            addrs = ["127.0.0.1", *ROUTER_NETNS_ADDRESSES, *extra_ips]
            san += [x509.IPAddress(ipaddress.ip_address(a)) for a in dict.fromkeys(addrs)]
            # clientAuth too: a router may connect to another router
            usages = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
        else:  # a client: it names only its identity, and cannot serve TLS
            san, usages = [x509.DNSName(n)], [ExtendedKeyUsageOID.CLIENT_AUTH]
        cert = (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, n)]))
            .issuer_name(ca_cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now)
            .not_valid_after(min(until, ca_cert.not_valid_after_utc))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(_key_usage(x509, cert_sign=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
            .add_extension(x509.SubjectAlternativeName(san), critical=False)
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                critical=False,
            )
            .sign(ca_key, hashes.SHA256())
        )
        _write_key(paths.keys[n], key, serialization)
        paths.certs[n].write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return paths


def _ip(a: str) -> str:
    try:
        return str(ipaddress.ip_address(a))
    except ValueError:
        raise CertError(f"--ip {a!r} is not an IPv4 or IPv6 address") from None


def _key_usage(x509, cert_sign: bool):
    return x509.KeyUsage(
        digital_signature=not cert_sign,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=not cert_sign,
        key_cert_sign=cert_sign,
        crl_sign=cert_sign,
        encipher_only=False,
        decipher_only=False,
    )


def _write_key(path: Path, key, serialization) -> None:
    data = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def describe(cert_path: Path) -> dict:
    """CN, SANs and validity of a certificate (for `bht certs` output and tests)."""
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    c = x509.load_pem_x509_certificate(Path(cert_path).read_bytes())
    cn = c.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
    try:
        san = c.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        names = [str(v) for v in san.get_values_for_type(x509.DNSName)]
        ips = [str(v) for v in san.get_values_for_type(x509.IPAddress)]
    except x509.ExtensionNotFound:
        names, ips = [], []
    return {
        "cn": cn,
        "issuer": c.issuer.rfc4514_string(),
        "dns": names,
        "ip": ips,
        "not_after": c.not_valid_after_utc.isoformat(),
    }


# ----------------------------------------------------------------------------- Zenoh configs


def _rule(rid: str, messages: list[str], flows: list[str], keys: list[str]) -> dict:
    return {
        "id": rid,
        "permission": "allow",
        "messages": messages,
        "flows": flows,
        "key_exprs": keys,
    }


def station_keys(role: str, session: str = "*") -> dict[str, list[str]]:
    """The exact keys of identity `role` (console or slave) in `session` ("*": any one):

    put      its sample, its operating_state, its own operator key (`bht operator` at that
             station holds the station's identity), and the slave its heart_rate
    receive  the peer's sample and operating_state, its own operator key (the station takes
             the commands) and its own operating_state (`bht operator` reads the station's
             epoch and acknowledgement from it), and the console the slave's heart_rate; never
             the peer's operator key
    token    its liveliness token; watch: the peer's
    """
    peer, b = _PEER[role], f"bht/{session}"
    heart = [f"{b}/slave/heart_rate"]
    return {
        "put": [
            f"{b}/{role}/{_SAMPLE_KEY[role]}", f"{b}/{role}/operating_state",
            f"{b}/{role}/operator", *(heart if role == "slave" else []),
        ],
        "receive": [
            f"{b}/{peer}/{_SAMPLE_KEY[peer]}", f"{b}/{peer}/operating_state",
            f"{b}/{role}/operator", f"{b}/{role}/operating_state",
            *(heart if role == "console" else []),
        ],
        "token": [f"{b}/alive/{role}"],
        "watch": [f"{b}/alive/{peer}"],
    }  # fmt: skip


def _udp_sample_rules(session: str) -> tuple[list[dict], dict, dict]:
    """Rules, policy and subject of the UDP sample sessions: any UDP transport (it has no
    certificate to tell the console from the slave) may put and be sent the two sample keys of
    `session`, and learn their subscribers; nothing else (no state, operator key or token)."""
    keys = [f"bht/{session}/{r}/{_SAMPLE_KEY[r]}" for r in ("console", "slave")]
    rules = [
        _rule("udp-put-samples", _PUB, ["ingress"], keys),
        _rule("udp-learn-subscribers", ["declare_subscriber"], ["egress"], keys),
        _rule("udp-subscribe-samples", ["declare_subscriber"], ["ingress"], keys),
        _rule("udp-receive-samples", _PUB, ["egress"], keys),
    ]
    policy = {"id": "udp-samples-policy", "rules": [r["id"] for r in rules],
              "subjects": ["udp-samples"]}  # fmt: skip
    return rules, policy, {"id": "udp-samples", "link_protocols": ["udp"]}


def access_control(session: str = "*", udp_samples: bool = False) -> dict:
    """The router's access control: default deny, one policy per certificate CN, exact keys of
    `session` (default "*": any session; a name ties every identity to that session).

    Flows are seen from the router: `ingress` is what a remote sends to it, `egress` what it
    forwards to a remote. A station may put only its own keys (station_keys) and announce only
    its own liveliness token; it may subscribe to (and be sent) the peer's sample and state, its
    own operator key and its own state. The viewer may subscribe to (and be sent) the four sample
    and state keys and watch both tokens; it may put nothing and declare no token. Any other CN
    (or a link without a certificate, which TLS refuses anyway) matches no subject and gets the
    default: deny. Zenoh matches a message's key against a rule by inclusion, so a sub-key
    (`.../measured_cp/x`), another session or a wildcard subscription matches no rule.
    """
    rules: list[dict] = []
    policies: list[dict] = []
    for own in ("console", "slave"):
        k = station_keys(own, session)
        r = [
            _rule(f"{own}-put-own", _PUB, ["ingress"], k["put"]),
            _rule(f"{own}-learn-subscribers", ["declare_subscriber"], ["egress"], k["put"]),
            _rule(f"{own}-subscribe", ["declare_subscriber"], ["ingress"], k["receive"]),
            _rule(f"{own}-receive", _PUB, ["egress"], k["receive"]),
            _rule(f"{own}-token-own", ["liveliness_token"], ["ingress"], k["token"]),
            _rule(
                f"{own}-watch-peer",
                ["declare_liveliness_subscriber", "liveliness_query"],
                ["ingress"],
                k["watch"],
            ),
            _rule(f"{own}-see-peer-token", ["liveliness_token"], ["egress"], k["watch"]),
        ]
        rules += r
        policies.append({"id": f"{own}-policy", "rules": [x["id"] for x in r], "subjects": [own]})
    seen = [
        *station_keys("console", session)["put"][:2],
        *station_keys("slave", session)["put"][:2],
        f"bht/{session}/slave/heart_rate",
    ]
    tokens = [f"bht/{session}/alive/console", f"bht/{session}/alive/slave"]
    viewer = [
        _rule("viewer-subscribe", ["declare_subscriber"], ["ingress"], seen),
        _rule("viewer-receive", _PUB, ["egress"], seen),
        _rule(
            "viewer-watch",
            ["declare_liveliness_subscriber", "liveliness_query"],
            ["ingress"],
            tokens,
        ),
        _rule("viewer-see-tokens", ["liveliness_token"], ["egress"], tokens),
    ]
    rules += viewer
    policies.append(
        {"id": "viewer-policy", "rules": [x["id"] for x in viewer], "subjects": ["viewer"]}
    )
    subjects = [{"id": n, "cert_common_names": [n]} for n in ("console", "slave", "viewer")]
    if udp_samples:
        udp_rules, udp_policy, udp_subject = _udp_sample_rules(session)
        rules += udp_rules
        policies.append(udp_policy)
        subjects.append(udp_subject)
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _transport(tls: dict | None, protocols: Sequence[str] = ("tls",)) -> dict:
    """Transport settings shared by every secure config (router and clients must agree).

    Not `lowlatency`: in that mode a put writes straight into the TCP socket, and with the link
    cut the socket's buffer fills and the put blocks. Measured in the two-host harness (veth cut
    for 2.5 s): the slave's 1 kHz loop stopped for 2.25 s (no retraction, no control) and the
    router, stuck the same way, later delivered 1.5 s old master samples. The default
    (queued) transport drops a put whose queue stays full for wait_before_drop (100 µs here,
    default 1 ms) and never blocks the control loop; its extra latency (~0.1 ms on loopback,
    FACTS.md) is small next to a network's. QoS stays on so keep-alives do not queue behind data.
    """
    link: dict = {
        "protocols": list(protocols),  # nothing else is opened or accepted
        "tx": {
            "lease": 1000,  # a silent peer is declared gone after ~1 s
            "keep_alive": 4,
            "queue": {"congestion_control": {"drop": {"wait_before_drop": 100}}},
        },
    }
    if tls is not None:
        link["tls"] = tls
    return {"unicast": {"lowlatency": False, "qos": {"enabled": True}}, "link": link}


def _udp_endpoints(router: Sequence[str]) -> list[str]:
    """udp/<host>:<port + UDP_PORT_OFFSET> for each router host:port."""
    out = []
    for hp in router:
        host, _, port = hp.rpartition(":")
        if not host or not port.isdigit():
            raise ConfigError(f"router address must be host:port, got {hp!r}")
        out.append(f"udp/{host}:{int(port) + UDP_PORT_OFFSET}")
    return out


def samples_config(
    role: str, router: Sequence[str] = (f"{PLACEHOLDER_ROUTER}:{ROUTER_PORT}",)
) -> dict:
    """The UDP-only client config of a station's sample session (sample_link "udp"): it connects
    to the router's UDP port and opens nothing else; no TLS, no certificate (see the module
    docstring for what protects these samples)."""
    if role not in _SAMPLE_KEY:
        raise ConfigError(f"role must be console or slave for a samples config; got {role!r}")
    return {
        "mode": "client",
        "connect": {"endpoints": _udp_endpoints(router)},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": _transport(None, ["udp"]),
    }


def zenoh_config(
    role: str,
    certs: str | Path = PLACEHOLDER_CERTS,
    router: Sequence[str] = (f"{PLACEHOLDER_ROUTER}:{ROUTER_PORT}",),
    session: str = "*",
    sample_link: str = "tls",
) -> dict:
    """The secure Zenoh config of `role` (router, console, slave or viewer) as a dict.

    certs: the folder of `bht certs` (absolute path, or the placeholder). router: host:port of
    the router; the router listens on all of them, a client connects to them (Zenoh tries each).
    session: the one session the router's access control allows ("*": any). sample_link "udp":
    the router also listens for the stations' UDP sample sessions (module docstring).
    """
    if role not in IDENTITIES:
        raise ConfigError(f"role must be one of {', '.join(IDENTITIES)}; got {role!r}")
    if sample_link not in SAMPLE_LINKS:
        raise ConfigError(
            f"sample link must be one of {', '.join(SAMPLE_LINKS)}; got {sample_link!r}"
        )
    udp = sample_link == "udp"
    if not router:
        raise ConfigError("at least one router address (host:port) is needed")
    d = str(certs).rstrip("/")
    ca = f"{d}/ca.pem"
    key, cert = f"{d}/{role}.key", f"{d}/{role}.pem"
    endpoints = [f"tls/{hp}" for hp in router]
    scouting = {"multicast": {"enabled": False}, "gossip": {"enabled": role == "router"}}
    if role == "router":
        tls = {
            "root_ca_certificate": ca,
            "listen_private_key": key,
            "listen_certificate": cert,
            "connect_private_key": key,  # used if this router connects to another one
            "connect_certificate": cert,
            "enable_mtls": True,  # a client without a CA-signed certificate is refused
            "verify_name_on_connect": True,
            "close_link_on_expiration": True,  # a link ends when the peer's certificate does
            "so_sndbuf": SNDBUF,
        }
        return {
            "mode": "router",
            "listen": {"endpoints": endpoints + (_udp_endpoints(router) if udp else [])},
            "connect": {"endpoints": []},
            "scouting": scouting,
            "transport": _transport(tls, ["tls", "udp"] if udp else ["tls"]),
            "access_control": access_control(session, udp),
        }
    tls = {
        "root_ca_certificate": ca,
        "connect_private_key": key,
        "connect_certificate": cert,
        "enable_mtls": True,
        "verify_name_on_connect": True,  # the router's certificate must name its address
        "close_link_on_expiration": True,  # (panics on close with lowlatency, not used here)
        "so_sndbuf": SNDBUF,
    }
    return {
        "mode": "client",
        "connect": {"endpoints": endpoints},
        "listen": {"endpoints": []},
        "scouting": scouting,
        "transport": _transport(tls),
    }


_HEADER = {
    "router": "Zenoh router of the surgery network: mutual TLS, access control with default deny.",
    "console": "Surgeon console, TLS client of the router (certificate CN = console).",
    "slave": "Slave station, TLS client of the router (certificate CN = slave).",
    "viewer": "Monitor / viewer, TLS client of the router (CN = viewer): may only subscribe.",
    "console-samples": "Console's sample session: UDP client of the router, samples only, no TLS.",
    "slave-samples": "Slave's sample session: UDP client of the router, samples only, no TLS.",
}


def render_json5(role: str, cfg: dict, template: bool = False) -> str:
    """A config dict as a JSON5 file (valid JSON too) with a short header comment."""
    head = [f"// {_HEADER[role]}"]
    if template:
        head += [
            "// Written by bht.certs.write_templates; edit bht/certs.py, not this file (a test",
            "// compares them). Replace ${BHT_CERTS} with the folder `bht certs --out` wrote,",
            "// ${BHT_ROUTER} with the router's address and ${BHT_SESSION} with the session",
            "// (operating room) name (envsubst does all three), or let `bht certs",
            "// --zenoh-configs DIR --router HOST:PORT --session NAME` write concrete files.",
        ]
    else:
        head.append("// Written by `bht certs --zenoh-configs` (bht/certs.py); see docs/deploy.md.")
    return "\n".join(head) + "\n" + _dump(cfg, 0) + "\n"


def _dump(v, level: int) -> str:
    """JSON with dicts one key per line and lists of scalars on one line."""
    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(v, dict):
        if not v:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {_dump(x, level + 1)}" for k, x in v.items()]
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if isinstance(v, list) and any(isinstance(x, (dict, list)) for x in v):
        items = [f"{inner}{_dump(x, level + 1)}" for x in v]
        return "[\n" + ",\n".join(items) + f"\n{pad}]"
    return json.dumps(v)


def write_zenoh_configs(
    out: Path,
    certs: Path,
    router: Sequence[str],
    force: bool = False,
    session: str = "*",
    sample_link: str = "tls",
) -> dict[str, Path]:
    """Write router/console/slave/viewer.json5 into `out` with absolute certificate paths (the
    router's access control for `session`, "*": any); with sample_link "udp" also
    console-samples.json5 and slave-samples.json5 (the stations' --zenoh-samples-config)."""
    out = Path(out)
    files = {r: out / f"{r}.json5" for r in IDENTITIES}
    udp = {r: out / f"{r}-samples.json5" for r in _SAMPLE_KEY} if sample_link == "udp" else {}
    existing = [p for p in [*files.values(), *udp.values()] if p.exists()]
    if existing and not force:
        raise CertError(f"{existing[0]} exists; pass --force to overwrite")
    _private_dir(out)  # 0700 whatever the umask: the router's config is its access control
    certs = Path(certs).resolve()
    for role, path in files.items():
        cfg = zenoh_config(role, certs, router, session, sample_link)
        write_with_mode(path, render_json5(role, cfg), 0o600 if role == "router" else 0o644)
    for role, path in udp.items():
        write_with_mode(path, render_json5(f"{role}-samples", samples_config(role, router)), 0o644)
    return {**files, **{f"{r}-samples": p for r, p in udp.items()}}


def write_templates(folder: Path) -> dict[str, Path]:
    """(Re)write deploy/secure/*.json5: the configs with the placeholders."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files = {r: folder / f"{r}.json5" for r in IDENTITIES}
    for role, path in files.items():
        cfg = zenoh_config(role, session=PLACEHOLDER_SESSION)
        path.write_text(render_json5(role, cfg, template=True))
    return files


# ----------------------------------------------------------------------------- command line


def add_arguments(p: argparse.ArgumentParser):
    p.add_argument(
        "--out", type=Path, required=True, help="folder for the certificates and keys (0700)"
    )
    p.add_argument(
        "--ca-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="folder for the new CA's private key (0700; default OUT-ca); never one the "
        "configs point at",
    )
    p.add_argument(
        "--days",
        type=int,
        default=DEFAULT_DAYS,
        help=f"validity [days] (default {DEFAULT_DAYS})",
    )
    p.add_argument(
        "--ip",
        action="append",
        default=[],
        metavar="ADDR",
        help="extra IP subject alternative name of the router's certificate (repeatable)",
    )
    p.add_argument(
        "--dns",
        action="append",
        default=[],
        metavar="NAME",
        help="extra DNS subject alternative name of the router's certificate (repeatable)",
    )
    p.add_argument(
        "--ca",
        type=Path,
        default=None,
        metavar="DIR",
        help="sign with the CA in DIR (ca.pem, ca.key: a --ca-dir of an earlier run) instead "
        "of making a new one (rotation)",
    )
    p.add_argument(
        "--names",
        default=",".join(IDENTITIES),
        help=f"comma-separated identities to issue (default {','.join(IDENTITIES)})",
    )
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.add_argument(
        "--sample-link",
        choices=SAMPLE_LINKS,
        default="tls",
        help="how the 1 kHz samples travel: tls (default, on the stations' TLS sessions) or udp "
        "(a second, UDP-only session per station through the router; docs/deploy.md)",
    )
    p.add_argument(
        "--zenoh-configs",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write router/console/slave/viewer.json5 with absolute paths into DIR",
    )
    p.add_argument(
        "--router",
        action="append",
        default=None,
        metavar="HOST:PORT",
        help=f"router address for --zenoh-configs (repeatable; default 127.0.0.1:{ROUTER_PORT})",
    )
    p.add_argument(
        "--session",
        default=None,
        metavar="NAME",
        help="tie every identity to this session (operating room) in the router's access "
        "control (default: any session)",
    )
    return run


def run(args: argparse.Namespace) -> int:
    names = [n.strip() for n in args.names.split(",") if n.strip()]
    ca = None
    if args.ca is not None:
        ca = (args.ca / "ca.pem", args.ca / "ca.key")
        missing = [str(p) for p in ca if not p.is_file()]
        if missing:
            raise CertError(f"--ca {args.ca}: {', '.join(missing)} not found")
    session = "*"
    if args.session is not None:
        try:
            session = wire.validate_session(args.session)
        except wire.WireError as exc:
            raise CertError(f"--session: {exc}") from None
    check_output_dir(args.out, "--out")  # all checked before anything is created or issued
    pointed = {"--out": args.out}
    if args.zenoh_configs is not None:
        check_output_dir(args.zenoh_configs, "--zenoh-configs")
        pointed["--zenoh-configs"] = args.zenoh_configs
    ca_dir = default_ca_dir(args.out) if args.ca_dir is None else args.ca_dir
    if ca is None:
        check_ca_dir(ca_dir, pointed)
        check_output_dir(ca_dir, "--ca-dir")
    output_dir(args.out, "--out")
    paths = issue(args.out, args.days, names, args.ip, args.dns, args.force, ca, ca_dir)
    made = "reused" if ca else "new"
    key_file = args.out / "session.key"
    kept = key_file.exists() and not args.force
    if not kept:
        write_key_file(key_file, force=True)
    session_key = read_key_file(key_file)
    op_file = write_operator_key_file(args.out / "operator.key", session_key, force=True)
    pub_file = write_public_key_file(args.out / "stations.pub", session_key, force=True)
    print(
        f"bht certs: {'kept' if kept else 'new'} session key {key_file} (0600; give it to both "
        f"stations as --key-file); operator key {op_file} (0600; for bht operator --key-file, "
        f"in place of the session key); public keys {pub_file} (0644; for readers)"
    )
    print(
        f"bht certs: {made} CA {paths.ca_cert} (key {paths.ca_key}: keep that folder offline, "
        "off every deployed host)"
    )
    for n in paths.certs:
        d = describe(paths.certs[n])
        print(
            f"bht certs: {n}: {paths.certs[n]}, key {paths.keys[n]}; CN={d['cn']}, "
            f"valid until {d['not_after'][:10]}"
        )
    if args.zenoh_configs is not None:
        router = args.router or [f"127.0.0.1:{ROUTER_PORT}"]
        files = write_zenoh_configs(
            args.zenoh_configs, args.out, router, args.force, session, args.sample_link
        )
        print(f"bht certs: Zenoh configs {', '.join(str(p) for p in files.values())}")
    return 0
