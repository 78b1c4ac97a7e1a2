"""`bht certs`: a development CA, per-identity certificates, and the secure Zenoh configs.

    bht certs --out DIR [--days N] [--ip ADDR ...] [--dns NAME ...] [--force]
              [--ca CA_DIR] [--names console,slave,...]
              [--zenoh-configs DIR2 [--router HOST:PORT ...]]

Writes into DIR (file names are part of the deployment contract, docs/deploy.md):

    ca.pem                the development CA certificate (give it to every host)
    ca.key                the CA's private key (keep it off the surgery network)
    <identity>.pem        the identity's certificate, CN = the identity name
    <identity>.key        its private key, PKCS#8 PEM, mode 0600

for the identities console, slave, router and viewer. Keys are ECDSA P-256; certificates are
signed by the CA, valid for --days (default 365), carry the extended key usages serverAuth and
clientAuth (every link is mutually authenticated, either end may listen) and the subject
alternative names localhost, the identity name, 127.0.0.1 and the netns test addresses
(NETNS_ADDRESSES) plus any --ip / --dns given. The Zenoh router's access control
(`cert_common_names`) matches the CN, so the CN is the identity: a certificate is the permission.

`zenoh_config(role, ...)` builds the secure Zenoh config of one role (router with mutual TLS and a
default-deny access control list; console, slave and viewer as TLS clients of it) as a dict;
`write_zenoh_configs` writes the four as JSON5 files with absolute certificate paths. The
templates in deploy/secure/*.json5 are the same function's output with the placeholders
`${BHT_CERTS}` and `${BHT_ROUTER}` (tests/security checks they do not drift): substitute them
by hand or with `envsubst`, or let `bht certs --zenoh-configs` write concrete ones.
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

from bht.keys import write_key_file
from bht.paths import check_output_dir, output_dir
from common.errors import BhtError, ConfigError

IDENTITIES = ("console", "slave", "router", "viewer")
# Addresses of the two-host harness (tests/tools/netns.py): console link 10.77.1.0/24, slave link
# 10.77.2.0/24, the router is .1 on both.
NETNS_ADDRESSES = ("10.77.1.1", "10.77.1.2", "10.77.2.1", "10.77.2.2")
DEFAULT_DAYS = 365
ROUTER_PORT = 7447
CA_NAME = "bht development CA"
# TCP send buffer of TLS links [bytes]: a cut link holds at most ~0.1 s of 1 kHz samples
# there (the kernel's autotuned buffer held seconds, delivered stale when the link came back)
SNDBUF = 16384
PLACEHOLDER_CERTS = "${BHT_CERTS}"
PLACEHOLDER_ROUTER = "${BHT_ROUTER}"

_PUB = ["put", "delete"]  # Zenoh 1.x access-control message kinds that carry samples
_KEYS_OF = {
    "console": "bht/*/console/**",
    "slave": "bht/*/slave/**",
}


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


def cert_paths(out: Path, names: Sequence[str] = IDENTITIES) -> Issued:
    """The file names `issue` writes into `out` (see the module docstring)."""
    out = Path(out)
    return Issued(
        out / "ca.pem",
        out / "ca.key",
        {n: out / f"{n}.pem" for n in names},
        {n: out / f"{n}.key" for n in names},
    )


def issue(
    out: Path,
    days: int = DEFAULT_DAYS,
    names: Sequence[str] = IDENTITIES,
    ips: Sequence[str] = (),
    dns: Sequence[str] = (),
    force: bool = False,
    ca: tuple[Path, Path] | None = None,
) -> Issued:
    """Write a CA (or reuse `ca` = (cert, key)) and one certificate + key per name into `out`.

    Refuses to overwrite an existing file unless `force`. `names` may hold names other than the
    four identities (tests issue wrong-CN certificates from the same CA).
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
    paths = cert_paths(out, names)
    wanted = [*paths.certs.values(), *paths.keys.values()]
    if ca is None:
        wanted += [paths.ca_cert, paths.ca_key]
    elif Path(ca[0]).resolve() != paths.ca_cert.resolve():
        wanted.append(paths.ca_cert)
    existing = [p for p in wanted if p.exists()]
    if existing and not force:
        raise CertError(
            f"{existing[0]} exists ({len(existing)} of the files do); pass --force to overwrite"
        )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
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
        _write_key(paths.ca_key, ca_key, serialization)
        paths.ca_cert.write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
    else:
        ca_pem = Path(ca[0]).read_bytes()
        ca_cert = x509.load_pem_x509_certificate(ca_pem)
        ca_key = serialization.load_pem_private_key(Path(ca[1]).read_bytes(), password=None)
        if Path(ca[0]).resolve() != paths.ca_cert.resolve():
            paths.ca_cert.write_bytes(ca_pem)  # the hosts need the CA certificate, never its key
        paths = Issued(paths.ca_cert, Path(ca[1]), paths.certs, paths.keys)

    for n in names:
        key = ec.generate_private_key(ec.SECP256R1())
        san = [x509.DNSName("localhost"), x509.DNSName(n), *(x509.DNSName(d) for d in dns)]
        addrs = ["127.0.0.1", *NETNS_ADDRESSES, *extra_ips]
        san += [x509.IPAddress(ipaddress.ip_address(a)) for a in dict.fromkeys(addrs)]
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
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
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


