"""Fixtures of the security tests: a development PKI, secure configs, a TLS router on loopback,
bounded child processes (each stopped by pid at teardown)."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bht import certs

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
PEER = str(Path(__file__).with_name("peer.py"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def pki(tmp_path_factory):
    """The four identities, plus CA-signed certificates with other CNs (intruder) and a
    certificate with CN=console from a foreign CA (forged)."""
    root = tmp_path_factory.mktemp("pki")
    issued = certs.issue(root / "certs")
    certs.issue(root / "certs", names=["intruder"], ca=(issued.ca_cert, issued.ca_key))
    foreign = certs.issue(root / "foreign", names=["console"])
    return {"dir": root / "certs", "issued": issued, "foreign": foreign, "root": root}


def write_config(path: Path, cfg: dict) -> Path:
    path.write_text(json.dumps(cfg))
    return path


def client_config(
    pki, role: str, router: list[str], cert: str | None = None, key_dir: Path | None = None
) -> dict:
    """A secure client config of `role` whose certificate is swapped for `cert` (a name in
    key_dir, default the PKI folder); cert="" removes the client certificate altogether."""
    cfg = certs.zenoh_config(role if role in certs.IDENTITIES else "viewer", pki["dir"], router)
    tls = cfg["transport"]["link"]["tls"]
    if cert == "":
        del tls["connect_private_key"], tls["connect_certificate"]
    elif cert is not None:
        d = key_dir or pki["dir"]
        tls["connect_private_key"] = str(d / f"{cert}.key")
        tls["connect_certificate"] = str(d / f"{cert}.pem")
    return cfg


class Procs:
    """Child processes stopped (SIGTERM, then SIGKILL) by pid at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, argv: list[str], **kw) -> subprocess.Popen:
        kw.setdefault("stdin", subprocess.DEVNULL)
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
        kw.setdefault("text", True)
        p = subprocess.Popen(argv, cwd=REPO, **kw)
        self.procs.append(p)
        return p

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


@pytest.fixture
def procs():
    ps = Procs()
    yield ps
    ps.stop_all()


def run_peer(config: Path, *args: str, timeout: float = 30.0) -> dict:
    """Run peer.py to completion; its last stdout line as JSON."""
    r = subprocess.run(
        [PY, PEER, str(config), *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"peer.py {args} printed nothing (rc {r.returncode}): {r.stderr[-1500:]}"
    return json.loads(lines[-1])


def start_peer(procs: Procs, config: Path, *args: str) -> subprocess.Popen:
    """Start peer.py (sub / watch / alive) and wait until it says it is ready."""
    p = procs.start([PY, PEER, str(config), *args])
    line = p.stdout.readline()
    assert '"ready": true' in line, f"peer.py {args} not ready: {line} {p.stderr.read()[-800:]}"
    return p


def finish(p: subprocess.Popen, timeout: float = 30.0) -> dict:
    out, err = p.communicate(timeout=timeout)
    lines = [ln for ln in out.splitlines() if ln.startswith("{")]
    assert lines, f"no result (rc {p.returncode}): {err[-1500:]}"
    return json.loads(lines[-1])


def wait_listening(port: int, timeout_s: float = 15.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port}")


@pytest.fixture(scope="module")
def secure_router(pki, tmp_path_factory):
    """`bht router` with deploy/secure's router config on a free loopback port (TLS, mTLS, ACL)."""
    d = tmp_path_factory.mktemp("router")
    port = free_port()
    router = [f"127.0.0.1:{port}"]
    files = certs.write_zenoh_configs(d, pki["dir"], router)
    p = subprocess.Popen(
        [PY, "-m", "bht.cli", "router", "--zenoh-config", str(files["router"])],
        cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        wait_listening(port)
        yield {"port": port, "router": router, "files": files, "dir": d, "proc": p}
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)
