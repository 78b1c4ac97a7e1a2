"""File modes of what the project writes, under the most permissive umask (000): private keys
0600, the folders that hold them 0700, the Rerun telemetry rings 0600, new output folders 0700.

Each command runs in a child process whose umask is 000, so a file or folder is private only if
the code asks for it, not because the test machine's umask happens to be strict.
"""

from __future__ import annotations

import os
import stat
import subprocess
from pathlib import Path

from bht import certs
from runtime.rerun_sink import TelemetrySink

from .conftest import PY, REPO

KEY, DIR = 0o600, 0o700


def mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def bht_umask_000(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "bht.cli", *args], cwd=REPO, capture_output=True, text=True, timeout=timeout,
        stdin=subprocess.DEVNULL, preexec_fn=lambda: os.umask(0),
    )  # fmt: skip


def test_keys_and_their_folders_are_the_owners_only(tmp_path):
    out, ca_dir, zdir = tmp_path / "pki", tmp_path / "offline" / "ca", tmp_path / "zenoh"
    r = bht_umask_000("certs", "--out", str(out), "--ca-dir", str(ca_dir),
                      "--zenoh-configs", str(zdir))  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert mode(out) == DIR and mode(ca_dir) == DIR
    keys = sorted(p.name for p in out.glob("*.key"))
    assert keys == sorted([*(f"{n}.key" for n in certs.IDENTITIES), "session.key", "operator.key"])
    for k in keys:
        assert mode(out / k) == KEY, k
    assert mode(out / "stations.pub") == 0o644  # public keys: readable, writable by the owner only
    assert mode(ca_dir / "ca.key") == KEY


def test_the_zenoh_config_folder_is_0700_and_the_router_acl_0600_whatever_the_umask(tmp_path):
    """Issue 27: under umask 000 the configs were 0666 in a 0777 folder, so any local user could
    rewrite the router's access control. Now the folder is 0700, router.json5 0600 and the
    clients' configs 0644, also when the folder existed before (--force rewrites)."""
    out, zdir = tmp_path / "pki", tmp_path / "zenoh"
    for extra in ([], ["--force"]):
        r = bht_umask_000("certs", "--out", str(out), "--zenoh-configs", str(zdir),
                          "--sample-link", "udp", *extra)  # fmt: skip
        assert r.returncode == 0, r.stderr
        assert mode(zdir) == DIR
        assert mode(zdir / "router.json5") == KEY
        for f in zdir.glob("*.json5"):
            if f.name != "router.json5":
                assert mode(f) == 0o644, f.name
        assert len(list(zdir.glob("*.json5"))) == 6  # four identities, two UDP sample configs
        os.chmod(zdir, 0o777)  # as the old code left it: the rerun must close it again


def test_a_new_output_folder_is_the_owners_only_and_an_existing_one_keeps_its_mode(tmp_path):
    """`bht experiment --out` (the same bht.paths.output_dir as the stations' and the demo's)."""
    new = tmp_path / "runs" / "table1"
    args = ["table1", "--set", "duration_s=0.05", "--no-plots", "--no-rrd"]
    r = bht_umask_000("experiment", *args, "--out", str(new))
    assert r.returncode == 0, r.stderr
    assert (new / "metrics.json").is_file() and mode(new) == DIR
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o755)  # a folder the user made and chose: left as it is
    assert bht_umask_000("experiment", *args, "--out", str(shared)).returncode == 0
    assert mode(shared) == 0o755


def test_the_telemetry_ring_is_the_owners_only_whatever_the_umask(tmp_path):
    old = os.umask(0)
    try:
        sink = TelemetrySink("m1", "console", [("t", 1), ("x_m", 3)], recording_id="rid",
                             save=tmp_path / "c.rrd")  # fmt: skip
    finally:
        os.umask(old)
    try:
        assert sink.wait_ready()
        assert mode(sink.path) == KEY
    finally:
        sink.close()