def access_control() -> dict:
    """The router's access control: default deny, one policy per certificate CN.

    Flows are seen from the router: `ingress` is what a remote sends to it, `egress` what it
    forwards to a remote. A station may put only its own keys and announce only its own
    liveliness token; it may subscribe to (and be sent) the peer's keys and token, and its own
    operator key (`bht/<session>/<station>/operator`, which only its own identity may put). The
    viewer may declare subscribers and liveliness subscribers and be sent everything under
    bht/**; it may put nothing and declare no token. Any other CN (or a link without a
    certificate, which TLS refuses anyway) matches no subject and gets the default: deny.
    """
    rules: list[dict] = []
    policies: list[dict] = []
    for own, peer in (("console", "slave"), ("slave", "console")):
        own_keys, peer_keys = [_KEYS_OF[own]], [_KEYS_OF[peer]]
        own_alive, peer_alive = [f"bht/*/alive/{own}"], [f"bht/*/alive/{peer}"]
        own_op = [f"bht/*/{own}/operator"]
        r = [
            _rule(f"{own}-put-own", _PUB, ["ingress"], own_keys),
            _rule(f"{own}-learn-subscribers", ["declare_subscriber"], ["egress"], own_keys),
            _rule(f"{own}-subscribe-peer", ["declare_subscriber"], ["ingress"], peer_keys),
            _rule(f"{own}-receive-peer", _PUB, ["egress"], peer_keys),
            _rule(f"{own}-token-own", ["liveliness_token"], ["ingress"], own_alive),
            _rule(
                f"{own}-watch-peer",
                ["declare_liveliness_subscriber", "liveliness_query"],
                ["ingress"],
                peer_alive,
            ),
            _rule(f"{own}-see-peer-token", ["liveliness_token"], ["egress"], peer_alive),
            # operator commands (bht operator: pedal and buttons at this station) arrive on the
            # station's own operator key, put by a tool holding this station's identity
            _rule(f"{own}-operator-in", ["declare_subscriber"], ["ingress"], own_op),
            _rule(f"{own}-operator-deliver", _PUB, ["egress"], own_op),
        ]
        rules += r
        policies.append({"id": f"{own}-policy", "rules": [x["id"] for x in r], "subjects": [own]})
    viewer = [
        _rule("viewer-subscribe", ["declare_subscriber"], ["ingress"], ["bht/**"]),
        _rule("viewer-receive", _PUB, ["egress"], ["bht/**"]),
        _rule(
            "viewer-watch",
            ["declare_liveliness_subscriber", "liveliness_query"],
            ["ingress"],
            ["bht/*/alive/*"],
        ),
        _rule("viewer-see-tokens", ["liveliness_token"], ["egress"], ["bht/*/alive/*"]),
    ]
    rules += viewer
    policies.append(
        {"id": "viewer-policy", "rules": [x["id"] for x in viewer], "subjects": ["viewer"]}
    )
    subjects = [{"id": n, "cert_common_names": [n]} for n in ("console", "slave", "viewer")]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _transport(tls: dict) -> dict:
    """Transport settings shared by every secure config (router and clients must agree).

    Not `lowlatency`: in that mode a put writes straight into the TCP socket, and with the link
    cut the socket's buffer fills and the put blocks. Measured in the two-host harness (veth cut
    for 2.5 s): the slave's 1 kHz loop stopped for 2.25 s (no retraction, no control) and the
    router, stuck the same way, later delivered 1.5 s old master samples. The default
    (queued) transport drops a put whose queue stays full for wait_before_drop (100 µs here,
    default 1 ms) and never blocks the control loop; its extra latency (~0.1 ms on loopback,
    FACTS.md) is small next to a network's. QoS stays on so keep-alives do not queue behind data.
    """
    return {
        "unicast": {"lowlatency": False, "qos": {"enabled": True}},
        "link": {
            "protocols": ["tls"],  # nothing but TLS is opened or accepted
            "tx": {
                "lease": 1000,  # a silent peer is declared gone after ~1 s
                "keep_alive": 4,
                "queue": {"congestion_control": {"drop": {"wait_before_drop": 100}}},
            },
            "tls": tls,
        },
    }


def zenoh_config(
    role: str,
    certs: str | Path = PLACEHOLDER_CERTS,
    router: Sequence[str] = (f"{PLACEHOLDER_ROUTER}:{ROUTER_PORT}",),
) -> dict:
    """The secure Zenoh config of `role` (router, console, slave or viewer) as a dict.

    certs: the folder of `bht certs` (absolute path, or the placeholder). router: host:port of
    the router; the router listens on all of them, a client connects to them (Zenoh tries each).
    """
    if role not in IDENTITIES:
        raise ConfigError(f"role must be one of {', '.join(IDENTITIES)}; got {role!r}")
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
            "listen": {"endpoints": endpoints},
            "connect": {"endpoints": []},
            "scouting": scouting,
            "transport": _transport(tls),
            "access_control": access_control(),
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
}


def render_json5(role: str, cfg: dict, template: bool = False) -> str:
    """A config dict as a JSON5 file (valid JSON too) with a short header comment."""
    head = [f"// {_HEADER[role]}"]
    if template:
        head += [
            "// Written by bht.certs.write_templates; edit bht/certs.py, not this file (a test",
            "// compares them). Replace ${BHT_CERTS} with the folder `bht certs --out` wrote",
            "// and ${BHT_ROUTER} with the router's address (envsubst does both), or let",
            "// `bht certs --zenoh-configs DIR --router HOST:PORT` write concrete files.",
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
    out: Path, certs: Path, router: Sequence[str], force: bool = False
) -> dict[str, Path]:
    """Write router/console/slave/viewer.json5 into `out` with absolute certificate paths."""
    out = Path(out)
    files = {r: out / f"{r}.json5" for r in IDENTITIES}
    existing = [p for p in files.values() if p.exists()]
    if existing and not force:
        raise CertError(f"{existing[0]} exists; pass --force to overwrite")
    out.mkdir(parents=True, exist_ok=True)
    certs = Path(certs).resolve()
    for role, path in files.items():
        path.write_text(render_json5(role, zenoh_config(role, certs, router)))
    return files


def write_templates(folder: Path) -> dict[str, Path]:
    """(Re)write deploy/secure/*.json5: the configs with the placeholders."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files = {r: folder / f"{r}.json5" for r in IDENTITIES}
    for role, path in files.items():
        path.write_text(render_json5(role, zenoh_config(role), template=True))
    return files


# ----------------------------------------------------------------------------- command line


def add_arguments(p: argparse.ArgumentParser):
    p.add_argument("--out", type=Path, required=True, help="folder for the CA, certificates, keys")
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
        help="extra IP subject alternative name on every certificate (repeatable)",
    )
    p.add_argument(
        "--dns",
        action="append",
        default=[],
        metavar="NAME",
        help="extra DNS subject alternative name (repeatable)",
    )
    p.add_argument(
        "--ca",
        type=Path,
        default=None,
        metavar="DIR",
        help="sign with the CA in DIR (ca.pem, ca.key) instead of making a new one (rotation)",
    )
    p.add_argument(
        "--names",
        default=",".join(IDENTITIES),
        help=f"comma-separated identities to issue (default {','.join(IDENTITIES)})",
    )
    p.add_argument("--force", action="store_true", help="overwrite existing files")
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
    return run


def run(args: argparse.Namespace) -> int:
    names = [n.strip() for n in args.names.split(",") if n.strip()]
    ca = None
    if args.ca is not None:
        ca = (args.ca / "ca.pem", args.ca / "ca.key")
        missing = [str(p) for p in ca if not p.is_file()]
        if missing:
            raise CertError(f"--ca {args.ca}: {', '.join(missing)} not found")
    check_output_dir(args.out, "--out")  # both checked before anything is created or issued
    if args.zenoh_configs is not None:
        check_output_dir(args.zenoh_configs, "--zenoh-configs")
    output_dir(args.out, "--out")
    paths = issue(args.out, args.days, names, args.ip, args.dns, args.force, ca)
    made = "reused" if ca else "new"
    key_file = args.out / "session.key"
    kept = key_file.exists() and not args.force
    if not kept:
        write_key_file(key_file, force=True)
    print(
        f"bht certs: {'kept' if kept else 'new'} session key {key_file} (0600; give it to both "
        "stations as --key-file)"
    )
    print(f"bht certs: {made} CA {paths.ca_cert} (key {paths.ca_key}: keep it offline)")
    for n in paths.certs:
        d = describe(paths.certs[n])
        print(
            f"bht certs: {n}: {paths.certs[n]}, key {paths.keys[n]}; CN={d['cn']}, "
            f"valid until {d['not_after'][:10]}"
        )
    if args.zenoh_configs is not None:
        router = args.router or [f"127.0.0.1:{ROUTER_PORT}"]
        files = write_zenoh_configs(args.zenoh_configs, args.out, router, args.force)
        print(f"bht certs: Zenoh configs {', '.join(str(p) for p in files.values())}")
    return 0
